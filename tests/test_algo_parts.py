"""The learners' shared parts, each against hand-derived values: the update-to-data schedule,
the circular replay storage, CascadeObs stacking, the per-robot loss reduction the base class
gives every learner; and the env protocol is its own name beside the concrete family env."""

from __future__ import annotations

import pytest
import torch

from casnet_warp.algos.buffers import ReplayBuffer
from casnet_warp.algos.normalize import CascadeNormalizer, IdentityNormalizer, make_normalizer
from casnet_warp.algos.obs import obs_flatten, obs_stack
from casnet_warp.algos.ppo import PPO, PPOConfig
from casnet_warp.algos.updates import implied_count, updates_owed
from casnet_warp.envs.protocol import GoalVecEnvLike, VecEnvLike, check_env
from casnet_warp.envs.toy import ChainReacher
from kinematics.cascade import CascadeObs


def _obs(values: list[float]) -> CascadeObs:
    """B = len(values) rows of one link; the value sits in the link feature and external."""
    x = torch.tensor(values)
    return CascadeObs(x.view(-1, 1, 1, 1), torch.ones(len(values), 1, dtype=torch.long),
                      torch.zeros(len(values), 1, 0), torch.ones(len(values), dtype=torch.long),
                      x.view(-1, 1), 1)


def test_updates_owed_floors_the_ratio_times_the_count():
    assert updates_owed(1.0, 30, 0, "r") == 30
    assert updates_owed(0.29, 100, 0, "r") == 29  # 0.29 * 100 = 28.999999999999996 in floats
    assert updates_owed(0.25, 10, 2, "r") == 0  # floor(2.5) = 2 already done
    assert updates_owed(2.0, 3, 10, "r") == 0  # never negative
    with pytest.raises(ValueError, match="my_ratio must be a finite number"):
        updates_owed(float("nan"), 1, 0, "my_ratio")
    with pytest.raises(ValueError, match="my_ratio"):
        updates_owed(-1.0, 1, 0, "my_ratio")
    assert implied_count(30, 0.75) == 40 and implied_count(5, 0.0) == 0


def test_replay_buffer_wraps_around_and_saves_only_held_rows():
    buf = ReplayBuffer(capacity=3, action_dim=1)
    for start in (0.0, 2.0):  # 2 + 2 rows into 3 slots: rows 0, 1 then 2, 0
        o = _obs([start, start + 1])
        buf.add(o, torch.zeros(2, 1), torch.tensor([start, start + 1]), o,
                torch.zeros(2, dtype=torch.bool), torch.zeros(2, dtype=torch.long))
    assert (buf.pos, buf.size, len(buf)) == (1, 3, 3)
    assert buf.data["reward"].tolist() == [3.0, 1.0, 2.0]
    st = buf.state()
    assert int(st["pos"]) == 1 and int(st["size"]) == 3 and st["data/reward"].shape == (3,)
    again = ReplayBuffer(capacity=5, action_dim=1)
    again.load(st)
    assert again.data["reward"].tolist() == [3.0, 1.0, 2.0, 0.0, 0.0] and len(again) == 3


def test_obs_stack_and_flatten_are_time_major():
    a, b = _obs([1.0, 2.0]), _obs([3.0, 4.0])
    flat = obs_flatten(obs_stack([a, b]))
    assert flat.external.flatten().tolist() == [1.0, 2.0, 3.0, 4.0]
    per_world = obs_stack([a, b], dim=1)
    assert per_world.link.shape == (2, 2, 1, 1, 1)
    assert per_world.external[:, :, 0].tolist() == [[1.0, 3.0], [2.0, 4.0]]


def test_base_gives_every_learner_the_per_robot_reduction_and_normaliser():
    env = ChainReacher({"chain1": [0.9], "chain2": [0.5, 0.4]}, envs_per_robot=1)
    small = {"policy": dict(encoder_hidden=4, meta_hidden=(4,), decoder_hidden=4),
             "value": dict(encoder_hidden=4, head_hidden=(4,))}
    algo = PPO(env, net_kwargs=small, config=PPOConfig(n_steps=2, n_minibatches=1))
    x = torch.tensor([1.0, 2.0, 3.0, 10.0])
    robot = torch.tensor([0, 0, 0, 1])
    assert float(algo._reduce(robot)(x)) == pytest.approx((2.0 + 10.0) / 2)
    assert isinstance(algo.normalizer, CascadeNormalizer) and algo.tracker is not None
    plain = PPO(env, net_kwargs=small,
                config=PPOConfig(per_robot_loss=False, normalize_obs=False))
    assert float(plain._reduce(robot)(x)) == pytest.approx(16.0 / 4)
    assert isinstance(plain.normalizer, IdentityNormalizer)
    assert isinstance(make_normalizer(algo.spec, False, 5.0), IdentityNormalizer)


def test_protocol_is_its_own_name_and_the_envs_satisfy_it():
    from casnet_warp.envs import FamilyVecEnv

    assert VecEnvLike is not FamilyVecEnv
    toy = ChainReacher({"chain1": [0.9]}, envs_per_robot=1, sparse=True)
    assert isinstance(toy, VecEnvLike) and isinstance(toy, GoalVecEnvLike)
    check_env(toy, goal=True)
    assert not isinstance(object(), VecEnvLike)
