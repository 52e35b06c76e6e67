"""``casnet-warp train|eval|report|quickstart`` through ``casnet_warp.cli.main``: smoke runs on
tiny budgets, the files they leave, and user errors (message on stderr, exit code 2)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import torch
from support import cli_run

from casnet_warp import cli
from casnet_warp.config import TrainConfig
from casnet_warp.rundir import load_run

TINY = ["--worlds", "2", "--task", "max_steps=20", "--set", "n_steps=20", "--backend", "mujoco",
        "--episodes", "1", "--no-progress"]

# A user's three-link planar arm, hand-written (no casnet metadata), fingertip site at the end.
USER_ARM = """<mujoco model="my_arm">
  <option timestep="0.01" integrator="RK4"/>
  <default><joint type="hinge" axis="0 0 1" damping="1" armature="1"/>
    <motor gear="20" ctrlrange="-1 1" ctrllimited="true"/></default>
  <worldbody>
    <body name="l0"><joint name="j0"/>
      <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.01"/>
      <body name="l1" pos="0.1 0 0"><joint name="j1" range="-3 3" limited="true"/>
        <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.01"/>
        <body name="l2" pos="0.1 0 0"><joint name="j2" range="-3 3" limited="true"/>
          <geom type="capsule" fromto="0 0 0 0.08 0 0" size="0.01"/>
          <site name="arm_tip" pos="0.09 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator><motor joint="j0"/><motor joint="j1"/><motor joint="j2"/></actuator>
</mujoco>
"""




@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "run1"
    rc = cli.main(["train", "--family", "reacher", "--algo", "ppo", "--policy", "casnet",
                   "--seed", "2", "--out", str(out), "--steps", "400", *TINY])
    assert rc == 0
    return out


def test_train_writes_a_run(trained):
    run = load_run(trained)
    assert run.method == "CASNET" and run.config["seed"] == 2
    assert run.config["hparams"]["n_steps"] == 20 and run.config["task"] == {"max_steps": 20}
    assert run.progress["time/steps"][-1] == 400
    assert {r.split for r in run.eval.results} == {"train", "test"}
    assert list(trained.glob("events.out.tfevents.*")), "TensorBoard events missing"


def test_train_resume_extends_the_budget(trained, tmp_path, capsys):
    import shutil

    copy = tmp_path / "run1"
    shutil.copytree(trained, copy)
    rc, out, err = cli_run(capsys, "train", "--out", str(copy), "--resume", "--steps", "600",
                       "--no-progress")
    assert rc == 0, err
    assert "run directory" in out
    cfg = TrainConfig.load(copy)
    assert cfg.total_steps == 600 and cfg.seed == 2
    assert load_run(copy).progress["time/steps"].tolist() == [200, 400, 600]


def test_eval_split_names_and_user_file(trained, tmp_path, capsys):
    arm = tmp_path / "arm.xml"
    arm.write_text(USER_ARM)
    rc, out, err = cli_run(capsys, "eval", str(trained), "--split", "ood", "Reacher-v21", str(arm),
                       "--episodes", "1", "--random", "--no-progress")
    assert rc == 0, err
    lines = out.splitlines()
    header = next(i for i, ln in enumerate(lines) if ln.startswith("robot"))
    assert lines[header].split()[:4] == ["robot", "split", "DOF", "CASNET"]
    rows = {ln.split()[0]: ln.split() for ln in lines[header + 2:] if ln.strip()
            and not ln.startswith("score")}
    assert set(rows) == {"Reacher-v60", "Reacher-v61", "Reacher-v62", "Reacher-v21", "my_arm"}
    assert rows["Reacher-v60"][1:3] == ["ood", "6"] and rows["my_arm"][1] == "custom"
    # "mean +- std": the mean parses as a number
    assert re.fullmatch(r"-?\d+\.\d", rows["Reacher-v21"][3])
    saved = json.loads((trained / "eval.json").read_text())
    assert "my_arm" in {e["robot"] for e in saved["robots"]}


def test_report_is_self_contained(trained, tmp_path, capsys):
    rc, out, err = cli_run(capsys, "report", str(trained), "-o", str(tmp_path / "rep.html"))
    assert rc == 0, err
    html = (tmp_path / "rep.html").read_text()
    assert (tmp_path / "rep.md").is_file()
    assert "data:image/png;base64," in html
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", html)
    assert "CASNET" in html


def test_quickstart_smoke(tmp_path, capsys):
    out = tmp_path / "qs"
    rc, stdout, err = cli_run(capsys, "quickstart", "--out", str(out), "--steps", "1500",
                          "--worlds", "1", "--episodes", "1", "--backend", "mujoco",
                          "--no-progress")
    assert rc == 0, err
    for f in ("report.html", "report.md", "eval.json", "representations.safetensors",
              "zero_shot.md", "baselines/random/eval.json"):
        assert (out / f).is_file(), f
    assert "Zero-shot returns" in stdout
    for name in ("Reacher-v11", "Reacher-v52", "Reacher-v62", "Reacher-v50"):
        assert name in stdout
    run_data = load_run(out)
    reps = run_data.representations
    assert len(set(reps.labels)) == 6  # 1- to 6-DOF reachers
    random_run = load_run(out / "baselines" / "random")
    assert random_run.method == "Random"
    assert {r.robot for r in random_run.eval.results} == {r.robot for r in run_data.eval.results}
    assert random_run.eval.dov_distance == {}  # left out of the transfer analysis
    assert set(run_data.eval.dov_distance) == {r.robot for r in run_data.eval.results}


@pytest.mark.parametrize(
    ("cores", "load", "threads"),
    [(2, 0.3, 2), (2, 0.99, 2), (2, 1.0, 1), (2, 13.6, 1), (1, 0.0, 1), (16, 10.0, 2),
     (None, 0.0, 1), (2, None, 1)],
)
def test_quickstart_takes_the_second_core_only_while_it_is_idle(cores, load, threads):
    from casnet_warp.commands.quickstart import update_threads_for

    assert update_threads_for(cores, load) == threads


def _fake_stat(root, pid, tid, state, nice, comm="py (x) y"):
    d = root / str(pid) / "task" / str(tid)
    d.mkdir(parents=True, exist_ok=True)
    # pid (comm) state, then fields 4-18, then nice (field 19)
    fields = [state] + ["0"] * 15 + [str(nice)] + ["1", "0"]
    (d / "stat").write_text(f"{tid} ({comm}) " + " ".join(fields) + "\n")


def test_competing_load_counts_runnable_threads_at_our_priority_or_above(tmp_path):
    """A niced background job does not take the second core from the quickstart (measured:
    two update threads 1.16x end to end beside niced work at load average 3); a runnable
    thread at the same priority does."""
    import os

    from casnet_warp.commands.quickstart import competing_load, update_threads_for

    mine = os.nice(0)
    _fake_stat(tmp_path, 100, 100, "R", mine)        # competes
    _fake_stat(tmp_path, 100, 101, "S", mine)        # sleeping thread of the same process
    _fake_stat(tmp_path, 200, 200, "R", mine + 10)   # niced: does not compete
    _fake_stat(tmp_path, 300, 301, "R", mine - 1 if mine > -20 else mine)  # higher priority
    _fake_stat(tmp_path, os.getpid(), os.getpid(), "R", mine)  # ourselves: not counted
    load = competing_load(tmp_path, samples=2, interval_s=0.0)
    assert load == 2.0
    assert update_threads_for(2, load) == 1
    (tmp_path / "100" / "task" / "100" / "stat").write_text(
        "100 (py) S " + " ".join(["0"] * 15 + [str(mine), "1", "0"]))
    (tmp_path / "300" / "task" / "301" / "stat").unlink()
    assert competing_load(tmp_path, samples=1) == 0.0
    assert update_threads_for(2, competing_load(tmp_path, samples=1)) == 2


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["train", "--policy", "mlp"], "policy: unknown architecture 'mlp'"),
        (["train", "--set", "n_step=3"], "ppo has no hyperparameter 'n_step'"),
        (["train", "--set", "novalue"], "expected KEY=VALUE"),
        (["train", "--family", "snake"], "unknown family 'snake'"),
        (["eval", "/nonexistent/run", "--split", "test"], "does not exist"),
        (["report", "/nonexistent/run"], "does not exist"),
    ],
)
def test_user_errors_exit_2(argv, needle, capsys, tmp_path):
    argv = [*argv, "--out", str(tmp_path / "r")] if argv[0] == "train" else argv
    rc, _, err = cli_run(capsys, *argv)
    assert rc == 2
    assert needle in err
    assert "Traceback" not in err


def test_cli_cuda_without_a_cuda_device_exits_2(capsys, tmp_path):
    device = "cuda:99" if torch.cuda.is_available() else "cuda"
    rc, _, err = cli_run(capsys, "train", "--out", str(tmp_path / "r"), "--device", device, *TINY)
    assert rc == 2 and "cuda" in err and "Traceback" not in err


def test_cli_refuses_to_overwrite_and_bad_report_suffix(trained, capsys, tmp_path):
    rc, _, err = cli_run(capsys, "train", "--out", str(trained), "--steps", "400", *TINY)
    assert rc == 2 and "already holds a run" in err
    rc, _, err = cli_run(capsys, "report", str(trained), "-o", str(tmp_path / "r.txt"))
    assert rc == 2 and "ending in .html" in err


def test_cli_eval_corrupted_checkpoint_exits_2(trained, tmp_path, capsys):
    import shutil

    copy = tmp_path / "broken"
    shutil.copytree(trained, copy)
    model = next((copy / "checkpoint").glob("model-*.safetensors"))
    model.write_bytes(model.read_bytes()[:100])
    rc, _, err = cli_run(capsys, "eval", str(copy), "--split", "test", "--no-progress")
    assert rc == 2 and "corrupted" in err
