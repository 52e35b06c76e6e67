"""CASNET on the real reacher observations: a batch mixing all 1-6 DOF reachers of the paper
with a 7-DOF reacher no network was built for gives one action per actuator, and each robot's
rows equal what the same robot gets alone (so padding never changes a robot's action)."""

from __future__ import annotations

import torch

from casnet_warp.envs import FamilyVecEnv
from casnet_warp.nn import make_policy
from casnet_warp.nn.casnet import ObsSpec
from robots import registry
from robots.ood import ood_reachers


def test_mixed_1_to_6_dof_reachers_and_an_unseen_7_dof_one():
    seven = ood_reachers(1, seed=3, dof=7)[0]
    robots = [*registry.family("reacher").robots, seven]
    env = FamilyVecEnv(robots, 1, backend="warp", seed=0)
    obs = env.reset(seed=0)
    # Built for the 1-5 DOF training reachers only: K = 5 links, 5 actions.
    spec = ObsSpec(link_dim=obs.link.shape[-1], limb_dim=obs.limb.shape[-1],
                   ext_dim=obs.external.shape[-1], depth=1, max_limbs=1, max_links=5,
                   max_actuators=5)  # fmt: skip
    torch.manual_seed(0)
    policy = make_policy("casnet", spec)
    with torch.no_grad():
        mean, log_std = policy(obs, num_actions=7)
    assert mean.shape == (len(robots), 7) and log_std.shape == (len(robots), 7)
    n = obs.n_actuators()
    assert n.tolist() == [r.dof for r in robots]
    for i, robot in enumerate(robots):
        k = robot.dof
        assert torch.all(mean[i, k:] == 0), robot.name  # nothing beyond the robot's actuators
        assert torch.all(mean[i, :k] != 0), robot.name
        alone = obs.index(slice(i, i + 1))
        # Trim the padding to this robot's own size: the same network, no padded links at all.
        alone.link = alone.link[:, :, :k]
        with torch.no_grad():
            m1, _ = policy(alone, num_actions=k)
        torch.testing.assert_close(m1[0], mean[i, :k], rtol=1e-5, atol=1e-6)
