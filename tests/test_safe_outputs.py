"""Every file casnet-warp writes goes to a regular file through a temporary one beside it, and
every file a user hands it is read only as a regular file: ``export`` and its sidecar,
``render`` clips, ``experiment --report-only`` (tables, plots, job records, meta.json),
``train``'s progress.csv and TensorBoard logs, ``robots survey``. One writer per run
directory. ``export`` refuses non-finite policies and checks the graph it wrote. Counts, sizes
and seeds are range-checked by option name before anything is written. MuJoCo writes no
MUJOCO_LOG.TXT into the current directory."""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import torch
from support import cli_run

from casnet_warp.api import CHECKPOINT_DIR, load_algorithm, train
from casnet_warp.config import TrainConfig

REPO = Path(__file__).resolve().parents[1]
TINY = dict(robots=("Reacher-v10", "Reacher-v20"), worlds_per_robot=2, task={"max_steps": 20},
            hparams={"n_steps": 20}, backend="mujoco", total_steps=40, eval_splits=(),
            log_formats=("csv",))


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    return train(TrainConfig(out=str(tmp_path_factory.mktemp("safe") / "run"), seed=2, **TINY))


def finishes(fn, seconds: float = 20.0):
    """``fn()``'s exception (or None) if it ends within ``seconds``; a hang fails the test."""
    box: dict = {}

    def target():
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed to the caller
            box["exc"] = exc

    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), f"still running after {seconds} s (hangs)"
    return box.get("exc")


def specials(folder: Path, name: str) -> dict[str, Path]:
    """A FIFO, a symlink to a file, a directory and (as root) a /dev/full of our own, each
    under its own sub-folder at ``name``."""
    out = {}
    for kind in ("FIFO", "symbolic link", "directory", "device"):
        d = folder / kind.replace(" ", "_")
        d.mkdir()
        p = d / name
        if kind == "FIFO":
            os.mkfifo(p)
        elif kind == "symbolic link":
            (d / "victim.txt").write_text("keep me")
            p.symlink_to(d / "victim.txt")
        elif kind == "directory":
            p.mkdir()
        else:
            try:
                os.mknod(p, stat.S_IFCHR | 0o666, os.makedev(1, 7))
            except (PermissionError, OSError):
                d.rmdir()
                continue
        out[kind] = p
    return out


def snapshot(p: Path):
    st = os.lstat(p)
    return st.st_mode, st.st_ino, st.st_rdev


def no_temporaries(folder: Path) -> list[Path]:
    return [f for f in folder.rglob(".*") if f.name.endswith(".tmp")]


# ----------------------------------------------------------------------------------------------
# export


def test_export_refuses_special_targets_and_leaves_no_temporary(run, tmp_path, capsys):
    for kind, target in specials(tmp_path, "p.onnx").items():
        before = snapshot(target)
        rc, _, err = cli_run(capsys, "export", str(run), "--robot", "Reacher-v21", "-o",
                             str(target))
        assert rc == 2 and f"is a {kind}" in err and "Traceback" not in err, (kind, err)
        assert snapshot(target) == before, kind
        assert not (target.parent / "p.onnx.json").exists()
    assert (tmp_path / "symbolic_link" / "victim.txt").read_text() == "keep me"
    assert no_temporaries(tmp_path) == []


def test_export_refuses_a_link_at_the_sidecar_and_never_follows_a_planted_temporary(
        run, tmp_path, capsys):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    (tmp_path / "p.onnx.json").symlink_to(victim)
    rc, _, err = cli_run(capsys, "export", str(run), "--robot", "Reacher-v21", "-o",
                         str(tmp_path / "p.onnx"))
    assert rc == 2 and "p.onnx.json is a symbolic link" in err, err
    assert not (tmp_path / "p.onnx").exists()
    (tmp_path / "p.onnx.json").unlink()
    # The old fixed temporary name: a link planted there is never written through.
    (tmp_path / ".p.onnx.tmp").symlink_to(victim)
    rc, _, err = cli_run(capsys, "export", str(run), "--robot", "Reacher-v21", "-o",
                         str(tmp_path / "p.onnx"))
    assert rc == 0, err
    assert victim.read_text() == "keep me"
    assert (tmp_path / "p.onnx").stat().st_size > 1000


def _damaged(run: Path, tmp_path: Path, edit) -> Path:
    bad = tmp_path / "bad"
    shutil.copytree(run, bad)
    algo = load_algorithm(bad)
    with torch.no_grad():
        edit(algo)
    algo.save(bad / CHECKPOINT_DIR)
    return bad


@pytest.mark.parametrize(("what", "edit"), [
    ("policy weight", lambda a: next(a.policy.parameters()).view(-1)[0].fill_(float("nan"))),
    ("normaliser link.mean", lambda a: a.normalizer.link.mean.view(-1)[0].fill_(float("inf"))),
    ("normaliser link.var (negative)", lambda a: a.normalizer.link.var.view(-1)[0].fill_(-1.0)),
])
def test_export_refuses_a_policy_that_is_not_finite(run, tmp_path, what, edit):
    from casnet_warp.export import ExportCheckError, export_onnx

    bad = _damaged(run, tmp_path, edit)
    with pytest.raises(ExportCheckError, match=what.replace("(", r"\(").replace(")", r"\)")):
        export_onnx(bad, "Reacher-v21", tmp_path / "p.onnx")
    assert not (tmp_path / "p.onnx").exists() and not (tmp_path / "p.onnx.json").exists()
    assert no_temporaries(tmp_path) == []


def test_export_checks_the_written_graph_and_writes_strict_json(run, tmp_path, monkeypatch):
    import casnet_warp.export as ex

    path = ex.export_onnx(run, "Reacher-v21", tmp_path / "ok.onnx")

    def no_constants(token):
        raise AssertionError(f"sidecar holds {token}")

    json.loads(ex.sidecar_path(path).read_text(), parse_constant=no_constants)
    real = ex._run_onnx
    monkeypatch.setattr(ex, "_run_onnx", lambda p, feeds: real(p, feeds) + 1e-3)
    with pytest.raises(ex.ExportCheckError, match="differs from torch by"):
        ex.export_onnx(run, "Reacher-v21", tmp_path / "off.onnx")
    assert not (tmp_path / "off.onnx").exists() and no_temporaries(tmp_path) == []


# ----------------------------------------------------------------------------------------------
# render


def test_render_refuses_special_targets_before_the_episode(run, tmp_path, capsys):
    for suffix in (".gif", ".mp4"):
        sub = tmp_path / suffix[1:]
        sub.mkdir()
        for kind, target in specials(sub, f"clip{suffix}").items():
            before = snapshot(target)
            box: dict = {}
            exc = finishes(lambda t=target, box=box: box.update(r=cli_run(
                capsys, "render", str(run), "--robot", "Reacher-v21", "-o", str(t), "--steps",
                "2", "--size", "32x32")))
            assert exc is None, repr(exc)
            rc, _, err = box["r"]
            assert rc == 2 and f"is a {kind}" in err and "Traceback" not in err, (kind, err)
            assert snapshot(target) == before, (suffix, kind)
        assert (sub / "symbolic_link" / "victim.txt").read_text() == "keep me"
    assert no_temporaries(tmp_path) == []


@pytest.mark.parametrize(("argv", "needle"), [
    (["--size", "20000x16"], "--size: each side must be 16-4096"),
    (["--size", "99999999999999999999x16"], "--size must look like"),
    (["--every", "1000000"], "--every must be an integer in [1, 100000]"),
    (["--every", "0"], "--every must be an integer in [1, 100000]"),
    (["--steps", "-3"], "--steps must be an integer in [1, 100000]"),
    (["--seed", "99999999999999999999999"], "--seed must be an integer in [0, 4294967295]"),
])
def test_render_ranges_by_option_name(run, tmp_path, capsys, argv, needle):
    out = tmp_path / "clip.gif"
    rc, _, err = cli_run(capsys, "render", str(run), "--robot", "Reacher-v21", "-o", str(out),
                         *argv)
    assert rc == 2 and needle in err and "Traceback" not in err, err
    assert not out.exists()


def test_gif_frame_delay_stays_in_the_format():
    import numpy as np
    from PIL import Image

    from casnet_warp.render import GIF_MAX_DELAY_MS, encode_gif

    frames = np.zeros((2, 16, 16, 3), dtype=np.uint8)
    data = encode_gif(frames, dt=100000 * 0.02)  # --every 100000 of a 50 Hz reacher
    im = Image.open(__import__("io").BytesIO(data))
    # Pillow merges the two equal frames into one, their delays added: still in the field
    assert GIF_MAX_DELAY_MS - 20 <= im.info["duration"] <= GIF_MAX_DELAY_MS


# ----------------------------------------------------------------------------------------------
# train: progress.csv, the writer lock, TensorBoard on resume, seeds


def test_train_never_writes_through_a_link_at_progress_csv(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    (out / "progress.csv").symlink_to(victim)
    rc, _, err = cli_run(capsys, "train", "--out", str(out), "--robots", "Reacher-v10",
                         "--worlds", "1", "--steps", "20", "--set", "n_steps=20", "--task",
                         "max_steps=20", "--backend", "mujoco", "--eval-splits", "none",
                         "--no-progress")
    assert rc == 2 and "progress.csv is a symbolic link" in err, err
    assert victim.read_text() == "keep me"


def _hold_lock(folder: Path):
    """A second process holding ``folder``'s writer lock until its stdin closes."""
    code = ("import sys; from casnet_warp.rundir import lock_run_dir\n"
            f"with lock_run_dir({str(folder)!r}):\n"
            "    print('held', flush=True); sys.stdin.read()\n")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    p = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True, env=env)
    assert p.stdout.readline().strip() == "held"
    return p


def test_one_writer_per_run_directory(tmp_path, capsys):
    from casnet_warp.algos.logger import Logger
    from casnet_warp.rundir import RunDirLocked

    out = tmp_path / "run"
    holder = _hold_lock(out)
    try:
        rc, _, err = cli_run(capsys, "train", "--out", str(out), "--robots", "Reacher-v10",
                             "--worlds", "1", "--steps", "20", "--set", "n_steps=20",
                             "--backend", "mujoco", "--eval-splits", "none", "--no-progress")
        assert rc == 2 and f"pid {holder.pid}" in err, err
        assert not (out / "config.json").exists() and not (out / "progress.csv").exists()
        with pytest.raises(RunDirLocked, match=f"pid {holder.pid}") as info:
            Logger(out, ("csv",))  # the library's training path takes it too
        assert info.value.pid == holder.pid
    finally:
        holder.stdin.close()
        holder.wait(10)
    log = Logger(out, ("csv",))  # released with the process: the next writer takes it
    log.close()


def test_study_directory_lock_refuses_a_second_experiment(tmp_path, capsys):
    out = tmp_path / "study"
    holder = _hold_lock(out)
    try:
        rc, _, err = cli_run(capsys, "experiment", "reachers", "--smoke", "--out", str(out),
                             "--seeds", "1", "--jobs", "1", "--quiet")
        assert rc == 2 and f"pid {holder.pid}" in err, err
        assert not (out / "log.txt").exists() and not (out / "jobs").exists()
    finally:
        holder.stdin.close()
        holder.wait(10)


def test_resume_cuts_tensorboard_events_with_progress_csv(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from casnet_warp.algos.logger import Logger

    log = Logger(tmp_path, ("csv", "tensorboard"))
    for step in (100, 200, 300, 400, 500):
        log.record("train/loss", step / 100)
        log.dump(step)
    log.close()  # a run killed after step 500 whose last checkpoint is at step 300
    log = Logger(tmp_path, ("csv", "tensorboard"), resume_step=300)
    log.record("train/loss", -1.0)
    log.dump(400)
    log.close()
    rows = (tmp_path / "progress.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["100", "200", "300", "400"]
    steps = []
    for f in sorted(tmp_path.glob("events.out.tfevents.*")):
        acc = EventAccumulator(str(f), purge_orphaned_data=False)
        acc.Reload()
        steps += [(e.step, e.value) for e in acc.Scalars("train/loss")]
    assert sorted(steps) == [(100, 1.0), (200, 2.0), (300, 3.0), (400, -1.0)]


def test_training_seed_out_of_range_writes_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    rc, _, err = cli_run(capsys, "train", "--out", str(out), "--seed",
                         "99999999999999999999999", "--no-progress")
    assert rc == 2 and "seed: must be >= 0 and <= 4294967295" in err and "Traceback" not in err
    assert not out.exists()


# ----------------------------------------------------------------------------------------------
# eval and experiment option ranges


def test_eval_episodes_and_seed_ranges(run, capsys):
    for argv, needle in ((["--episodes", "100000000000"], "--episodes must be in [1, 100000]"),
                         (["--episodes", "0"], "--episodes must be in [1, 100000]"),
                         (["--seed", "-1"], "--seed must be in [0, 4294967295]")):
        rc, _, err = cli_run(capsys, "eval", str(run), "Reacher-v21", "--no-save", *argv)
        assert rc == 2 and needle in err and "Traceback" not in err, err


def test_eval_refuses_an_edited_family_and_an_unknown_family_label(run, tmp_path, capsys):
    from robots.io import robot_to_string
    from robots.registry import get

    edited = tmp_path / "edited"
    shutil.copytree(run, edited)
    cfg = json.loads((edited / "config.json").read_text())
    (edited / "config.json").write_text(json.dumps({**cfg, "family": "crawler"}))
    for cmd in (["eval", str(edited), "--episodes", "1", "--no-save"],
                ["export", str(edited), "--robot", "Reacher-v21", "-o", str(tmp_path / "e.onnx")]):
        rc, _, err = cli_run(capsys, *cmd)
        assert rc == 2 and "config.json: family 'crawler' does not match its training robot" \
            in err and "Traceback" not in err, err
    f = tmp_path / "alien.xml"
    f.write_text(robot_to_string(get("Reacher-v21").replace(name="my_arm"), "mjcf").replace(
        'name="casnet_family" data="reacher"', 'name="casnet_family" data="alien"'))
    rc, _, err = cli_run(capsys, "eval", str(run), str(f), "--episodes", "1", "--no-save")
    assert rc == 2 and "labelled a 'alien'; this run was trained on the reacher" in err, err


@pytest.mark.parametrize(("argv", "needle"), [
    (["--budget-scale", "inf"], "--budget-scale must be a number in (0, 1000]"),
    (["--budget-scale", "-1"], "--budget-scale must be a number in (0, 1000]"),
    (["--budget-scale", "nan"], "--budget-scale must be a number in (0, 1000]"),
    (["--seeds", "99999999999999999999999"], "--seeds must be integers in [0, 4294967295]"),
    (["--seeds", "1", "1"], "--seeds must be distinct"),
    (["--jobs", "0"], "--jobs must be an integer in [1, 1024]"),
])
def test_experiment_ranges_before_any_file(tmp_path, capsys, argv, needle):
    out = tmp_path / "study"
    rc, _, err = cli_run(capsys, "experiment", "reachers", "--smoke", "--out", str(out), *argv)
    assert rc == 2 and needle in err and "Traceback" not in err, err
    assert not out.exists()


# ----------------------------------------------------------------------------------------------
# experiment --report-only: what it reads and writes


@pytest.fixture
def study(tmp_path) -> Path:
    """A copy of the committed reacher study's records (jobs/*.json, meta.json)."""
    out = tmp_path / "reachers"
    out.mkdir()
    shutil.copytree(REPO / "results" / "reachers" / "jobs", out / "jobs")
    shutil.copy(REPO / "results" / "reachers" / "meta.json", out / "meta.json")
    return out


def report_only(capsys, out: Path) -> tuple[int, str]:
    rc, _, err = cli_run(capsys, "experiment", "reachers", "--report-only", "--out", str(out),
                         "--quiet")
    assert "Traceback" not in err
    return rc, err


def _edit_job(out: Path, key: str, fn) -> None:
    p = out / "jobs" / f"{key}.json"
    doc = json.loads(p.read_text())
    doc = fn(doc) or doc
    p.write_text(json.dumps(doc))


def _first_robot(doc: dict) -> dict:
    return doc["evals"]["test"]["robots"][0]


@pytest.mark.parametrize(("edit", "needle"), [
    (lambda d: [1, 2, 3], "casnet-s1.json: top level must be a JSON object, got list"),
    (lambda d: _first_robot(d).update(returns=[True, False]),
     "evals.test.robots[0] (Reacher-v11).returns[0] must be a finite number, got true"),
    (lambda d: d["evals"]["test"].update(robots={}),
     "evals.test.robots must be a non-empty list of robot results, got {}"),
    (lambda d: d["evals"]["test"].update(episodes=-5),
     "evals.test.episodes must be an integer >= 1, got -5"),
    (lambda d: _first_robot(d).update(sim_errors=-1),
     "(Reacher-v11).sim_errors must be an integer >= 0, got -1"),
    (lambda d: d.update(run_dir="/etc"), "run_dir must be a run directory <study>/runs/<job>"),
    (lambda d: _first_robot(d).update(returns=["x"]), "returns[0] must be a finite number"),
    (lambda d: _first_robot(d).update(returns=[[1, 2], [3]]),
     "returns[0] must be a finite number, got [1, 2]"),
    (lambda d: _first_robot(d).update(successes=[2.0] * len(_first_robot(d)["returns"])),
     "successes[0] must lie in [0.0, 1.0]"),
])
def test_report_only_validates_job_records_field_by_field(study, capsys, edit, needle):
    _edit_job(study, "casnet-s1", edit)
    rc, err = report_only(capsys, study)
    assert rc == 2 and needle in err, err
    assert not (study / "table.md").exists()


def test_report_only_calls_a_cut_record_corrupt_not_unfinished(study, capsys):
    p = study / "jobs" / "casnet-s1.json"
    p.write_bytes(p.read_bytes()[:500])
    rc, err = report_only(capsys, study)
    assert rc == 2 and "casnet-s1.json is not valid JSON (cut short or corrupt?)" in err, err
    p.write_text("[" * 100000 + "]" * 100000)
    rc, err = report_only(capsys, study)
    assert rc == 2 and "casnet-s1.json is not valid JSON" in err, err


@pytest.mark.parametrize(("edit", "needle"), [
    (lambda d: [], "meta.json: top level must be a JSON object, got list"),
    (lambda d: d.update(budget_scale=-1), "budget_scale must be a number in (0, 1000], got -1"),
    (lambda d: d.update(seeds=["1"]), "seeds must be integers"),
    (lambda d: d.update(smoke="yes"), "smoke must be true or false"),
])
def test_report_only_validates_meta_json(study, capsys, edit, needle):
    p = study / "meta.json"
    doc = json.loads(p.read_text())
    doc = edit(doc) if edit(doc) is not None else doc
    p.write_text(json.dumps(doc))
    rc, err = report_only(capsys, study)
    assert rc == 2 and needle in err, err


def test_report_only_reads_no_linked_meta_json(study, capsys):
    (study / "meta.json").unlink()
    (study / "meta.json").symlink_to("/etc/passwd")
    rc, err = report_only(capsys, study)
    assert rc == 2 and "meta.json is a symbolic link" in err, err


@pytest.mark.parametrize("name", ["table.md", "results.csv", "returns.png", "log.txt"])
def test_report_only_never_writes_through_links(study, tmp_path, capsys, name):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    (study / name).symlink_to(victim)
    rc, err = report_only(capsys, study)
    assert rc == 2 and f"{name} is a symbolic link" in err, err
    assert victim.read_text() == "keep me"
    assert name == "table.md" or not (study / "table.md").exists()  # refused before writing


def test_committed_study_records_follow_the_format():
    from experiments.jobfiles import read_job, read_meta

    n = 0
    for study in sorted((REPO / "results").iterdir()):
        if not (study / "meta.json").is_file() or not (study / "jobs").is_dir():
            continue
        read_meta(study)
        for f in (study / "jobs").glob("*.json"):
            assert read_job(study, f.stem) is not None, f
            n += 1
    assert n > 50


# ----------------------------------------------------------------------------------------------
# robot files and the survey


def test_survey_neither_hangs_on_a_fifo_nor_reads_a_device(tmp_path):
    from robots.corpus import survey
    from robots.io import save_robot
    from robots.registry import get

    save_robot(get("Reacher-v21").replace(name="my_arm"), tmp_path / "arm.xml")
    os.mkfifo(tmp_path / "x.xml")
    (tmp_path / "zz.xml").symlink_to("/dev/zero")
    box = {}
    exc = finishes(lambda: box.update(rows=survey([tmp_path], configurations=1)))
    assert exc is None, repr(exc)
    by = {Path(e.path).name: e for e in box["rows"]}
    assert by["arm.xml"].status == "loads"
    assert by["x.xml"].status == "refused" and "is a FIFO" in by["x.xml"].reason
    assert by["zz.xml"].status == "refused" and "is a device" in by["zz.xml"].reason


@pytest.mark.parametrize("kind", ["FIFO", "directory"])
def test_robot_file_that_is_not_a_file_is_named_so(tmp_path, kind):
    from robots.io import load_robot
    from robots.xmlsafe import RobotFileError

    p = tmp_path / "arm.xml"
    os.mkfifo(p) if kind == "FIFO" else p.mkdir()
    box = {}
    exc = finishes(lambda: box.update(r=load_robot(p)))
    assert isinstance(exc, RobotFileError), repr(exc)
    assert f"is a {kind}, not a regular file" in str(exc) and str(p) in str(exc)


# ----------------------------------------------------------------------------------------------
# MuJoCo's log file


def test_no_mujoco_log_in_the_current_directory(tmp_path, monkeypatch, capsys):
    import mujoco

    monkeypatch.chdir(tmp_path)
    rc, _, _ = cli_run(capsys, "robots", "list")
    assert rc == 0
    m = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body><joint/><geom size=".1"/></body></worldbody></mujoco>')
    d = mujoco.MjData(m)
    d.qvel[:] = 1e300  # "Nan, Inf or huge value in QVEL": MuJoCo's warning handler runs
    mujoco.mj_step(m, d)
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
