"""The fast GRU paths (casnet_warp.nn.fastrnn: the ensemble GRU and the packed GRU)
against PyTorch's packed GRU and finite differences; whole CASNET networks, alone and as
ensembles, on the fast paths against the packed reference path."""

from __future__ import annotations

import pytest
import torch

from casnet_warp.nn import make_policy, make_q, make_value
from casnet_warp.nn.casnet import (
    ObsSpec,
    policy_forward,
    q_forward,
    rnn_path,
    run_packed,
    run_rnn,
    set_rnn_path,
)
from casnet_warp.nn.fastrnn import (
    EnsembleGRU,
    PackedGRU,
    SeqLayout,
    layout_for,
    run_ensemble_gru,
)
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


def _run(gru, x, lengths, path, static=None):
    """One GRU through ``run_rnn`` (an ensemble of one)."""
    out, last = run_rnn([gru], x[None], lengths, path, None if static is None else static[None])
    return out[0], last[0]


@pytest.mark.parametrize("path", ["ensemble", "packed"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_gru_equals_packed_gru_outputs_and_gradients(seed, path):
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
                     ("fast", lambda: _run(gru, x, lengths, path))):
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


@pytest.mark.parametrize("path", ["ensemble", "packed"])
def test_static_input_equals_broadcast_input(path):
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
    o2, l2 = _run(gru, x, lengths, path, static=st)
    g2 = torch.autograd.grad((o2 * w_out).sum() + l2.sum(), params)
    torch.testing.assert_close(o2, o1, rtol=0, atol=1e-12)
    torch.testing.assert_close(l2, l1, rtol=0, atol=1e-12)
    for a, b in zip(g1, g2, strict=True):
        torch.testing.assert_close(b, a, rtol=0, atol=1e-10)
    o3, _ = _run(gru, x, lengths, "reference", static=st)  # the same arguments
    torch.testing.assert_close(o3, o1, rtol=0, atol=0)


@pytest.mark.parametrize("shared", [True, False])
def test_ensemble_gru_equals_each_member_on_packed_gru(shared):
    """Three GRUs in one ensemble pass, on one input they all read or one input each, with a
    per-sequence input: outputs, final states and every gradient equal each member's own
    packed ``torch.nn.GRU`` (float64, 1e-6 and tighter); padding: zero out, zero gradient in,
    and a NaN there changes nothing."""
    g = torch.Generator().manual_seed(7)
    torch.manual_seed(7)
    N, T, F, H, U, E = 23, 5, 4, 6, 3, 3
    grus = [torch.nn.GRU(U + F, H, batch_first=True).double() for _ in range(E)]
    Ex = 1 if shared else E
    x = torch.randn(Ex, N, T, F, generator=g, dtype=torch.float64, requires_grad=True)
    st = torch.randn(Ex, N, U, generator=g, dtype=torch.float64, requires_grad=True)
    lengths = torch.randint(0, T + 1, (N,), generator=g)
    lengths[:3] = torch.tensor([0, T, 1])
    wo = torch.randn(E, N, T, H, generator=g, dtype=torch.float64)
    wl = torch.randn(E, N, H, generator=g, dtype=torch.float64)
    params = [x, st] + [p for gru in grus for p in gru.parameters()]
    out, last = run_rnn(grus, x, lengths, "ensemble", static=st)
    g1 = torch.autograd.grad((out * wo).sum() + (last * wl).sum(), params)
    ref_loss, ref_out, ref_last = 0.0, [], []
    for e, gru in enumerate(grus):
        xe, se = x[0 if shared else e], st[0 if shared else e]
        o, la = run_packed(gru, torch.cat([se[:, None].expand(N, T, U), xe], -1), lengths)
        ref_out.append(o)
        ref_last.append(la)
        ref_loss = ref_loss + (o * wo[e]).sum() + (la * wl[e]).sum()
    g2 = torch.autograd.grad(ref_loss, params)
    torch.testing.assert_close(out, torch.stack(ref_out), rtol=0, atol=1e-12)
    torch.testing.assert_close(last, torch.stack(ref_last), rtol=0, atol=1e-12)
    for a, b in zip(g1, g2, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-10)
    pad = torch.arange(T)[None] >= lengths[:, None]
    assert bool((out[:, pad] == 0).all()) and bool((g1[0][:, pad] == 0).all())
    dirty = x.detach().clone()
    dirty[:, pad] = float("nan")
    out_d, last_d = run_rnn(grus, dirty.requires_grad_(True), lengths, "ensemble", static=st)
    torch.testing.assert_close(out_d, out, rtol=0, atol=0)
    gd = torch.autograd.grad((out_d * wo).sum() + (last_d * wl).sum(), [dirty] + params[1:])
    assert bool((gd[0][:, pad] == 0).all())
    for a, b in zip(gd[1:], g1[1:], strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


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


def test_ensemble_gru_backward_matches_finite_differences():
    """The ensemble GRU's analytic backward against finite differences: two members, a shared
    packed input and per-member static inputs."""
    g = torch.Generator().manual_seed(3)
    T, F, H, U, E = 4, 3, 4, 2, 2
    lengths = torch.tensor([4, 1, 0, 3, 2])
    lay = SeqLayout.build(lengths, T)
    P = lay.packed_size
    x = torch.randn(1, P, F, generator=g, dtype=torch.float64, requires_grad=True)
    st = torch.randn(E, 5, U, generator=g, dtype=torch.float64, requires_grad=True)
    w = [torch.randn(E, 3 * H, U + F, generator=g, dtype=torch.float64),
         torch.randn(E, 3 * H, H, generator=g, dtype=torch.float64),
         torch.randn(E, 3 * H, generator=g, dtype=torch.float64),
         torch.randn(E, 3 * H, generator=g, dtype=torch.float64)]
    w = [(0.5 * t).requires_grad_(True) for t in w]

    def f(x, st, w_ih, w_hh, b_ih, b_hh):
        return EnsembleGRU.apply(x, st, w_ih, w_hh, b_ih, b_hh, lay)

    assert torch.autograd.gradcheck(f, (x, st, *w), eps=1e-6, atol=1e-7)
    out, last = run_ensemble_gru(tuple(t.detach() for t in w), torch.randn(1, 5, T, F).double(),
                                 lay, torch.randn(E, 5, U).double())
    assert out.shape == (E, 5, T, H) and last.shape == (E, 5, H)


@pytest.mark.parametrize("path", ["ensemble", "packed"])
def test_inference_path_equals_autograd_path(path):
    g = torch.Generator().manual_seed(4)
    gru = torch.nn.GRU(5, 8, batch_first=True)
    x = torch.randn(30, 6, 5, generator=g)
    lengths = torch.randint(0, 7, (30,), generator=g)
    out, last = _run(gru, x, lengths, path)
    with torch.inference_mode():
        out_i, last_i = _run(gru, x, lengths, path)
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


@pytest.mark.parametrize("path", ["ensemble", "packed"])
@pytest.mark.parametrize("depth", [1, 2])
def test_casnet_fast_path_equals_packed_path(depth, path):
    """Policy, value and Q networks on a batch mixing 1-7 DOF chains (depth 1) or legged robots
    (depth 2): same outputs and parameter gradients on a fast path and the reference, float64."""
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
    for net in nets:
        set_rnn_path(net, path)
    fast_out, fast_grads = _net_outputs_and_grads(nets, obs, act)
    with rnn_path(nets, "reference"):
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


@pytest.mark.parametrize("depth", [1, 2])
def test_casnet_ensemble_pass_equals_separate_reference_calls(depth):
    """Twin Q critics in one pass (``q_forward``) and two policies in one pass
    (``policy_forward``), each member on its own observation or one shared: values and the
    gradients of every member's parameters, of the actions and of the observations equal
    separate calls on the reference path, float64."""
    torch.manual_seed(1)
    if depth == 1:
        obs = _mixed_chains([1, 7, 3, 5, 2, 6])
    else:
        obs = _legged([[2, 2, 2, 2], [3, 3, 3, 3, 3, 3], [2, 3, 2, 3]])
    obs2 = _legged([[2, 2, 2, 2], [3, 3, 3, 3, 3, 3], [2, 3, 2, 3]], seed=5) if depth == 2 \
        else _mixed_chains([1, 7, 3, 5, 2, 6], seed=5)
    spec = ObsSpec.from_obs(obs)
    qs = [make_q("casnet", spec, encoder_hidden=8).double() for _ in range(2)]
    pis = [make_policy("casnet", spec, encoder_hidden=8, decoder_hidden=8,
                       mean_gain=1.0).double() for _ in range(2)]
    A = spec.max_actuators
    act = torch.randn(2, obs.batch_size, A, dtype=torch.float64, requires_grad=True)
    w = torch.linspace(-1, 1, obs.batch_size, dtype=torch.float64)
    for shared in (True, False):
        members = obs if shared else [obs, obs2]
        each = [obs, obs] if shared else [obs, obs2]
        a_in = act[:1] if shared else act
        params = [act] + [p for q in qs for p in q.parameters()]
        y = q_forward(qs, members, a_in)
        g1 = torch.autograd.grad((y * w).sum(), params)
        with rnn_path(qs, "reference"):
            ys = [q(o, a_in[0 if shared else e])
                  for e, (q, o) in enumerate(zip(qs, each, strict=True))]
        g2 = torch.autograd.grad(sum((v * w).sum() for v in ys), params, allow_unused=True)
        torch.testing.assert_close(y, torch.stack(ys), rtol=0, atol=1e-10)
        for a, b in zip(g1, g2, strict=True):
            torch.testing.assert_close(a, torch.zeros_like(a) if b is None else b,
                                       rtol=0, atol=1e-9)
        pparams = [p for pi in pis for p in pi.parameters()]
        mean, log_std, _ = policy_forward(pis, members, A)
        g1 = torch.autograd.grad((mean * w[:, None]).sum() + log_std.sum(), pparams)
        with rnn_path(pis, "reference"):
            refs = [pi(o) for pi, o in zip(pis, each, strict=True)]
        g2 = torch.autograd.grad(sum((m * w[:, None]).sum() + s.sum() for m, s in refs), pparams)
        torch.testing.assert_close(mean, torch.stack([m for m, _ in refs]), rtol=0, atol=1e-10)
        for a, b in zip(g1, g2, strict=True):
            torch.testing.assert_close(a, b, rtol=0, atol=1e-9)
