"""The small shared helpers: ``Robot.map_links`` and ``envs.rollout.first_episode_totals``."""

from __future__ import annotations

from dataclasses import replace

import torch

from casnet_warp.envs.rollout import SuccessTracker, first_episode_totals
from casnet_warp.envs.tasks import make_task
from robots import registry


def test_map_links_counts_links_limb_by_limb_and_keeps_the_rest():
    robot = registry.get("Hexapod-v10")
    seen = []

    def fn(i, lk):
        seen.append((i, lk.name))
        return replace(lk, length=lk.length + i)

    out = robot.map_links(fn)
    names = [lk.name for lk in robot.links]
    assert seen == list(enumerate(names))
    assert [lk.length for lk in out.links] == [lk.length + i for i, lk in enumerate(robot.links)]
    assert [lb.name for lb in out.limbs] == [lb.name for lb in robot.limbs]
    assert [len(lb.links) for lb in out.limbs] == [len(lb.links) for lb in robot.limbs]
    assert out.name == robot.name and out.base == robot.base and out.options == robot.options
    assert robot.map_links(lambda i, lk: lk) == robot


class _Scripted:
    """Three worlds; world w terminates at step w + 1 (world 2 never within 3 steps, it is
    truncated at 3); reward 1 + step; forward speed 2 m/s, dt 0.1 s."""

    num_envs = 3
    dt = torch.full((3,), 0.1)

    def reset(self, seed=None):
        self.t = 0
        return torch.zeros(3)

    def step(self, action):
        self.t += 1
        r = torch.full((3,), 1.0 + self.t)
        term = torch.tensor([self.t == 1, self.t == 2, False])
        trunc = torch.tensor([False, False, self.t == 3])
        info = {"forward_speed": torch.full((3,), 2.0)}
        return torch.zeros(3), r, term, trunc, info


def test_first_episode_totals_stops_counting_where_each_world_ended():
    out = first_episode_totals(_Scripted(), lambda o: torch.zeros(3, 1), steps=5)
    # world 0: step 1 only (2); world 1: steps 1-2 (2 + 3); world 2: steps 1-3 (2 + 3 + 4)
    assert out.returns.tolist() == [2.0, 5.0, 9.0]
    torch.testing.assert_close(out.forward, torch.tensor([0.2, 0.4, 0.6], dtype=torch.float64))
    assert out.ended.tolist() == [True, True, True]
    short = first_episode_totals(_Scripted(), lambda o: torch.zeros(3, 1), steps=1)
    assert short.returns.tolist() == [2.0, 2.0, 2.0]
    assert short.ended.tolist() == [True, False, False]


class _Arm:
    """Two worlds of a goal task along a hand-made trajectory of fingertip-goal distances
    (m), one row per step: world 0 reaches the goal at step 2 and leaves it, world 1 reaches
    it at the last step; is_success and the sparse reward by the manipulator task's rule."""

    num_envs = 2
    dt = None

    def __init__(self, distances):
        self.d = torch.tensor(distances, dtype=torch.float64)
        self.task = make_task("manipulator", max_steps=len(distances))

    def reset(self, seed=None):
        self.t = 0
        return torch.zeros(2)

    def step(self, action):
        d = self.d[self.t]
        self.t += 1
        # fingertips at (d, 0, 0), goals at the origin: the task's own success rule
        tip = torch.stack([d, torch.zeros(2, dtype=d.dtype), torch.zeros(2, dtype=d.dtype)], 1)
        r = self.task.compute_reward(tip, torch.zeros_like(tip))
        done = torch.full((2,), self.t == len(self.d))
        info = {"is_success": r.clone(), "distance": d.clone()}
        return torch.zeros(2), r, torch.zeros(2, dtype=torch.bool), done, info


def test_success_at_any_step_and_at_the_last_step():
    # world 0: 0.30 -> 0.04 (reached) -> 0.20 (left); world 1: 0.30 -> 0.20 -> 0.01
    arm = _Arm([[0.30, 0.30], [0.04, 0.20], [0.20, 0.01]])
    out = first_episode_totals(arm, lambda o: torch.zeros(2, 1))
    assert out.successes.tolist() == [1.0, 1.0]  # the authors' rule: any step
    assert out.final_successes.tolist() == [0.0, 1.0]  # the last step only
    torch.testing.assert_close(out.final_distances,
                               torch.tensor([0.20, 0.01], dtype=torch.float64))
    assert out.returns.tolist() == [1.0, 1.0]
    # an episode cut after 2 steps ends at its second step for both rules
    cut = first_episode_totals(_Arm([[0.30, 0.30], [0.04, 0.20], [0.20, 0.01]]),
                               lambda o: torch.zeros(2, 1), steps=2)
    assert cut.successes.tolist() == [1.0, 0.0] and cut.final_successes.tolist() == [1.0, 0.0]
    # the tracker alone: a world that ended at step 1 stops counting
    tr = SuccessTracker(2)
    tr.update({"is_success": torch.tensor([0.0, 0.0])}, torch.tensor([True, True]),
              torch.tensor([True, False]))
    tr.update({"is_success": torch.tensor([1.0, 1.0])}, torch.tensor([False, True]),
              torch.tensor([False, True]))
    assert tr.any_step.tolist() == [0.0, 1.0] and tr.last_step.tolist() == [0.0, 1.0]
    # a task without goals reports no success
    assert first_episode_totals(_Scripted(), lambda o: torch.zeros(3, 1), 3).successes is None
