"""CASNET: cascaded recurrent encoders -> meta-policy -> decoders in inverse order.

The paper (section "Cascaded model network"): "The first RNN cell uses this input to form sets
of representations of higher-order sub-systems which are then passed as input to the next RNN
cell ... This representation is then augmented with any external observation ... and passed to
meta-policy's network. Output of the meta-policy is decoded in inverse order ... Input to a
decoder is output of the previous decoder (or meta-policy) combined with the hidden-states of
the corresponding encoder."

Data flow for a batch of ``B`` robots, padded to ``L`` limbs of ``K`` links (``CascadeObs``):

    encoder level 1 (links):  over each limb's links, input link features (B, L, K, F_link)
                              [+ the link's action, in Q critics]
                              -> per-link hidden (B, L, K, H1), final hidden per limb (B, L, H1)
    encoder level 2 (limbs):  depth 2 only; over each robot's limbs, input
                              [final level-1 hidden, limb features] (B, L, H1 + F_limb)
                              -> per-limb hidden (B, L, H2), final hidden (B, H2)
    robot representation:     final hidden of the top encoder
    meta-policy:              MLP over [robot representation, (depth 1: limb features), external]
    decoder level 2 (limbs):  depth 2 only; input [meta output, per-limb level-2 hidden]
    decoder level 1 (links):  input [decoder-2 output of the limb (depth 1: meta output),
                              per-link level-1 hidden] -> linear -> one action mean per link

Every recurrent pass runs on ``torch.nn.utils.rnn.pack_padded_sequence``: padded links and padded
limbs never enter a cell (limbs with zero links are dropped before packing), padded outputs are
exact zeros, and padded inputs receive exact zero gradient. The learned log-std is
state-independent and shared by every actuator (one scalar), so it is defined for any DOF; a
per-index log-std (the authors' code) has no value for an actuator index never seen in training.

Direction: unidirectional by default, as in the authors' code (the paper does not say). A
unidirectional level-1 encoder gives link ``k`` a hidden state summarising links ``0..k`` (base
to tip); the full sequence reaches every decoder step through the robot representation and the
meta-policy, so no information is lost. ``bidirectional=True`` is available for the encoders
(hidden states then concatenate both directions; the decoders stay unidirectional).

Actions are laid out as the simulator expects (``Robot.links`` order, limb by limb): actuator
``j`` of robot ``b`` is link ``k`` of limb ``l`` with ``j = sum(n_links[b, :l]) + k``; see
``links_to_actions`` / ``actions_to_links``.
"""

from __future__ import annotations

import contextlib
import json
import threading
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field

import torch
import torch.nn as nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

from kinematics.cascade import CascadeObs

from .fastrnn import gru_supported, layout_for, run_ensemble_gru, run_gru

# ----------------------------------------------------------------------------------------------
# Observation spec and validation


@dataclass(frozen=True)
class ObsSpec:
    """Static description of a family's observations, enough to build any network.

    Attributes:
        link_dim: F_link, features per link.
        limb_dim: F_limb, features per limb (0 for chains).
        ext_dim: F_ext, external features (goal, torso state).
        depth: cascade depth, 1 or 2.
        max_limbs: L, padded number of limbs.
        max_links: K, padded number of links per limb.
        max_actuators: action width the env expects (``max_nu``).
        robot_names: unique robot names known to per-robot networks (Expert, HCP-I) and used
            for per-robot objective normalisation; index = robot id.
    """

    link_dim: int
    limb_dim: int
    ext_dim: int
    depth: int
    max_limbs: int
    max_links: int
    max_actuators: int
    robot_names: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self):
        if self.depth not in (1, 2):
            raise ValueError(f"cascade depth must be 1 or 2, got {self.depth}")
        for name in ("link_dim", "max_limbs", "max_links", "max_actuators"):
            if getattr(self, name) < 1:
                raise ValueError(f"ObsSpec.{name} must be >= 1, got {getattr(self, name)}")

    @classmethod
    def from_obs(
        cls,
        obs: CascadeObs,
        max_actuators: int | None = None,
        robot_names: Sequence[str] = (),
    ) -> ObsSpec:
        B, L, K, F = obs.link.shape
        n_act = int(obs.n_actuators().max()) if B else 1
        return cls(
            link_dim=F,
            limb_dim=obs.limb.shape[-1],
            ext_dim=obs.external.shape[-1],
            depth=obs.depth,
            max_limbs=L,
            max_links=K,
            max_actuators=int(max_actuators) if max_actuators is not None else n_act,
            robot_names=tuple(robot_names),
        )

    @property
    def n_robots(self) -> int:
        return len(self.robot_names)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["robot_names"] = list(self.robot_names)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ObsSpec:
        d = dict(d)
        d["robot_names"] = tuple(d.get("robot_names", ()))
        return cls(**d)

    def to_json(self) -> str:
        return json.dumps(self.to_dict())


def validate_obs(obs: CascadeObs, spec: ObsSpec | None = None) -> None:
    """Raise ValueError naming what is inconsistent in ``obs`` (shapes, counts, depth)."""
    if obs.link.dim() != 4:
        raise ValueError(f"CascadeObs.link must be (B, L, K, F_link), got {tuple(obs.link.shape)}")
    B, L, K, F = obs.link.shape
    if obs.n_links.shape != (B, L):
        raise ValueError(f"CascadeObs.n_links must be {(B, L)}, got {tuple(obs.n_links.shape)}")
    if obs.limb.dim() != 3 or obs.limb.shape[:2] != (B, L):
        raise ValueError(f"CascadeObs.limb must be ({B}, {L}, F_limb), got {tuple(obs.limb.shape)}")
    if obs.n_limbs.shape != (B,):
        raise ValueError(f"CascadeObs.n_limbs must be ({B},), got {tuple(obs.n_limbs.shape)}")
    if obs.external.dim() != 2 or obs.external.shape[0] != B:
        raise ValueError(
            f"CascadeObs.external must be ({B}, F_ext), got {tuple(obs.external.shape)}"
        )
    if obs.depth not in (1, 2):
        raise ValueError(f"CascadeObs.depth must be 1 or 2, got {obs.depth}")
    if B == 0:
        return
    key = None
    if B * L <= _VALIDATED_MAX_ROWS:
        # rollouts and evaluation show the same robots at every step: check their counts once
        key = (L, K, obs.depth, obs.n_links.cpu().numpy().tobytes(),
               obs.n_limbs.cpu().numpy().tobytes())
    if key is not None:
        with _VALIDATED_LOCK:
            seen = key in _VALIDATED
    if key is None or not seen:
        _check_counts(obs)
        if key is not None:
            # rollout threads and the update thread validate at once: the cache is shared
            with _VALIDATED_LOCK:
                _VALIDATED[key] = None
                if len(_VALIDATED) > 64:
                    _VALIDATED.popitem(last=False)
    if spec is not None:
        got = (F, obs.limb.shape[-1], obs.external.shape[-1], obs.depth)
        want = (spec.link_dim, spec.limb_dim, spec.ext_dim, spec.depth)
        if got != want:
            raise ValueError(
                f"observation (F_link, F_limb, F_ext, depth) = {got} but the network was built "
                f"for {want}"
            )


#: Link/limb counts already checked by ``validate_obs`` (small batches only).
_VALIDATED: OrderedDict[tuple, None] = OrderedDict()
_VALIDATED_LOCK = threading.Lock()
_VALIDATED_MAX_ROWS = 8192


def _check_counts(obs: CascadeObs) -> None:
    B, L, K, _ = obs.link.shape
    if int(obs.n_links.min()) < 0 or int(obs.n_links.max()) > K:
        raise ValueError(f"CascadeObs.n_links must lie in [0, {K}]")
    if int(obs.n_limbs.min()) < 1 or int(obs.n_limbs.max()) > L:
        raise ValueError(f"CascadeObs.n_limbs must lie in [1, {L}]")
    limb_real = torch.arange(L, device=obs.n_limbs.device)[None, :] < obs.n_limbs[:, None]
    if bool(((obs.n_links > 0) != limb_real).any()):
        bad = int(((obs.n_links > 0) != limb_real).any(dim=1).nonzero()[0])
        raise ValueError(
            f"sample {bad}: limbs 0..n_limbs-1 must have >= 1 link and padded limbs 0 links "
            f"(n_limbs={int(obs.n_limbs[bad])}, n_links={obs.n_links[bad].tolist()})"
        )
    if obs.depth == 1 and int(obs.n_limbs.max()) != 1:
        raise ValueError("a depth-1 CascadeObs must have exactly one limb per robot")


def obs_as(obs: CascadeObs, dtype: torch.dtype) -> CascadeObs:
    """The observation with float fields cast to ``dtype`` (a no-op when they already are)."""
    if obs.link.dtype == dtype and obs.limb.dtype == dtype and obs.external.dtype == dtype:
        return obs
    return CascadeObs(
        obs.link.to(dtype),
        obs.n_links,
        obs.limb.to(dtype),
        obs.n_limbs,
        obs.external.to(dtype),
        obs.depth,
    )


# ----------------------------------------------------------------------------------------------
# Action layout


def actuator_layout(n_links: torch.Tensor, max_links: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Index of each (limb, link) slot in the flat actuator vector.

    Args:
        n_links: (B, L) long.
        max_links: K.
    Returns:
        index: (B, L, K) long, ``sum(n_links[b, :l]) + k`` (meaningless where not real).
        real: (B, L, K) bool, ``k < n_links[b, l]``.
    """
    offset = torch.cumsum(n_links, dim=1) - n_links
    k = torch.arange(max_links, device=n_links.device)
    index = offset[..., None] + k
    real = k < n_links[..., None]
    return index, real


#: Gather layouts of ``links_to_actions`` / ``actions_to_links`` by link counts (CPU only):
#: training batches show the same few robots over and over, and one DDPG/SAC update converts
#: the same batch five or six times.
_LAYOUTS: OrderedDict[tuple, tuple[torch.Tensor, ...]] = OrderedDict()
_LAYOUTS_MAX = 32
#: Larger batches (PPO's minibatches, each a new mix of robots) are not cached: at most
#: ~1 MB per entry.
_LAYOUT_MAX_SLOTS = 65536
_LAYOUTS_LOCK = threading.Lock()


def _gather_layout(n_links: torch.Tensor, max_links: int, width: int) -> tuple:
    """Row indices that move values between the (B, L, K) link layout and the (B, width)
    actuator order by one ``index_select`` (cached by the link counts on the CPU).

    Returns ``(to_actions, every_actuator_real, to_links, every_link_real)``:
        to_actions: (B * width,) rows of ``x.reshape(B * L * K, ...)`` in actuator order; an
            actuator past a robot's count reads row ``B * L * K``, a zero row appended then.
        every_actuator_real: no such padding (no zero row needed).
        to_links: (B * L * K,) rows of ``a.reshape(B * width, ...)`` in link order, padding
            slots reading the zero row ``B * width``.
        every_link_real: no padded link slot.
    Raises ValueError if a robot has more than ``width`` actuators.
    """
    key = None
    slots = n_links.numel() * max(max_links, width)
    if n_links.device.type == "cpu" and slots <= _LAYOUT_MAX_SLOTS:
        key = (tuple(n_links.shape), max_links, width, n_links.numpy().tobytes())
        with _LAYOUTS_LOCK:
            hit = _LAYOUTS.get(key)
            if hit is not None:
                _LAYOUTS.move_to_end(key)
                return hit
    # normal tensors even when first built under torch.inference_mode(): the cached layout
    # is used later by calls that autograd records
    with torch.inference_mode(False):
        out = _build_gather_layout(n_links.clone() if n_links.is_inference() else n_links,
                                   max_links, width)
    if key is not None:
        with _LAYOUTS_LOCK:
            _LAYOUTS[key] = out
            if len(_LAYOUTS) > _LAYOUTS_MAX:
                _LAYOUTS.popitem(last=False)
    return out


def _build_gather_layout(n_links: torch.Tensor, max_links: int, width: int) -> tuple:
    B, L = n_links.shape
    K, dev = max_links, n_links.device
    n = n_links.sum(1)
    if B and int(n.max()) > width:
        raise ValueError(f"a robot has {int(n.max())} actuators but the action width is {width}")
    index, link_real = actuator_layout(n_links, K)
    index, link_real = index.reshape(B, L * K), link_real.reshape(B, L * K)
    # the real slots in (l, k) order are the actuators in order; the rest go to a spare column
    pos = torch.where(link_real, index, torch.full_like(index, width))
    slots = torch.arange(L * K, device=dev).expand(B, -1)
    src = torch.zeros(B, width + 1, dtype=torch.long, device=dev).scatter(1, pos, slots)
    act_real = torch.arange(width, device=dev)[None] < n[:, None]
    b = torch.arange(B, device=dev)[:, None]
    to_actions = torch.where(act_real, b * (L * K) + src[:, :width], B * L * K).reshape(-1)
    to_links = torch.where(link_real, b * width + index.clamp_max(max(width - 1, 0)), B * width)
    return to_actions, bool(act_real.all()), to_links.reshape(-1), bool(link_real.all())


def _select_rows(x: torch.Tensor, rows: torch.Tensor, no_padding: bool) -> torch.Tensor:
    """``x[rows]`` over its first dimension, where row ``len(x)`` is a zero row."""
    if not no_padding:
        x = torch.cat([x, x.new_zeros((1,) + tuple(x.shape[1:]))])
    return x.index_select(0, rows)


def links_to_actions(x: torch.Tensor, n_links: torch.Tensor, width: int) -> torch.Tensor:
    """Per-link values (B, L, K, *F) -> flat actuator order (B, width, *F), zero-padded.

    Only real links are read, so padding (even NaN) never reaches the output, and its gradient
    is exactly zero."""
    B, L, K = x.shape[:3]
    trailing = tuple(x.shape[3:])
    rows, dense, _, _ = _gather_layout(n_links, K, width)
    flat = x.reshape((B * L * K,) + trailing)
    return _select_rows(flat, rows, dense).view((B, width) + trailing)


def actions_to_links(a: torch.Tensor, n_links: torch.Tensor, max_links: int) -> torch.Tensor:
    """Flat actuator values (B, A, *F) -> per-link layout (B, L, K, *F), zero at padding.

    Padded actuator entries of ``a`` are never read (their gradient is exactly zero)."""
    B, A = a.shape[:2]
    L = n_links.shape[1]
    trailing = tuple(a.shape[2:])
    _, _, rows, dense = _gather_layout(n_links, max_links, A)
    flat = a.reshape((B * A,) + trailing)
    return _select_rows(flat, rows, dense).view((B, L, max_links) + trailing)


# ----------------------------------------------------------------------------------------------
# Building blocks

_ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "silu": nn.SiLU}


def mlp(
    in_dim: int,
    hidden: Sequence[int],
    out_dim: int | None,
    activation: str = "tanh",
    out_gain: float = 1.0,
) -> nn.Sequential:
    """MLP with orthogonal init; ``out_dim=None`` ends after the last hidden activation."""
    if activation not in _ACTIVATIONS:
        raise ValueError(f"unknown activation {activation!r}; choose from {sorted(_ACTIVATIONS)}")
    act = _ACTIVATIONS[activation]
    gain = nn.init.calculate_gain("tanh" if activation == "tanh" else "relu")
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        lin = nn.Linear(d, h)
        nn.init.orthogonal_(lin.weight, gain=gain)
        nn.init.zeros_(lin.bias)
        layers += [lin, act()]
        d = h
    if out_dim is not None:
        lin = nn.Linear(d, out_dim)
        nn.init.orthogonal_(lin.weight, gain=out_gain)
        nn.init.zeros_(lin.bias)
        layers.append(lin)
    return nn.Sequential(*layers)


def make_rnn(kind: str, in_dim: int, hidden: int, bidirectional: bool = False) -> nn.RNNBase:
    if kind == "gru":
        return nn.GRU(in_dim, hidden, batch_first=True, bidirectional=bidirectional)
    if kind == "lstm":
        return nn.LSTM(in_dim, hidden, batch_first=True, bidirectional=bidirectional)
    raise ValueError(f"unknown rnn {kind!r}; choose 'gru' or 'lstm'")


def run_packed(
    rnn: nn.RNNBase, x: torch.Tensor, lengths: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Run ``rnn`` over padded sequences without letting padding into any cell.

    Args:
        rnn: batch_first GRU/LSTM (uni- or bidirectional).
        x: (N, T, F) padded input.
        lengths: (N,) long, valid length of each row; rows of length 0 are skipped.
    Returns:
        out: (N, T, D * H) per-step hidden states, exact zeros at padding and skipped rows.
        last: (N, D * H) final hidden state (both directions concatenated), zero if skipped.
    """
    N, T = x.shape[:2]
    D = 2 if rnn.bidirectional else 1
    H = rnn.hidden_size
    lengths_cpu = lengths.to("cpu", torch.int64)
    valid = (lengths_cpu > 0).nonzero().squeeze(-1)
    if valid.numel() == 0:
        return x.new_zeros(N, T, D * H), x.new_zeros(N, D * H)
    full = valid.numel() == N
    xv = x if full else x.index_select(0, valid.to(x.device))
    lv = lengths_cpu if full else lengths_cpu.index_select(0, valid)
    packed = pack_padded_sequence(xv, lv, batch_first=True, enforce_sorted=False)
    pout, hn = rnn(packed)
    if isinstance(hn, tuple):  # LSTM: (h, c)
        hn = hn[0]
    seq, _ = pad_packed_sequence(pout, batch_first=True, total_length=T)
    # hn: (num_layers * D, Nv, H); take the top layer's directions
    h_top = hn[-D:].transpose(0, 1).reshape(-1, D * H)
    if full:
        return seq, h_top
    valid = valid.to(x.device)
    out = x.new_zeros(N, T, D * H).index_copy(0, valid, seq)
    last = x.new_zeros(N, D * H).index_copy(0, valid, h_top)
    return out, last


#: How CASNET runs its recurrent cells (a network's ``rnn_path``):
#: ``"ensemble"``: the valid steps, every member of an ensemble pass in one batched product
#: (``fastrnn.EnsembleGRU``; a single network runs as on ``"packed"``); ``"packed"``: the
#: valid steps, one network at a time (``fastrnn.PackedGRU``; the path before the ensemble
#: one, kept for ``benchmarks/update_cost.py``); ``"reference"``: ``torch.nn.GRU`` on
#: ``pack_padded_sequence`` (``run_packed``), what the other two are tested against. LSTMs and
#: bidirectional cells always take the reference path.
RNN_PATHS = ("ensemble", "packed", "reference")


def _check_path(path: str) -> str:
    if path not in RNN_PATHS:
        raise ValueError(f"unknown rnn_path {path!r}; choose from {RNN_PATHS}")
    return path


_GRU_WEIGHTS = ("weight_ih_l0", "weight_hh_l0", "bias_ih_l0", "bias_hh_l0")


def stack_members(tensors: Sequence[torch.Tensor]) -> torch.Tensor:
    """(E, ...) from ``E`` same-shaped tensors (a view for one member); differentiable, so the
    gradient of an ensemble pass reaches each member's own parameter."""
    return tensors[0][None] if len(tensors) == 1 else torch.stack(list(tensors))


def run_rnn(
    rnns: Sequence[nn.RNNBase],
    x: torch.Tensor,
    lengths: torch.Tensor,
    path: str = "ensemble",
    static: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``E = len(rnns)`` cells of one shape over padded sequences, :func:`run_packed`'s
    contract per member (padding reaches no output, zeros at padding, zero gradient to padded
    inputs).

    Args:
        rnns: the members (batch-first GRUs / LSTMs of equal shapes).
        x: (Ex, N, T, F), Ex = E (an input per member) or 1 (one input every member reads).
        lengths: (N,) long valid lengths.
        path: one of ``RNN_PATHS``.
        static: (Ex, N, U) or None: an input of each sequence read at every step before its
            own (the step input is ``[static[e, i], x[e, i, t]]``; projected once per sequence).
    Returns:
        out (E, N, T, D * H), last (E, N, D * H).
    """
    _check_path(path)
    N, T = x.shape[1:3]
    fast = all(gru_supported(r) for r in rnns)
    if fast and path == "ensemble" and len(rnns) > 1:
        w = tuple(stack_members([getattr(r, n) for r in rnns]) for n in _GRU_WEIGHTS)
        return run_ensemble_gru(w, x, layout_for(lengths, T), static)
    outs, lasts = [], []
    # one network: PackedGRU's 2-D products (faster than a batch of one here; the same
    # rounding as before the ensemble path)
    lay = layout_for(lengths, T) if fast and path != "reference" else None
    for e, rnn in enumerate(rnns):
        xe = x[e if x.shape[0] > 1 else 0]
        se = None if static is None else static[e if static.shape[0] > 1 else 0]
        if lay is not None:
            o, la = run_gru(rnn, xe, lay, se)
        else:
            if se is not None:
                xe = torch.cat([se[:, None].expand(N, T, se.shape[-1]), xe], -1)
            o, la = run_packed(rnn, xe, lengths)
        outs.append(o)
        lasts.append(la)
    return stack_members(outs), stack_members(lasts)


def set_rnn_path(module: nn.Module, path: str) -> None:
    """Set ``rnn_path`` on every CASNET part of ``module`` (see ``RNN_PATHS``)."""
    _check_path(path)
    for m in module.modules():
        if hasattr(m, "rnn_path"):
            m.rnn_path = path


@contextlib.contextmanager
def rnn_path(modules: nn.Module | Sequence[nn.Module], path: str) -> Iterator[None]:
    """Within this block the CASNET parts of ``modules`` run on ``path``."""
    mods = [modules] if isinstance(modules, nn.Module) else list(modules)
    saved = [(m, m.rnn_path) for mod in mods for m in mod.modules() if hasattr(m, "rnn_path")]
    try:
        for mod in mods:
            set_rnn_path(mod, path)
        yield
    finally:
        for m, p in saved:
            m.rnn_path = p


def apply_mlp(nets: Sequence[nn.Sequential], x: torch.Tensor) -> torch.Tensor:
    """``E`` MLPs of one shape (``mlp``'s Linear / activation layers) on x (Ex, B, D), Ex in
    {1, E}: (E, B, out), one batched product per layer (a plain call for one member)."""
    if len(nets) == 1:
        return nets[0](x[0])[None]
    E = len(nets)
    h = x.expand(E, *x.shape[1:]) if x.shape[0] == 1 else x
    for layers in zip(*nets, strict=True):
        first = layers[0]
        if isinstance(first, nn.Linear):
            w = stack_members([m.weight for m in layers])
            b = stack_members([m.bias for m in layers])
            h = torch.baddbmm(b[:, None], h, w.transpose(1, 2))
        else:  # element-wise activation, the same in every member
            h = first(h)
    return h


def _apply_linear(layers: Sequence[nn.Linear], x: torch.Tensor) -> torch.Tensor:
    """``E`` Linear layers on x (E, B, D): (E, B, out) (a plain call for one member)."""
    if len(layers) == 1:
        return layers[0](x[0])[None]
    w = stack_members([m.weight for m in layers])
    b = stack_members([m.bias for m in layers])
    return torch.baddbmm(b[:, None], x, w.transpose(1, 2))


def _members(obs: CascadeObs | Sequence[CascadeObs]) -> list[CascadeObs]:
    """An ensemble's observations: one for all members or one per member (same robots)."""
    obs_list = [obs] if isinstance(obs, CascadeObs) else list(obs)
    if not obs_list:
        raise ValueError("an ensemble pass needs at least one observation")
    first = obs_list[0]
    for o in obs_list[1:]:
        if o.link.shape != first.link.shape or not (
            torch.equal(o.n_links, first.n_links) and torch.equal(o.n_limbs, first.n_limbs)
        ):
            raise ValueError("the members' observations of an ensemble pass must show the same "
                             "robots (equal shapes, n_links and n_limbs)")
    return obs_list


def _stack_field(obs_list: Sequence[CascadeObs], name: str, dtype: torch.dtype) -> torch.Tensor:
    return stack_members([getattr(o, name).to(dtype) for o in obs_list])


def _saved_widths(value: int | Sequence[int]) -> int | list[int]:
    """A width argument (one for every level, or one per level) as a config stores it."""
    return value if isinstance(value, int) else list(value)


def _per_level(value: int | Sequence[int], depth: int, name: str) -> tuple[int, ...]:
    if isinstance(value, int):
        return (value,) * depth
    value = tuple(int(v) for v in value)
    if len(value) != depth:
        raise ValueError(f"{name} needs {depth} entries (one per cascade level), got {value}")
    return value


# ----------------------------------------------------------------------------------------------
# Cascade encoder


class CascadeEncoder(nn.Module):
    """Encoders of the cascade (the "representation learner").

    Args:
        spec: the family's observation spec.
        hidden: hidden size per level (int or one per level, level 1 first).
        rnn: "gru" or "lstm".
        bidirectional: bidirectional encoder cells.
        extra_link_dim: extra per-link inputs appended to the link features (Q critics feed
            each actuator's action here).
        rnn_path: how the cells run (``RNN_PATHS``; an execution choice, not saved in
            configs: every path computes the same function).
    """

    def __init__(
        self,
        spec: ObsSpec,
        hidden: int | Sequence[int] = 64,
        rnn: str = "gru",
        bidirectional: bool = False,
        extra_link_dim: int = 0,
        rnn_path: str = "ensemble",
    ):
        super().__init__()
        self.spec = spec
        self.depth = spec.depth
        self.hidden = _per_level(hidden, spec.depth, "encoder_hidden")
        self.extra_link_dim = extra_link_dim
        self.rnn_path = _check_path(rnn_path)
        D = 2 if bidirectional else 1
        self.link_rnn = make_rnn(rnn, spec.link_dim + extra_link_dim, self.hidden[0], bidirectional)
        self.link_out_dim = D * self.hidden[0]
        if self.depth == 2:
            self.limb_rnn = make_rnn(
                rnn, self.link_out_dim + spec.limb_dim, self.hidden[1], bidirectional
            )
            self.limb_out_dim = D * self.hidden[1]
            self.robot_dim = self.limb_out_dim
            self.summary_dim = self.robot_dim + spec.ext_dim
        else:
            self.limb_out_dim = 0
            self.robot_dim = self.link_out_dim
            # depth 1: the single limb's features (if any) join the external observation
            self.summary_dim = self.robot_dim + spec.limb_dim + spec.ext_dim

    def forward(
        self, obs: CascadeObs, extra_link: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """Encode a batch.

        Args:
            obs: CascadeObs with link (B, L, K, F_link).
            extra_link: (B, L, K, extra_link_dim) or None.
        Returns dict with:
            robot: (B, H_robot) robot representation (top encoder's final hidden state).
            summary: (B, summary_dim) [robot, (depth 1: limb features), external], the
                meta-policy / value / Q head input.
            link_hidden: (B, L, K, H1) level-1 hidden state of every link (0 at padding).
            limb_code: (B, L, H1) final level-1 hidden state per limb (0 for padded limbs).
            limb_hidden: (B, L, H2) level-2 hidden state per limb (depth 2 only).
        """
        extra = None if extra_link is None else extra_link[None]
        return {k: v[0] for k, v in encode([self], obs, extra).items()}


def encode(
    encoders: Sequence[CascadeEncoder],
    obs: CascadeObs | Sequence[CascadeObs],
    extra_link: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """``E`` encoders of one shape in one pass: ``CascadeEncoder.forward``'s outputs with a
    leading member dimension (E, B, ...).

    Args:
        encoders: the members (their ``rnn_path`` is the first member's).
        obs: one CascadeObs every member reads, or one per member (the same robots).
        extra_link: (Ex, B, L, K, extra_link_dim), Ex in {1, E}, or None.
    """
    enc = encoders[0]
    E = len(encoders)
    obs_list = _members(obs)
    for o in obs_list:
        validate_obs(o, enc.spec)
    o0 = obs_list[0]
    dtype = enc.link_rnn.weight_ih_l0.dtype
    path = enc.rnn_path
    B, L, K, _ = o0.link.shape
    x = _stack_field(obs_list, "link", dtype)  # (Ex, B, L, K, F)
    if enc.extra_link_dim:
        want = (B, L, K, enc.extra_link_dim)
        if extra_link is None or tuple(extra_link.shape[1:]) != want or \
                extra_link.shape[0] not in (1, E):
            raise ValueError(f"this encoder needs extra per-link inputs of shape {want}")
        if x.shape[0] != extra_link.shape[0]:
            n = max(x.shape[0], extra_link.shape[0])
            x, extra_link = x.expand(n, *x.shape[1:]), extra_link.expand(n, *extra_link.shape[1:])
        x = torch.cat([x, extra_link.to(dtype)], dim=-1)
    seq, last = run_rnn([e.link_rnn for e in encoders], x.reshape(x.shape[0], B * L, K, -1),
                        o0.n_links.reshape(-1), path)
    link_hidden = seq.view(E, B, L, K, -1)
    limb_code = last.view(E, B, L, -1)
    rep: dict[str, torch.Tensor] = {"link_hidden": link_hidden, "limb_code": limb_code}
    external = _stack_field(obs_list, "external", dtype).expand(E, B, -1)
    if enc.depth == 2:
        limb = _stack_field(obs_list, "limb", dtype).expand(E, B, L, -1)
        limb_in = torch.cat([limb_code, limb], dim=-1)
        limb_hidden, robot = run_rnn([e.limb_rnn for e in encoders], limb_in, o0.n_limbs, path)
        rep["limb_hidden"] = limb_hidden
        rep["robot"] = robot
        rep["summary"] = torch.cat([robot, external], dim=-1)
    else:
        robot = limb_code[:, :, 0]
        rep["robot"] = robot
        limb0 = _stack_field(obs_list, "limb", dtype)[:, :, 0].expand(E, B, -1)
        rep["summary"] = torch.cat([robot, limb0, external], dim=-1)
    return rep


# ----------------------------------------------------------------------------------------------
# Policy, value and Q networks


class CasnetPolicy(nn.Module):
    """CASNET actor: encoders -> meta-policy -> decoders -> one Gaussian mean per actuator.

    ``forward(obs, robot=None, num_actions=None)`` returns ``mean`` (B, A) in actuator order
    (zero at padded actuators) and ``log_std`` (B, A) (one learned scalar, broadcast), with
    ``A = num_actions`` or ``spec.max_actuators``; ``robot`` is accepted and ignored (the
    morphology is read from the observation), so every policy shares one interface.
    """

    arch = "casnet"

    def __init__(
        self,
        spec: ObsSpec,
        encoder_hidden: int | Sequence[int] = 64,
        meta_hidden: Sequence[int] = (64, 64),
        decoder_hidden: int | Sequence[int] = 64,
        rnn: str = "gru",
        bidirectional: bool = False,
        activation: str = "tanh",
        log_std_init: float = 0.0,
        mean_gain: float = 0.01,
        rnn_path: str = "ensemble",
    ):
        super().__init__()
        self.spec = spec
        self.config = dict(
            encoder_hidden=_saved_widths(encoder_hidden),
            meta_hidden=list(meta_hidden),
            decoder_hidden=_saved_widths(decoder_hidden),
            rnn=rnn,
            bidirectional=bidirectional,
            activation=activation,
            log_std_init=log_std_init,
            mean_gain=mean_gain,
        )
        if not meta_hidden:
            raise ValueError("meta_hidden needs at least one layer")
        # rnn_path is how the cells run, not what they compute: not part of the saved config
        self.encoder = CascadeEncoder(spec, encoder_hidden, rnn, bidirectional,
                                      rnn_path=rnn_path)
        # meta-policy ends in an activation: its output is a code for the decoders, not an action
        self.meta_policy = mlp(self.encoder.summary_dim, meta_hidden, None, activation)
        meta_out = meta_hidden[-1]
        dec = _per_level(decoder_hidden, spec.depth, "decoder_hidden")
        if spec.depth == 2:
            self.limb_decoder = make_rnn(rnn, meta_out + self.encoder.limb_out_dim, dec[1])
            upper = dec[1]
        else:
            upper = meta_out
        self.link_decoder = make_rnn(rnn, upper + self.encoder.link_out_dim, dec[0])
        self.action_head = nn.Linear(dec[0], 1)
        nn.init.orthogonal_(self.action_head.weight, gain=mean_gain)
        nn.init.zeros_(self.action_head.bias)
        self.log_std = nn.Parameter(torch.full((1,), float(log_std_init)))

    @property
    def rnn_path(self) -> str:
        return self.encoder.rnn_path

    @rnn_path.setter
    def rnn_path(self, path: str) -> None:
        self.encoder.rnn_path = _check_path(path)

    def represent(
        self, obs: CascadeObs, robot: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """The encoders' outputs (see ``CascadeEncoder.forward``) plus ``meta`` (B, M)."""
        rep = self.encoder(obs)
        rep["meta"] = self.meta_policy(rep["summary"])
        return rep

    def forward(
        self,
        obs: CascadeObs,
        robot: torch.Tensor | None = None,
        num_actions: int | None = None,
        return_repr: bool = False,
    ):
        mean, log_std, rep = policy_forward([self], obs, num_actions)
        if return_repr:
            return mean[0], log_std[0], {k: v[0] for k, v in rep.items()}
        return mean[0], log_std[0]


def policy_forward(
    policies: Sequence[CasnetPolicy],
    obs: CascadeObs | Sequence[CascadeObs],
    num_actions: int | None = None,
) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
    """``E`` CASNET policies of one shape in one pass (``obs``: one for all or one per member,
    the same robots): mean (E, B, A), log_std (E, B, A) and the representations (E, B, ...)
    (``represent``'s, plus ``link_decoded`` (E, B, L, K, D1))."""
    pi = policies[0]
    E = len(policies)
    obs_list = _members(obs)
    o0 = obs_list[0]
    B, L, K, _ = o0.link.shape
    path = pi.encoder.rnn_path
    rep = encode([p.encoder for p in policies], obs_list)
    meta = apply_mlp([p.meta_policy for p in policies], rep["summary"])
    rep["meta"] = meta
    # the decoders' input from the level above is the same at every step of a sequence:
    # passed as a per-sequence (static) input, not broadcast over the steps
    if pi.spec.depth == 2:
        upper, _ = run_rnn([p.limb_decoder for p in policies], rep["limb_hidden"], o0.n_limbs,
                           path, static=meta)  # (E, B, L, D2)
    else:
        upper = meta[:, :, None].expand(E, B, L, meta.shape[-1])
    dec1, _ = run_rnn(
        [p.link_decoder for p in policies],
        rep["link_hidden"].reshape(E, B * L, K, -1),
        o0.n_links.reshape(-1),
        path,
        static=upper.reshape(E, B * L, -1),
    )
    mean_links = _apply_linear([p.action_head for p in policies], dec1.reshape(E, B * L * K, -1))
    A = pi.spec.max_actuators if num_actions is None else int(num_actions)
    # links_to_actions moves the (B, L, K) layout with members as a trailing dimension
    mean_links = mean_links.view(E, B, L, K).permute(1, 2, 3, 0)
    mean = links_to_actions(mean_links, o0.n_links, A).permute(2, 0, 1)
    log_std = stack_members([p.log_std for p in policies])[:, None].expand(E, B, A)
    rep["link_decoded"] = dec1.view(E, B, L, K, -1)
    return mean, log_std, rep


class _CasnetCritic(nn.Module):
    """Shared constructor of the CASNET critics: a cascade encoder and an MLP head on its
    summary. ``extra_link_dim`` is the per-link input the critic appends (its actions)."""

    arch = "casnet"
    default_activation = "tanh"
    extra_link_dim = 0

    def __init__(
        self,
        spec: ObsSpec,
        encoder_hidden: int | Sequence[int] = 64,
        head_hidden: Sequence[int] = (64, 64),
        rnn: str = "gru",
        bidirectional: bool = False,
        activation: str | None = None,
        rnn_path: str = "ensemble",
    ):
        super().__init__()
        activation = self.default_activation if activation is None else activation
        self.spec = spec
        self.config = dict(
            encoder_hidden=_saved_widths(encoder_hidden),
            head_hidden=list(head_hidden),
            rnn=rnn,
            bidirectional=bidirectional,
            activation=activation,
        )
        self.encoder = CascadeEncoder(
            spec, encoder_hidden, rnn, bidirectional, extra_link_dim=self.extra_link_dim,
            rnn_path=rnn_path,
        )
        self.head = mlp(self.encoder.summary_dim, head_hidden, 1, activation, out_gain=1.0)


class CasnetValue(_CasnetCritic):
    """State value V(obs) (B,) from the robot representation + external observation
    (activation ``tanh`` unless given)."""

    default_activation = "tanh"

    def forward(self, obs: CascadeObs, robot: torch.Tensor | None = None) -> torch.Tensor:
        return self.head(self.encoder(obs)["summary"]).squeeze(-1)

    @property
    def rnn_path(self) -> str:
        return self.encoder.rnn_path

    @rnn_path.setter
    def rnn_path(self, path: str) -> None:
        self.encoder.rnn_path = _check_path(path)


class CasnetQ(_CasnetCritic):
    """Action value Q(obs, a) (B,): each actuator's action is appended to its link's input of
    the level-1 encoder, so the action reaches the critic through the morphology (and padded
    action entries are never read). Activation ``relu`` unless given."""

    default_activation = "relu"
    extra_link_dim = 1

    def forward(
        self, obs: CascadeObs, actions: torch.Tensor, robot: torch.Tensor | None = None
    ) -> torch.Tensor:
        """obs: CascadeObs (B, ...); actions: (B, A) in actuator order -> (B,)."""
        return q_forward([self], obs, actions[None])[0]

    @property
    def rnn_path(self) -> str:
        return self.encoder.rnn_path

    @rnn_path.setter
    def rnn_path(self, path: str) -> None:
        self.encoder.rnn_path = _check_path(path)


def q_forward(
    critics: Sequence[CasnetQ],
    obs: CascadeObs | Sequence[CascadeObs],
    actions: torch.Tensor,
) -> torch.Tensor:
    """``E`` CASNET Q critics of one shape in one pass: (E, B).

    Args:
        critics: the members.
        obs: one CascadeObs for all members or one per member (the same robots).
        actions: (Ex, B, A), Ex in {1, E}, in actuator order.
    """
    obs_list = _members(obs)
    o0 = obs_list[0]
    K = o0.link.shape[2]
    # actions_to_links moves (B, A) rows with the members as a trailing dimension
    a_links = actions_to_links(actions.permute(1, 2, 0), o0.n_links, K).permute(3, 0, 1, 2)
    rep = encode([q.encoder for q in critics], obs_list, a_links[..., None])
    return apply_mlp([q.head for q in critics], rep["summary"]).squeeze(-1)


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


__all__ = [
    "ObsSpec",
    "validate_obs",
    "actuator_layout",
    "links_to_actions",
    "actions_to_links",
    "run_packed",
    "run_rnn",
    "RNN_PATHS",
    "set_rnn_path",
    "rnn_path",
    "encode",
    "policy_forward",
    "q_forward",
    "apply_mlp",
    "stack_members",
    "mlp",
    "CascadeEncoder",
    "CasnetPolicy",
    "CasnetValue",
    "CasnetQ",
    "count_parameters",
]
