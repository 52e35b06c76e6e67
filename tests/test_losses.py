"""Losses and estimators against values derived by hand (worked out in the comments), densities
against torch.distributions and numerical integration, HER relabelling on a tiny episode."""

from __future__ import annotations

import math

import pytest
import torch

from casnet_warp.algos.ddpg_her import ddpg_actor_loss, ddpg_critic_loss, ddpg_target
from casnet_warp.algos.gae import bootstrap_values, gae
from casnet_warp.algos.her import HerReplayBuffer
from casnet_warp.algos.ppo import (
    normalize_advantages,
    ppo_entropy_loss,
    ppo_policy_loss,
    ppo_value_loss,
)
from casnet_warp.algos.sac import (
    sac_actor_loss,
    sac_critic_loss,
    sac_target,
    sac_temperature_loss,
)
from casnet_warp.algos.updates import per_robot_mean, polyak_update
from casnet_warp.nn.distributions import (
    action_mask,
    gaussian_entropy,
    tanh_gaussian_log_prob,
    tanh_gaussian_rsample,
)
from kinematics.cascade import CascadeObs

D = torch.float64


def close(a, b, tol=1e-10):
    torch.testing.assert_close(
        torch.as_tensor(a, dtype=D), torch.as_tensor(b, dtype=D), rtol=tol, atol=tol
    )


# ---------------------------------------------------------------------------------------------
# GAE


def test_gae_termination_and_truncation_by_hand():
    # column 0: r = [1, 2, 3], V(s_t) = [0.5, 1.0, 1.5]; step 1 terminates (episode 1 ends, no
    # bootstrap), step 2 is cut by the time limit with V(final_obs) = 4.0.
    # column 1: no ends, r = [0, 0, 1], V = 0, V(obs after the rollout) = 10.
    gamma, lam = 0.9, 0.8
    r = torch.tensor([[1.0, 0.0], [2.0, 0.0], [3.0, 1.0]], dtype=D)
    v = torch.tensor([[0.5, 0.0], [1.0, 0.0], [1.5, 0.0]], dtype=D)
    term = torch.tensor([[False, False], [True, False], [False, False]])
    trunc = torch.tensor([[False, False], [False, False], [True, False]])
    final_v = torch.tensor([[0.0, 0.0], [99.0, 0.0], [4.0, 0.0]], dtype=D)  # 99: must be unused
    last_v = torch.tensor([-7.0, 10.0], dtype=D)  # col 0 ended at the last step: -7 unused
    nv = bootstrap_values(v, last_v, final_v, term | trunc)
    close(nv, [[1.0, 0.0], [99.0, 0.0], [4.0, 10.0]])
    adv, ret = gae(r, v, nv, term, trunc, gamma, lam)
    # col 0: delta0 = 1 + .9*1.0 - .5 = 1.4; delta1 = 2 - 1.0 = 1.0 (terminated);
    #        delta2 = 3 + .9*4.0 - 1.5 = 5.1 (truncated: bootstrap, but no recursion past it)
    #        A2 = 5.1; A1 = 1.0 (episode ended at 1); A0 = 1.4 + .72 * 1.0 = 2.12
    # col 1: delta = [0, 0, 1 + 9 = 10]; A2 = 10; A1 = .72*10 = 7.2; A0 = .72*7.2 = 5.184
    close(adv, [[2.12, 5.184], [1.0, 7.2], [5.1, 10.0]])
    close(ret, [[2.62, 5.184], [2.0, 7.2], [6.6, 10.0]])
    with pytest.raises(ValueError, match="shape"):
        gae(r, v[:2], nv, term, trunc)


# ---------------------------------------------------------------------------------------------
# PPO


def test_ppo_clipped_policy_loss_by_hand():
    # ratios r = [1, 1.5, 0.5], advantages [1, 1, -1], clip 0.2:
    # surr1 = [1, 1.5, -0.5], surr2 = [1, 1.2, -0.8] -> min = [1, 1.2, -0.8], loss = -1.4/3
    lp = torch.tensor([0.0, math.log(1.5), math.log(0.5)], dtype=D, requires_grad=True)
    old = torch.zeros(3, dtype=D)
    adv = torch.tensor([1.0, 1.0, -1.0], dtype=D)
    loss, st = ppo_policy_loss(lp, old, adv, 0.2)
    close(loss, -1.4 / 3)
    close(st["clip_fraction"], 2 / 3)
    close(st["approx_kl"], ((1.5 - 1 - math.log(1.5)) + (0.5 - 1 - math.log(0.5))) / 3)
    loss.backward()
    # clipped entries carry no gradient; entry 0: d(-r*A/3)/dlp = -r*A/3 = -1/3
    close(lp.grad, [-1 / 3, 0.0, 0.0])


def test_ppo_value_and_entropy_losses_by_hand():
    v = torch.tensor([1.0, 2.0], dtype=D)
    R = torch.tensor([0.0, 4.0], dtype=D)
    close(ppo_value_loss(v, R), (1.0 + 4.0) / 2)
    # clipped: V_clip = old + clamp(V - old, +-0.2) = [0.7, 2.3] -> errors [.49, 2.89];
    # elementwise max with [1, 4] -> 2.5
    close(ppo_value_loss(v, R, torch.tensor([0.5, 2.5], dtype=D), 0.2), 2.5)
    # here the clipped error is the larger: V=1, old=0, R=1.5 -> max(.25, 1.3^2) = 1.69
    close(
        ppo_value_loss(
            torch.tensor([1.0], dtype=D),
            torch.tensor([1.5], dtype=D),
            torch.tensor([0.0], dtype=D),
            0.2,
        ),
        1.69,
    )
    # entropy of N(., exp(log_std)) summed over 2 real of 3 actuators:
    # 2 * (0.5 + 0.5 log 2pi) + (log_std_0 + log_std_1)
    log_std = torch.tensor([[0.1, -0.3, 7.0]], dtype=D)
    ent = gaussian_entropy(log_std, action_mask(torch.tensor([2]), 3))
    close(ent, [2 * (0.5 + 0.5 * math.log(2 * math.pi)) + 0.1 - 0.3])
    close(ppo_entropy_loss(torch.tensor([1.0, 3.0], dtype=D)), -2.0)


def test_per_robot_mean_and_advantage_normalisation():
    x = torch.tensor([1.0, 2.0, 3.0, 10.0], dtype=D)
    robot = torch.tensor([0, 0, 0, 1])
    close(per_robot_mean(x, robot, 3), (2.0 + 10.0) / 2)  # robot 2 absent: not counted
    close(per_robot_mean(x), 4.0)
    a = normalize_advantages(x, "robot", robot)
    close(a[:3], [-math.sqrt(1.5), 0.0, math.sqrt(1.5)], tol=1e-6)  # std of [1,2,3] = sqrt(2/3)
    close(a[3], 0.0)


# ---------------------------------------------------------------------------------------------
# SAC


def test_tanh_log_prob_against_torch_distributions():
    g = torch.Generator().manual_seed(0)
    mean = torch.randn(4, 3, generator=g, dtype=D)
    log_std = torch.randn(4, 3, generator=g, dtype=D) * 0.5
    mask = action_mask(torch.tensor([1, 2, 3, 3]), 3)
    a, lp = tanh_gaussian_rsample(mean, log_std, mask, torch.Generator().manual_seed(1))
    assert bool((a[~mask] == 0).all()) and bool((a.abs() < 1).all())
    lp2 = tanh_gaussian_log_prob(mean, log_std, a, mask, eps=1e-15)
    close(lp, lp2, tol=1e-8)
    for b, n in enumerate([1, 2, 3, 3]):
        dist = torch.distributions.TransformedDistribution(
            torch.distributions.Normal(mean[b, :n], log_std[b, :n].exp()),
            [torch.distributions.TanhTransform()],
        )
        close(lp[b], dist.log_prob(a[b, :n]).sum(), tol=1e-8)


def test_tanh_density_integrates_to_one_and_matches_samples():
    mean = torch.tensor([[0.7]], dtype=D)
    log_std = torch.tensor([[0.2]], dtype=D)
    mask = torch.ones(1, 1, dtype=torch.bool)
    x = torch.linspace(-1 + 1e-9, 1 - 1e-9, 400001, dtype=D)
    p = tanh_gaussian_log_prob(
        mean.expand(len(x), 1), log_std.expand(len(x), 1), x[:, None], mask.expand(len(x), 1), eps=0
    ).exp()
    close(torch.trapezoid(p, x), 1.0, tol=1e-4)
    # probability of (0, 0.5) from the density vs from samples
    inside = (x > 0) & (x < 0.5)
    p_int = float(torch.trapezoid(p[inside], x[inside]))
    a, _ = tanh_gaussian_rsample(
        mean.expand(200000, 1),
        log_std.expand(200000, 1),
        mask.expand(200000, 1),
        torch.Generator().manual_seed(2),
    )
    frac = float(((a > 0) & (a < 0.5)).double().mean())
    assert abs(frac - p_int) < 4 * math.sqrt(p_int * (1 - p_int) / 200000)


def test_sac_losses_by_hand():
    # target: min(Q1', Q2') - alpha logpi' = [2 + .2, 4 - 0] = [2.2, 4]; y = r + .9 (1-d) soft_v
    y = sac_target(
        torch.tensor([1.0, 1.0], dtype=D),
        torch.tensor([False, True]),
        torch.tensor([2.0, 5.0], dtype=D),
        torch.tensor([3.0, 4.0], dtype=D),
        torch.tensor([-1.0, 0.0], dtype=D),
        0.2,
        0.9,
    )
    close(y, [1 + 0.9 * 2.2, 1.0])
    # critic: q1 errors [-.5, 1] -> .625; q2 errors [-1.5, -1] -> 1.625
    close(
        sac_critic_loss(
            torch.tensor([1.0, 2.0], dtype=D),
            torch.zeros(2, dtype=D),
            torch.tensor([1.5, 1.0], dtype=D),
        ),
        0.625 + 1.625,
    )
    # actor: mean(.2 * [-1, .5] - min([1, 2], [.5, 3])) = mean([-.7, -1.9]) = -1.3
    close(
        sac_actor_loss(
            torch.tensor([-1.0, 0.5], dtype=D),
            torch.tensor([1.0, 2.0], dtype=D),
            torch.tensor([0.5, 3.0], dtype=D),
            0.2,
        ),
        -1.3,
    )
    # temperature: -mean(log a * (lp + H)) with lp = [-1, -3], H = -2 -> 4 log a; its gradient
    # is +4 > 0 so gradient descent lowers alpha (entropy 2 is above the target -2)
    log_alpha = torch.tensor(math.log(0.2), dtype=D, requires_grad=True)
    loss = sac_temperature_loss(log_alpha, torch.tensor([-1.0, -3.0], dtype=D), -2.0)
    close(loss, 4 * math.log(0.2))
    loss.backward()
    close(log_alpha.grad, 4.0)


def test_polyak_convention():
    a, b = torch.nn.Linear(2, 2), torch.nn.Linear(2, 2)
    with torch.no_grad():
        a.weight.fill_(1.0)
        b.weight.fill_(0.0)
    polyak_update(a, b, 0.05)  # target <- 0.95 target + 0.05 online
    close(b.weight.double(), torch.full((2, 2), 0.05, dtype=D), tol=1e-7)


# ---------------------------------------------------------------------------------------------
# DDPG


def test_ddpg_losses_by_hand():
    y = ddpg_target(
        torch.tensor([-1.0, -1.0, 0.0], dtype=D),
        torch.tensor([False, True, False]),
        torch.tensor([-3.0, -3.0, -80.0], dtype=D),
        0.98,
        clip=(-50.0, 0.0),
    )
    close(y, [-1 - 0.98 * 3, -1.0, -50.0])
    close(
        ddpg_critic_loss(torch.tensor([0.0, 1.0], dtype=D), torch.tensor([1.0, 3.0], dtype=D)), 2.5
    )
    # actor: -mean(Q) + l2 * mean(per-robot mean of a^2 over real actuators)
    a = torch.tensor([[0.5, 9.0], [1.0, -1.0]], dtype=D)
    mask = torch.tensor([[True, False], [True, True]])
    loss = ddpg_actor_loss(torch.tensor([-2.0, -4.0], dtype=D), a, mask, 0.5)
    close(loss, 3.0 + 0.5 * (0.25 + 1.0) / 2)


# ---------------------------------------------------------------------------------------------
# HER


def _tiny_her(T=4):
    """One episode: o_t carries t in its link feature; achieved goal ag_t = (t, 0); g = (10, 10);
    reward 0 within 0.5 of the goal, else -1."""

    def with_goal(obs, goal):
        return CascadeObs(obs.link, obs.n_links, obs.limb, obs.n_limbs, goal.clone(), obs.depth)

    def compute_reward(ag, g, info):
        assert "robot" in info
        return -(torch.linalg.norm(ag - g, dim=-1) > 0.5).float()

    buf = HerReplayBuffer(10, T, 1, with_goal, compute_reward, replay_k=4)
    t = torch.arange(T + 1, dtype=torch.float32)
    obs = CascadeObs(
        t.view(1, T + 1, 1, 1, 1),
        torch.ones(1, T + 1, 1, dtype=torch.long),
        torch.zeros(1, T + 1, 1, 0),
        torch.ones(1, T + 1, dtype=torch.long),
        torch.zeros(1, T + 1, 2),
        1,
    )
    ag = torch.stack([t, torch.zeros(T + 1)], -1)[None]
    g = torch.tensor([[10.0, 10.0]])
    actions = (t[:T] * 100).view(1, T, 1)
    buf.add_episodes(obs, ag, g, actions, torch.zeros(1, T, dtype=torch.bool), torch.tensor([3]))
    return buf


def test_her_future_relabelling_tiny_episode():
    buf = _tiny_her()
    gen = torch.Generator().manual_seed(0)
    ep = torch.zeros(4, dtype=torch.long)
    t = torch.tensor([0, 1, 2, 3])
    her = torch.tensor([True, True, False, True])
    fut = torch.tensor([1, 3, 4, 4])
    s = buf.sample(4, gen, ep=ep, t=t, her_mask=her, future_t=fut)
    # goals: ag_1 = (1,0), ag_3 = (3,0), original (10,10), ag_4 = (4,0)
    close(s.goal.double(), [[1, 0], [3, 0], [10, 10], [4, 0]])
    close(s.obs.external.double(), s.goal.double())
    close(s.next_obs.external.double(), s.goal.double())
    close(s.obs.link[:, 0, 0, 0].double(), [0, 1, 2, 3])  # o_t
    close(s.next_obs.link[:, 0, 0, 0].double(), [1, 2, 3, 4])  # o_{t+1}
    close(s.actions[:, 0].double(), [0, 100, 200, 300])
    # reward = compute_reward(ag_{t+1}, goal): ag_1 = goal -> 0; ag_2 vs (3,0) -> -1;
    # ag_3 vs (10,10) -> -1; ag_4 = goal -> 0
    close(s.reward.double(), [0, -1, -1, 0])
    assert s.robot.tolist() == [3, 3, 3, 3]


def test_her_random_sampling_statistics():
    T = 4
    buf = _tiny_her(T)
    gen = torch.Generator().manual_seed(1)
    s = buf.sample(40000, gen)
    t = s.obs.link[:, 0, 0, 0].long()
    # relabelled with probability 1 - 1/(1+k) = 0.8
    assert abs(float(s.relabelled.float().mean()) - 0.8) < 0.01
    rel = s.relabelled
    ft = s.future_t[rel]
    assert bool((ft > t[rel]).all()) and bool((ft <= T).all())
    # future index uniform over t+1..T: for t = 0 each of 1..4 has probability 1/4
    f0 = ft[t[rel] == 0]
    counts = torch.bincount(f0, minlength=T + 1)[1:].double() / len(f0)
    assert float((counts - 0.25).abs().max()) < 0.02
    # relabelled goals are the achieved goals ag_future = (future_t, 0)
    close(s.goal[rel][:, 0].double(), ft.double())
