"""MuJoCo Warp (``mujoco_warp``) behind the :class:`~casnet_warp.sim.base.Simulator` interface.

Every family runs here, the crawlers with ground contact included. It is not differentiable
(MuJoCo Warp 4.0 has no gradients) and computes in float32.

Batching: robots whose compiled MuJoCo Warp models agree in everything that is not a per-world
parameter share one model and one ``Data`` (a *group*). Per-world parameters are the Model
fields whose array spec starts with ``"*"`` in ``mujoco_warp/_src/types.py`` (body poses,
masses, inertias, joint axes and ranges, damping, armature, frictionloss, geom sizes, gears,
ctrl ranges, the derived ``*_invweight0``, timestep, ...); MuJoCo Warp reads them as
``field[worldid % field.shape[0]]``, so a group expands each field that differs between its
robots (see the layout below). Everything else (tree shape, sizes, joint and geom types, which
joints are limited, contact filters, integrator, solver settings) must be equal, and is
compared field by field on the models ``mujoco_warp.put_model`` makes. The 18 reachers form 6
groups (one per link count); the 270 manipulators 3 (one per DOF count); the 19 training
crawlers 13. (``dof_length`` differs between robots but is read by sleeping alone, which the
models leave off, so it is not compared.)

Buffers: ``nconmax`` (contact slots per world, pooled over a group's worlds) and ``njmax``
(constraint rows, per world) are sized per robot by :func:`calibrate_buffers`: ``nconmax`` =
the larger of the geom pairs that may collide (which bounds the broadphase candidates MuJoCo
Warp keeps in the same buffer) and 1.25x the most contacts MuJoCo C makes in
``calibration_steps`` steps standing and under random controls; ``njmax`` = dry-friction and
joint-limit rows plus the pyramid rows of those contacts. (Oversizing them by nworld made MuJoCo
Warp 10x slower.) Should a step still overflow, the group's buffers grow, the step is
redone from the saved state and a :class:`RuntimeWarning` names the new sizes (set them with
``nconmax=``/``njmax=`` to avoid it).

Worlds of a group are laid out robot-interleaved (world j of a group of k robots runs robot
j % k) when every robot has the same number of worlds, so each expanded field has one row per
robot and the compiled kernels (some specialise on a field's row count) do not depend on the
number of worlds; otherwise each world gets its own row.

Speed: each group's ``frame_skip`` physics steps (plus forward kinematics for ``site_xpos``) are
captured once into a Warp graph (``wp.ScopedCapture``), so a step is one graph launch per group.
Groups run one after the other on one core: concurrent MuJoCo Warp launches from two threads
crashed (segfault) on the CPU with constraints present.
The first construction compiles MuJoCo Warp's kernels (20-30 s on a CPU; a few more seconds per
new topology); they are cached in ``~/.cache/warp``.

State tensors are float32, padded as in :mod:`casnet_warp.sim.base`; they are outputs (change
the state with ``reset``). Worlds whose state turns non-finite or exceeds 1e10 (MuJoCo's
``mjMAXVAL``) are frozen at their last finite state and listed by ``bad_worlds()`` until reset.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
import torch

from casnet_warp.sim.base import Simulator
from casnet_warp.sim.mujoco_backend import RobotModel, _PaddedState, compile_robots
from robots.model import Robot

__all__ = ["MjWarpSimulator", "calibrate_buffers"]

_MAXVAL = 1e10  # MuJoCo's mjMAXVAL: larger state values count as exploded
_MARGIN = 1.25


def _import():
    import mujoco_warp as mjw
    import warp as wp

    return wp, mjw


@contextlib.contextmanager
def _quiet(wp):
    """Hold Warp's log level at WARNING while kernels load (it logs every module at INFO)."""
    old = wp.config.log_level
    wp.config.log_level = max(old, wp.LOG_WARNING)
    try:
        yield
    finally:
        wp.config.log_level = old


def _spec_shape(ftype: Any) -> tuple:
    return tuple(getattr(ftype, "shape", ()))


def _is_array_field(ftype: Any) -> bool:
    return type(ftype).__name__ in ("array", "_ArrayAnnotation") or hasattr(ftype, "dtype")


def _batched_fields(obj: Any) -> list[str]:
    """Names of the fields of a mujoco_warp dataclass whose spec has a leading ``"*"``."""
    return [
        f.name
        for f in dataclasses.fields(obj)
        if _is_array_field(f.type) and _spec_shape(f.type)[:1] == ("*",)
    ]


def _feed(h: Any, name: str, value: Any) -> None:
    h.update(name.encode())
    if value is None:
        h.update(b"<none>")
    elif hasattr(value, "numpy") and hasattr(value, "dtype"):  # a warp array
        a = value.numpy()
        h.update(repr((a.shape, a.dtype.str)).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    elif isinstance(value, np.ndarray):
        h.update(repr((value.shape, value.dtype.str)).encode())
        h.update(np.ascontiguousarray(value).tobytes())
    else:
        h.update(repr(value).encode())


# Shared (not per-world) fields that only a feature the models leave off reads: robots may
# differ in them and still share a model. dof_length: read by sleeping alone (sleep.py).
_UNUSED_WITHOUT_SLEEP = ("dof_length",)


def _signature(mw: Any, sleep: bool) -> str:
    """Hash of everything in a mujoco_warp Model that is shared by all worlds (not ``"*"``)."""
    h = hashlib.sha256()
    skip = {"opt", "block_dim", "callback"} | (set() if sleep else set(_UNUSED_WITHOUT_SLEEP))
    for obj, prefix in ((mw, ""), (mw.opt, "opt."), (mw.block_dim, "block_dim.")):
        batched = set(_batched_fields(obj)) if dataclasses.is_dataclass(obj) else set()
        for f in dataclasses.fields(obj):
            if f.name in skip:
                continue
            v = getattr(obj, f.name)
            if f.name in batched:
                # the per-world values may differ; their shapes past the world dim may not
                _feed(h, prefix + f.name, None if v is None else tuple(v.shape[1:]))
            else:
                _feed(h, prefix + f.name, v)
    return h.hexdigest()


def calibrate_buffers(
    c: RobotModel, steps: int = 200, seed: int = 0
) -> tuple[int, int, dict[str, int]]:
    """Per-world ``nconmax``/``njmax`` for one robot, from its collision pairs and MuJoCo C.

    ``nconmax`` must hold the broadphase candidates (MuJoCo Warp stores them in the contact
    buffer) and the contacts: the candidates are at most the geom pairs that may collide
    (contype/conaffinity and parent filters), the contacts are measured: MuJoCo C is run for
    ``steps`` physics steps standing (zero control) and ``steps`` under uniform random
    controls from the initial state, and the largest contact count plus 25 % is kept.
    ``njmax`` holds one row per dof with dry friction, one per limited joint and the pyramid
    rows of that many contacts (or the most rows MuJoCo C used, if larger).

    Returns:
        (nconmax, njmax, stats) with stats ``npair``, ``ncon`` and ``nefc`` (the C maxima).
    """
    m = c.model
    pairs = _contact_pairs(m)
    max_con = max_efc = 0
    if len(pairs):
        d = mujoco.MjData(m)
        rng = np.random.default_rng(seed)
        lo = np.where(np.isfinite(c.ctrl_lo), c.ctrl_lo, -1.0)
        hi = np.where(np.isfinite(c.ctrl_hi), c.ctrl_hi, 1.0)
        for mode in ("zero", "random"):
            mujoco.mj_resetData(m, d)
            for _ in range(steps):
                d.ctrl[:] = 0.0 if mode == "zero" else rng.uniform(lo, hi)
                mujoco.mj_step(m, d)
                max_con = max(max_con, int(d.ncon))
                max_efc = max(max_efc, int(d.nefc))
    nfric = int((m.dof_frictionloss > 0).sum()) if not _disabled(m, "FRICTIONLOSS") else 0
    nlim = int(m.jnt_limited.sum()) if not _disabled(m, "LIMIT") else 0
    ncon = math.ceil(max_con * _MARGIN) + 1 if len(pairs) else 0
    npyr = 2 * (int(m.geom_condim.max(initial=1)) - 1)
    nconmax = max(len(pairs), ncon)
    njmax = max(nfric + nlim + ncon * max(npyr, 1), max_efc, 1)
    return nconmax, njmax, {"npair": len(pairs), "ncon": max_con, "nefc": max_efc}


def _disabled(m: mujoco.MjModel, flag: str) -> bool:
    return bool(m.opt.disableflags & int(getattr(mujoco.mjtDisableBit, "mjDSBL_" + flag)))


def _contact_pairs(m: mujoco.MjModel) -> np.ndarray:
    """(npair, 2) geom pairs MuJoCo's contype/conaffinity and parent filters let collide."""
    if _disabled(m, "CONTACT") or _disabled(m, "CONSTRAINT"):
        return np.zeros((0, 2), dtype=np.int64)
    out = []
    body_parent = m.body_parentid
    weld = m.body_weldid
    for g1 in range(m.ngeom):
        for g2 in range(g1 + 1, m.ngeom):
            if not (
                (m.geom_contype[g1] & m.geom_conaffinity[g2])
                or (m.geom_contype[g2] & m.geom_conaffinity[g1])
            ):
                continue
            b1, b2 = weld[m.geom_bodyid[g1]], weld[m.geom_bodyid[g2]]
            if b1 == b2:
                continue
            if not _disabled(m, "FILTERPARENT") and b1 != 0 and b2 != 0:
                if weld[body_parent[b1]] == b2 or weld[body_parent[b2]] == b1:
                    continue
            out.append((g1, g2))
    return np.asarray(out, dtype=np.int64).reshape(-1, 2)


@dataclass
class _Chunk:
    """Worlds of a group that share one MuJoCo Warp ``Data`` (one per thread)."""

    worlds: np.ndarray  # (n,) global world indices in the Data's world order
    geom_xpos0: np.ndarray  # (n, ngeom, 3) MuJoCo C kinematics at qpos0 (for static geoms)
    geom_xmat0: np.ndarray  # (n, ngeom, 3, 3)
    data: Any = None
    graph: Any = None
    kin_graph: Any = None
    warm: Any = None  # qacc_warmstart before the step, to redo an overflowed step
    time: Any = None
    step_fn: Any = None
    kin_fn: Any = None


@dataclass
class _Group:
    """Robots sharing one MuJoCo Warp model (same topology and frame_skip)."""

    robots: list[int]
    frame_skip: int
    nq: int
    nv: int
    nu: int
    site_ids: np.ndarray  # (nsite,) tip site ids (equal for all robots of a group)
    model: Any
    nconmax: int
    njmax: int
    chunks: list[_Chunk] = dataclasses.field(default_factory=list)

    @property
    def worlds(self) -> np.ndarray:
        return np.concatenate([c.worlds for c in self.chunks])


class MjWarpSimulator(_PaddedState, Simulator):
    """MuJoCo Warp: one model and one ``Data`` per group of robots of one topology.

    Args:
        robots: the robots (a mixed list).
        worlds_per_robot: worlds of each robot (an int for all, or one per robot).
        disable: MJCF option flags to disable, e.g. ``("limit", "frictionloss")``.
        mjcf: optional MJCF text per robot replacing :func:`robots.mjcf.to_mjcf`.
        nconmax, njmax: per-world buffer sizes for every group (default: calibrated with MuJoCo
            C, see the module docstring).
        calibration_steps: MuJoCo C steps per calibration trajectory.
        device: Warp device (``"cpu"``; a CUDA device works the same way).
        graph: capture each chunk's step in a Warp graph (``False``: launch kernels one by one).

    Tensors: float32, padded (:class:`~casnet_warp.sim.mujoco_backend._PaddedState`).
    """

    def __init__(
        self,
        robots: Sequence[Robot],
        worlds_per_robot: int | Sequence[int] = 1,
        *,
        disable: Iterable[str] = (),
        mjcf: Sequence[str] | None = None,
        nconmax: int | None = None,
        njmax: int | None = None,
        calibration_steps: int = 200,
        device: str = "cpu",
        graph: bool = True,
    ):
        wp, mjw = _import()
        self._wp, self._mjw = wp, mjw
        ot = mjw.OverflowType
        # buffer overflows only (ITERATIONS etc. are also reported there, but are no overflow)
        self._overflow_bits = int(ot.NEFC | ot.NJMAX_NNZ | ot.BROADPHASE | ot.NARROWPHASE)
        self.device = device
        self._use_graph = bool(graph)
        for name, v in (("nconmax", nconmax), ("njmax", njmax)):
            if v is not None and (not isinstance(v, int) or v < 0):
                raise ValueError(f"{name} must be a non-negative int, got {v!r}")
        compiled = compile_robots(robots, disable, mjcf)
        self._init_layout(compiled, worlds_per_robot, torch.float32)
        used = sorted(set(self._wr.tolist()))
        with wp.ScopedDevice(device), _quiet(wp):
            models = {}
            for r in used:
                try:
                    models[r] = mjw.put_model(compiled[r].model)
                except NotImplementedError as exc:
                    raise ValueError(
                        f"robot {compiled[r].robot.name!r}: MuJoCo Warp does not support "
                        f"its model: {exc}"
                    ) from exc
            buckets: dict[tuple, list[int]] = {}
            for r in used:
                sleep = bool(compiled[r].model.opt.enableflags & mujoco.mjtEnableBit.mjENBL_SLEEP)
                key = (_signature(models[r], sleep), compiled[r].robot.options.frame_skip)
                buckets.setdefault(key, []).append(r)
            self._groups: list[_Group] = []
            for (_, frame_skip), rs in buckets.items():
                g = self._make_group(rs, int(frame_skip), models, nconmax, njmax, calibration_steps)
                self._groups.append(g)
            self._chunks = [(g, c) for g in self._groups for c in g.chunks]
            self.reset()

    # --- construction --------------------------------------------------------------------
    def _make_group(self, rs, frame_skip, models, nconmax, njmax, calibration_steps) -> _Group:
        wp = self._wp
        compiled = self.compiled
        per_robot = [np.flatnonzero(self._wr == r) for r in rs]
        counts = {len(w) for w in per_robot}
        if len(counts) == 1:
            # Interleave the robots (local world j runs robot rs[j % k]) so that per-robot
            # parameter rows serve every world through MuJoCo Warp's worldid % rows: the rows,
            # and with them the compiled kernels, do not depend on the number of worlds.
            order = np.stack(per_robot, axis=1).reshape(-1)
            rows_of = list(rs)
        else:
            order = np.concatenate(per_robot)  # one parameter row per world
            rows_of = [int(r) for r in self._wr[order]]
        m = models[rs[0]]
        # Per-world parameters: expand every "*" field in which the group's robots differ.
        for obj_of in (lambda mw: mw, lambda mw: mw.opt):
            for name in _batched_fields(obj_of(m)):
                vals = {r: getattr(obj_of(models[r]), name).numpy() for r in rs}
                first = vals[rs[0]]
                if all(np.array_equal(v, first) for v in vals.values()):
                    continue
                stacked = np.concatenate([vals[r][:1] for r in rows_of], axis=0)
                dtype = getattr(obj_of(m), name).dtype
                setattr(obj_of(m), name, wp.array(stacked, dtype=dtype))
        # Overflow is checked after every step; MuJoCo Warp's own printf would only repeat it.
        m.opt.warn_overflow = 0
        if nconmax is None or njmax is None:
            cal = [calibrate_buffers(compiled[r], calibration_steps) for r in rs]
            nconmax = max(x[0] for x in cal) if nconmax is None else nconmax
            njmax = max(x[1] for x in cal) if njmax is None else njmax
        kin = {}
        for r in rs:
            d = mujoco.MjData(compiled[r].model)
            mujoco.mj_kinematics(compiled[r].model, d)
            kin[r] = (d.geom_xpos.astype(np.float32), d.geom_xmat.astype(np.float32))
        c0 = compiled[rs[0]]
        g = _Group(
            robots=list(rs),
            frame_skip=frame_skip,
            nq=c0.nq,
            nv=c0.nv,
            nu=c0.nu,
            site_ids=c0.site_ids,
            model=m,
            nconmax=int(nconmax),
            njmax=int(njmax),
        )
        # One chunk (Data) per group. Several chunks stepped from a thread pool would use both
        # cores, but concurrent MuJoCo Warp launches on the CPU crash (segfault) with
        # constraints present (measured with warp 1.19 / mujoco_warp 4.0.0).
        robot_of = self._wr[order]
        ch = _Chunk(
            worlds=order,
            geom_xpos0=np.stack([kin[r][0] for r in robot_of]),
            geom_xmat0=np.stack([kin[r][1] for r in robot_of]).reshape(len(order), -1, 3, 3),
        )
        self._build_data(g, ch)
        g.chunks.append(ch)
        return g

    def _build_data(self, g: _Group, ch: _Chunk) -> None:
        """(Re)allocate a chunk's Data for the group's buffer sizes and capture its graphs."""
        wp, mjw = self._wp, self._mjw
        mjm = self.compiled[g.robots[0]].model
        ch.data = mjw.make_data(mjm, nworld=len(ch.worlds), nconmax=g.nconmax, njmax=g.njmax)
        d = ch.data
        # make_data places static geoms (those welded to the world, e.g. a fixed base's
        # marker) from the first robot only; the physics never moves them.
        d.geom_xpos.assign(ch.geom_xpos0)
        d.geom_xmat.assign(ch.geom_xmat0)
        ch.warm = wp.zeros_like(d.qacc_warmstart)
        ch.time = wp.zeros_like(d.time)
        m = g.model

        def step():
            d.overflow.zero_()
            wp.copy(ch.warm, d.qacc_warmstart)
            wp.copy(ch.time, d.time)
            for _ in range(g.frame_skip):
                mjw.step(m, d)
            mjw.kinematics(m, d)  # site_xpos at the new state

        def kinematics():
            mjw.kinematics(m, d)

        ch.step_fn, ch.kin_fn = step, kinematics
        if self._use_graph:
            step()  # compile outside the capture
            for fn, attr in ((step, "graph"), (kinematics, "kin_graph")):
                with wp.ScopedCapture(device=self.device) as cap:
                    fn()
                setattr(ch, attr, cap.graph)

    # --- helpers ---------------------------------------------------------------------------
    def _launch(self, ch: _Chunk, which: str = "step") -> None:
        wp = self._wp
        with wp.ScopedDevice(self.device):
            if self._use_graph:
                wp.capture_launch(ch.graph if which == "step" else ch.kin_graph)
            else:
                (ch.step_fn if which == "step" else ch.kin_fn)()
            wp.synchronize_device(self.device)

    def _pull(self, g: _Group, ch: _Chunk, local: np.ndarray) -> None:
        if len(local) == 0:
            return
        d = ch.data
        w = ch.worlds[local]
        self._qpos[w, : g.nq] = d.qpos.numpy()[local]
        self._qvel[w, : g.nv] = d.qvel.numpy()[local]
        self._site[w, : len(g.site_ids)] = d.site_xpos.numpy()[local][:, g.site_ids]

    def _set_rows(self, arr, local: np.ndarray, rows: np.ndarray) -> None:
        if self.device == "cpu":
            arr.numpy()[local] = rows  # a view of the Warp array
        else:
            a = arr.numpy()
            a[local] = rows
            arr.assign(a)

    @property
    def groups(self) -> list[np.ndarray]:
        """World indices of each group (worlds sharing one MuJoCo Warp model)."""
        return [g.worlds for g in self._groups]

    @property
    def buffer_sizes(self) -> list[tuple[int, int]]:
        """(nconmax, njmax) of each group."""
        return [(g.nconmax, g.njmax) for g in self._groups]

    # --- interface ---------------------------------------------------------------------------
    def reset(self, mask: torch.Tensor | None = None, qpos=None, qvel=None) -> None:
        ids, qp, qv, pos_in_ids, sel = self._reset_selection(mask, qpos, qvel)
        with self._wp.ScopedDevice(self.device):
            for g, ch in self._chunks:
                local = np.flatnonzero(sel[ch.worlds])
                if len(local) == 0:
                    continue
                self._reset_chunk(g, ch, local)
                rows = pos_in_ids[ch.worlds[local]]
                if qp is not None:
                    self._set_rows(ch.data.qpos, local, qp[rows, : g.nq])
                if qv is not None:
                    self._set_rows(ch.data.qvel, local, qv[rows, : g.nv])
                self._launch(ch, "kinematics")
                self._pull(g, ch, local)
        self._ctrl[ids] = 0.0
        self._bad[ids] = False

    def _reset_chunk(self, g: _Group, ch: _Chunk, local: np.ndarray) -> None:
        wp = self._wp
        flags = np.zeros(len(ch.worlds), dtype=bool)
        flags[local] = True
        # qpos = the world's own qpos0 (a per-robot model field where robots differ)
        self._mjw.reset_data(g.model, ch.data, reset=wp.array(flags, dtype=wp.bool))

    def step(self, ctrl: torch.Tensor) -> None:
        c = self._check_ctrl(ctrl)
        clamped = np.clip(c, self._ctrl_lo, self._ctrl_hi)
        for g, ch in self._chunks:
            gc = c[ch.worlds, : g.nu].astype(np.float32)
            gc[self._bad[ch.worlds]] = 0.0
            self._set_rows(ch.data.ctrl, slice(None), gc)
        for _, ch in self._chunks:
            self._launch(ch)
        with self._wp.ScopedDevice(self.device):
            for g, ch in self._chunks:
                self._finish(g, ch, c)
        good = ~self._bad
        self._ctrl[good] = clamped[good]

    def _finish(self, g: _Group, ch: _Chunk, c: np.ndarray) -> None:
        """Overflow check (grow and redo), bad-world check and copy-out of one chunk."""
        for attempt in range(6):
            if not (ch.data.overflow.numpy() & self._overflow_bits).any():
                break
            if attempt == 5:
                raise RuntimeError(
                    f"MuJoCo Warp buffers still overflow at nconmax={g.nconmax}, "
                    f"njmax={g.njmax} for robots {self._names(g)}"
                )
            self._grow(g, ch)
            gc = c[ch.worlds, : g.nu].astype(np.float32)
            gc[self._bad[ch.worlds]] = 0.0
            self._set_rows(ch.data.ctrl, slice(None), gc)
            self._launch(ch)
        d = ch.data
        bad_before = self._bad[ch.worlds]
        q, v = d.qpos.numpy(), d.qvel.numpy()
        with np.errstate(invalid="ignore"):
            ok = (np.abs(q) < _MAXVAL).all(axis=1) & (np.abs(v) < _MAXVAL).all(axis=1)
        self._bad[ch.worlds[~ok]] = True
        if (~ok).any():
            # keep non-finite numbers out of the shared buffers: park these worlds at their
            # initial state (they stay frozen in the tensors and reported until reset)
            self._reset_chunk(g, ch, np.flatnonzero(~ok))
        self._pull(g, ch, np.flatnonzero(ok & ~bad_before))

    def _grow(self, g: _Group, ch: _Chunk) -> None:
        """Enlarge a group's buffers after an overflow and restore the chunk's pre-step state."""
        d = ch.data
        n = len(ch.worlds)
        ncand = max(int(d.ncollision.numpy()[0]), int(d.nacon.numpy()[0]))
        nefc = int(d.nefc.numpy().max())
        old = (g.nconmax, g.njmax)
        g.nconmax = max(g.nconmax, math.ceil(ncand / n * _MARGIN) + 1)
        g.njmax = max(g.njmax, math.ceil(nefc * _MARGIN) + 1)
        if (g.nconmax, g.njmax) == old:
            g.nconmax, g.njmax = 2 * g.nconmax + 1, 2 * g.njmax + 1
        warnings.warn(
            f"MuJoCo Warp buffers overflowed for robots {self._names(g)}: growing "
            f"(nconmax, njmax) from {old} to {(g.nconmax, g.njmax)} and redoing the step; "
            f"pass nconmax=/njmax= to size them up front",
            RuntimeWarning,
            stacklevel=4,
        )
        warm = ch.warm.numpy().copy()
        time = ch.time.numpy().copy()
        with _quiet(self._wp):
            self._build_data(g, ch)
        d = ch.data
        d.qpos.assign(self._qpos[ch.worlds, : g.nq].astype(np.float32))
        d.qvel.assign(self._qvel[ch.worlds, : g.nv].astype(np.float32))
        d.qacc_warmstart.assign(warm)
        d.time.assign(time)

    def _names(self, g: _Group) -> str:
        names = [self.robots[r].name for r in g.robots]
        return ", ".join(names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")
