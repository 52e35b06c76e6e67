"""TrainConfig, train() and evaluate(): config round trips and errors, the run-directory
contract (read back with the analysis layer's own reader), evaluation on names, splits and a
user's MJCF file (checked against an independent rollout of the single-robot gymnasium env),
exact resume after an interruption, and corrupted checkpoints."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from support import TINY_TRAIN

from casnet_warp.api import (
    CHECKPOINT_DIR,
    compare_with_random,
    evaluate,
    evaluate_random,
    load_algorithm,
    read_eval,
    train,
)
from casnet_warp.config import ConfigError, TrainConfig
from casnet_warp.rundir import load_run
from robots import registry
from robots.dov import distance
from robots.registry import nearest_train_distance

ROOT = Path(__file__).resolve().parents[1]
TRAIN = ["Reacher-v10", "Reacher-v20", "Reacher-v30", "Reacher-v40", "Reacher-v50"]
TEST = ["Reacher-v11", "Reacher-v12", "Reacher-v21", "Reacher-v22", "Reacher-v31",
        "Reacher-v32", "Reacher-v41", "Reacher-v42", "Reacher-v51", "Reacher-v52"]
OOD = ["Reacher-v60", "Reacher-v61", "Reacher-v62"]


# A planar two-link arm written by hand the way a user would (no casnet <custom> metadata):
# hinges about z, motors with gear 20 and ctrlrange -1..1, a fingertip site, RK4 at 0.01 s.
USER_ARM = """<mujoco model="my_arm">
  <option timestep="0.01" integrator="RK4"/>
  <default><joint damping="1" armature="1"/></default>
  <worldbody>
    <body name="base" pos="0 0 0">
      <body name="upper" pos="0 0 0">
        <joint name="shoulder" type="hinge" axis="0 0 1"/>
        <geom type="capsule" fromto="0 0 0 0.11 0 0" size="0.01"/>
        <body name="fore" pos="0.11 0 0">
          <joint name="elbow" type="hinge" axis="0 0 1" range="-3 3" limited="true"/>
          <geom type="capsule" fromto="0 0 0 0.13 0 0" size="0.01"/>
          <site name="arm_tip" pos="0.14 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder" gear="20" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="elbow" gear="20" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
</mujoco>
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "casnet-tiny"
    return train(TrainConfig(out=str(out), seed=3, **TINY_TRAIN))


# ----------------------------------------------------------------------------------------------
# TrainConfig


def test_config_json_round_trip(tmp_path):
    cfg = TrainConfig(
        family="crawler", robots=("Quadruped-v10", "Hexapod-v26"), algo="sac", policy="hcp_i",
        seed=7, total_steps=12345, time_limit_s=30.5, worlds_per_robot=3, device="cpu",
        out=str(tmp_path / "r"), name="x", backend="mujoco", features="rich",
        task={"max_steps": 64}, hparams={"batch_size": 128, "learn_alpha": True},
        net={"policy": {"hidden": [32, 32]}}, checkpoint_every=0, log_formats=("csv",),
        eval_splits=("test",), eval_episodes=4, eval_seed=9, save_representations=False,
    )
    back = TrainConfig.from_json(cfg.to_json())
    assert back == cfg
    assert isinstance(back.robots, tuple) and isinstance(back.eval_splits, tuple)
    cfg.save(tmp_path / "c.json")
    assert TrainConfig.load(tmp_path / "c.json") == cfg
    resolved = cfg.resolved()
    assert TrainConfig.from_dict(json.loads(resolved.to_json())) == resolved


def test_resolved_defaults_follow_the_paper():
    cfg = TrainConfig().resolved()
    assert cfg.robots == tuple(TRAIN)
    assert cfg.algo == "ppo" and cfg.policy == "casnet"
    # Paper, reacher table: "Total episodes 2000", 300-step episodes, 5 training robots.
    assert cfg.total_steps == 2000 * 300 * 5
    hp = cfg.hparams
    assert (hp["lr"], hp["clip_range"], hp["gamma"], hp["gae_lambda"]) == (3e-4, 0.2, 0.99, 0.95)
    assert hp["n_minibatches"] == 4  # the paper's "batch size 4"
    # The authors' budgets: steps of every training robot (19 crawlers, 240 arms), their
    # update clocks counting in the same unit.
    crawler = TrainConfig(family="crawler").resolved()
    assert crawler.algo == "sac" and crawler.total_steps == 200_000 * 19
    assert (crawler.hparams["lr"], crawler.hparams["batch_size"], crawler.hparams["tau"],
            crawler.hparams["gamma"], crawler.hparams["alpha"]) == (3e-4, 256, 0.05, 0.99, 0.2)
    assert (crawler.hparams["learn_alpha"], crawler.hparams["learning_starts"],
            crawler.hparams["buffer_size"]) == (False, 2560, 1_500_000)
    assert (crawler.hparams["updates_per_step"], crawler.hparams["update_unit"],
            crawler.hparams["updates_per_env_step"]) == (1.0, "all_robots", None)
    manip = TrainConfig(family="manipulator").resolved()
    assert manip.algo == "ddpg_her" and manip.total_steps == 625_000 * 240
    assert (manip.hparams["lr_actor"], manip.hparams["lr_critic"], manip.hparams["batch_size"],
            manip.hparams["polyak"], manip.hparams["gamma"], manip.hparams["replay_k"],
            manip.hparams["noise_eps"], manip.hparams["random_eps"],
            manip.hparams["action_l2"]) == (1e-4, 1e-4, 64, 0.95, 0.98, 4, 0.2, 0.3, 1.0)
    assert (manip.hparams["updates_per_episode"], manip.hparams["update_unit"],
            manip.hparams["target_update_every"],
            manip.hparams["updates_per_world_episode"]) == (40, "all_robots", 40, None)
    with pytest.raises(ConfigError, match="update_unit: must be one of"):
        TrainConfig(family="crawler", hparams={"update_unit": "vector"}).validate()
    # An override changes only its field; episodes of another length scale the PPO budget.
    short = TrainConfig(hparams={"n_steps": 50}, task={"max_steps": 100}).resolved()
    assert short.hparams["n_steps"] == 50 and short.hparams["lr"] == 3e-4
    assert short.total_steps == 2000 * 100 * 5


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"family": "snake"}, "family: unknown family 'snake'"),
        ({"robots": ("Reacher-v99",)}, "no robot 'Reacher-v99'"),
        ({"robots": ("Hexapod-v26",)}, "no robot 'Hexapod-v26' in family 'reacher'"),
        ({"robots": ()}, "robots: the list is empty"),
        ({"algo": "trpo"}, "algo: unknown algorithm 'trpo'"),
        ({"algo": "ddpg_her"}, "needs a goal-conditioned family"),
        ({"policy": "mlp"}, "policy: unknown architecture 'mlp'"),
        ({"seed": -1}, "seed: must be >= 0"),
        ({"seed": "1"}, "seed: expected an integer"),
        ({"worlds_per_robot": True}, "worlds_per_robot: expected an integer, got a boolean"),
        ({"total_steps": 0}, "total_steps: must be >= 1"),
        ({"device": "gpu"}, "device: 'gpu' is not a device"),
        ({"backend": "physx"}, "backend: unknown backend 'physx'"),
        ({"features": "fancy"}, "features: no feature set 'fancy'"),
        ({"task": {"max_step": 5}}, "task:"),
        ({"hparams": {"n_step": 5}}, "ppo has no hyperparameter 'n_step' (did you mean n_steps"),
        ({"hparams": {"n_steps": "many"}}, "hparams.n_steps: expected int"),
        ({"net": {"critic": {}}}, "net: unknown roles ['critic']"),
        ({"eval_splits": ("val",)}, "eval_splits: unknown ['val']"),
        ({"eval_episodes": 0}, "eval_episodes: must be >= 1"),
        ({"time_limit_s": -3.0}, "time_limit_s: must be > 0"),
        ({"log_formats": ("wandb",)}, "log_formats: unknown ['wandb']"),
    ],
)
def test_config_validation_errors(changes, needle):
    with pytest.raises(ConfigError) as exc:
        TrainConfig(**changes).validate()
    assert needle in str(exc.value)


def test_config_reports_every_problem_and_unknown_fields():
    with pytest.raises(ConfigError) as exc:
        TrainConfig(seed=-1, policy="mlp", eval_episodes=0).validate()
    msg = str(exc.value)
    assert "seed" in msg and "policy" in msg and "eval_episodes" in msg
    with pytest.raises(ConfigError, match=r"unknown field 'totl_steps' \(did you mean total_steps"):
        TrainConfig.from_dict({"totl_steps": 5})
    with pytest.raises(ConfigError, match="not valid JSON"):
        TrainConfig.from_json("{nope")


def test_cuda_device_error_is_clear(tmp_path):
    device = "cuda:99" if torch.cuda.is_available() else "cuda"
    with pytest.raises(ConfigError, match="cuda") as exc:
        train(TrainConfig(out=str(tmp_path / "r"), device=device, **TINY_TRAIN))
    assert "--device cpu" in str(exc.value) or "does not exist" in str(exc.value)
    assert not (tmp_path / "r").exists()


def test_import_stays_light():
    code = ("import sys, casnet_warp; assert 'torch' not in sys.modules, 'torch imported'; "
            "assert casnet_warp.TrainConfig.__name__ == 'TrainConfig'; "
            "assert 'torch' not in sys.modules; assert callable(casnet_warp.train)")
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True)


# ----------------------------------------------------------------------------------------------
# The run directory


def test_run_dir_satisfies_the_analysis_contract(run_dir):
    run = load_run(run_dir)  # the analysis layer's reader validates every file
    cfg = run.config
    assert run.name == "casnet-tiny" and run.method == "CASNET"
    assert (cfg["algo"], cfg["family"], cfg["seed"]) == ("ppo", "reacher", 3)
    assert cfg["train_robots"] == TRAIN and cfg["test_robots"] == TEST
    # 200 env steps per iteration (module constant TINY_TRAIN), two iterations.
    np.testing.assert_array_equal(run.progress["time/steps"], [200.0, 400.0])
    assert "rollout/ep_return_mean" in run.progress and "train/policy_loss" in run.progress
    by_robot = {r.robot: r for r in run.eval.results}
    assert sorted(by_robot) == sorted(TRAIN + TEST)
    for name, r in by_robot.items():
        assert r.returns.shape == (2,) and np.all(np.isfinite(r.returns))
        assert r.split == ("train" if name in TRAIN else "test")
        assert r.group == registry.get(name).tags["dov_group"]
    for name in TRAIN:
        assert run.eval.dov_distance[name] == 0.0
    for name in TEST:
        want, _ = nearest_train_distance(registry.get(name))
        assert math.isclose(run.eval.dov_distance[name], want, rel_tol=1e-12)
    reps = run.representations
    assert reps.representations.shape[0] == len(reps.labels) == len(reps.robots)
    assert reps.representations.shape[1] == 64  # CASNET's encoder hidden size
    assert set(reps.robots) == set(TRAIN + TEST)
    assert all(lab == registry.get(n).tags["dov_group"]
               for lab, n in zip(reps.labels, reps.robots, strict=True))
    assert (run_dir / CHECKPOINT_DIR / "checkpoint.json").is_file()
    assert TrainConfig.load(run_dir).resolved() == TrainConfig.load(run_dir)


def test_existing_run_is_not_overwritten(run_dir):
    cfg = TrainConfig.load(run_dir)
    with pytest.raises(ValueError, match="already holds a run"):
        train(cfg)


def _manual_return(run_dir: Path, robot: str, seed: int, width: int | None = None) -> float:
    """An independent rollout: the single-robot gymnasium env (replica 0 of its robot, the
    same goals as world 0 of a vector env under one seed), the loaded policy's mean action."""
    from casnet_warp.envs import CasnetEnv

    algo = load_algorithm(run_dir)
    cfg = TrainConfig.load(run_dir)
    env = CasnetEnv(robot, backend=cfg.backend, task=cfg.task, family="reacher")
    env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        obs = env.cascade_obs()
        with torch.no_grad():
            mean, _ = algo.policy(algo.normalizer.normalize(obs), None, width or env.nu)
        a = mean.clamp(-1, 1)[0, : env.nu].numpy()
        _, r, term, trunc, _ = env.step(a)
        total += float(r)
        done = term or trunc
    return total


def test_evaluate_names_split_and_user_mjcf(run_dir, tmp_path):
    arm = tmp_path / "my_arm.xml"
    arm.write_text(USER_ARM)
    res = evaluate(run_dir, ["Reacher-v21", "ood", str(arm), "Reacher-v10"], episodes=2, seed=5)
    assert res.names() == ["Reacher-v21", *OOD, "my_arm", "Reacher-v10"]
    assert [r.split for r in res.robots] == ["test", "ood", "ood", "ood", "custom", "train"]
    assert res["Reacher-v60"].dof == 6 and res["my_arm"].dof == 2
    for r in res.robots:
        assert r.returns.shape == (2,) and np.all(np.isfinite(r.returns))
    # World 0 of each robot against the independent single-env rollout (CASNET acts for 6 DOF,
    # more than any training robot, through its per-link decoder).
    for name, width in (("Reacher-v21", None), ("Reacher-v60", 6), ("Reacher-v10", None)):
        want = _manual_return(run_dir, name, seed=5, width=width)
        np.testing.assert_allclose(res[name].returns[0], want, rtol=1e-5)
    # DOV distances: to the nearest training robot, computed here pairwise.
    train = [registry.get(n) for n in TRAIN]
    from robots.io import load_robot

    for name, robot in (("Reacher-v60", registry.get("Reacher-v60")),
                        ("my_arm", load_robot(arm))):
        want = min(distance(robot, t, "reacher") for t in train)
        assert math.isclose(res[name].dov_distance, want, rel_tol=1e-12)
    assert res["Reacher-v10"].dov_distance == 0.0
    # A different seed gives different goals, the same seed the same returns.
    again = evaluate(run_dir, ["Reacher-v21"], episodes=2, seed=5)
    np.testing.assert_array_equal(again["Reacher-v21"].returns, res["Reacher-v21"].returns)
    other = evaluate(run_dir, ["Reacher-v21"], episodes=2, seed=6)
    assert not np.array_equal(other["Reacher-v21"].returns, res["Reacher-v21"].returns)


def test_evaluate_errors(run_dir, tmp_path):
    with pytest.raises(KeyError, match="Reacher-v99"):
        evaluate(run_dir, ["Reacher-v99"], episodes=1)
    with pytest.raises(ValueError, match="is a crawler"):
        evaluate(run_dir, ["Hexapod-v26"], episodes=1)
    with pytest.raises(FileNotFoundError, match="robot file not found"):
        evaluate(run_dir, [str(tmp_path / "missing.xml")], episodes=1)
    with pytest.raises(FileNotFoundError, match="config.json is missing"):
        evaluate(tmp_path, ["test"], episodes=1)
    with pytest.raises(ValueError, match="episodes must be >= 1"):
        evaluate(run_dir, ["test"], episodes=0)


def test_random_baseline_same_episodes_and_save_merges(run_dir):
    rnd = evaluate_random(run_dir, ["Reacher-v21", "Reacher-v60"], episodes=3, seed=5)
    assert rnd.method == "Random" and rnd.names() == ["Reacher-v21", "Reacher-v60"]
    again = evaluate_random(run_dir, ["Reacher-v21", "Reacher-v60"], episodes=3, seed=5)
    np.testing.assert_array_equal(rnd["Reacher-v60"].returns, again["Reacher-v60"].returns)
    # A robot's random episodes do not depend on which robots share the batch.
    alone = evaluate_random(run_dir, ["Reacher-v21"], episodes=3, seed=5)
    np.testing.assert_array_equal(alone["Reacher-v21"].returns, rnd["Reacher-v21"].returns)
    assert len(set(rnd["Reacher-v21"].returns.tolist())) == 3  # different goals per episode
    pol = evaluate(run_dir, ["Reacher-v21", "Reacher-v60"], episodes=3, seed=5, save=True)
    rows = compare_with_random(pol, rnd, best=0.0)
    for row in rows:
        r, q = pol[row.robot].mean, rnd[row.robot].mean
        assert math.isclose(row.score, 100 * (r - q) / (0.0 - q), rel_tol=1e-12)
    # save=True merged into eval.json: the earlier robots are kept, the new one added.
    back = read_eval(run_dir)
    assert set(back.names()) == set(TRAIN + TEST + ["Reacher-v60"])
    assert back["Reacher-v21"].returns.shape == (3,) and back["Reacher-v10"].returns.shape == (2,)
    assert back["Reacher-v60"].split == "ood"
    assert load_run(run_dir).eval is not None


def test_expert_baseline_uses_nearest_expert_and_cannot_grow(tmp_path):
    run = train(TrainConfig(out=str(tmp_path / "expert"), policy="expert", total_steps=200,
                            eval_splits=(), **{k: v for k, v in TINY_TRAIN.items()
                                               if k != "total_steps"}))
    assert load_run(run).method == "Expert" and not (run / "eval.json").exists()
    res = evaluate(run, ["Reacher-v21", "Reacher-v10"], episodes=1)
    assert res["Reacher-v21"].nearest_train in TRAIN
    with pytest.raises(ValueError, match="cannot act for \\['Reacher-v60'\\]"):
        evaluate(run, ["Reacher-v60"], episodes=1)


# ----------------------------------------------------------------------------------------------
# Resume and checkpoints


def _weights(run: Path) -> dict[str, torch.Tensor]:
    from casnet_warp.algos.checkpoint import load_checkpoint

    _, parts = load_checkpoint(run / CHECKPOINT_DIR)
    return {k: v for k, v in parts["model"].items() if k.startswith(("net/", "optim/", "norm/"))}


def test_interrupted_run_resumes_to_the_same_weights(tmp_path):
    base = dict(TINY_TRAIN, task={"max_steps": 15}, hparams={"n_steps": 10}, total_steps=500,
                checkpoint_every=2, eval_splits=())
    # 100 env steps per iteration; episodes (15 steps) straddle iterations and checkpoints.
    full = train(TrainConfig(out=str(tmp_path / "full"), **base))

    class Crash(Exception):
        pass

    def crash_after_300(p):
        if p.phase == "train" and p.done >= 300:
            raise Crash

    cut = TrainConfig(out=str(tmp_path / "cut"), **base)
    with pytest.raises(Crash):
        train(cut, progress_fn=crash_after_300)
    # The checkpoint of iteration 2 (200 steps) survived; progress.csv logged up to 300.
    from casnet_warp.algos.checkpoint import load_checkpoint

    manifest, _ = load_checkpoint(tmp_path / "cut" / CHECKPOINT_DIR)
    assert manifest["counters"]["num_steps"] == 200
    train(cut, resume=True)
    a, b = _weights(full), _weights(tmp_path / "cut")
    assert a.keys() == b.keys() and len(a) > 10
    for k in a:
        assert torch.equal(a[k], b[k]), k
    pa, pb = load_run(full).progress, load_run(tmp_path / "cut").progress
    np.testing.assert_array_equal(pb["time/steps"], [100, 200, 300, 400, 500])
    np.testing.assert_array_equal(pa["rollout/ep_return_mean"], pb["rollout/ep_return_mean"])


def test_resume_refuses_a_different_configuration(run_dir):
    cfg = TrainConfig.load(run_dir).replace(seed=4, total_steps=600)
    with pytest.raises(ConfigError, match="seed: run has 3, config says 4"):
        train(cfg, resume=True)


def test_corrupted_checkpoint_gives_a_clear_error(tmp_path):
    from casnet_warp.algos.checkpoint import CheckpointError

    run = train(TrainConfig(out=str(tmp_path / "r"), eval_splits=(),
                            **dict(TINY_TRAIN, total_steps=200)))
    model = next((run / CHECKPOINT_DIR).glob("model-*.safetensors"))
    data = bytearray(model.read_bytes())
    data[len(data) // 2] ^= 0xFF
    model.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="corrupted"):
        evaluate(run, ["Reacher-v21"], episodes=1)
    with pytest.raises(CheckpointError, match="corrupted"):
        train(TrainConfig.load(run).replace(total_steps=400), resume=True)
    (run / CHECKPOINT_DIR / "checkpoint.json").write_text("{ not json")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        evaluate(run, ["Reacher-v21"], episodes=1)


@pytest.mark.parametrize(
    ("family", "algo", "extra"),
    [
        ("crawler", "sac", dict(robots=("Quadruped-v10", "Hexapod-v26"), task={"max_steps": 15},
                                hparams={"learning_starts": 20, "steps_per_iteration": 10,
                                         "batch_size": 32})),
        ("manipulator", "ddpg_her", dict(robots=("Manipulator-v5-00",), task={"max_steps": 10},
                                         hparams={"episode_steps": 10, "batch_size": 16,
                                                  "updates_per_world_episode": 2})),
    ],
)
def test_other_families_and_algorithms(tmp_path, family, algo, extra):
    run = train(TrainConfig(family=family, algo=algo, out=str(tmp_path / family), backend="mujoco",
                            worlds_per_robot=2, total_steps=80, eval_episodes=1,
                            eval_splits=("train",), log_formats=("csv",), **extra))
    data = load_run(run)
    assert (data.config["algo"], data.config["family"]) == (algo, family)
    assert [r.robot for r in data.eval.results] == list(extra["robots"])
    assert data.progress["time/steps"][-1] >= 80
    # Manipulators report success (sparse goal reward); the others do not.
    assert all((r.successes is not None) == (family == "manipulator") for r in data.eval.results)
    # ... at any step and at the last step, with the fingertip's final distance to the goal,
    # consistent with the last-step flag (closer than the task's 0.05 m), also in eval.json.
    raw = json.loads((run / "eval.json").read_text())["robots"]
    assert all(("final_distances" in e) == (family == "manipulator") for e in raw)
    assert all(("final_successes" in e) == (family == "manipulator") for e in raw)
    assert all((r.final_successes is not None) == (family == "manipulator")
               for r in data.eval.results)
    if family == "manipulator":
        ev = evaluate(run, ["Manipulator-v5-00"], episodes=3, seed=4)
        (r,) = ev.robots
        assert r.final_distances.shape == r.returns.shape == (3,)
        assert np.all(r.final_distances > 0) and np.all(r.final_distances < 3.0)
        np.testing.assert_array_equal(r.final_successes,
                                      (r.final_distances < 0.05).astype(float))
        # the reward is 1 for each step within the tolerance: a success at any step is a
        # positive return
        np.testing.assert_array_equal(r.successes, (r.returns > 0).astype(float))
        assert np.all(r.successes >= r.final_successes)
        rnd = evaluate_random(run, ["Manipulator-v5-00"], episodes=3, seed=4).robots[0]
        assert rnd.final_distances.shape == (3,) and np.all(rnd.final_distances > 0)
        np.testing.assert_array_equal(rnd.successes, (rnd.returns > 0).astype(float))
        from casnet_warp.commands.eval import results_table

        table = results_table(ev).splitlines()
        assert "success (any step)" in table[0] and "success (last step)" in table[0]
        assert "final dist. (m)" in table[0]
        assert f"{r.final_distances.mean():.3f}" in table[2]
