"""The legged Warp simulator's chunked, threaded and graph-captured stepping against the plain
one-launch step (the reference: same kernel, one launch over all worlds, no graph)."""

from __future__ import annotations

import numpy as np
import torch

from casnet_warp.sim.warp_legged import LeggedWarpSimulator
from robots import registry

NAMES = ["Quadruped-v10", "Hexapod-v10", "Hexapod-v53"]


def _make(**kw) -> LeggedWarpSimulator:
    # float64, six legs: the kernels tests/test_sim_warp_legged.py compiles
    return LeggedWarpSimulator([registry.get(n) for n in NAMES], 5, dtype="float64",
                               nleg_max=6, **kw)


def _state(sim):
    return [t.clone() for t in (sim.qpos, sim.qvel, sim.site_xpos, sim.ctrl)]


def test_threaded_and_captured_steps_equal_one_plain_launch_bit_for_bit():
    ref = _make(nthread=1, capture=False)
    sims = [_make(nthread=1), _make(nthread=2), _make(nthread=2, capture=False),
            _make(nthread=3)]
    assert [len(s._chunks) for s in sims] == [1, 8, 8, 12]
    g = torch.Generator().manual_seed(0)
    q0 = ref.initial_qpos()
    q0[:, 7:] += 0.3 * (torch.rand(q0[:, 7:].shape, generator=g, dtype=torch.float64) - 0.5)
    v0 = 0.2 * torch.randn(ref.nworld, ref.nv_max, generator=g, dtype=torch.float64)
    for s in [ref, *sims]:
        s.reset(qpos=q0, qvel=v0)
    for t in range(25):
        u = torch.rand(ref.nworld, ref.nu_max, generator=g, dtype=torch.float64) * 2.6 - 1.3
        ref.step(u)
        want = _state(ref)
        for s in sims:
            s.step(u)
            for a, b in zip(want, _state(s), strict=True):
                assert torch.equal(a, b), (t, s.nthread)
    # the robots moved (a comparison of frozen states would prove nothing)
    assert float((ref.qpos[:, 7:] - q0[:, 7:]).abs().max()) > 0.1
    for s in sims:
        s.close()


def test_threaded_step_freezes_only_the_bad_world():
    ref = _make(nthread=1, capture=False)
    two = _make(nthread=2)
    v = torch.zeros(ref.nworld, ref.nv_max, dtype=torch.float64)
    v[7, 6] = 1e6  # beyond max_qvel: world 7 goes bad at the first step
    u = torch.zeros(ref.nworld, ref.nu_max, dtype=torch.float64)
    for s in (ref, two):
        s.reset(qvel=v)
        s.step(u)
        s.step(u)
    assert [w for w, _ in two.bad_worlds()] == [w for w, _ in ref.bad_worlds()] == [7]
    for a, b in zip(_state(ref), _state(two), strict=True):
        assert torch.equal(a, b)
    two.close()
    assert two.nthread == 1 and np.isfinite(two.qpos.numpy()).all()
