"""A GRU over variable-length sequences with a hand-written backward, for CPU training.

CASNET runs its encoders and decoders over every robot's links (and limbs) in every minibatch.
PyTorch's CPU GRU differentiates its cell op by op, so its backward costs about four times its
forward; ``pack_padded_sequence`` sorts the lengths again on every call. This module keeps
what ``run_packed`` guarantees and drops those costs:

- :class:`SeqLayout` sorts a batch's lengths once (descending, like a packed sequence) and holds
  the index maps that gather the valid steps (time-major, ``batch_sizes`` decreasing) and
  scatter the outputs back. One layout serves every network that reads the same robots in a
  minibatch (the policy's encoder and decoder, the value network) and the rollout steps of a
  fixed set of robots (:func:`layout_for` caches it by the lengths' values).
- :class:`PackedGRU` (an ``autograd.Function``) runs the recurrence on the gathered valid steps
  only, so padding never enters a cell and padded inputs get exactly zero gradient; its
  backward is the GRU's analytic adjoint, step by step in reverse, with the weight gradients
  taken in one matrix product over all steps.

The equations are PyTorch's (gate order r, z, n):

    r = sigmoid(W_ir x + b_ir + W_hr h + b_hr)
    z = sigmoid(W_iz x + b_iz + W_hz h + b_hz)
    n = tanh(W_in x + b_in + r * (W_hn h + b_hn))
    h' = (1 - z) * n + z * h

``tests/test_fastrnn.py`` checks outputs and gradients against ``torch.nn.GRU`` on packed
sequences in float64 and the analytic backward against finite differences.
"""

from __future__ import annotations

import weakref
from collections import OrderedDict
from dataclasses import dataclass

import torch
import torch.nn as nn


@dataclass(frozen=True)
class SeqLayout:
    """Index maps of ``N`` sequences of padded length ``T`` with the given valid lengths.

    Attributes:
        N, T: batch and padded length.
        lengths: (N,) long, valid length of each row (0: the row is skipped).
        batch_sizes: valid rows at each step, non-increasing (a Python list, len = max length).
        offsets: start of each step's rows in the packed (time-major) layout.
        gather: (P,) long, flat index ``row * T + t`` of each packed step, rows sorted by length
            descending within each step (P = total valid steps).
        order: (N_valid,) long, the rows with length > 0, longest first.
        last: (N_valid,) long, packed position of each sorted row's last step.
        prev: (P - batch_sizes[0],) long, packed position of each step's previous hidden state
            (steps t >= 1).
        rows: (P,) long, the row (sequence) of each packed step (``gather // T``).
    """

    N: int
    T: int
    lengths: torch.Tensor
    batch_sizes: tuple[int, ...]
    offsets: tuple[int, ...]
    gather: torch.Tensor
    order: torch.Tensor
    last: torch.Tensor
    prev: torch.Tensor
    rows: torch.Tensor

    @property
    def n_valid(self) -> int:
        return self.batch_sizes[0] if self.batch_sizes else 0

    @property
    def packed_size(self) -> int:
        return int(self.gather.numel())

    @staticmethod
    def build(lengths: torch.Tensor, T: int) -> SeqLayout:
        """Layout of rows with ``lengths`` (N,) (each in [0, T]) padded to ``T`` steps."""
        lengths = lengths.reshape(-1).to(torch.int64)
        device = lengths.device
        N = int(lengths.numel())
        lc = lengths.cpu()
        if N and (int(lc.min()) < 0 or int(lc.max()) > T):
            raise ValueError(f"sequence lengths must lie in [0, {T}], got {lc.tolist()}")
        # stable sort: equal lengths keep their order (deterministic layouts)
        srt, order = torch.sort(lc, descending=True, stable=True)
        n_valid = int((srt > 0).sum())
        order, srt = order[:n_valid], srt[:n_valid]
        tmax = int(srt[0]) if n_valid else 0
        steps = torch.arange(tmax)
        # batch_sizes[t] = number of rows longer than t
        bs = (srt[None, :] > steps[:, None]).sum(1) if tmax else torch.zeros(0, dtype=torch.long)
        batch_sizes = tuple(int(b) for b in bs)
        offs = [0]
        for b in batch_sizes[:-1]:
            offs.append(offs[-1] + b)
        offsets = tuple(offs) if batch_sizes else ()
        if tmax:
            gather = torch.cat([order[:b] * T + t for t, b in enumerate(batch_sizes)])
            # sorted row i's last step sits at offsets[len_i - 1] + i
            off_t = torch.tensor(offsets, dtype=torch.long)
            last = off_t[srt - 1] + torch.arange(n_valid)
            prev = torch.cat(
                [offsets[t - 1] + torch.arange(b) for t, b in enumerate(batch_sizes) if t > 0]
            ) if tmax > 1 else torch.zeros(0, dtype=torch.long)
        else:
            gather = last = prev = torch.zeros(0, dtype=torch.long)
        return SeqLayout(
            N=N,
            T=T,
            lengths=lengths,
            batch_sizes=batch_sizes,
            offsets=offsets,
            gather=gather.to(device),
            order=order.to(device),
            last=last.to(device),
            prev=prev.to(device),
            rows=(gather // max(T, 1)).to(device),
        )


_CACHE: OrderedDict[tuple, SeqLayout] = OrderedDict()
_CACHE_SIZE = 16
#: Layouts of at most this many rows are cached by the lengths' values (rollouts and
#: evaluation step the same robots over and over). Larger batches (minibatches of random
#: samples) are cached by the identity of their lengths tensor only, which the policy and the
#: value network of one minibatch share.
_CACHE_MAX_ROWS = 8192
_BY_ID: OrderedDict[tuple, tuple[weakref.ref, SeqLayout]] = OrderedDict()
_BY_ID_SIZE = 8


def layout_for(lengths: torch.Tensor, T: int) -> SeqLayout:
    """The :class:`SeqLayout` of ``lengths`` (N,) padded to ``T`` (cached, see above)."""
    N = int(lengths.numel())
    if N > _CACHE_MAX_ROWS:
        key = (id(lengths), lengths._version, T)
        hit = _BY_ID.get(key)
        if hit is not None and hit[0]() is lengths:
            return hit[1]
        lay = SeqLayout.build(lengths, T)
        _BY_ID[key] = (weakref.ref(lengths), lay)
        if len(_BY_ID) > _BY_ID_SIZE:
            _BY_ID.popitem(last=False)
        return lay
    lc = lengths.reshape(-1).to("cpu", torch.int64)
    key = (T, str(lengths.device), lc.numpy().tobytes())
    hit = _CACHE.get(key)
    if hit is not None:
        _CACHE.move_to_end(key)
        return hit
    lay = SeqLayout.build(lengths, T)
    _CACHE[key] = lay
    if len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return lay


def _input_projection(xp, static, w_ih, b_ih, lay: SeqLayout):
    """Every step's input projection at once (P, 3H): ``W_ih [static_row; x_step] + b_ih``.

    A per-sequence ``static`` input (N, U) (the decoders' input from the level above, the same
    at every step of a sequence) is projected once per sequence, not once per step."""
    U = 0 if static is None else static.shape[1]
    gi = torch.addmm(b_ih, xp, w_ih[:, U:].t())
    if U:
        gi += (static @ w_ih[:, :U].t()).index_select(0, lay.rows)
    return gi


def _gru_forward(gi, w_hh, b_hh, lay: SeqLayout, keep: bool):
    """Recurrence over the packed input projections ``gi`` (P, 3H). Returns packed outputs
    (P, H) and, with ``keep``, what the backward needs: rz (P, 2H) (the r and z gates), n (P, H),
    gh (P, 3H) (the hidden projections, of which the backward reads the n part)."""
    H = w_hh.shape[1]
    P = gi.shape[0]
    out = gi.new_empty(P, H)
    if keep:
        rz_all = gi.new_empty(P, 2 * H)
        n_all = gi.new_empty(P, H)
        gh_all = gi.new_empty(P, 3 * H)
    else:
        b0 = lay.batch_sizes[0]
        rz_buf = gi.new_empty(b0, 2 * H)
        n_buf = gi.new_empty(b0, H)
        gh_buf = gi.new_empty(b0, 3 * H)
    tmp = gi.new_empty(lay.batch_sizes[0], H)
    h = None
    for t, b in enumerate(lay.batch_sizes):
        s = lay.offsets[t]
        g = gi[s : s + b]
        if keep:
            rz, n, gh = rz_all[s : s + b], n_all[s : s + b], gh_all[s : s + b]
        else:
            rz, n, gh = rz_buf[:b], n_buf[:b], gh_buf[:b]
        if h is None:  # h0 = 0: the hidden projection is its bias
            gh.copy_(b_hh.expand(b, 3 * H))
        else:
            torch.addmm(b_hh, h[:b], w_hh.t(), out=gh)
        torch.add(g[:, : 2 * H], gh[:, : 2 * H], out=rz)
        rz.sigmoid_()
        torch.addcmul(g[:, 2 * H :], rz[:, :H], gh[:, 2 * H :], out=n)
        n.tanh_()
        h_new = out[s : s + b]
        z = rz[:, H:]
        if h is None:  # h' = n - z n
            torch.mul(z, n, out=h_new)
            torch.sub(n, h_new, out=h_new)
        else:  # h' = n + z (h - n)
            d = torch.sub(h[:b], n, out=tmp[:b])
            torch.addcmul(n, z, d, out=h_new)
        h = h_new
    if keep:
        return out, rz_all, n_all, gh_all
    return out, None, None, None


class PackedGRU(torch.autograd.Function):
    """Single-layer unidirectional GRU on the valid steps of padded sequences.

    ``apply(x, static, w_ih, w_hh, b_ih, b_hh, layout)`` with x (N, T, F) and ``static``
    (N, U) or None (a per-sequence input, read at every step before x: the step input is
    ``[static, x_t]``) returns ``(out (N, T, H), last (N, H))``: per-step hidden states (exact
    zeros at padding and at rows of length 0) and each row's final hidden state (zero for
    length 0)."""

    @staticmethod
    def forward(ctx, x, static, w_ih, w_hh, b_ih, b_hh, lay: SeqLayout):
        N, T, F = x.shape
        H = w_hh.shape[1]
        xp = x.reshape(N * T, F).index_select(0, lay.gather)
        gi = _input_projection(xp, static, w_ih, b_ih, lay)
        outp, rz, n, gh = _gru_forward(gi, w_hh, b_hh, lay, keep=True)
        out = x.new_zeros(N * T, H).index_copy_(0, lay.gather, outp).view(N, T, H)
        last = x.new_zeros(N, H).index_copy_(0, lay.order, outp.index_select(0, lay.last))
        ctx.save_for_backward(xp, static, w_ih, w_hh, outp, rz, n, gh)
        ctx.lay = lay
        ctx.shape = (N, T, F)
        return out, last

    @staticmethod
    def backward(ctx, g_out, g_last):
        xp, static, w_ih, w_hh, outp, rz, n, gh = ctx.saved_tensors
        U = 0 if static is None else static.shape[1]
        lay: SeqLayout = ctx.lay
        N, T, F = ctx.shape
        H = w_hh.shape[1]
        P = xp.shape[0]
        b0 = lay.batch_sizes[0]
        # gradient reaching each packed output, from the per-step outputs and the final states
        if g_out is not None:
            dout = g_out.reshape(N * T, H).index_select(0, lay.gather)
        else:
            dout = xp.new_zeros(P, H)
        if g_last is not None:
            dout.index_add_(0, lay.last, g_last.index_select(0, lay.order))
        # factors that do not depend on the incoming gradient, for all steps at once:
        # h' = (1 - z) n + z h, n = tanh(a_n + r gh_n), r/z = sigmoid(a_r/a_z)
        r, z = rz[:, :H], rz[:, H:]
        hprev = torch.zeros_like(outp)
        if P > b0:
            hprev[b0:] = outp.index_select(0, lay.prev)
        f_n = (1.0 - z) * (1.0 - n * n)  # dL/da_n = dh * f_n
        f_z = (hprev - n) * z * (1.0 - z)  # dL/da_z = dh * f_z
        f_r = gh[:, 2 * H :] * r * (1.0 - r)  # dL/da_r = dL/da_n * f_r
        dgi = xp.new_empty(P, 3 * H)  # gradient on the input projections (a_r, a_z, a_n)
        dghn = xp.new_empty(P, H)  # gradient on gh_n (those on gh_r, gh_z equal a_r's, a_z's)
        w_rz, w_n = w_hh[: 2 * H], w_hh[2 * H :]
        carry = None
        for t in range(len(lay.batch_sizes) - 1, -1, -1):
            b = lay.batch_sizes[t]
            s = lay.offsets[t]
            dh = dout[s : s + b]
            if carry is not None:
                dh[: carry.shape[0]] += carry
            dgi_t = dgi[s : s + b]
            dan = torch.mul(dh, f_n[s : s + b], out=dgi_t[:, 2 * H :])
            torch.mul(dan, f_r[s : s + b], out=dgi_t[:, :H])
            torch.mul(dh, f_z[s : s + b], out=dgi_t[:, H : 2 * H])
            dghn_t = torch.mul(dan, r[s : s + b], out=dghn[s : s + b])
            if t > 0:  # dL/dh_{t-1}
                carry = torch.addmm(dh * z[s : s + b], dgi_t[:, : 2 * H], w_rz)
                carry.addmm_(dghn_t, w_n)
        need_x, need_s, need_wih, need_whh, need_bih, need_bhh = ctx.needs_input_grad[:6]
        dx = dstatic = dwih = dwhh = dbih = dbhh = None
        if need_x:
            dxp = dgi @ w_ih[:, U:]
            dx = xp.new_zeros(N * T, F).index_copy_(0, lay.gather, dxp).view(N, T, F)
        if U and (need_s or need_wih):
            dsu = xp.new_zeros(N, 3 * H).index_add_(0, lay.rows, dgi)  # per-sequence sums
            if need_s:
                dstatic = dsu @ w_ih[:, :U]
        if need_wih:
            dwih = dgi.t() @ xp
            if U:
                dwih = torch.cat([dsu.t() @ static, dwih], 1)
        if need_bih or need_bhh:
            sums = dgi.sum(0)
        if need_bih:
            dbih = sums
        if need_bhh:
            dbhh = torch.cat([sums[: 2 * H], dghn.sum(0)])
        if need_whh:
            # h0 = 0: only steps t >= 1 contribute
            dwhh = torch.zeros_like(w_hh)
            if P > b0:
                hp = hprev[b0:]
                dwhh[: 2 * H] = dgi[b0:, : 2 * H].t() @ hp
                dwhh[2 * H :] = dghn[b0:].t() @ hp
        return dx, dstatic, dwih, dwhh, dbih, dbhh, None


def gru_supported(rnn: nn.RNNBase) -> bool:
    """Whether :func:`run_gru` can run ``rnn`` (a batch-first, single-layer, unidirectional GRU
    with biases)."""
    return (
        isinstance(rnn, nn.GRU)
        and rnn.num_layers == 1
        and not rnn.bidirectional
        and rnn.bias
        and rnn.batch_first
        and getattr(rnn, "proj_size", 0) == 0
    )


def run_gru(
    rnn: nn.GRU, x: torch.Tensor, lay: SeqLayout, static: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """``rnn`` over padded ``x`` (N, T, F) with layout ``lay``: (out (N, T, H), last (N, H)),
    as :func:`casnet_warp.nn.casnet.run_packed` returns them. With ``static`` (N, U), every
    step's input is ``[static[i], x[i, t]]`` (``rnn`` takes U + F inputs)."""
    N, T, _ = x.shape
    if static is not None and static.shape[0] != N:
        raise ValueError(f"static input has {static.shape[0]} rows, x has {N}")
    if lay.N != N or lay.T != T:
        raise ValueError(f"layout is for ({lay.N}, {lay.T}) sequences, input is ({N}, {T})")
    H = rnn.hidden_size
    if lay.n_valid == 0:
        return x.new_zeros(N, T, H), x.new_zeros(N, H)
    w = (rnn.weight_ih_l0, rnn.weight_hh_l0, rnn.bias_ih_l0, rnn.bias_hh_l0)
    grads = x.requires_grad or (static is not None and static.requires_grad)
    if torch.is_grad_enabled() and (grads or any(p.requires_grad for p in w)):
        return PackedGRU.apply(x, static, *w, lay)
    # inference: no autograd bookkeeping, nothing kept for a backward
    F = x.shape[-1]
    xp = x.reshape(N * T, F).index_select(0, lay.gather)
    gi = _input_projection(xp, static, w[0], w[2], lay)
    outp, *_ = _gru_forward(gi, w[1], w[3], lay, keep=False)
    out = x.new_zeros(N * T, H).index_copy_(0, lay.gather, outp).view(N, T, H)
    last = x.new_zeros(N, H).index_copy_(0, lay.order, outp.index_select(0, lay.last))
    return out, last


# ----------------------------------------------------------------------------------------------
# The packed GRU over an ensemble of networks


def _ens_forward(xp, static, w_ih, w_hh, b_ih, b_hh, lay: SeqLayout, keep: bool):
    """The recurrence of :class:`EnsembleGRU` on packed steps. ``xp`` (Ex, P, F), ``static``
    (Ex, N, U) or None, weights (E, ...). Returns packed outputs (E, P, H) and, with ``keep``,
    ``rz`` (E, P, 2H), ``n`` (E, P, H), ``ghn`` (E, P, H) (the n part of the hidden
    projection)."""
    E, G, _ = w_ih.shape
    H = G // 3
    P = xp.shape[1]
    U = 0 if static is None else static.shape[-1]
    gi = torch.matmul(xp, w_ih[:, :, U:].transpose(1, 2))
    if gi.shape[0] != E:
        gi = gi.expand(E, P, G).contiguous()
    if U:
        gs = torch.baddbmm(b_ih[:, None], static.expand(E, *static.shape[1:]),
                           w_ih[:, :, :U].transpose(1, 2))
        gi += gs.index_select(1, lay.rows)
    else:
        gi += b_ih[:, None]
    out = xp.new_empty(E, P, H)
    b0 = lay.batch_sizes[0]
    if keep:
        rz_all = xp.new_empty(E, P, 2 * H)
        n_all = xp.new_empty(E, P, H)
        ghn_all = xp.new_empty(E, P, H)
    else:
        rz_buf, n_buf = xp.new_empty(E, b0, 2 * H), xp.new_empty(E, b0, H)
    gh = xp.new_empty(E, b0, G)
    tmp = xp.new_empty(E, b0, H)
    w_hT = w_hh.transpose(1, 2)
    b_h = b_hh[:, None]
    h = None
    for t, b in enumerate(lay.batch_sizes):
        s = lay.offsets[t]
        g = gi[:, s : s + b]
        rz = rz_all[:, s : s + b] if keep else rz_buf[:, :b]
        n = n_all[:, s : s + b] if keep else n_buf[:, :b]
        if h is None:  # h0 = 0: the hidden projection is its bias
            ghv = b_h.expand(E, b, G)
        else:
            ghv = torch.baddbmm(b_h, h[:, :b], w_hT, out=gh[:, :b])
        torch.add(g[..., : 2 * H], ghv[..., : 2 * H], out=rz)
        rz.sigmoid_()
        if keep:
            ghn_all[:, s : s + b] = ghv[..., 2 * H :]
        torch.addcmul(g[..., 2 * H :], rz[..., :H], ghv[..., 2 * H :], out=n)
        n.tanh_()
        h_new = out[:, s : s + b]
        z = rz[..., H:]
        if h is None:  # h' = n - z n
            torch.mul(z, n, out=h_new)
            torch.sub(n, h_new, out=h_new)
        else:  # h' = n + z (h - n)
            d = torch.sub(h[:, :b], n, out=tmp[:, :b])
            torch.addcmul(n, z, d, out=h_new)
        h = h_new
    if keep:
        return out, rz_all, n_all, ghn_all
    return out, None, None, None


class EnsembleGRU(torch.autograd.Function):
    """``E`` single-layer unidirectional GRUs of one shape at once on the valid steps of
    padded sequences (:class:`PackedGRU` with a leading member dimension: every product is one
    batched product over the members).

    ``apply(xp, static, w_ih, w_hh, b_ih, b_hh, layout)``: ``xp`` (Ex, P, F) the packed valid
    steps (``layout.gather``; Ex = E, or 1 for an input every member reads), ``static``
    (Ex, N, U) or None (a per-sequence input read at every step before x), weights
    (E, 3H, U + F), (E, 3H, H), (E, 3H), (E, 3H). Returns the packed outputs (E, P, H). The
    backward is the GRU's analytic adjoint (the module docstring's equations), step by step in
    reverse, the weight gradients in one batched product over all steps."""

    @staticmethod
    def forward(ctx, xp, static, w_ih, w_hh, b_ih, b_hh, lay: SeqLayout):
        outp, rz, n, ghn = _ens_forward(xp, static, w_ih, w_hh, b_ih, b_hh, lay, keep=True)
        ctx.save_for_backward(xp, static, w_ih, w_hh, outp, rz, n, ghn)
        ctx.lay = lay
        return outp

    @staticmethod
    def backward(ctx, g_outp):
        xp, static, w_ih, w_hh, outp, rz, n, ghn = ctx.saved_tensors
        lay: SeqLayout = ctx.lay
        E, G, _ = w_ih.shape
        H = G // 3
        Ex, P, F = xp.shape
        U = 0 if static is None else static.shape[-1]
        b0 = lay.batch_sizes[0]
        dout = g_outp.clone()
        r, z = rz[..., :H], rz[..., H:]
        hprev = torch.zeros_like(outp)
        if P > b0:
            hprev[:, b0:] = outp.index_select(1, lay.prev)
        f_n = (1.0 - z) * (1.0 - n * n)  # dL/da_n = dh * f_n
        f_z = (hprev - n) * z * (1.0 - z)  # dL/da_z = dh * f_z
        f_r = ghn * r * (1.0 - r)  # dL/da_r = dL/da_n * f_r
        dgi = xp.new_empty(E, P, G)
        dghn = xp.new_empty(E, P, H)
        w_rz, w_n = w_hh[:, : 2 * H], w_hh[:, 2 * H :]
        carry = None
        for t in range(len(lay.batch_sizes) - 1, -1, -1):
            b = lay.batch_sizes[t]
            s = lay.offsets[t]
            dh = dout[:, s : s + b]
            if carry is not None:
                dh[:, : carry.shape[1]] += carry
            dgi_t = dgi[:, s : s + b]
            dan = torch.mul(dh, f_n[:, s : s + b], out=dgi_t[..., 2 * H :])
            torch.mul(dan, f_r[:, s : s + b], out=dgi_t[..., :H])
            torch.mul(dh, f_z[:, s : s + b], out=dgi_t[..., H : 2 * H])
            dghn_t = torch.mul(dan, r[:, s : s + b], out=dghn[:, s : s + b])
            if t > 0:  # dL/dh_{t-1}
                carry = torch.baddbmm(dh * z[:, s : s + b], dgi_t[..., : 2 * H], w_rz)
                carry.baddbmm_(dghn_t, w_n)
        need_x, need_s, need_wih, need_whh, need_bih, need_bhh = ctx.needs_input_grad[:6]
        dxp = dstatic = dwih = dwhh = dbih = dbhh = None
        if need_x:
            dxp = torch.bmm(dgi, w_ih[:, :, U:])
            if Ex == 1 and E > 1:
                dxp = dxp.sum(0, keepdim=True)
        if U and (need_s or need_wih):
            dsu = xp.new_zeros(E, lay.N, G).index_add_(1, lay.rows, dgi)  # per-sequence sums
            if need_s:
                dstatic = torch.bmm(dsu, w_ih[:, :, :U])
                if static.shape[0] == 1 and E > 1:
                    dstatic = dstatic.sum(0, keepdim=True)
        if need_wih:
            dwih = torch.matmul(dgi.transpose(1, 2), xp)
            if U:
                dwih = torch.cat(
                    [torch.bmm(dsu.transpose(1, 2), static.expand(E, *static.shape[1:])), dwih],
                    2)
        if need_bih or need_bhh:
            sums = dgi.sum(1)
        if need_bih:
            dbih = sums
        if need_bhh:
            dbhh = torch.cat([sums[:, : 2 * H], dghn.sum(1)], 1)
        if need_whh:
            # h0 = 0: only steps t >= 1 contribute
            dwhh = torch.zeros_like(w_hh)
            if P > b0:
                hp = hprev[:, b0:]
                dwhh[:, : 2 * H] = torch.bmm(dgi[:, b0:, : 2 * H].transpose(1, 2), hp)
                dwhh[:, 2 * H :] = torch.bmm(dghn[:, b0:].transpose(1, 2), hp)
        return dxp, dstatic, dwih, dwhh, dbih, dbhh, None


def run_ensemble_gru(
    weights: tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor],
    x: torch.Tensor,
    lay: SeqLayout,
    static: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``E`` GRUs (``weights`` = stacked (w_ih, w_hh, b_ih, b_hh), each (E, ...)) over padded
    batch-first ``x`` (Ex, N, T, F), Ex in {1, E}, with layout ``lay``: (out (E, N, T, H), last
    (E, N, H)), zeros at padding and for rows of length 0, as
    :func:`casnet_warp.nn.casnet.run_packed` returns them per member. Padded inputs are never
    read (even NaN there reaches nothing; their gradient is exactly zero). ``static``
    (Ex, N, U): a per-sequence input read before every step's."""
    w_ih, w_hh, b_ih, b_hh = weights
    E, H = w_ih.shape[0], w_hh.shape[-1]
    Ex, N, T, F = x.shape
    if Ex not in (1, E):
        raise ValueError(f"input has {Ex} members, the ensemble {E}")
    if lay.N != N or lay.T != T:
        raise ValueError(f"layout is for ({lay.N}, {lay.T}) sequences, input is ({N}, {T})")
    if static is not None and (static.shape[0] not in (1, E) or static.shape[1] != N):
        raise ValueError(f"static input {tuple(static.shape)} does not fit ({E}, {N}, U)")
    if lay.n_valid == 0:
        return x.new_zeros(E, N, T, H), x.new_zeros(E, N, H)
    xp = x.reshape(Ex, N * T, F).index_select(1, lay.gather)
    grads = x.requires_grad or (static is not None and static.requires_grad)
    if torch.is_grad_enabled() and (grads or any(w.requires_grad for w in weights)):
        outp = EnsembleGRU.apply(xp, static, w_ih, w_hh, b_ih, b_hh, lay)
    else:
        outp = _ens_forward(xp, static, w_ih, w_hh, b_ih, b_hh, lay, keep=False)[0]
    out = outp.new_zeros(E, N * T, H).index_copy(1, lay.gather, outp).view(E, N, T, H)
    last = outp.new_zeros(E, N, H).index_copy(1, lay.order, outp.index_select(1, lay.last))
    return out, last

__all__ = ["SeqLayout", "layout_for", "PackedGRU", "gru_supported", "run_gru", "EnsembleGRU",
           "run_ensemble_gru"]
