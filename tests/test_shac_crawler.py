"""SHAC / APG on the crawlers through the legged warp simulator (float64, one quadruped and
one hexapod in one batch; the simulators share the compiled modules of
tests/test_sim_warp_legged.py).

References: the plain FamilyVecEnv's crawler reward and termination (the differentiable env
must be the same task), central finite differences of the SHAC training objective, and the
objective itself at a fixed start state and fixed exploration noise (gradient steps must
improve it).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

from casnet_warp.algos.shac import SHAC, SHACConfig
from casnet_warp.envs import FamilyVecEnv
from casnet_warp.envs.diffenv import DiffEnv
from casnet_warp.sim.warp_legged import LeggedWarpSimulator
from robots import registry

sys.path.insert(0, str(Path(__file__).parent))
from test_shac import SMALL, _flat_grad_check  # noqa: E402

NAMES = ["Quadruped-v10", "Hexapod-v10"]


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def crawler_env(worlds, max_steps):
    sim = LeggedWarpSimulator([registry.get(n) for n in NAMES], worlds, dtype="float64",
                              nleg_max=6)
    return FamilyVecEnv(NAMES, worlds, sim=sim, dtype=torch.float64,
                        task={"max_steps": max_steps})


def test_diff_env_is_the_crawler_task():
    plain, diff = crawler_env(2, 6), DiffEnv(crawler_env(2, 6))
    assert plain.reset(seed=3).link.equal(diff.reset(seed=3).link)
    g = torch.Generator().manual_seed(0)
    for _ in range(8):  # across the episode end (autoreset)
        a = torch.rand(plain.num_envs, plain.max_actuators, generator=g,
                       dtype=torch.float64) * 2.4 - 1.2  # some outside the ctrlrange
        o1, r1, t1, u1, i1 = plain.step(a)
        o2, r2, t2, u2, i2 = diff.step(a)
        for f in ("link", "external"):
            torch.testing.assert_close(getattr(o2, f), getattr(o1, f), rtol=0, atol=1e-9)
        torch.testing.assert_close(r2.double(), r1.double(), rtol=0, atol=1e-5)
        torch.testing.assert_close(i2["forward_speed"], i1["forward_speed"].double())
        assert torch.equal(t1, t2) and torch.equal(u1, u2)
    with pytest.raises(ValueError, match="no goal"):
        DiffEnv(crawler_env(1, 4), reward="dense")


@pytest.mark.parametrize("critic", [True, False])
def test_crawler_objective_gradient_matches_finite_differences(critic):
    # the window (5 steps) crosses an episode end (3 steps): gradients through contact, the
    # reset and (SHAC) the critic's bootstrap value
    env = crawler_env(2, 3)
    algo = SHAC(env, net_kwargs=SMALL, config=SHACConfig(horizon=5, critic=critic), seed=0)
    algo.rollout_window()
    _flat_grad_check(algo)


def test_shac_trains_two_crawlers_and_its_objective_improves():
    env = crawler_env(2, 64)
    algo = SHAC(env, net_kwargs=SMALL, config=SHACConfig(horizon=8), seed=0)
    metrics = [algo._iteration() for _ in range(3)]
    assert algo.num_steps == 3 * 8 * env.num_envs
    for m in metrics:
        assert m["train/grad_finite"] == 1.0 and m["train/actor_grad_norm"] > 0, m
        assert torch.isfinite(torch.tensor(m["train/actor_loss"]))
    # The objective at one start state and one draw of the exploration noise: a
    # deterministic function of the policy, which SHAC's gradient steps must improve
    # (measured: -1.092 -> -1.121 in 10 steps, monotone but for the last step).
    e = algo.env
    state, gen = e.get_state(), algo.generator.get_state()
    algo.normalizer.update = lambda obs: None

    def objective():
        e.set_state(state)
        algo.generator.set_state(gen)
        return algo.rollout_window()[0]

    first = float(objective().detach())
    params = list(algo.policy.parameters())
    for _ in range(10):
        loss = objective()
        algo.actor_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, algo.config.max_grad_norm)
        algo.actor_optimizer.step()
    last = float(objective().detach())
    assert last < first - 0.01, (first, last)
