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

from .fastrnn import SeqLayout, gru_supported, layout_for, run_gru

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
    if key is None or key not in _VALIDATED:
        _check_counts(obs)
        if key is not None:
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


#: Whether :func:`run_rnn` takes the fast GRU path (``casnet_warp.nn.fastrnn``); the packed
#: path (``run_packed``) is the reference it is tested against and serves LSTMs and
#: bidirectional cells.
FAST_RNN = True


def run_rnn(
    rnn: nn.RNNBase,
    x: torch.Tensor,
    lengths: torch.Tensor,
    layout: SeqLayout | None = None,
    static: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`run_packed`'s contract (padding never enters a cell, zeros at padding), on the
    fast GRU path when ``rnn`` is a plain GRU. ``layout`` (of ``lengths`` over x's T steps)
    can be passed to reuse it between calls over the same robots. ``static`` (N, U): an input
    of each sequence that every step reads before its own, i.e. the step input is
    ``[static[i], x[i, t]]`` (the fast path projects it once per sequence)."""
    if FAST_RNN and gru_supported(rnn):
        lay = layout if layout is not None else layout_for(lengths, x.shape[1])
        return run_gru(rnn, x, lay, static)
    if static is not None:
        N, T = x.shape[:2]
        x = torch.cat([static[:, None].expand(N, T, static.shape[-1]), x], -1)
    return run_packed(rnn, x, lengths)


@contextlib.contextmanager
def packed_reference() -> Iterator[None]:
    """Within this block every CASNET network runs on the packed reference path."""
    global FAST_RNN
    old = FAST_RNN
    FAST_RNN = False
    try:
        yield
    finally:
        FAST_RNN = old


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
    """

    def __init__(
        self,
        spec: ObsSpec,
        hidden: int | Sequence[int] = 64,
        rnn: str = "gru",
        bidirectional: bool = False,
        extra_link_dim: int = 0,
    ):
        super().__init__()
        self.spec = spec
        self.depth = spec.depth
        self.hidden = _per_level(hidden, spec.depth, "encoder_hidden")
        self.extra_link_dim = extra_link_dim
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
        validate_obs(obs, self.spec)
        obs = obs_as(obs, self.link_rnn.weight_ih_l0.dtype)
        B, L, K, _ = obs.link.shape
        x = obs.link
        if self.extra_link_dim:
            if extra_link is None or extra_link.shape != (B, L, K, self.extra_link_dim):
                raise ValueError(
                    "this encoder needs extra per-link inputs of shape "
                    f"{(B, L, K, self.extra_link_dim)}"
                )
            x = torch.cat([x, extra_link.to(x.dtype)], dim=-1)
        link_lay = layout_for(obs.n_links, K)
        seq, last = run_rnn(self.link_rnn, x.reshape(B * L, K, -1), obs.n_links.reshape(-1),
                            link_lay)
        link_hidden = seq.view(B, L, K, -1)
        limb_code = last.view(B, L, -1)
        rep: dict[str, torch.Tensor] = {"link_hidden": link_hidden, "limb_code": limb_code}
        if self.depth == 2:
            limb_in = torch.cat([limb_code, obs.limb.to(limb_code.dtype)], dim=-1)
            limb_hidden, robot = run_rnn(
                self.limb_rnn, limb_in, obs.n_limbs, layout_for(obs.n_limbs, L)
            )
            rep["limb_hidden"] = limb_hidden
            rep["robot"] = robot
            rep["summary"] = torch.cat([robot, obs.external.to(robot.dtype)], dim=-1)
        else:
            robot = limb_code[:, 0]
            rep["robot"] = robot
            rep["summary"] = torch.cat(
                [robot, obs.limb[:, 0].to(robot.dtype), obs.external.to(robot.dtype)], dim=-1
            )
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
        self.encoder = CascadeEncoder(spec, encoder_hidden, rnn, bidirectional)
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
        rep = self.represent(obs)
        B, L, K, _ = obs.link.shape
        meta = rep["meta"]
        # the decoders' input from the level above is the same at every step of a sequence:
        # passed as a per-sequence (static) input, not broadcast over the steps
        if self.spec.depth == 2:
            upper, _ = run_rnn(
                self.limb_decoder, rep["limb_hidden"], obs.n_limbs,
                layout_for(obs.n_limbs, L), static=meta,
            )  # (B, L, D2)
        else:
            upper = meta[:, None].expand(B, L, meta.shape[-1])
        dec1, _ = run_rnn(
            self.link_decoder,
            rep["link_hidden"].reshape(B * L, K, -1),
            obs.n_links.reshape(-1),
            layout_for(obs.n_links, K),
            static=upper.reshape(B * L, -1),
        )
        mean_links = self.action_head(dec1).view(B, L, K)
        A = self.spec.max_actuators if num_actions is None else int(num_actions)
        mean = links_to_actions(mean_links, obs.n_links, A)
        log_std = self.log_std.expand(B, A)
        if return_repr:
            rep["link_decoded"] = dec1.view(B, L, K, -1)
            return mean, log_std, rep
        return mean, log_std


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
            spec, encoder_hidden, rnn, bidirectional, extra_link_dim=self.extra_link_dim
        )
        self.head = mlp(self.encoder.summary_dim, head_hidden, 1, activation, out_gain=1.0)


class CasnetValue(_CasnetCritic):
    """State value V(obs) (B,) from the robot representation + external observation
    (activation ``tanh`` unless given)."""

    default_activation = "tanh"

    def forward(self, obs: CascadeObs, robot: torch.Tensor | None = None) -> torch.Tensor:
        return self.head(self.encoder(obs)["summary"]).squeeze(-1)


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
        K = obs.link.shape[2]
        a_links = actions_to_links(actions, obs.n_links, K)[..., None]
        return self.head(self.encoder(obs, a_links)["summary"]).squeeze(-1)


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
    "packed_reference",
    "mlp",
    "CascadeEncoder",
    "CasnetPolicy",
    "CasnetValue",
    "CasnetQ",
    "count_parameters",
]
