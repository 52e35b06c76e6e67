"""What a new user hits first: ``import casnet_warp`` registers the gymnasium ids (cheaply), and
``casnet-warp train --eval-splits none`` skips the evaluation as its help says."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from casnet_warp import cli
from casnet_warp._gym_ids import ROBOT_NAMES
from robots import registry

ROOT = Path(__file__).resolve().parents[1]


def test_id_list_is_the_registry():
    names = registry.names()
    assert list(ROBOT_NAMES) == names, (
        "casnet_warp/_gym_ids.py is out of date with robots.registry; set ROBOT_NAMES to "
        f"{tuple(names)!r}")


def test_import_casnet_warp_registers_the_ids_without_building_anything():
    # A fresh interpreter: only `import casnet_warp`, then gymnasium.make by id.
    code = """
import sys, gymnasium
import casnet_warp
ids = sorted(k for k in gymnasium.registry if k.startswith("casnet_warp/"))
heavy = sorted(m for m in ("torch", "warp", "mujoco", "robots.registry", "casnet_warp.envs")
               if m in sys.modules)
env = gymnasium.make("casnet_warp/Reacher-v21", backend="mujoco")
obs, _ = env.reset(seed=0)
print(repr((ids, heavy, env.unwrapped.robot.name, env.unwrapped.robot.dof)))
"""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    res = subprocess.run([sys.executable, "-W", "ignore", "-c", code], capture_output=True,
                         text=True, env=env, timeout=300, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    ids, heavy, name, dof = eval(res.stdout.strip().splitlines()[-1])
    assert ids == sorted(f"casnet_warp/{n}" for n in registry.names())
    assert heavy == []  # registration imported none of them; make() did, after this check
    assert name == "Reacher-v21" and dof == registry.get("Reacher-v21").dof


def test_eval_splits_none_skips_the_evaluation(tmp_path, capsys):
    tiny = ["--family", "reacher", "--algo", "ppo", "--steps", "40", "--worlds", "2",
            "--task", "max_steps=20", "--set", "n_steps=20", "--backend", "mujoco",
            "--no-progress"]
    out = tmp_path / "run"
    assert cli.main(["train", *tiny, "--out", str(out), "--eval-splits", "none"]) == 0
    assert json.loads((out / "config.json").read_text())["eval_splits"] == []
    assert not (out / "eval.json").exists()
    assert (out / "checkpoint").is_dir()
    capsys.readouterr()
    rc = cli.main(["train", *tiny, "--out", str(tmp_path / "b"), "--eval-splits", "none",
                   "test"])
    err = capsys.readouterr().err
    assert rc == 2 and "'none' cannot be combined" in err
