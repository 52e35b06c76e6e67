"""Algorithms on the toy chain reacher: learning beats documented thresholds, same seed gives the
same run, a run killed mid-way and resumed from its checkpoint ends bit-for-bit equal to an
uninterrupted one, bad checkpoints give clear errors, rollouts bootstrap truncated episodes from
the final observation, the logger writes namespaced keys.

Thresholds (measured on this CPU with seeds 0, 1, 2; documented so a regression shows). The
paper's learning rates (3e-4 PPO/SAC, 1e-4 DDPG), DDPG's action L2 weight 1 and polyak 0.95 are
meant for runs of 10^5-10^6 steps; these short tests raise the learning rates to 1e-3 and DDPG
uses action_l2 0.05, polyak 0.9, so that each learns in tens of seconds.
- PPO-CASNET, chain1/2/3 family, 24 envs, 36k steps, 5 epochs x 4 minibatches: deterministic
  return per 50-step episode above -30 (measured -19.5, -23.7, -17.8); a random policy scores
  about -51, the zero action about -48.
- SAC-CASNET (learned temperature), chain1/2 family, 8 envs, 4.8k steps: return above -30
  (measured about -16 for each seed); random about -55, zero about -52.
- DDPG+HER-CASNET, sparse chain1/2 goal reaching (radius 0.15, 15-step episodes), 12 episodes
  of 40 updates: success at the last step >= 0.2 (measured 0.44, 0.34, 0.42); zero action 0,
  random about 0.06.
"""

from __future__ import annotations

import json
import math
import time

import pytest
import torch
from support import FAM2
from support import SMALL_NETS as SMALL

from casnet_warp.algos.checkpoint import CheckpointError
from casnet_warp.algos.ddpg_her import DDPGHER, DDPGHERConfig
from casnet_warp.algos.logger import Logger
from casnet_warp.algos.ppo import PPO, PPOConfig
from casnet_warp.algos.sac import SAC, SACConfig
from casnet_warp.algos.utils import use_one_call_per_network
from casnet_warp.envs.protocol import check_env
from casnet_warp.envs.toy import STAR_FAMILY, ChainReacher, evaluate
from kinematics.cascade import CascadeObs

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def params_equal(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def optim_equal(a: torch.optim.Optimizer, b: torch.optim.Optimizer) -> bool:
    sa, sb = a.state_dict()["state"], b.state_dict()["state"]
    return sa.keys() == sb.keys() and all(
        torch.equal(torch.as_tensor(sa[i][k]), torch.as_tensor(sb[i][k])) for i in sa for k in sa[i]
    )


def final_success(env, act_fn, T, seed=123):
    obs = env.reset(seed=seed)
    for _ in range(T):
        obs, _, _, _, info = env.step(act_fn(obs))
    return float(info["is_success"].float().mean())


# ---------------------------------------------------------------------------------------------
# Env protocol


class NextStepEnv(ChainReacher):
    autoreset_mode = "next-step"


def test_check_env_errors():
    with pytest.raises(ValueError, match="same-step"):
        check_env(NextStepEnv(FAM2, envs_per_robot=1))
    with pytest.raises(TypeError, match="lacks"):
        check_env(object())
    with pytest.raises(TypeError, match="achieved_goal"):

        class NoGoal:
            num_envs, max_actuators, robot_names = 1, 1, ["a"]

            def reset(self, seed=None): ...

            def step(self, a): ...

        check_env(NoGoal(), goal=True)


class ScriptedEnv:
    """Two worlds, one link each. The observation's external feature is a unique number per
    (world, step); env 0 truncates every 2 steps, env 1 terminates every 3. Records everything
    it returned so the test can derive the bootstrap values by itself."""

    autoreset_mode = "same-step"
    num_envs, max_actuators, robot_names = 2, 1, ["a", "b"]

    def __init__(self):
        self.k, self.t = 0, torch.zeros(2, dtype=torch.long)
        self.log = []

    def _obs(self, base):
        x = torch.tensor([[base + 0.0], [base + 1000.0]])
        return CascadeObs(
            torch.zeros(2, 1, 1, 1),
            torch.ones(2, 1, dtype=torch.long),
            torch.zeros(2, 1, 0),
            torch.ones(2, dtype=torch.long),
            x,
            1,
        )

    def reset(self, seed=None):
        self.k, self.t = 0, torch.zeros(2, dtype=torch.long)
        return self._obs(0)

    def step(self, actions):
        self.k += 1
        self.t += 1
        trunc = torch.tensor([bool(self.t[0] == 2), False])
        term = torch.tensor([False, bool(self.t[1] == 3)])
        done = trunc | term
        info = {}
        if bool(done.any()):
            info["final_obs"] = self._obs(5000 + self.k)
            self.t = torch.where(done, torch.zeros_like(self.t), self.t)
        obs = self._obs(self.k)
        rew = torch.tensor([1.0, 2.0])
        self.log.append((obs, info.get("final_obs"), rew, term, trunc))
        return obs, rew, term, trunc, info


class ExternalValue(torch.nn.Module):
    def forward(self, obs, robot=None):
        return 0.001 * obs.external[:, 0]


def test_ppo_rollout_bootstraps_truncation_from_final_obs():
    env = ScriptedEnv()
    cfg = PPOConfig(n_steps=7, normalize_obs=False, gamma=0.9, gae_lambda=0.7)
    algo = PPO(env, net_kwargs=SMALL, config=cfg)
    algo.value = ExternalValue()
    obs0 = env.reset()
    algo._last_obs = obs0
    _, d = algo.collect_rollout()
    T = 7
    ext = [obs0.external[:, 0]] + [o.external[:, 0] for o, *_ in env.log]
    V = torch.stack([0.001 * e for e in ext])  # (T+1, 2) values of the observations seen
    rew = torch.stack([r for _, _, r, _, _ in env.log])
    term = torch.stack([t for *_, t, _ in env.log])
    trunc = torch.stack([t for *_, t in env.log])
    # expected bootstrap: V(final_obs) after a truncation, V(next obs) if the episode goes on;
    # after a termination nothing (checked through the advantages below)
    for t in range(T):
        for b in range(2):
            if trunc[t, b]:
                want = 0.001 * env.log[t][1].external[b, 0]
                assert abs(float(d["next_val"][t, b]) - float(want)) < 1e-6
            elif not term[t, b]:
                assert abs(float(d["next_val"][t, b]) - float(V[t + 1, b])) < 1e-6
    # advantages from the definition: A_t = sum_l (gamma lam)^l delta_{t+l} within the episode
    g, lam = 0.9, 0.7
    adv = d["adv"].view(T, 2)
    for b in range(2):
        for t in range(T):
            total, w, s = 0.0, 1.0, t
            while s < T:
                if term[s, b]:
                    nv = 0.0
                elif trunc[s, b]:
                    nv = 0.001 * float(env.log[s][1].external[b, 0])
                else:
                    nv = float(V[s + 1, b])
                total += w * (float(rew[s, b]) + g * nv - float(V[s, b]))
                if term[s, b] or trunc[s, b]:
                    break
                w *= g * lam
                s += 1
            assert abs(float(adv[t, b]) - total) < 1e-5, (t, b)


# ---------------------------------------------------------------------------------------------
# Learning


@pytest.mark.slow  # a learning check: the slow tier (pyproject addopts)
def test_ppo_casnet_learns_toy_reacher():
    env = ChainReacher(envs_per_robot=8, episode_steps=50)
    ev = ChainReacher(envs_per_robot=8, episode_steps=50)
    cfg = PPOConfig(n_steps=50, n_epochs=5, n_minibatches=4, lr=1e-3)
    nets = {"policy": dict(encoder_hidden=32, decoder_hidden=32), "value": dict(encoder_hidden=32)}
    algo = PPO(env, net_kwargs=nets, config=cfg, seed=0)
    t0 = time.perf_counter()
    algo.learn(36_000)
    elapsed = time.perf_counter() - t0
    ret = evaluate(ev, lambda o: algo.predict(o), episodes=2)
    zero = evaluate(ev, lambda o: torch.zeros(ev.num_envs, ev.max_actuators), episodes=2)
    assert zero < -40
    assert ret > -30, f"PPO-CASNET return {ret:.1f} (zero action {zero:.1f}) in {elapsed:.0f}s"


@pytest.mark.slow  # a learning check: the slow tier (pyproject addopts)
def test_sac_casnet_learns_toy_reacher():
    env = ChainReacher(FAM2, envs_per_robot=4, episode_steps=50)
    ev = ChainReacher(FAM2, envs_per_robot=8, episode_steps=50)
    # one gradient step per 8 transitions (one per vector step of these 8 worlds), as measured
    cfg = SACConfig(
        batch_size=128, learning_starts=1000, steps_per_iteration=50, lr=1e-3, learn_alpha=True,
        updates_per_env_step=1 / 8,
    )
    nets = {"policy": dict(encoder_hidden=32, decoder_hidden=32), "q": dict(encoder_hidden=32)}
    algo = SAC(env, net_kwargs=nets, config=cfg, seed=0)
    algo.learn(4_800)
    ret = evaluate(ev, lambda o: algo.predict(o), episodes=2)
    assert ret > -30, f"SAC-CASNET return {ret:.1f}"


@pytest.mark.slow  # a learning check: the slow tier (pyproject addopts)
def test_ddpg_her_casnet_learns_sparse_goal_reaching():
    T = 15

    def mk(n):
        return ChainReacher(
            FAM2, envs_per_robot=n, episode_steps=T, sparse=True, success_radius=0.15
        )

    env, ev = mk(4), mk(32)
    cfg = DDPGHERConfig(
        episode_steps=T,
        updates_per_world_episode=5,  # 40 per vector episode of these 8 worlds
        batch_size=128,
        lr_actor=1e-3,
        lr_critic=1e-3,
        action_l2=0.05,
        polyak=0.9,
        target_clip=(-1 / (1 - 0.98), 0.0),
    )
    nets = {"policy": dict(encoder_hidden=64, decoder_hidden=64), "q": dict(encoder_hidden=64)}
    algo = DDPGHER(env, net_kwargs=nets, config=cfg, seed=0)
    zero = final_success(ev, lambda o: torch.zeros(ev.num_envs, ev.max_actuators), T)
    algo.learn(12 * T * env.num_envs)
    assert algo.iteration == 12 and algo.n_updates == 480
    succ = final_success(ev, lambda o: algo.predict(o), T)
    assert zero == 0.0
    assert succ >= 0.2, f"DDPG+HER success {succ:.2f}"


# ---------------------------------------------------------------------------------------------
# Determinism and resume


def make_ppo(seed=0):
    env = ChainReacher(FAM2, envs_per_robot=2, episode_steps=6)
    return PPO(
        env, net_kwargs=SMALL, config=PPOConfig(n_steps=5, n_epochs=2, n_minibatches=2), seed=seed
    )


def make_sac(seed=0):
    env = ChainReacher(FAM2, envs_per_robot=2, episode_steps=6)
    cfg = SACConfig(
        batch_size=16,
        learning_starts=24,
        steps_per_iteration=5,
        learn_alpha=True,
        normalize_obs=True,
    )
    return SAC(env, net_kwargs=SMALL, config=cfg, seed=seed)


def make_sac_star(seed=0):
    env = ChainReacher(STAR_FAMILY, envs_per_robot=2, episode_steps=6)
    cfg = SACConfig(batch_size=16, learning_starts=24, steps_per_iteration=5)
    return SAC(env, net_kwargs=SMALL, config=cfg, seed=seed)


def make_ddpg(seed=0):
    env = ChainReacher(FAM2, envs_per_robot=2, episode_steps=5, sparse=True)
    cfg = DDPGHERConfig(episode_steps=5, updates_per_world_episode=0.75, batch_size=16,
                        target_update_every=None)
    return DDPGHER(env, net_kwargs=SMALL, config=cfg, seed=seed)


MAKERS = {
    "ppo": (make_ppo, PPO, 5 * 4),
    "sac": (make_sac, SAC, 5 * 4),
    "sac_depth2": (make_sac_star, SAC, 5 * 4),
    "ddpg": (make_ddpg, DDPGHER, 5 * 4),
}


def all_equal(a, b) -> bool:
    mods = all(params_equal(m, b._modules()[n]) for n, m in a._modules().items())
    opts = all(optim_equal(o, b._optimizers()[n]) for n, o in a._optimizers().items())
    return mods and opts and a.num_steps == b.num_steps


@pytest.mark.parametrize("name", sorted(MAKERS))
def test_same_seed_same_run(name):
    make, _, per_iter = MAKERS[name]
    a, b, c = make(0), make(0), make(1)
    for x in (a, b, c):
        x.learn(4 * per_iter)
    assert all_equal(a, b)
    assert not all_equal(a, c)


@pytest.mark.parametrize("name", sorted(MAKERS))
def test_killed_run_resumes_to_same_result(name, tmp_path):
    make, cls, per_iter = MAKERS[name]
    total = 5 * per_iter
    ref = make(0).learn(total)

    class Killed(Exception):
        pass

    run = make(0)

    def kill_at_3(step, metrics):
        if run.iteration == 3:
            raise Killed

    with pytest.raises(Killed):
        run.learn(total, callback=kill_at_3, checkpoint_dir=tmp_path, checkpoint_every=2)
    fresh_env = make(0).env  # as if in a new process
    resumed = cls.load(tmp_path, env=fresh_env)
    assert resumed.iteration == 2 and resumed.exact_resume
    resumed.learn(total)
    assert resumed.iteration == ref.iteration
    assert all_equal(ref, resumed)
    # and the resumed run acts like the reference on a new observation
    obs = make(0).env.reset(seed=5)
    torch.testing.assert_close(ref.predict(obs), resumed.predict(obs), rtol=0, atol=0)


class NoStateReacher:
    """A ChainReacher hiding get_state / set_state (an env that cannot be checkpointed)."""

    autoreset_mode = "same-step"

    def __init__(self, *args, **kwargs):
        self._env = ChainReacher(*args, **kwargs)
        self.num_envs = self._env.num_envs
        self.max_actuators = self._env.max_actuators
        self.robot_names = self._env.robot_names

    def reset(self, seed=None):
        return self._env.reset(seed)

    def step(self, actions):
        return self._env.step(actions)


def test_resume_without_env_state_restarts_episodes(tmp_path):
    def make():
        env = NoStateReacher(FAM2, envs_per_robot=2, episode_steps=6)
        return PPO(env, net_kwargs=SMALL, config=PPOConfig(n_steps=5, n_minibatches=2))

    a = make()
    a.learn(40)
    a.save(tmp_path)
    b = PPO.load(tmp_path, env=make().env)
    assert not b.exact_resume and b.num_steps == 40 and b.iteration == 2
    assert params_equal(a.policy, b.policy) and optim_equal(a.optimizer, b.optimizer)
    b.learn(60)
    assert b.num_steps == 60


@pytest.mark.parametrize("worlds", [1, 3])
def test_ddpg_updates_per_world_episode_whatever_the_worlds(monkeypatch, worlds):
    # 1.5 gradient steps per episode of one world: after E world-episodes floor(1.5 E) steps
    # (one world, or 2 robots x 3 worlds collecting 6 episodes per vector episode), and the
    # target networks move after every 4th gradient step of the run, counted by hand.
    import casnet_warp.algos.ddpg_her as mod

    family = {"chain1": [0.9]} if worlds == 1 else FAM2  # 1 world, or 2 robots x 3
    env = ChainReacher(family, envs_per_robot=worlds, episode_steps=4, sparse=True)
    cfg = DDPGHERConfig(episode_steps=4, batch_size=8, updates_per_world_episode=1.5,
                        target_update_every=4)
    algo = DDPGHER(env, net_kwargs=SMALL, config=cfg, seed=0)
    calls = []
    real = mod.polyak_update
    monkeypatch.setattr(mod, "polyak_update",
                        lambda src, dst, tau: (calls.append(algo.n_updates), real(src, dst, tau)))
    counts = []
    for k in range(1, 4):
        algo.learn(k * 4 * env.num_envs)
        counts.append(algo.n_updates)
    n = env.num_envs
    assert n == (1 if worlds == 1 else 6)
    assert counts == [math.floor(1.5 * n * k) for k in (1, 2, 3)]  # 1 world: 1, 3, 4
    assert algo.world_episodes == 3 * n
    # two networks (actor, critic) per soft update, at 4, 8, ...
    assert calls == [m for m in range(4, counts[-1] + 1, 4) for _ in range(2)]
    # the legacy per-world field wins over the default clock
    assert DDPGHERConfig(updates_per_world_episode=1.5).schedule() == (1.5, "world")


@pytest.mark.parametrize("worlds", [1, 3])
def test_ddpg_cycle_counts_episodes_of_all_robots(monkeypatch, worlds):
    # The authors' cycle in miniature: one episode of every training robot (2 robots x
    # `worlds` worlds), then `updates_per_episode` gradient steps and one soft update of the
    # target networks. With one world per robot a vector episode is one cycle; with 3 it is 3.
    import casnet_warp.algos.ddpg_her as mod

    env = ChainReacher(FAM2, envs_per_robot=worlds, episode_steps=4, sparse=True)
    cfg = DDPGHERConfig(episode_steps=4, batch_size=8, updates_per_episode=5,
                        target_update_every=5)
    assert cfg.schedule() == (5.0, "all_robots")
    algo = DDPGHER(env, net_kwargs=SMALL, config=cfg, seed=0)
    calls = []
    real = mod.polyak_update
    monkeypatch.setattr(mod, "polyak_update",
                        lambda src, dst, tau: (calls.append((algo.n_updates, tau)),
                                               real(src, dst, tau)))
    algo.learn(3 * 4 * env.num_envs)  # 3 vector episodes = 3 x `worlds` cycles
    cycles = 3 * worlds
    assert algo.num_steps == 3 * 4 * 2 * worlds and algo.world_episodes == 2 * cycles
    assert algo.n_updates == 5 * cycles
    # one soft update (actor and critic, weight 0.05 on the online network) per cycle
    assert calls == [(5 * c, pytest.approx(0.05)) for c in range(1, cycles + 1) for _ in (0, 1)]
    # the authors' defaults: 40 updates per cycle, a soft update once per 40
    d = DDPGHERConfig()
    assert (d.updates_per_episode, d.update_unit, d.target_update_every) == (40, "all_robots", 40)
    assert d.schedule() == (40.0, "all_robots")


def test_ddpg_target_clip_from_the_reward_range():
    from casnet_warp.algos.ddpg_her import ddpg_target, return_range

    # -1/0 rewards: [-1/(1-gamma), 0] (the HER baselines' clip); 0/1: [0, 1/(1-gamma)]
    assert return_range((-1.0, 0.0), 0.98) == pytest.approx((-50.0, 0.0))
    assert return_range((0.0, 1.0), 0.98) == pytest.approx((0.0, 50.0))
    env = ChainReacher(FAM2, envs_per_robot=1, episode_steps=4, sparse=True)
    algo = DDPGHER(env, net_kwargs=SMALL, config=DDPGHERConfig(episode_steps=4), seed=0)
    assert algo.q_clip == pytest.approx((-50.0, 0.0))
    y = ddpg_target(torch.tensor([0.0, -1.0, -1.0]), torch.zeros(3, dtype=torch.bool),
                    torch.tensor([5.0, -80.0, -10.0]), 0.98, algo.q_clip)
    torch.testing.assert_close(y, torch.tensor([0.0, -50.0, -1.0 - 9.8]))
    dense = ChainReacher(FAM2, envs_per_robot=1, episode_steps=4)
    assert DDPGHER(dense, net_kwargs=SMALL, config=DDPGHERConfig(episode_steps=4)).q_clip is None
    from casnet_warp.envs.vector import FamilyVecEnv

    arm = FamilyVecEnv(["Manipulator-v5-00"], 1, task={"max_steps": 4})
    assert arm.reward_range == (0.0, 1.0)


@pytest.mark.parametrize(("fam", "worlds", "ratio"),
                         [("one", 1, 1.0), ("two", 3, 1.0), ("two", 3, 0.25), ("two", 1, 2.0)])
def test_sac_updates_per_world_step_whatever_the_worlds(fam, worlds, ratio):
    # after learning starts (buffer >= 24 transitions), floor(ratio * transitions collected
    # since, the step that fills it included) gradient steps, counted at every iteration;
    # "one": a single world (1 robot x 1), "two": 2 robots x `worlds`
    family = {"chain1": [0.9]} if fam == "one" else FAM2
    env = ChainReacher(family, envs_per_robot=worlds, episode_steps=6)
    n = env.num_envs
    cfg = SACConfig(batch_size=8, learning_starts=24, steps_per_iteration=5,
                    updates_per_env_step=ratio)
    algo = SAC(env, net_kwargs=SMALL, config=cfg, seed=0)
    start_vec = -(-24 // n)  # vector steps until the buffer holds 24 transitions
    for it in range(1, 6):
        algo.learn(it * 5 * n)
        learned = max(0, it * 5 - start_vec + 1) * n
        assert algo.n_updates == math.floor(ratio * learned), (it, algo.n_updates)
    assert algo.n_updates > 0
    assert SACConfig(updates_per_env_step=ratio).schedule() == (ratio, "world")


@pytest.mark.parametrize("worlds", [1, 3])
def test_sac_updates_per_step_of_all_robots(monkeypatch, worlds):
    # The authors' clock: one gradient step (and one soft update of both target critics,
    # weight 0.05 on the online one) per step of every training robot: 2 robots x `worlds`
    # worlds, so a vector step is `worlds` ticks; counted from the vector step at which the
    # buffer first holds learning_starts = 24 transitions.
    import casnet_warp.algos.sac as mod

    env = ChainReacher(FAM2, envs_per_robot=worlds, episode_steps=6)
    n = env.num_envs
    cfg = SACConfig(batch_size=8, learning_starts=24, steps_per_iteration=5)
    assert cfg.schedule() == (1.0, "all_robots")
    algo = SAC(env, net_kwargs=SMALL, config=cfg, seed=0)
    calls = []
    real = mod.polyak_update
    monkeypatch.setattr(mod, "polyak_update",
                        lambda src, dst, tau: (calls.append(tau), real(src, dst, tau)))
    algo.learn(4 * 5 * n)  # 20 vector steps
    start_vec = -(-24 // n)  # 12 (one world per robot) or 4 (three)
    assert algo.num_steps == 20 * n
    assert algo.n_updates == (20 - start_vec + 1) * worlds  # 9 or 51
    assert calls == [pytest.approx(0.05)] * (2 * algo.n_updates)
    d = SACConfig()
    assert (d.updates_per_step, d.update_unit, d.batch_size, d.tau, d.alpha, d.learn_alpha,
            d.learning_starts, d.buffer_size) == (1.0, "all_robots", 256, 0.05, 0.2, False,
                                                   2560, 1_500_000)


def test_ddpg_refuses_episodes_shorter_than_configured():
    env = ChainReacher(FAM2, envs_per_robot=1, episode_steps=3, sparse=True)
    algo = DDPGHER(env, net_kwargs=SMALL, config=DDPGHERConfig(episode_steps=5))
    with pytest.raises(ValueError, match="episode_steps=5"):
        algo.learn(10)


def test_toy_kinematics_by_hand():
    env = ChainReacher({"c2": [0.5, 0.4]}, envs_per_robot=1)
    env.q[0, 0, :2] = torch.tensor([0.3, -1.1])
    x = 0.5 * math.cos(0.3) + 0.4 * math.cos(0.3 - 1.1)
    y = 0.5 * math.sin(0.3) + 0.4 * math.sin(0.3 - 1.1)
    torch.testing.assert_close(env.tip()[0], torch.tensor([x, y]))
    obs = env._obs()
    torch.testing.assert_close(env.achieved_goal(obs), env.tip())
    g = torch.tensor([[0.1, 0.2]])
    torch.testing.assert_close(env.with_goal(obs, g).external, torch.cat([g, env.tip() - g], 1))
    # depth 2: arms clockwise from +y at radius 0.1, each pointing outward; tip = centroid
    star = ChainReacher({"s": [[0.5], [0.3, 0.2], [0.5]]}, envs_per_robot=1, base_radius=0.1)
    star.q[0, 1, :2] = torch.tensor([0.4, 0.2])
    tips = []
    for l, (lengths, qs) in enumerate([([0.5], [0.0]), ([0.3, 0.2], [0.4, 0.2]), ([0.5], [0.0])]):
        phi = math.pi / 2 - 2 * math.pi * l / 3
        px, py, ang = 0.1 * math.cos(phi), 0.1 * math.sin(phi), phi
        for ln, q in zip(lengths, qs, strict=True):
            ang += q
            px, py = px + ln * math.cos(ang), py + ln * math.sin(ang)
        tips.append((px, py))
    want = torch.tensor([sum(t[0] for t in tips) / 3, sum(t[1] for t in tips) / 3])
    torch.testing.assert_close(star.tip()[0], want)
    sobs = star._obs()
    assert sobs.depth == 2 and sobs.limb.shape == (1, 3, 2) and star.max_actuators == 4
    torch.testing.assert_close(star.achieved_goal(sobs), star.tip())
    # actions are in arm-by-arm order: actuator 2 is arm 1's second joint
    star.reset(seed=0)
    star.step(torch.tensor([[0.0, 0.0, 1.0, 0.0]]))
    torch.testing.assert_close(star.q[0, 1, 1], torch.tensor(0.2))
    assert float(star.q.abs().sum()) == pytest.approx(0.2)


# ---------------------------------------------------------------------------------------------
# Bad checkpoints


def test_corrupted_and_mismatched_checkpoints(tmp_path):
    algo = make_ppo()
    algo.learn(20)
    d = tmp_path / "ck"
    algo.save(d)
    manifest = json.loads((d / "checkpoint.json").read_text())
    model = d / manifest["files"]["model"]
    good = model.read_bytes()

    # flipped byte -> checksum mismatch
    bad = bytearray(good)
    bad[len(bad) // 2] ^= 0xFF
    model.write_bytes(bytes(bad))
    with pytest.raises(CheckpointError, match="corrupted"):
        PPO.load(d)
    # truncated file
    model.write_bytes(good[: len(good) // 3])
    with pytest.raises(CheckpointError, match="corrupted"):
        PPO.load(d)
    # garbage whose checksum was "fixed" in the manifest: the safetensors parser rejects it
    import hashlib

    model.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00not json at all!")
    m2 = dict(manifest)
    m2["sha256"] = dict(manifest["sha256"], model=hashlib.sha256(model.read_bytes()).hexdigest())
    (d / "checkpoint.json").write_text(json.dumps(m2))
    with pytest.raises(CheckpointError, match="corrupted"):
        PPO.load(d)
    model.write_bytes(good)
    (d / "checkpoint.json").write_text(json.dumps(manifest))
    PPO.load(d)  # restored: loads again

    # missing file, broken manifest, no checkpoint at all
    model.rename(d / "elsewhere")
    with pytest.raises(CheckpointError, match="missing"):
        PPO.load(d)
    (d / "elsewhere").rename(model)
    (d / "checkpoint.json").write_text('{"format": "casnet-warp-checkpoint", "vers')
    with pytest.raises(CheckpointError, match="not valid JSON"):
        PPO.load(d)
    (d / "checkpoint.json").write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError, match="holds no checkpoint"):
        PPO.load(tmp_path / "nothing")

    # another algorithm's checkpoint
    with pytest.raises(CheckpointError, match="written by 'ppo'"):
        SAC.load(d)
    # an env with other robots
    other = ChainReacher({"chain1": [0.9], "chain3": [0.4, 0.3, 0.25]}, envs_per_robot=2)
    with pytest.raises(CheckpointError, match="trained on robots"):
        PPO.load(d, env=other)
    # a network config that no longer matches the weights
    m3 = json.loads(json.dumps(manifest))
    m3["networks"]["policy"]["kwargs"]["encoder_hidden"] = 8
    (d / "checkpoint.json").write_text(json.dumps(m3))
    with pytest.raises(CheckpointError, match="does not match the policy network"):
        PPO.load(d)


def test_save_is_atomic_and_keeps_one_set_of_files(tmp_path):
    algo = make_sac()
    algo.learn(40)
    algo.save(tmp_path)
    algo.learn(60)
    algo.save(tmp_path)
    files = sorted(p.name for p in tmp_path.iterdir())
    manifest = json.loads((tmp_path / "checkpoint.json").read_text())
    assert files == sorted(["checkpoint.json", *manifest["files"].values()])
    assert set(manifest["files"]) == {"model", "buffer"}
    loaded = SAC.load(tmp_path)  # without an env: for predict only
    obs = ChainReacher(FAM2, envs_per_robot=1).reset(seed=1)
    torch.testing.assert_close(loaded.predict(obs), algo.predict(obs), rtol=0, atol=0)
    with pytest.raises(ValueError, match="without an env"):
        loaded.learn(1000)


# ---------------------------------------------------------------------------------------------
# Zero-shot use, baselines, logger


def test_casnet_policy_acts_on_unseen_bigger_robot():
    algo = make_ppo()
    algo.learn(20)
    big = ChainReacher({"chain5": [0.2] * 5}, envs_per_robot=2)
    a = algo.predict(big.reset(seed=0), num_actions=big.max_actuators)
    assert a.shape == (2, 5) and bool((a.abs() <= 1).all())
    big.step(a)


@pytest.mark.parametrize("arch", ["expert", "hcp_e", "hcp_i"])
def test_baselines_train_with_ppo_and_sac(arch, tmp_path):
    env = ChainReacher(FAM2, envs_per_robot=2, episode_steps=6)
    algo = PPO(env, arch=arch, config=PPOConfig(n_steps=5, n_minibatches=2), seed=0)
    algo.learn(20)
    algo.save(tmp_path / "ppo")
    PPO.load(tmp_path / "ppo", env=ChainReacher(FAM2, envs_per_robot=2, episode_steps=6))
    sac = SAC(
        env,
        arch=arch,
        config=SACConfig(batch_size=8, learning_starts=8, steps_per_iteration=4),
        seed=0,
    )
    sac.learn(24)
    assert sac.n_updates > 0


def test_logger_writes_namespaced_csv_and_tensorboard(tmp_path):
    log = Logger(tmp_path, formats=("csv", "tensorboard"))
    algo = make_ppo()
    algo.logger = log
    algo.learn(40)
    log.record("eval/return", -3.5)
    log.dump(999)
    log.close()
    import csv

    rows = list(csv.DictReader(open(tmp_path / "progress.csv")))
    assert len(rows) == 3
    assert {"step", "train/approx_kl", "train/policy_loss", "time/num_steps"} <= set(rows[0])
    assert rows[-1]["eval/return"] == "-3.5" and rows[0]["eval/return"] == ""
    assert float(rows[1]["time/num_steps"]) == 40
    assert list(tmp_path.glob("events.out.tfevents.*"))
    with pytest.raises(ValueError, match="formats"):
        Logger(tmp_path, formats=("stdout",))


def test_adam_helper_is_torch_adam_to_rounding_and_shares_its_state():
    """``algos.utils.adam`` (fused where torch can) against torch's default Adam: the same
    trajectory to float rounding over 200 steps, and each loads the other's state."""
    import copy

    from casnet_warp.algos.utils import adam
    from casnet_warp.nn.casnet import mlp

    torch.manual_seed(0)
    a = mlp(12, (32, 32), 3, "relu")
    b = copy.deepcopy(a)
    opt_a = torch.optim.Adam(a.parameters(), lr=1e-3, eps=1e-5)
    opt_b = adam(b.parameters(), lr=1e-3, eps=1e-5)
    assert opt_b.defaults.get("fused"), "the CPU build of torch has a fused Adam"
    g = torch.Generator().manual_seed(1)
    for _ in range(200):
        x = torch.randn(64, 12, generator=g)
        for net, opt in ((a, opt_a), (b, opt_b)):
            opt.zero_grad()
            net(x).pow(2).mean().backward()
            opt.step()
    for p, q in zip(a.parameters(), b.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=1e-6)
    opt_c = adam(copy.deepcopy(a).parameters(), lr=1e-3, eps=1e-5)
    opt_c.load_state_dict(opt_a.state_dict())
    opt_a.load_state_dict(opt_b.state_dict())
    assert int(opt_c.state_dict()["state"][0]["step"]) == 200


def make_ddpg_expert(seed=0):
    env = ChainReacher(FAM2, envs_per_robot=2, episode_steps=5, sparse=True)
    cfg = DDPGHERConfig(episode_steps=5, updates_per_world_episode=0.75, batch_size=16,
                        target_update_every=None)
    nets = {"policy": {"hidden": (16, 16)}, "q": {"hidden": (16, 16)}}
    return DDPGHER(env, arch="expert", net_kwargs=nets, config=cfg, seed=seed)


@pytest.mark.parametrize("name", ["sac", "sac_depth2", "ddpg", "ddpg_expert"])
def test_stacked_update_path_equals_one_call_per_network(name):
    """The same seed on the stacked path (twin critics / targets in one pass, DDPG+HER's target
    and online networks in one pass each, Experts as one batched ensemble, the dense GRU) and
    on one call per network: the same run to float32 rounding (the same random draws in the
    same order; only the order of floating-point sums differs)."""
    make = make_ddpg_expert if name == "ddpg_expert" else MAKERS[name][0]
    per_iter = 5 * 4
    a, b = make(0), make(0)
    a.stack_networks = True  # DDPG+HER stacks on a GPU only by default
    use_one_call_per_network(b)
    for x in (a, b):
        x.learn(4 * per_iter)
    assert a.n_updates == b.n_updates > 0
    for n, m in a._modules().items():
        for (k, p), q in zip(m.state_dict().items(), b._modules()[n].state_dict().values(),
                             strict=True):
            torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-5, msg=f"{n}.{k}")
