"""``casnet-warp export`` / ``casnet_warp.export_onnx``: the ONNX graph, run by onnxruntime,
gives the torch policy's deterministic actions (``Algorithm.predict``, the packed-sequence
implementation the package acts with) within 1e-5 on 1,000 observations of real rollouts, for a
reacher (PPO: clipped mean), a crawler (PPO, depth 2, four legs) and a manipulator (DDPG+HER:
tanh). The sidecar is checked against the robot and the normaliser; misfits get clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from casnet_warp import cli
from casnet_warp.api import CHECKPOINT_DIR, load_algorithm, make_env, train
from casnet_warp.config import TrainConfig
from casnet_warp.export import export_onnx, sidecar_path
from robots import registry

ort = pytest.importorskip("onnxruntime", reason="the [onnx] extra (.ci/run installs it)")

RUNS = {
    "reacher": dict(family="reacher", algo="ppo", robots=("Reacher-v10", "Reacher-v20"),
                    task={"max_steps": 20}, hparams={"n_steps": 20}),
    "crawler": dict(family="crawler", algo="ppo", robots=("Quadruped-v10",),
                    task={"max_steps": 20}, hparams={"n_steps": 20}),
    "manipulator": dict(family="manipulator", algo="ddpg_her", robots=("Manipulator-v5-00",),
                        task={"max_steps": 10},
                        hparams={"episode_steps": 10, "batch_size": 16,
                                 "updates_per_world_episode": 1.0}),
}
# Robots exported: one not trained on where the family allows (zero-shot, a different DOF).
TARGETS = {"reacher": "Reacher-v31", "crawler": "Hexapod-v26", "manipulator": "Manipulator-v6-03"}


def _tiny_run(root: Path, family: str) -> Path:
    run = train(TrainConfig(out=str(root / family), backend="mujoco", worlds_per_robot=2,
                            total_steps=40, eval_splits=(), log_formats=("csv",),
                            **RUNS[family]))
    # A few dozen steps barely move the initial weights, whose action head is scaled by 0.01
    # (actions ~0.01): perturb every policy weight and give the action head unit gain, so the
    # actions span [-1, 1], saturate the squashing and differ between states.
    algo = load_algorithm(run)
    g = torch.Generator().manual_seed(7)
    actor = getattr(algo, algo.actor_name)
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(torch.randn(p.shape, generator=g, dtype=p.dtype) * 0.1)
        w = actor.action_head.weight
        w.copy_(w / w.norm() * 3.0)
    algo.save(run / CHECKPOINT_DIR)
    return run


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("export")
    return {f: _tiny_run(root, f) for f in RUNS}


def _observations(run: Path, robot: str, n: int = 1000):
    """n observations of ``robot`` from random-action rollouts (50 worlds x 20 steps)."""
    cfg = TrainConfig.load(run)
    env = make_env(cfg.replace(task={"max_steps": 1000}), [robot], 50)
    g = torch.Generator().manual_seed(3)
    obs_list = [env.reset(seed=11)]
    while sum(o.batch_size for o in obs_list) < n:
        a = torch.rand(env.num_envs, env.max_actuators, generator=g) * 2 - 1
        obs_list.append(env.step(a)[0])
    env.close()
    cat = {k: torch.cat([getattr(o, k) for o in obs_list])[:n]
           for k in ("link", "n_links", "limb", "n_limbs", "external")}
    from kinematics.cascade import CascadeObs

    return CascadeObs(cat["link"], cat["n_links"], cat["limb"], cat["n_limbs"],
                      cat["external"], obs_list[0].depth)


@pytest.mark.parametrize("family", list(RUNS))
def test_onnx_actions_equal_torch(runs, family, tmp_path):
    run, robot = runs[family], TARGETS[family]
    path = export_onnx(run, robot, tmp_path / "policy.onnx")
    side = json.loads(sidecar_path(path).read_text())
    obs = _observations(run, robot)
    want = load_algorithm(run).predict(obs, deterministic=True).numpy()
    r = registry.get(robot)
    assert want.shape == (1000, r.nu)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    feeds = {i["name"]: getattr(obs, i["name"]).numpy().astype(np.float32)
             for i in side["inputs"]}
    assert [i.name for i in sess.get_inputs()] == list(feeds)
    (got,) = sess.run(["action"], feeds)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
    # One observation at a time, as a controller feeds it (the graph was traced with N = 2).
    (one,) = sess.run(["action"], {k: v[7:8] for k, v in feeds.items()})
    np.testing.assert_allclose(one, want[7:8], rtol=0, atol=1e-5)
    # The comparison means something: actions spread over [-1, 1] and differ between states.
    assert want.std(axis=0).min() > 0.05 and np.abs(want).max() > 0.5
    # Sidecar: the robot's actuators in Robot.links order, input shapes, the normaliser.
    assert side["robot"] == robot and side["family"] == family and side["dof"] == r.dof
    assert [a["joint"] for a in side["action"]["actuators"]] == [
        f"{lk.name}_joint" for lk in r.links]
    assert [a["gear"] for a in side["action"]["actuators"]] == [lk.actuator.gear for lk in r.links]
    for i in side["inputs"]:
        assert list(feeds[i["name"]].shape[1:]) == i["shape"][1:]
        cols = [c for f in i["features"] for c in f["columns"]]
        assert cols == list(range(i["shape"][-1]))
    assert side["action"]["squash"] == ("clip" if RUNS[family]["algo"] == "ppo" else "tanh")
    algo = load_algorithm(run)
    np.testing.assert_allclose(side["normalizer"]["link"]["mean"],
                               algo.normalizer.link.mean.double().numpy())
    assert side["limbs"] == [{"name": lb.name, "links": [lk.name for lk in lb.links],
                              "n_links": lb.dof} for lb in r.limbs]


def test_robots_that_do_not_fit_get_clear_errors(runs, tmp_path):
    with pytest.raises(ValueError, match="is a crawler; this run was trained on the reacher"):
        export_onnx(runs["reacher"], "Hexapod-v26", tmp_path / "p.onnx")
    with pytest.raises(ValueError, match="not the split 'test'"):
        export_onnx(runs["reacher"], "test", tmp_path / "p.onnx")
    with pytest.raises(ValueError, match="must end in .onnx"):
        export_onnx(runs["reacher"], "Reacher-v21", tmp_path / "p.bin")
    # A user's file of another family's shape: a four-legged robot for a chain (depth-1) run.
    from robots.io import robot_to_string

    quad = registry.get("Quadruped-v10")
    f = tmp_path / "my_quad.xml"
    f.write_text(robot_to_string(quad, "mjcf").replace("Quadruped-v10", "my_quad")
                 .replace("crawler", "custom"))
    with pytest.raises(ValueError, match=r"cannot be placed in the reacher family|single-limb"):
        export_onnx(runs["reacher"], str(f), tmp_path / "p.onnx")
    assert not (tmp_path / "p.onnx").exists()


def test_cli_export(runs, tmp_path, capsys):
    out = tmp_path / "arm.onnx"
    rc = cli.main(["export", str(runs["reacher"]), "--robot", "Reacher-v21", "--format",
                   "onnx", "-o", str(out)])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert out.is_file() and sidecar_path(out).is_file() and str(out) in cap.out
    # A user's robot file (here a registered reacher written out under another name).
    from robots.io import robot_to_string

    arm = tmp_path / "my_arm.xml"
    arm.write_text(robot_to_string(registry.get("Reacher-v42"), "mjcf").replace(
        'model="Reacher-v42"', 'model="my_arm"'))
    rc = cli.main(["export", str(runs["reacher"]), "--robot", str(arm), "-o",
                   str(tmp_path / "my_arm.onnx")])
    assert rc == 0, capsys.readouterr().err
    side = json.loads(sidecar_path(tmp_path / "my_arm.onnx").read_text())
    assert side["robot"] == "my_arm" and side["dof"] == registry.get("Reacher-v42").dof
    assert side["outputs"][0]["shape"] == ["N", registry.get("Reacher-v42").nu]
    capsys.readouterr()
    rc = cli.main(["export", str(runs["reacher"]), "--robot", "Quadruped-v10", "-o",
                   str(tmp_path / "q.onnx")])
    assert rc == 2 and "is a crawler" in capsys.readouterr().err
