"""The small shared helpers: ``Robot.map_links`` and ``envs.rollout.first_episode_totals``."""

from __future__ import annotations

from dataclasses import replace

import torch

from casnet_warp.envs.rollout import first_episode_totals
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
