"""SHAC / APG through the differentiable Warp simulator.

References: the plain FamilyVecEnv (the differentiable env must be the same task, step by
step), central finite differences in float64 of the training objective (policy parameters ->
CASNET -> physics -> reward, across an episode boundary, with the critic's bootstrap), hand-
derived lambda-returns, and the return of a do-nothing policy (learning threshold).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from casnet_warp.algos.shac import (
    APG,
    SHAC,
    APGConfig,
    SHACConfig,
    td_lambda_targets,
    window_objective,
)
from casnet_warp.envs import FamilyVecEnv
from casnet_warp.envs.diffenv import DiffEnv
from casnet_warp.envs.rollout import first_episode_totals
from casnet_warp.sim.warp_backend import WarpSimulator
from robots import registry

SMALL = {
    "policy": {"encoder_hidden": 8, "meta_hidden": (8,), "decoder_hidden": 8},
    "value": {"encoder_hidden": 8, "head_hidden": (8,)},
}
REACHERS = ["Reacher-v10", "Reacher-v20"]


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def reacher_env(worlds, max_steps, dtype="float32", robots=REACHERS):
    sim = WarpSimulator([registry.get(r) for r in robots], worlds, dtype=dtype)
    td = torch.float64 if dtype == "float64" else torch.float32
    return FamilyVecEnv(robots, worlds, sim=sim, dtype=td, task={"max_steps": max_steps})


def test_diff_env_is_the_family_env_task():
    plain, diff = reacher_env(3, 7), DiffEnv(reacher_env(3, 7))
    assert plain.reset(seed=3).link.equal(diff.reset(seed=3).link)
    g = torch.Generator().manual_seed(0)
    for _ in range(16):  # two episode boundaries
        a = torch.rand(6, 2, generator=g) * 2.4 - 1.2  # some outside the ctrlrange
        o1, r1, te1, tr1, i1 = plain.step(a)
        o2, r2, te2, tr2, i2 = diff.step(a)
        for f in ("link", "external"):
            torch.testing.assert_close(getattr(o2, f), getattr(o1, f), rtol=0, atol=1e-6)
        torch.testing.assert_close(r2, r1, rtol=0, atol=1e-6)
        assert te2.equal(te1) and tr2.equal(tr1)
        if bool(tr1.any()):
            torch.testing.assert_close(i2["final_obs"].external, i1["final_obs"].external)
            torch.testing.assert_close(i2["episode_return"], i1["episode_return"], atol=1e-5,
                                       rtol=0)


def test_dense_manipulator_reward_is_negative_distance():
    names = ["Manipulator-v5-00"]
    plain = FamilyVecEnv(names, 2, backend="warp")
    diff = DiffEnv(FamilyVecEnv(names, 2, backend="warp"))
    assert diff.reward_kind == "dense"
    with pytest.raises(ValueError, match="zero gradient"):
        DiffEnv(FamilyVecEnv(names, 1, backend="warp"), reward="task")
    plain.reset(seed=1)
    diff.reset(seed=1)
    a = torch.full((2, 5), 0.7)
    _, r_sparse, _, _, info = plain.step(a)
    _, r, _, _, dinfo = diff.step(a)
    torch.testing.assert_close(r, -info["distance"], atol=1e-6, rtol=0)
    assert torch.equal(dinfo["is_success"].bool(), r_sparse.bool())


def test_diff_env_refuses_other_backends():
    env = FamilyVecEnv(["Reacher-v10"], 1, backend="mujoco")
    with pytest.raises(ValueError, match="warp"):
        DiffEnv(env)


def _flat_grad_check(algo, n_dirs=3, eps=1e-6):
    """Directional derivatives of the window objective: autograd vs central differences."""
    env = algo.env
    state = env.get_state()
    gen = algo.generator.get_state()
    algo.normalizer.update = lambda obs: None  # statistics frozen (constants in both)
    params = [p for p in algo.policy.parameters()]

    def loss_at(vec=None):
        if vec is not None:
            torch.nn.utils.vector_to_parameters(vec, params)
        env.set_state(state)
        algo.generator.set_state(gen)
        loss, _ = algo.rollout_window()
        return loss

    theta = torch.nn.utils.parameters_to_vector(params).detach().clone()
    loss = loss_at(theta.clone())
    algo.policy.zero_grad()
    loss.backward()
    grad = torch.cat([p.grad.reshape(-1) for p in params])
    assert grad.abs().sum() > 0
    g = torch.Generator().manual_seed(1)
    for _ in range(n_dirs):
        d = torch.randn(theta.shape, generator=g, dtype=theta.dtype)
        d /= d.norm()
        with torch.no_grad():
            lp = float(loss_at(theta + eps * d))
            lm = float(loss_at(theta - eps * d))
        fd = (lp - lm) / (2 * eps)
        ad = float(grad @ d)
        assert ad == pytest.approx(fd, rel=1e-5, abs=1e-10), (ad, fd)
    torch.nn.utils.vector_to_parameters(theta, params)


@pytest.mark.parametrize("critic", [True, False])
def test_training_objective_gradient_matches_finite_differences(critic):
    # float64 end to end; the window (5 steps) crosses an episode end (3 steps), so the
    # gradient runs through the truncation's bootstrap value of the final observation and
    # through the reset
    env = reacher_env(2, 3, dtype="float64")
    cfg = SHACConfig(horizon=5, critic=critic)
    algo = SHAC(env, net_kwargs=SMALL, config=cfg, seed=0)
    assert next(algo.policy.parameters()).dtype == torch.float64
    algo.rollout_window()  # non-trivial normaliser statistics and a mid-episode start
    _flat_grad_check(algo)


def test_td_lambda_targets_equal_weighted_n_step_returns():
    g = torch.Generator().manual_seed(0)
    T, B, gamma, lam = 6, 3, 0.9, 0.7
    rew = torch.randn(T, B, generator=g, dtype=torch.float64)
    val = torch.randn(T, B, generator=g, dtype=torch.float64)  # V(s_{t+1})
    ends = torch.zeros(T, B, dtype=torch.bool)
    ends[2, 0] = True  # an episode ends inside the window in world 0
    ends[-1] = True
    got = td_lambda_targets(rew, val, ends, gamma, lam)
    # reference: lambda-weighted n-step returns, the remaining weight on the longest one
    for b in range(B):
        for t in range(T):
            stop = next(k for k in range(t, T) if ends[k, b])
            N = stop - t + 1
            G = []
            for n in range(1, N + 1):
                ret = sum(gamma**i * float(rew[t + i, b]) for i in range(n))
                G.append(ret + gamma**n * float(val[t + n - 1, b]))
            want = sum((1 - lam) * lam ** (n - 1) * G[n - 1] for n in range(1, N))
            want += lam ** (N - 1) * G[N - 1]
            assert float(got[t, b]) == pytest.approx(want, rel=1e-12, abs=1e-12)
    with pytest.raises(ValueError, match="last step"):
        td_lambda_targets(rew, val, torch.zeros(T, B, dtype=torch.bool), gamma, lam)


def test_window_objective_by_hand():
    r = [torch.tensor([1.0, 2.0]), torch.tensor([3.0, 4.0]), torch.tensor([5.0, 6.0])]
    e = [torch.tensor([False, True]), torch.tensor([False, False]), torch.tensor([True, True])]
    v = [torch.tensor([10.0, 20.0]), torch.tensor([30.0, 40.0]), torch.tensor([50.0, 60.0])]
    gm = 0.5
    got = window_objective(r, e, v, gm)
    # world 0: one segment of 3 steps; world 1: segments [0] and [1, 2]
    w0 = 1 + gm * 3 + gm**2 * 5 + gm**3 * 50
    w1 = (2 + gm * 20) + (4 + gm * 6 + gm**2 * 60)
    torch.testing.assert_close(got, torch.tensor([w0, w1]))
    torch.testing.assert_close(window_objective(r, e, None, gm),
                               torch.tensor([1 + gm * 3 + gm**2 * 5, 2 + 4 + gm * 6]))


def _return(env, act, seed=99):
    return float(first_episode_totals(env, act, seed=seed).returns.mean())


def test_shac_learns_two_link_reacher():
    robots = ["Reacher-v20"]
    env = reacher_env(32, 300, robots=robots)
    ev = reacher_env(8, 300, robots=robots)
    idle = _return(ev, lambda o: torch.zeros(8, 2))
    algo = SHAC(env, config=SHACConfig(), seed=0)
    algo.learn(32 * 32 * 8)
    assert algo.num_steps == 32 * 32 * 8
    learned = _return(ev, algo.predict)
    # the task reward at rest is -distance each step; moving costs ctrl^2: a policy that
    # beats standing still by 10 % has learned to reach
    assert learned > 0.9 * idle, (learned, idle)


def test_apg_windows_are_whole_episodes_and_runs_are_reproducible(tmp_path):
    def make(seed=0):
        return APG(reacher_env(2, 6), net_kwargs=SMALL, config=APGConfig(), seed=seed)

    a, b = make(), make()
    assert a.horizon == 6
    a.learn(48)
    b.learn(48)
    assert a.num_steps == 48 and a.iteration == 2
    for pa, pb in zip(a.policy.parameters(), b.policy.parameters(), strict=True):
        assert torch.equal(pa, pb)
    obs = a.env.env.reset(seed=5)
    torch.testing.assert_close(a.predict(obs), b.predict(obs), rtol=0, atol=0)
    assert a.predict(obs).abs().max() < 1


def test_shac_save_load_resumes_exactly(tmp_path):
    def make():
        return SHAC(reacher_env(2, 5), net_kwargs=SMALL,
                    config=SHACConfig(horizon=3, critic_iterations=2, critic_minibatches=2),
                    seed=3)

    ref = make()
    ref.learn(24)
    run = make()
    run.learn(12)
    run.save(tmp_path)
    resumed = SHAC.load(tmp_path, env=reacher_env(2, 5))
    assert resumed.num_steps == 12 and resumed.exact_resume
    resumed.learn(24)
    for name in ("policy", "value", "target_value"):
        for p, q in zip(getattr(ref, name).parameters(), getattr(resumed, name).parameters(),
                        strict=True):
            torch.testing.assert_close(p, q, rtol=0, atol=0)
    # predict-only load (no env)
    alone = SHAC.load(tmp_path)
    obs = reacher_env(2, 5).reset(seed=1)
    assert alone.predict(obs).shape == (4, 2)
    assert np.isfinite(alone.predict(obs).numpy()).all()


def test_cli_trains_and_resumes_shac_and_apg_runs(tmp_path, capsys):
    """``casnet-warp train --algo shac|apg``: a run directory like any other algorithm's
    (config, progress, checkpoint, evaluation), resumable to a larger budget; the resumed run
    ends where one uninterrupted run of the same budget ends."""
    import json

    from casnet_warp import cli
    from casnet_warp.api import load_algorithm, read_eval

    def train(out, steps, algo="shac", resume=False):
        argv = ["train", "--algo", algo, "--robots", "Reacher-v20", "--worlds", "2",
                "--steps", str(steps), "--out", str(out), "--no-progress", "--episodes", "2",
                "--eval-splits", "train", "--task", "max_steps=8"]
        if algo == "shac":
            argv += ["--set", "horizon=4", "--set", "critic_iterations=2"]
        rc = cli.main(argv + (["--resume"] if resume else []))
        assert rc == 0, capsys.readouterr().err
        return out

    for algo in ("shac", "apg"):
        run = train(tmp_path / algo, 16, algo)
        cfg = json.loads((run / "config.json").read_text())
        assert cfg["algo"] == algo and cfg["total_steps"] == 16
        res = read_eval(run)
        assert [r.robot for r in res.robots] == ["Reacher-v20"]
        assert np.isfinite(res.robots[0].returns).all()
    whole = train(tmp_path / "whole", 32)
    split = train(tmp_path / "shac", 32, resume=True)
    a, b = load_algorithm(whole), load_algorithm(split)
    assert a.num_steps == b.num_steps == 32
    for p, q in zip(a.policy.parameters(), b.policy.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


@pytest.mark.parametrize(
    "overrides, needle",
    [
        ({"backend": "mujoco"}, "needs the differentiable 'warp' backend"),
        ({"device": "cuda"}, "runs on the CPU only"),
    ],
)
def test_config_refuses_model_based_runs_it_cannot_do(overrides, needle):
    from casnet_warp.config import ConfigError, TrainConfig

    with pytest.raises(ConfigError, match=needle):
        TrainConfig(algo="shac", **overrides).validate()


def test_config_runs_model_based_crawlers_on_the_warp_backend():
    from casnet_warp.config import ConfigError, TrainConfig

    assert TrainConfig(algo="shac", family="crawler").resolved().backend == "warp"
    assert TrainConfig(algo="ppo", family="crawler").resolved().backend is None
    with pytest.raises(ConfigError, match="needs the differentiable 'warp' backend"):
        TrainConfig(algo="apg", family="crawler", backend="mujoco").validate()


def test_model_based_budget_default_is_a_tenth_of_ppos():
    from casnet_warp.config import TrainConfig

    ppo = TrainConfig(algo="ppo").resolved().total_steps
    assert TrainConfig(algo="shac").resolved().total_steps == ppo // 10
    apg = TrainConfig(algo="apg").resolved()
    assert apg.total_steps == ppo // 10 and apg.hparams["critic"] is False
