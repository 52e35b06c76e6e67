"""Bad input gets a clear error, never a traceback, a hang or a silent wrong answer (issue 14):
blown-up simulations, hostile run directories, export targets that are not files, filesystem
errors, hyperparameters out of range, robot values out of range, run metadata that disagrees
with the checkpoint, and the ``eval`` command line."""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from support import TINY_TRAIN, cli_run

from casnet_warp import cli
from casnet_warp.api import evaluate, train
from casnet_warp.config import ConfigError, TrainConfig
from robots import registry
from robots.io import load_robot, robot_to_string

# 5 robots x 2 worlds x 20 steps = 200 env steps per PPO iteration; episodes of 20 steps.
TINY = dict(TINY_TRAIN, eval_splits=())


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "tiny"
    return train(TrainConfig(out=str(out), seed=3, **TINY))


def no_armature(robot, name: str):
    """``robot`` renamed, with armature 0 on every joint: the tiny capsule inertias (1e-5 kg m^2)
    against gear 20 and damping 1 make RK4 at 0.01 s diverge on the first step."""
    stripped = robot.map_links(
        lambda _, lk: dataclasses.replace(lk, joint=dataclasses.replace(lk.joint, armature=0.0)))
    return stripped.replace(name=name, split=None)


def plain_urdf(robot, path: Path) -> Path:
    """``robot`` written as URDF without the project's extension, as a vendor file would be."""
    text = re.sub(r"<gazebo>.*?</gazebo>", "", robot_to_string(robot, "urdf"), flags=re.S)
    assert "casnet" not in text
    path.write_text(text)
    return path


# ----------------------------------------------------------------------------------------------
# 1. a blown-up world is never a perfect score


def reach(robot) -> float:
    return max(sum(lk.length for lk in lb.links) + lb.tip_offset for lb in robot.limbs)


def test_blown_up_reacher_world_gets_the_reward_lower_bound():
    from casnet_warp.envs import FamilyVecEnv

    good = registry.get("Reacher-v21")
    bad = no_armature(good, "Broken-v21")
    env = FamilyVecEnv([good, bad], 2, backend="mujoco", family="reacher",
                       task={"max_steps": 20})
    env.reset(seed=0)
    g = torch.Generator().manual_seed(0)
    rewards = []
    a = torch.rand(env.num_envs, env.max_actuators, generator=g) * 2 - 1
    _, r, term, trunc, info = env.step(a)
    # Hand-derived bound: tip and goal lie within the reach R of the base, so the distance is
    # at most 2R; the control cost is at most the mean of ctrlrange^2 = 1 (ctrl weight 1).
    worst = -2.0 * reach(good) - 1.0
    np.testing.assert_array_equal(info["sim_error"].numpy(), [False, False, True, True])
    assert term[2:].all() and not term[:2].any()
    np.testing.assert_allclose(r[2:].numpy(), 20 * worst, rtol=1e-6)
    rewards.append(r[:2])
    for _ in range(40):
        a = torch.rand(env.num_envs, env.max_actuators, generator=g) * 2 - 1
        _, r, _, _, info = env.step(a)
        rewards.append(r[:2])
    assert float(torch.cat(rewards).min()) >= worst  # it is a lower bound of the real reward


def test_single_env_fast_path_scores_a_blown_up_world_as_the_vector_env():
    from casnet_warp.envs.single import CasnetEnv

    bad = no_armature(registry.get("Reacher-v21"), "Broken-v21")
    out = {}
    for fast in (True, False):
        env = CasnetEnv(bad, backend="mujoco", task={"max_steps": 20}, fast=fast)
        env.reset(seed=0)
        _, r, term, _, info = env.step(np.ones(env.action_space.shape, dtype=np.float32))
        assert info["sim_error"] and term
        out[fast] = r
    worst = -2.0 * reach(registry.get("Reacher-v21")) - 1.0
    np.testing.assert_allclose(out[True], out[False], rtol=1e-6)
    np.testing.assert_allclose(out[True], 20 * worst, rtol=1e-6)


def test_blown_up_manipulator_world_is_no_success():
    from casnet_warp.envs import FamilyVecEnv

    bad = no_armature(registry.get("Manipulator-v5-00"), "Broken-arm")
    bad = bad.replace(limbs=tuple(
        dataclasses.replace(lb, links=tuple(
            dataclasses.replace(lk, actuator=dataclasses.replace(lk.actuator, gear=1e4))
            for lk in lb.links)) for lb in bad.limbs))
    env = FamilyVecEnv([bad], 2, backend="mujoco", family="manipulator",
                       task={"max_steps": 10, "distance_threshold": 100.0})
    env.reset(seed=0)
    for _ in range(3):
        _, r, term, _, info = env.step(torch.ones(env.num_envs, env.max_actuators))
        if info["sim_error"].all():
            break
    assert info["sim_error"].all() and term.all()
    # With a 100 m threshold the frozen state counts as reached: still no success, no reward.
    assert float(r.abs().max()) == 0.0 and float(info["is_success"].max()) == 0.0


def test_eval_names_blown_up_robot_and_counts_it(run_dir, tmp_path, capsys):
    mjcf = tmp_path / "my_arm.xml"  # MJCF says armature="0" explicitly
    mjcf.write_text(robot_to_string(no_armature(registry.get("Reacher-v21"), "my_arm"), "mjcf"))
    rc, out, err = cli_run(capsys, "eval", str(run_dir), str(mjcf), "--episodes", "2",
                           "--no-progress")
    assert rc == 1
    assert "my_arm" in err and "blew up" in err and "2 of 2 episodes" in err
    assert "blown up" in out and "2/2" in out
    doc = json.loads((run_dir / "eval.json").read_text())
    (entry,) = [e for e in doc["robots"] if e["robot"] == "my_arm"]
    assert entry["sim_errors"] == 2
    worst = -2.0 * reach(registry.get("Reacher-v21")) - 1.0
    assert max(entry["returns"]) <= 20 * worst * (1 - 1e-6)
    res = evaluate(run_dir, ["Reacher-v21"], episodes=2)
    assert res["Reacher-v21"].sim_errors == 0 and res["Reacher-v21"].mean > 20 * worst


def test_training_refuses_to_go_on_past_blown_up_worlds():
    from casnet_warp.algos.base import SimulationBlowUpError
    from casnet_warp.algos.ppo import PPO, PPOConfig
    from casnet_warp.envs import FamilyVecEnv

    good = registry.get("Reacher-v10")
    bad = no_armature(registry.get("Reacher-v21"), "Broken-v21")
    env = FamilyVecEnv([good, bad], 2, backend="mujoco", family="reacher",
                       task={"max_steps": 20})
    algo = PPO(env, "casnet", None, PPOConfig(n_steps=20), seed=0)
    with pytest.raises(SimulationBlowUpError, match="Broken-v21: 40") as info:
        algo.learn(400)
    assert "Reacher-v10" not in str(info.value)
    assert algo.iteration == 0  # refused before the iteration counted (or was checkpointed)


@pytest.mark.parametrize("name", ["Reacher-v21", "Reacher-v60", "Manipulator-v7-03"])
@pytest.mark.parametrize("backend", ["mujoco", "warp"])
def test_plain_urdf_arm_does_not_blow_up(name, backend, tmp_path):
    from casnet_warp.envs import FamilyVecEnv

    robot = load_robot(plain_urdf(registry.get(name), tmp_path / "arm.urdf"))
    assert all(lk.joint.armature > 0 for lk in robot.links)
    env = FamilyVecEnv([robot], 2, backend=backend, family=registry.get(name).family)
    env.reset(seed=0)
    g = torch.Generator().manual_seed(0)
    for _ in range(150):
        a = torch.rand(env.num_envs, env.max_actuators, generator=g) * 2 - 1
        _, _, _, _, info = env.step(a)
        assert not info["sim_error"].any()


def test_progress_bars_name_blown_up_robots():
    import io

    from casnet_warp.api import Progress
    from casnet_warp.commands.train import ProgressBars

    f = io.StringIO()
    bars = ProgressBars(enabled=False, file=f)
    bars(Progress("eval", 1, 10))
    bars(Progress("eval", 2, 10, sim_errors={"my_arm": 3}))
    bars(Progress("eval", 3, 10, sim_errors={"my_arm": 3}))
    assert f.getvalue().count("my_arm (3 episodes)") == 1


# ----------------------------------------------------------------------------------------------
# 2. a hostile run directory reads nothing outside itself and nothing but regular files


def finishes(fn, seconds: float = 20.0):
    """``fn()``'s exception (or None) if it finishes within ``seconds``; else the test fails
    (a hang is a defect, not a pass)."""
    import threading

    box: dict = {}

    def target():
        try:
            fn()
        except Exception as exc:  # noqa: BLE001 - handed to the caller
            box["exc"] = exc

    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), f"still running after {seconds} s (hangs)"
    return box.get("exc")


def copy_run(run_dir: Path, tmp_path: Path, name: str = "copy") -> Path:
    out = tmp_path / name
    shutil.copytree(run_dir, out)
    return out


def edit_manifest(run: Path, fn) -> Path:
    mpath = run / "checkpoint" / "checkpoint.json"
    doc = json.loads(mpath.read_text())
    fn(doc)
    mpath.write_text(json.dumps(doc))
    return mpath


@pytest.mark.parametrize("target", ["/dev/zero", "/etc/passwd", "../config.json",
                                    "sub/model.safetensors", "fifo", "link"])
def test_manifest_cannot_name_files_outside_or_special(run_dir, tmp_path, target):
    import os

    from casnet_warp.algos.checkpoint import CheckpointError

    run = copy_run(run_dir, tmp_path)
    ck = run / "checkpoint"
    model = next(ck.glob("model-*.safetensors"))
    if target == "fifo":
        os.mkfifo(ck / "fifo.safetensors")
        target = "fifo.safetensors"
    elif target == "link":
        (ck / "link.safetensors").symlink_to(model)
        target = "link.safetensors"
    edit_manifest(run, lambda d: d["files"].update(model=target))
    exc = finishes(lambda: evaluate(run, ["Reacher-v21"], episodes=1))
    if exc is None and target == "fifo.safetensors":
        os.open(ck / target, os.O_WRONLY | os.O_NONBLOCK)
    assert isinstance(exc, CheckpointError), repr(exc)
    assert target.split("/")[-1] in str(exc) or target in str(exc)
    assert re.search(r"not a plain file name|symbolic link|FIFO|not a regular", str(exc))


@pytest.mark.parametrize("what", ["config.json", "checkpoint/checkpoint.json", "eval.json"])
@pytest.mark.parametrize("kind", ["symlink", "fifo", "device"])
def test_run_files_must_be_regular_files(run_dir, tmp_path, what, kind):
    import os

    from casnet_warp.api import read_eval
    from casnet_warp.rundir import load_run

    run = copy_run(run_dir, tmp_path)
    if what == "eval.json":
        evaluate(run, ["Reacher-v21"], episodes=1, save=True)
    p = run / what
    p.unlink()
    if kind == "symlink":
        secret = tmp_path / "secret.json"
        secret.write_text(json.dumps({"format": "x"}))
        p.symlink_to(secret)
    elif kind == "fifo":
        os.mkfifo(p)
    else:
        p.symlink_to("/dev/zero")
    reader = {"config.json": lambda: evaluate(run, ["Reacher-v21"], episodes=1),
              "checkpoint/checkpoint.json": lambda: evaluate(run, ["Reacher-v21"], episodes=1),
              "eval.json": lambda: read_eval(run)}[what]
    for fn in (reader, lambda: load_run(run)):
        if what == "checkpoint/checkpoint.json" and fn is not reader:
            continue
        exc = finishes(fn)
        assert isinstance(exc, ValueError), repr(exc)
        assert what.split("/")[-1] in str(exc)
        assert re.search(r"symbolic link|FIFO|not a regular|a device", str(exc)), str(exc)


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (lambda d: d.pop("counters"), "'counters' .* is missing"),
        (lambda d: d["counters"].update(num_steps="12x"), "counters.num_steps must be a non-neg"),
        (lambda d: d["counters"].update(iteration=-1), "counters.iteration must be a non-neg"),
        (lambda d: d.pop("arch"), "lacks 'arch'"),
        (lambda d: d["sha256"].update(model="zz"), "not a SHA-256"),
    ],
)
def test_checkpoint_counter_errors_are_clear(run_dir, tmp_path, edit, needle):
    from casnet_warp.algos.checkpoint import CheckpointError

    run = copy_run(run_dir, tmp_path)
    edit_manifest(run, edit)
    with pytest.raises(CheckpointError, match=needle):
        evaluate(run, ["Reacher-v21"], episodes=1)
    cfg = TrainConfig.load(run).replace(out=str(run), total_steps=600)
    with pytest.raises(CheckpointError, match=needle):
        train(cfg, resume=True)


# ----------------------------------------------------------------------------------------------
# 3. export writes files, it never replaces a device, FIFO, directory or symlink
# 5. filesystem errors are messages, and leave no temporary file behind


def special_targets(tmp_path: Path) -> dict[str, Path]:
    import os
    import stat

    out = {}
    os.mkfifo(tmp_path / "fifo.xml")
    out["FIFO"] = tmp_path / "fifo.xml"
    (tmp_path / "real.xml").write_text("keep me")
    (tmp_path / "link.xml").symlink_to(tmp_path / "real.xml")
    out["symbolic link"] = tmp_path / "link.xml"
    (tmp_path / "dir.xml").mkdir()
    out["directory"] = tmp_path / "dir.xml"
    try:  # a /dev/full of our own (char device 1, 7): needs root, as the report's case did
        os.mknod(tmp_path / "full.xml", stat.S_IFCHR | 0o666, os.makedev(1, 7))
        out["device"] = tmp_path / "full.xml"
    except (PermissionError, OSError):
        pass
    return out


def snapshot(p: Path):
    import os

    st = os.lstat(p)
    return st.st_mode, st.st_ino, st.st_rdev


def test_export_refuses_targets_that_are_not_files(tmp_path, capsys):
    for kind, target in special_targets(tmp_path).items():
        before = snapshot(target)
        rc, _, err = cli_run(capsys, "robots", "export", "Reacher-v21", "--format", "mjcf",
                             "-o", str(target))
        assert rc == 2, kind
        assert f"is a {kind}" in err, err
        assert "Traceback" not in err
        assert snapshot(target) == before, kind
    assert (tmp_path / "real.xml").read_text() == "keep me"
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.parametrize("argv", [
    ["robots", "export", "Reacher-v21", "-o", "{f}/arm.xml"],
    ["train", "--out", "{f}/run", "--steps", "200", "--worlds", "1", "--no-progress"],
    ["report", "RUN", "-o", "{f}/report.html"],
])
def test_paths_under_a_file_are_errors_not_tracebacks(run_dir, tmp_path, capsys, argv):
    f = tmp_path / "a_file"
    f.write_text("x")
    argv = [a.replace("{f}", str(f)).replace("RUN", str(run_dir)) for a in argv]
    rc, _, err = cli_run(capsys, *argv)
    assert rc == 2 and "Traceback" not in err
    assert str(f) in err and ("Not a directory" in err or "File exists" in err), err


def test_full_disk_during_export_leaves_no_temporary_file(tmp_path, capsys, monkeypatch):
    import errno
    import os

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "replace", full)
    rc, _, err = cli_run(capsys, "robots", "export", "Reacher-v21", "-o",
                         str(tmp_path / "arm.urdf"))
    assert rc == 2 and "No space left on device" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------------------------
# 11. options may come between RUN and the robot names


def test_eval_options_between_run_and_robots(run_dir, capsys):
    rc, out, err = cli_run(capsys, "eval", str(run_dir), "--episodes", "1", "Reacher-v21",
                           "Reacher-v12", "--no-save", "--no-progress")
    assert rc == 0, err
    assert "Reacher-v21" in out and "Reacher-v12" in out and "1 episodes each" in out
    with pytest.raises(SystemExit):
        cli.main(["eval", str(run_dir), "--episodes", "1", "Reacher-v21", "--bogus"])
    assert "unrecognized arguments: --bogus" in capsys.readouterr().err


# ----------------------------------------------------------------------------------------------
# 6. hyperparameters are range-checked before anything runs; a crashed start does not block


@pytest.mark.parametrize(("family", "setting", "needle"), [
    ("reacher", "n_steps=0", "hparams.n_steps: must be >= 1, got 0"),
    ("reacher", "n_minibatches=0", "hparams.n_minibatches: must be >= 1, got 0"),
    ("reacher", "gamma=5", "hparams.gamma: must be in (0, 1], got 5"),
    ("reacher", "lr=-0.1", "hparams.lr: must be > 0, got -0.1"),
    ("reacher", "target_kl=0", "hparams.target_kl: must be > 0, got 0"),
    ("crawler", "batch_size=0", "hparams.batch_size: must be >= 1, got 0"),
    ("crawler", "tau=2", "hparams.tau: must be in (0, 1], got 2"),
    ("manipulator", "polyak=1", "hparams.polyak: must be in [0, 1), got 1"),
])
def test_hyperparameters_out_of_range_are_refused_at_once(tmp_path, capsys, family, setting,
                                                          needle):
    import time

    out = tmp_path / "r"
    t0 = time.perf_counter()
    rc, _, err = cli_run(capsys, "train", "--family", family, "--set", setting, "--out",
                         str(out), "--steps", "200", "--no-progress")
    assert rc == 2 and needle in err and "Traceback" not in err, err
    assert time.perf_counter() - t0 < 10 and not out.exists()


def test_run_that_stopped_before_its_first_checkpoint_can_be_rerun(run_dir, tmp_path):
    crashed = tmp_path / "crashed"
    crashed.mkdir()
    shutil.copy(run_dir / "config.json", crashed / "config.json")
    (crashed / "progress.csv").write_text("step,time/steps\n200,200\n")
    cfg = TrainConfig.load(run_dir).replace(out=str(crashed), total_steps=200)
    train(cfg)
    assert (crashed / "checkpoint" / "checkpoint.json").is_file()
    assert (crashed / "progress.csv").read_text().count("\n200,") <= 1
    with pytest.raises(ValueError, match="already holds a run"):
        train(cfg)  # now it does hold one


# ----------------------------------------------------------------------------------------------
# 10. run metadata agrees with the checkpoint; a resume cannot shrink the budget


@pytest.mark.parametrize(("key", "value", "needle"), [
    ("policy", "expert", "policy: config.json says 'expert', the checkpoint holds 'casnet'"),
    ("seed", 9, "seed: config.json says 9, the checkpoint 3"),
    ("robots", ["Reacher-v10", "Reacher-v21", "Reacher-v30", "Reacher-v40", "Reacher-v50"],
     "robots: config.json says"),
    ("worlds_per_robot", 4, "robots: config.json says"),
    ("hparams", {"n_steps": 40}, "n_steps (40 vs 20)"),
])
def test_edited_config_json_cannot_relabel_the_checkpoint(run_dir, tmp_path, key, value,
                                                         needle):
    from casnet_warp.algos.checkpoint import CheckpointError

    run = copy_run(run_dir, tmp_path)
    doc = json.loads((run / "config.json").read_text())
    doc[key] = {**doc[key], **value} if isinstance(value, dict) else value
    doc["out"] = str(run)
    (run / "config.json").write_text(json.dumps(doc))
    with pytest.raises(CheckpointError, match=re.escape(needle)):
        evaluate(run, ["Reacher-v21"], episodes=1)


def test_resume_cannot_shrink_the_budget(run_dir, tmp_path):
    run = copy_run(run_dir, tmp_path)
    doc = json.loads((run / "config.json").read_text())
    doc["out"] = str(run)
    (run / "config.json").write_text(json.dumps(doc))
    before = (run / "config.json").read_text()
    cfg = TrainConfig.load(run).replace(total_steps=200)
    with pytest.raises(ConfigError, match="has already trained 400 env steps"):
        train(cfg, resume=True)
    assert (run / "config.json").read_text() == before


# ----------------------------------------------------------------------------------------------
# 4. the entity pre-check reads UTF-16 and UTF-32 files too


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-le", "utf-16-be", "utf-32",
                                      "utf-32-be"])
@pytest.mark.parametrize("fmt", ["mjcf", "urdf"])
def test_entities_are_refused_in_every_encoding(encoding, fmt, tmp_path):
    from robots.xmlsafe import RobotFileError

    text = robot_to_string(registry.get("Reacher-v21"), fmt)
    root = "<mujoco" if fmt == "mjcf" else "<robot"
    text = text.replace(root, f'<!DOCTYPE r [<!ENTITY e "0.01">]>\n{root}', 1)
    text = text.replace('"0.01"', '"&e;"', 2)  # used, as an attacker would
    path = tmp_path / ("arm.xml" if fmt == "mjcf" else "arm.urdf")
    path.write_bytes(text.encode(encoding))
    with pytest.raises(RobotFileError, match=r"declares an XML entity \(<!ENTITY e") as info:
        load_robot(path)
    assert str(info.value).startswith(f"{path}:")
    if encoding in ("utf-16", "utf-32"):  # with a byte order mark: without entity it reads
        path.write_bytes(robot_to_string(registry.get("Reacher-v21"), fmt).encode(encoding))
        assert load_robot(path).name == "Reacher-v21"


# ----------------------------------------------------------------------------------------------
# 7. robot values are bounded


@pytest.mark.parametrize(("fmt", "old", "new", "needle"), [
    ("mjcf", 'name="casnet_frame_skip" data="2"', 'name="casnet_frame_skip" data="1000000000"',
     "frame_skip = 1000000000"),
    ("mjcf", 'gear="20.0"', 'gear="1e30"', "actuator.gear = 1e+30"),
    ("urdf", '<mass value="0.032463124087094536"/>', '<mass value="1e300"/>', "mass = 1e+300"),
    ("urdf", '<mass value="0.032463124087094536"/>', '<mass value="1e-300"/>', "mass = 1e-300"),
    ("urdf", 'length="0.09"', 'length="-0.09"', "length='-0.09': sizes must be finite"),
])
def test_robot_values_out_of_bounds_are_refused(fmt, old, new, needle, tmp_path):
    from robots.xmlsafe import RobotFileError

    text = robot_to_string(registry.get("Reacher-v21"), fmt)
    assert old in text
    path = tmp_path / ("arm.xml" if fmt == "mjcf" else "arm.urdf")
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(RobotFileError, match=re.escape(needle)) as info:
        load_robot(path)
    assert info.value.line is not None  # names the element


@pytest.mark.parametrize("value", ["nan", "inf", "2.5", "0"])
def test_a_frame_skip_that_is_not_a_count_is_refused_by_name(value, tmp_path):
    from robots.xmlsafe import RobotFileError

    text = robot_to_string(registry.get("Reacher-v21"), "mjcf")
    old = 'name="casnet_frame_skip" data="2"'
    assert old in text
    path = tmp_path / "arm.xml"
    path.write_text(text.replace(old, f'name="casnet_frame_skip" data="{value}"', 1))
    with pytest.raises(RobotFileError, match="casnet_frame_skip must be one integer >= 1"):
        load_robot(path)


def test_robot_limits_keep_every_registered_robot():
    from robots.model import LIMITS

    assert LIMITS["frame_skip"][1] >= max(registry.get(n).options.frame_skip
                                          for n in registry.names())
    assert len(registry.names()) > 300  # all built, so all within the limits


# ----------------------------------------------------------------------------------------------
# 8. a bound on elements bounds the time; 9. what to_mjcf writes, the reader reads


def long_chain(n: int):
    base = registry.get("Reacher-v21")
    lk = base.links[0]
    links = tuple(dataclasses.replace(lk, name=f"l{i}", length=0.01) for i in range(n))
    limb = dataclasses.replace(base.limbs[0], links=links)
    return base.replace(name=f"chain{n}", limbs=(limb,), split=None)


def test_many_elements_are_refused_quickly(tmp_path):
    import time

    from robots.xmlsafe import MAX_ELEMENTS, RobotFileError

    text = robot_to_string(registry.get("Reacher-v21"), "mjcf")
    sites = "".join(f'<site name="s{i}" pos="0 0 0"/>' for i in range(MAX_ELEMENTS + 10))
    text = text.replace("<worldbody>", "<worldbody>" + sites, 1)
    path = tmp_path / "sites.xml"
    path.write_text(text)
    t0 = time.perf_counter()
    with pytest.raises(RobotFileError, match=f"more than {MAX_ELEMENTS} XML elements"):
        load_robot(path)
    assert time.perf_counter() - t0 < 10


def test_longest_chain_the_model_allows_round_trips_and_deeper_files_are_clear(tmp_path):
    from robots.model import LIMITS, ValidationError
    from robots.xmlsafe import MAX_DEPTH, RobotFileError

    n = int(LIMITS["links_per_limb"][1])
    assert n + 8 <= MAX_DEPTH  # mujoco > worldbody > base > n bodies > geom/site
    path = tmp_path / "chain.xml"
    path.write_text(robot_to_string(long_chain(n), "mjcf"))
    assert len(load_robot(path).links) == n
    with pytest.raises(ValidationError, match=r"links \(count\) = 201"):
        long_chain(n + 1)
    deep = "<mujoco><worldbody>" + "<body>" * 300 + "</body>" * 300 + "</worldbody></mujoco>"
    path.write_text(deep)
    with pytest.raises(RobotFileError, match=f"nested deeper than {MAX_DEPTH} levels") as info:
        load_robot(path)
    assert "XML_PARSE_HUGE" not in str(info.value)
