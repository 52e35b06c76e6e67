"""``casnet-warp robots list|show|export`` through ``casnet_warp.cli.main``."""

from __future__ import annotations

from pathlib import Path

import mujoco
import pytest

from casnet_warp import cli
from robots import registry
from robots.dov import dov_vector
from robots.io import load_robot, robot_differences

DATA = Path(__file__).parent / "data"


def run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = cli.main(["robots", *argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _rows(out: str) -> list[list[str]]:
    lines = out.strip().splitlines()
    assert lines[0].split() == ["name", "family", "split", "DOF", "legs"]
    return [ln.split() for ln in lines[2:-1]]


def test_list_all(capsys):
    rc, out, err = run(capsys, "list")
    assert rc == 0 and err == ""
    rows = _rows(out)
    assert [r[0] for r in rows] == registry.names()
    assert out.strip().splitlines()[-1] == "344 robots"
    for name, family, split, dof, legs in rows[::17]:
        robot = registry.get(name)
        assert family == robot.family and int(dof) == robot.dof
        assert int(legs) == (robot.n_legs if robot.base.floating else 0)
        assert split == (robot.split or "ood")


@pytest.mark.parametrize(
    ("args", "count"),
    [
        (("--family", "reacher"), 18),
        (("--family", "crawler"), 56),
        (("--family", "manipulator", "--split", "test"), 30),
        (("--family", "reacher", "--split", "train"), 5),
        (("--split", "ood"), 3),
    ],
)
def test_list_filters(capsys, args, count):
    rc, out, _ = run(capsys, "list", *args)
    assert rc == 0
    rows = _rows(out)
    assert len(rows) == count
    if "--family" in args:
        assert {r[1] for r in rows} == {args[args.index("--family") + 1]}


def test_show_registered_robot(capsys):
    robot = registry.get("Hexapod-v45")
    rc, out, err = run(capsys, "show", "Hexapod-v45")
    assert rc == 0 and err == ""
    assert out.startswith("Hexapod-v45  (family crawler, split test)")
    assert f"DOF {robot.dof}, actuators {robot.nu}, limbs 6" in out
    for link in robot.links:
        line = next(ln for ln in out.splitlines() if ln.split()[:1] == [link.name])
        cells = line.split()
        assert float(cells[1]) == pytest.approx(link.length, rel=1e-5)
        assert f"{link.joint.damping:.6g}" in cells and f"{link.actuator.gear:.6g}" in cells
    dov_line = next(ln for ln in out.splitlines() if "DOV vector" in ln)
    assert f"DOV vector ({dov_vector(robot).size})" in dov_line


def test_show_file(capsys):
    rc, out, _ = run(capsys, "show", str(DATA / "arm.xml"))
    assert rc == 0
    assert out.startswith("pedestal_arm  (family custom, split -)")
    assert "unlimited" in out and "passive" in out  # the wrist
    assert "DOV vector: not defined" in out  # a custom robot has no paper DOV space


@pytest.mark.parametrize("fmt", ["mjcf", "urdf"])
def test_export_registered_robot(capsys, tmp_path, fmt):
    out_path = tmp_path / f"robot.{'xml' if fmt == 'mjcf' else 'urdf'}"
    rc, out, err = run(capsys, "export", "Reacher-v31", "--format", fmt, "-o", str(out_path))
    assert rc == 0 and err == "" and out_path.is_file()
    assert f"as {fmt.upper()}" in out
    if fmt == "mjcf":
        model = mujoco.MjModel.from_xml_path(str(out_path))
        assert model.nu == registry.get("Reacher-v31").nu
    assert robot_differences(registry.get("Reacher-v31"), load_robot(out_path)) == []


def test_export_file_format_from_suffix(capsys, tmp_path):
    out_path = tmp_path / "sub" / "legged.xml"
    rc, _, _ = run(capsys, "export", str(DATA / "legged.urdf"), "-o", str(out_path))
    assert rc == 0
    assert out_path.read_text().startswith("<mujoco")
    assert robot_differences(load_robot(DATA / "legged.urdf"), load_robot(out_path)) == []


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (("show", "Reacher-v99"), "no robot named 'Reacher-v99' in family 'reacher'; close"),
        (("show", "NoSuchRobot"), "no robot named 'NoSuchRobot' in the registry"),
        (("show", "missing.urdf"), "robot file not found: missing.urdf"),
        (("show", str(DATA / "bad" / "malformed.xml")), "malformed.xml:6:"),
        (("show", str(DATA / "bad" / "prismatic.urdf")), "unsupported joint type 'prismatic'"),
        (("list", "--family", "fish"), "no family named 'fish'"),
        (("list", "--split", "validation"), "unknown split 'validation'"),
        (("export", "Reacher-v21", "-o", "out.txt"), "from its suffix '.txt'"),
        (("export", "Reacher-v21", "--format", "sdf", "-o", "out.xml"), "unknown format 'sdf'"),
        (("export", "Nope", "-o", "out.xml"), "no robot named 'Nope'"),
    ],
)
def test_errors_exit_2_with_a_message(capsys, tmp_path, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    rc, out, err = run(capsys, *argv)
    assert rc == 2
    assert err.startswith("casnet-warp robots: error: ")
    assert message in err
    assert "Traceback" not in err and out == ""
    assert not list(tmp_path.iterdir())  # nothing written


def test_no_action_prints_help_and_exits_2(capsys):
    rc, out, err = run(capsys)
    assert rc == 2 and "list" in err and "export" in err
