"""The fast GRU path (casnet_warp.nn.fastrnn) against PyTorch's packed GRU and finite
differences; whole CASNET networks on the fast path against the packed reference path."""

from __future__ import annotations

import pytest
import torch

from casnet_warp.nn import make_policy, make_q, make_value
from casnet_warp.nn.casnet import ObsSpec, packed_reference, run_packed, run_rnn
from casnet_warp.nn.fastrnn import PackedGRU, SeqLayout, layout_for
from kinematics.cascade import CascadeObs


def _mixed_chains(dofs, K=7, F=5, ext=3, seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    B = len(dofs)
    n = torch.tensor(dofs)[:, None]
    real = torch.arange(K)[None, None] < n[..., None]
    link = torch.where(real[..., None], torch.randn(B, 1, K, F, generator=g, dtype=dtype), 0.0)
    return CascadeObs(link, n, torch.zeros(B, 1, 0, dtype=dtype),
                      torch.ones(B, dtype=torch.long),
                      torch.randn(B, ext, generator=g, dtype=dtype), 1)


def _legged(legs, L=6, K=3, F=4, F_limb=2, ext=5, seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    B = len(legs)
    n_links = torch.zeros(B, L, dtype=torch.long)
    for b, ls in enumerate(legs):
        n_links[b, : len(ls)] = torch.tensor(ls)
    real = torch.arange(K)[None, None] < n_links[..., None]
    link = torch.where(real[..., None], torch.randn(B, L, K, F, generator=g, dtype=dtype), 0.0)
    n_limbs = torch.tensor([len(x) for x in legs])
    limb_real = torch.arange(L)[None] < n_limbs[:, None]
    limb = torch.where(limb_real[..., None],
                       torch.randn(B, L, F_limb, generator=g, dtype=dtype), 0.0)
    return CascadeObs(link, n_links, limb, n_limbs,
                      torch.randn(B, ext, generator=g, dtype=dtype), 2)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_gru_equals_packed_gru_outputs_and_gradients(seed):
    g = torch.Generator().manual_seed(seed)
    N, T, F, H = 41, 7, 5, 6
    gru = torch.nn.GRU(F, H, batch_first=True).double()
    x = torch.randn(N, T, F, generator=g, dtype=torch.float64, requires_grad=True)
    lengths = torch.randint(0, T + 1, (N,), generator=g)
    lengths[:3] = torch.tensor([0, T, 1])  # empty rows, full rows, single steps
    w_out = torch.randn(N, T, H, generator=g, dtype=torch.float64)
    w_last = torch.randn(N, H, generator=g, dtype=torch.float64)
    params = [x, *gru.parameters()]
    res = {}
    for name, fn in (("packed", lambda: run_packed(gru, x, lengths)),
                     ("fast", lambda: run_rnn(gru, x, lengths))):
        out, last = fn()
        loss = (out * w_out).sum() + (last * w_last).sum()
        res[name] = (out, last, torch.autograd.grad(loss, params))
    (o1, l1, g1), (o2, l2, g2) = res["packed"], res["fast"]
    torch.testing.assert_close(o2, o1, rtol=0, atol=1e-12)
    torch.testing.assert_close(l2, l1, rtol=0, atol=1e-12)
    for a, b in zip(g1, g2, strict=True):
        torch.testing.assert_close(b, a, rtol=0, atol=1e-10)
    # padding: exact zeros out, exact zero gradient in
    pad = torch.arange(T)[None] >= lengths[:, None]
    assert bool((o2[pad] == 0).all())
    assert bool((g2[0][pad] == 0).all())
    assert bool((l2[lengths == 0] == 0).all())


def test_static_input_equals_broadcast_input():
    """A per-sequence input read at every step (the decoders'): fast path with ``static`` equals
    the packed GRU on the broadcast concatenation, outputs and all gradients, float64."""
    g = torch.Generator().manual_seed(5)
    N, T, U, F, H = 23, 5, 3, 4, 6
    gru = torch.nn.GRU(U + F, H, batch_first=True).double()
    x = torch.randn(N, T, F, generator=g, dtype=torch.float64, requires_grad=True)
    st = torch.randn(N, U, generator=g, dtype=torch.float64, requires_grad=True)
    lengths = torch.randint(0, T + 1, (N,), generator=g)
    w_out = torch.randn(N, T, H, generator=g, dtype=torch.float64)
    params = [x, st, *gru.parameters()]
    full = torch.cat([st[:, None].expand(N, T, U), x], -1)
    o1, l1 = run_packed(gru, full, lengths)
    g1 = torch.autograd.grad((o1 * w_out).sum() + l1.sum(), params)
    o2, l2 = run_rnn(gru, x, lengths, static=st)
    g2 = torch.autograd.grad((o2 * w_out).sum() + l2.sum(), params)
    torch.testing.assert_close(o2, o1, rtol=0, atol=1e-12)
    torch.testing.assert_close(l2, l1, rtol=0, atol=1e-12)
    for a, b in zip(g1, g2, strict=True):
        torch.testing.assert_close(b, a, rtol=0, atol=1e-10)
    with packed_reference():  # the reference path takes the same arguments
        o3, _ = run_rnn(gru, x, lengths, static=st)
    torch.testing.assert_close(o3, o1, rtol=0, atol=0)


def test_fast_gru_backward_matches_finite_differences():
    g = torch.Generator().manual_seed(3)
    N, T, F, H = 6, 4, 3, 4
    gru = torch.nn.GRU(F, H, batch_first=True).double()
    x = torch.randn(N, T, F, generator=g, dtype=torch.float64, requires_grad=True)
    lengths = torch.tensor([4, 1, 0, 3, 2, 4])
    lay = SeqLayout.build(lengths, T)
    w = [p.detach().clone().requires_grad_(True) for p in gru.parameters()]

    def f(x, w_ih, w_hh, b_ih, b_hh):
        return PackedGRU.apply(x, None, w_ih, w_hh, b_ih, b_hh, lay)

    assert torch.autograd.gradcheck(f, (x, *w), eps=1e-6, atol=1e-7)
    # with a per-sequence input in front of x
    gru2 = torch.nn.GRU(2 + F, H, batch_first=True).double()
    w2 = [p.detach().clone().requires_grad_(True) for p in gru2.parameters()]
    st = torch.randn(N, 2, generator=g, dtype=torch.float64, requires_grad=True)

    def f2(x, st, w_ih, w_hh, b_ih, b_hh):
        return PackedGRU.apply(x, st, w_ih, w_hh, b_ih, b_hh, lay)

    assert torch.autograd.gradcheck(f2, (x, st, *w2), eps=1e-6, atol=1e-7)


def test_inference_path_equals_autograd_path():
    g = torch.Generator().manual_seed(4)
    gru = torch.nn.GRU(5, 8, batch_first=True)
    x = torch.randn(30, 6, 5, generator=g)
    lengths = torch.randint(0, 7, (30,), generator=g)
    out, last = run_rnn(gru, x, lengths)
    with torch.inference_mode():
        out_i, last_i = run_rnn(gru, x, lengths)
    torch.testing.assert_close(out_i, out, rtol=0, atol=0)
    torch.testing.assert_close(last_i, last, rtol=0, atol=0)


def test_layout_cache_follows_values_and_in_place_changes():
    a = torch.tensor([3, 1, 2, 0])
    la = layout_for(a, 4)
    assert layout_for(a.clone(), 4) is la  # small batches: by value
    assert layout_for(a, 5) is not la
    assert la.batch_sizes == (3, 2, 1)
    big = torch.randint(0, 5, (9000,))
    lb = layout_for(big, 4)
    assert layout_for(big, 4) is lb  # large batches: by identity
    big[0] = 4 if int(big[0]) != 4 else 3
    lb2 = layout_for(big, 4)
    assert lb2 is not lb and lb2.packed_size == int(big.sum())
    with pytest.raises(ValueError, match="lengths"):
        SeqLayout.build(torch.tensor([5]), 4)


def _net_outputs_and_grads(nets, obs, act):
    policy, value, q = nets
    calls = ((policy, lambda: policy(obs)[0]), (value, lambda: value(obs)),
             (q, lambda: q(obs, act)))
    outs, grads = [], []
    for net, call in calls:
        net.zero_grad(set_to_none=True)
        y = call()
        (y * torch.linspace(-1, 1, y.numel(), dtype=y.dtype).view_as(y)).sum().backward()
        outs.append(y.detach())
        grads.append([p.grad.clone() for p in net.parameters() if p.grad is not None])
    return outs, grads


@pytest.mark.parametrize("depth", [1, 2])
def test_casnet_fast_path_equals_packed_path(depth):
    """Policy, value and Q networks on a batch mixing 1-7 DOF chains (depth 1) or legged robots
    (depth 2): same outputs and parameter gradients on both paths, float64."""
    torch.manual_seed(0)
    if depth == 1:
        obs = _mixed_chains([1, 7, 3, 5, 2, 6, 4, 7, 1, 2])
    else:
        obs = _legged([[2, 2, 2, 2], [3, 3, 3, 3, 3, 3], [2, 3, 2, 3], [3, 2, 2, 3, 2, 2]])
    spec = ObsSpec.from_obs(obs)
    nets = [
        make_policy("casnet", spec, encoder_hidden=8, decoder_hidden=8, mean_gain=1.0).double(),
        make_value("casnet", spec, encoder_hidden=8).double(),
        make_q("casnet", spec, encoder_hidden=8).double(),
    ]
    act = torch.randn(obs.batch_size, spec.max_actuators, dtype=torch.float64)
    fast_out, fast_grads = _net_outputs_and_grads(nets, obs, act)
    with packed_reference():
        ref_out, ref_grads = _net_outputs_and_grads(nets, obs, act)
    for a, b in zip(fast_out, ref_out, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-10)
    for ga, gb in zip(fast_grads, ref_grads, strict=True):
        assert len(ga) == len(gb) > 0
        for a, b in zip(ga, gb, strict=True):
            torch.testing.assert_close(a, b, rtol=0, atol=1e-9)


def test_count_checks_are_cached_only_for_counts_that_passed():
    from casnet_warp.nn.casnet import validate_obs

    good = _legged([[2, 2], [3, 3, 3]], L=3)
    validate_obs(good)
    validate_obs(good)  # cached: same counts
    bad = _legged([[2, 2], [3, 3, 3]], L=3)
    bad.n_links[0, 2] = 1  # a padded limb with a link
    for _ in range(2):  # a refused layout is never remembered as valid
        with pytest.raises(ValueError, match="padded limbs 0 links"):
            validate_obs(bad)
