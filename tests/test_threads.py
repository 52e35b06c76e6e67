"""Torch threads per phase: PPO's rollouts on one thread, its updates on ``update_threads``;
off-policy learners run the whole iteration on it; the config's default; same seed, same run
with two update threads."""

from __future__ import annotations

import os

import pytest
import torch
from support import FAM2

from casnet_warp.algos.ppo import PPO, PPOConfig
from casnet_warp.algos.sac import SAC, SACConfig
from casnet_warp.config import THREADS_ENV, ConfigError, TrainConfig, available_cores
from casnet_warp.envs.toy import ChainReacher

SMALL = {
    "policy": dict(encoder_hidden=8, meta_hidden=(16,), decoder_hidden=8),
    "value": dict(encoder_hidden=8, head_hidden=(16,)),
    "q": dict(encoder_hidden=8, head_hidden=(16,)),
}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _ppo(seed=0, threads=None):
    env = ChainReacher(FAM2, 3, episode_steps=10)
    algo = PPO(env, net_kwargs=SMALL, config=PPOConfig(n_steps=10, n_minibatches=2), seed=seed)
    algo.update_threads = threads
    return algo


def test_ppo_rollout_on_one_thread_update_on_update_threads(monkeypatch):
    algo = _ppo(threads=2)
    seen = {"rollout": set(), "update": set()}
    rollout, update = algo.collect_rollout, algo._update

    def spy_rollout():
        seen["rollout"].add(torch.get_num_threads())
        return rollout()

    def spy_update(*a):
        seen["update"].add(torch.get_num_threads())
        return update(*a)

    monkeypatch.setattr(algo, "collect_rollout", spy_rollout)
    monkeypatch.setattr(algo, "_update", spy_update)
    algo.learn(60)
    assert seen == {"rollout": {1}, "update": {2}}
    assert torch.get_num_threads() == 1  # restored after each update


def test_off_policy_iteration_runs_on_update_threads(monkeypatch):
    env = ChainReacher(FAM2, 2, episode_steps=10)
    algo = SAC(env, net_kwargs=SMALL, config=SACConfig(learning_starts=8, batch_size=8,
                                                       steps_per_iteration=4), seed=0)
    algo.update_threads = 2
    seen = set()
    upd = algo._update

    def spy():
        seen.add(torch.get_num_threads())
        return upd()

    monkeypatch.setattr(algo, "_update", spy)
    algo.learn(40)
    assert seen == {2}
    assert torch.get_num_threads() == 1


def test_config_threads_default_and_validation(monkeypatch):
    # unset: one thread (two pay only on a machine the run has to itself), or the environment's
    monkeypatch.delenv(THREADS_ENV, raising=False)
    assert 1 <= available_cores() <= (os.cpu_count() or 1)
    for cfg in (TrainConfig(family="reacher", algo="ppo"),
                TrainConfig(family="crawler", algo="sac"), TrainConfig(family="manipulator")):
        assert cfg.update_threads() == 1
    monkeypatch.setenv(THREADS_ENV, "2")
    assert TrainConfig(family="reacher", algo="ppo").update_threads() == 2
    assert TrainConfig(family="reacher", algo="ppo", threads=3).update_threads() == 3
    monkeypatch.setenv(THREADS_ENV, "zero")
    with pytest.raises(ConfigError, match=THREADS_ENV):
        TrainConfig(family="reacher").update_threads()
    monkeypatch.setenv(THREADS_ENV, "1")
    with pytest.raises(ConfigError, match="threads"):
        TrainConfig(family="reacher", threads=0).validate()
    d = TrainConfig(family="reacher").to_dict()
    assert TrainConfig.from_dict(d).threads is None


def _params(algo):
    return [p.detach().clone() for m in algo._modules().values() for p in m.parameters()]


def test_same_seed_same_run_with_two_update_threads():
    a, b = _ppo(0, threads=2), _ppo(0, threads=2)
    for x in (a, b):
        x.learn(90)
    for p, q in zip(_params(a), _params(b), strict=True):
        assert torch.equal(p, q)
