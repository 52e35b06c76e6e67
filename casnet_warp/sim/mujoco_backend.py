"""MuJoCo C behind the :class:`~casnet_warp.sim.base.Simulator` interface, on all cores.

Each robot is compiled from its MJCF (:func:`robots.mjcf.to_mjcf`) into its own ``MjModel``.
Worlds are stepped by :class:`mujoco.batch.Batch` over per-simulation state rows: one ``Batch``
per group of robots whose models give ``MjData`` the same layout (same sizes) and the same
``frame_skip`` (cut into pieces, one thread each, stepped by a Python thread pool when
``nthread > 1``: see :class:`MujocoSimulator`), each simulation running on its own robot's
model (``Batch.set_models``). ``Batch`` is bit-identical to a loop of ``mj_step`` over one
``MjData`` per world at any thread count. It is as fast as ``mujoco.rollout`` (docs/sim.md,
"MuJoCo C backend: why mujoco.batch"), keeps the state in place between calls (``rollout``
copies it in and out and cannot give ``site_xpos`` at the new state) and reports failing
simulations one by one.

State is float64 (MuJoCo's ``mjtNum``): ``qpos``, ``qvel``, ``ctrl`` and ``site_xpos`` are
padded torch tensors over numpy buffers (see :mod:`casnet_warp.sim.base`), refreshed after every
``step``/``reset``. They are outputs: change the state through ``reset(qpos=..., qvel=...)``.

Controls: ``step(ctrl)`` hands the raw control to MuJoCo, which clamps it to each actuator's
``ctrlrange`` (the MJCF sets ``ctrllimited``); ``self.ctrl`` shows the clamped values.

Non-finite or exploding worlds: MuJoCo detects them (``mjWARN_BADQPOS``/``BADQVEL``/
``BADQACC``) and resets such a world on its own; this backend instead keeps the world's state
from before the step, freezes it (it is no longer stepped) and lists it in ``bad_worlds()``
until it is reset. MuJoCo prints its own one-line warning when that happens.
"""

from __future__ import annotations

import os
import re
import threading
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import mujoco
import numpy as np
import torch
from mujoco import batch as mj_batch

from casnet_warp.sim.base import Simulator, expand_worlds
from robots.model import Robot

__all__ = ["MujocoSimulator", "MujocoWorld", "RobotModel", "compile_robots", "group_key"]

#: With several threads, the worlds are cut into about this many pieces per thread, taken by
#: the threads in turn (a thread the OS deschedules on a shared machine then holds up one piece).
CHUNKS_PER_THREAD = 4

_BAD_WARNINGS = (
    int(mujoco.mjtWarning.mjWARN_BADQPOS),
    int(mujoco.mjtWarning.mjWARN_BADQVEL),
    int(mujoco.mjtWarning.mjWARN_BADQACC),
)


@dataclass
class RobotModel:
    """One robot compiled by MuJoCo, with the indices the padded layout needs.

    Attributes:
        robot: the morphology.
        xml: the MJCF text the model was compiled from.
        model: the compiled ``mujoco.MjModel``.
        site_ids: (nsite,) MuJoCo site ids of the limb tip sites, in ``Robot.limbs`` order.
        ctrl_lo, ctrl_hi: (nu,) control clamp per actuator (``-inf``/``inf`` if not limited).
    """

    robot: Robot
    xml: str
    model: mujoco.MjModel
    site_ids: np.ndarray
    ctrl_lo: np.ndarray
    ctrl_hi: np.ndarray

    @property
    def nq(self) -> int:
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        return int(self.model.nv)

    @property
    def nu(self) -> int:
        return int(self.model.nu)

    @property
    def nsite(self) -> int:
        return len(self.site_ids)


def compile_robots(
    robots: Sequence[Robot],
    disable: Iterable[str] = (),
    mjcf: Sequence[str] | None = None,
) -> list[RobotModel]:
    """Compile each robot's MJCF and check it matches the padded layout of ``base.py``.

    Args:
        robots: the robots.
        disable: MJCF ``<option><flag>`` names to disable (see :func:`robots.mjcf.to_mjcf`),
            e.g. ``("limit", "frictionloss")``; ignored where ``mjcf`` is given.
        mjcf: optional MJCF text per robot replacing :func:`robots.mjcf.to_mjcf` (it must use
            the generated names: hinge ``"<link>_joint"`` in ``Robot.links`` order, free joint
            first for a floating base, one actuator per actuated link, tip sites).

    Returns:
        One :class:`RobotModel` per robot.
    """
    from robots.mjcf import to_mjcf

    robots = list(robots)
    if not robots:
        raise ValueError("need at least one robot")
    if mjcf is not None and len(mjcf) != len(robots):
        raise ValueError(f"mjcf has {len(mjcf)} entries for {len(robots)} robots")
    disable = tuple(disable)
    out = []
    for i, robot in enumerate(robots):
        if not isinstance(robot, Robot):
            raise TypeError(f"robots[{i}] is a {type(robot).__name__}, not a robots.model.Robot")
        xml = to_mjcf(robot, disable=disable) if mjcf is None else mjcf[i]
        try:
            model = mujoco.MjModel.from_xml_string(xml)
        except ValueError as exc:
            raise ValueError(f"MJCF of robot {robot.name!r} does not compile: {exc}") from exc
        nq = robot.dof + (7 if robot.base.floating else 0)
        nv = robot.dof + (6 if robot.base.floating else 0)
        if (model.nq, model.nv, model.nu) != (nq, nv, robot.nu):
            raise ValueError(
                f"MJCF of robot {robot.name!r} has nq={model.nq}, nv={model.nv}, nu={model.nu}; "
                f"the robot needs nq={nq}, nv={nv}, nu={robot.nu}"
            )
        site_ids = []
        for limb in robot.limbs:
            sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, limb.tip_site)
            if sid < 0:
                raise ValueError(f"MJCF of robot {robot.name!r} has no site {limb.tip_site!r}")
            site_ids.append(sid)
        limited = model.actuator_ctrllimited.astype(bool)
        lo = np.where(limited, model.actuator_ctrlrange[:, 0], -np.inf)
        hi = np.where(limited, model.actuator_ctrlrange[:, 1], np.inf)
        out.append(RobotModel(robot, xml, model, np.asarray(site_ids, dtype=np.int64), lo, hi))
    return out


# Sizes of model-only data (names, custom text, keyframes, user fields, render assets): models
# differing only in these still give MjData the same layout.
_MODEL_ONLY_SIZES = re.compile(
    r"^n(names.*|text.*|paths|buffer|numeric.*|tuple.*|key|user_.*|tex.*|mat|skin.*)$"
)


def group_key(model: mujoco.MjModel) -> tuple[int, ...]:
    """The sizes of a model that shape its ``MjData``: models with equal keys can share one
    ``mujoco.batch.Batch`` (which checks the layout itself too)."""
    names = sorted(
        n
        for n in dir(model)
        if n.startswith("n")
        and isinstance(getattr(model, n), int)
        and not _MODEL_ONLY_SIZES.match(n)
    )
    return tuple(int(getattr(model, n)) for n in names)


class _PaddedState:
    """Padded per-world tensors shared by the MuJoCo-based backends (see ``base.py``):
    ``qpos`` (nworld, nq_max), ``qvel`` (nworld, nv_max), ``ctrl`` (nworld, nu_max),
    ``site_xpos`` (nworld, nsite_max, 3) in the backend's dtype; ``world_robot``, ``nq``,
    ``nv``, ``nu``, ``nsite`` (nworld,) long."""

    def _init_layout(
        self, compiled: list[RobotModel], worlds_per_robot, dtype: torch.dtype
    ) -> None:
        self.compiled = compiled
        self.robots = [c.robot for c in compiled]
        wr = np.asarray(expand_worlds(self.robots, worlds_per_robot), dtype=np.int64)
        self._wr = wr
        self.nworld = len(wr)
        self._nq, self._nv, self._nu, self._nsite = (
            np.asarray([getattr(c, a) for c in compiled], dtype=np.int64)[wr]
            for a in ("nq", "nv", "nu", "nsite")
        )
        nq_max, nv_max = int(self._nq.max()), int(self._nv.max())
        nu_max, ns_max = int(self._nu.max()), int(self._nsite.max())
        npd = torch.empty(0, dtype=dtype).numpy().dtype
        self._qpos = np.zeros((self.nworld, nq_max), dtype=npd)
        self._qvel = np.zeros((self.nworld, nv_max), dtype=npd)
        self._ctrl = np.zeros((self.nworld, nu_max), dtype=npd)
        self._site = np.zeros((self.nworld, ns_max, 3), dtype=npd)
        self.qpos = torch.from_numpy(self._qpos)
        self.qvel = torch.from_numpy(self._qvel)
        self.ctrl = torch.from_numpy(self._ctrl)
        self.site_xpos = torch.from_numpy(self._site)
        self.world_robot = torch.from_numpy(wr.copy())
        self.nq = torch.from_numpy(self._nq.copy())
        self.nv = torch.from_numpy(self._nv.copy())
        self.nu = torch.from_numpy(self._nu.copy())
        self.nsite = torch.from_numpy(self._nsite.copy())
        lo = np.full((self.nworld, max(nu_max, 1)), -np.inf)[:, :nu_max]
        hi = np.full((self.nworld, max(nu_max, 1)), np.inf)[:, :nu_max]
        for w, r in enumerate(wr):
            c = compiled[r]
            lo[w, : c.nu] = c.ctrl_lo
            hi[w, : c.nu] = c.ctrl_hi
        self._ctrl_lo, self._ctrl_hi = lo, hi
        self._bad = np.zeros(self.nworld, dtype=bool)

    # --- input checks ------------------------------------------------------------------
    def _mask_ids(self, mask) -> np.ndarray:
        if mask is None:
            return np.arange(self.nworld)
        m = torch.as_tensor(mask).detach().cpu().numpy()
        if m.dtype != np.bool_ or m.shape != (self.nworld,):
            raise ValueError(
                f"mask must be a bool tensor of shape ({self.nworld},), got {m.dtype} {m.shape}"
            )
        return np.flatnonzero(m)

    def _rows(self, value, ids: np.ndarray, width: int, what: str) -> np.ndarray | None:
        """Rows of ``value`` for worlds ``ids``: accepts (len(ids), width) or (nworld, width)."""
        if value is None:
            return None
        v = torch.as_tensor(value).detach().cpu().to(torch.float64).numpy()
        if v.ndim != 2 or v.shape[1] != width or v.shape[0] not in (len(ids), self.nworld):
            raise ValueError(
                f"{what} must have shape ({len(ids)}, {width}) (masked worlds) or "
                f"({self.nworld}, {width}) (all worlds), got {tuple(v.shape)}"
            )
        if v.shape[0] == self.nworld and len(ids) != self.nworld:
            v = v[ids]
        lengths = (self._nq if what == "qpos" else self._nv)[ids]
        for k in range(len(ids)):
            if not np.isfinite(v[k, : lengths[k]]).all():
                w = int(ids[k])
                raise ValueError(
                    f"{what} for world {w} ({self.robots[self._wr[w]].name}) is not finite"
                )
        return v

    def _reset_selection(self, mask, qpos, qvel):
        """What a batched ``reset`` needs: the worlds ``ids``, their checked ``qpos`` and
        ``qvel`` rows (or None), ``row`` (each world's row in them, -1 if not reset) and
        ``sel`` (nworld,) bool."""
        ids = self._mask_ids(mask)
        qp = self._rows(qpos, ids, self._qpos.shape[1], "qpos")
        qv = self._rows(qvel, ids, self._qvel.shape[1], "qvel")
        row = np.full(self.nworld, -1, dtype=np.int64)
        row[ids] = np.arange(len(ids))
        sel = np.zeros(self.nworld, dtype=bool)
        sel[ids] = True
        return ids, qp, qv, row, sel

    def _check_ctrl(self, ctrl) -> np.ndarray:
        c = torch.as_tensor(ctrl).detach().cpu().to(torch.float64).numpy()
        if c.shape != self._ctrl.shape:
            raise ValueError(
                f"ctrl must have shape {tuple(self._ctrl.shape)} (nworld, nu_max), got {c.shape}"
            )
        valid = np.arange(c.shape[1])[None, :] < self._nu[:, None]
        bad = ~np.isfinite(c) & valid
        if bad.any():
            w = int(np.flatnonzero(bad.any(axis=1))[0])
            raise ValueError(f"ctrl for world {w} ({self.robots[self._wr[w]].name}) is not finite")
        return np.where(valid, c, 0.0)

    def bad_worlds(self) -> list[tuple[int, str]]:
        return [(int(w), self.robots[self._wr[w]].name) for w in np.flatnonzero(self._bad)]


@dataclass
class _Group:
    worlds: np.ndarray  # (n,) global world indices
    batch: mj_batch.Batch
    frame_skip: int
    nq: int
    nv: int
    nu: int
    site_ids: np.ndarray  # (n, nsite) per-world tip site ids (robots of a group may differ)
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    site_xpos: np.ndarray
    time: np.ndarray


class MujocoSimulator(_PaddedState, Simulator):
    """MuJoCo C on all cores: one ``mujoco.batch.Batch`` per group of same-sized models.

    Args:
        robots: the robots (a mixed list).
        worlds_per_robot: worlds of each robot (an int for all, or one per robot).
        nthread: threads stepping the worlds (default ``os.cpu_count()``). With more than
            one, every group is cut into pieces of at most ``nworld / (nthread *
            CHUNKS_PER_THREAD)`` worlds, each a one-thread ``Batch``, and ``nthread`` Python
            threads (``Batch`` releases the GIL) take the pieces in turn, largest first: the
            crawlers' 12 groups of 2-6 worlds then share one parallel region per step instead
            of 12 hand-offs to a ``Batch`` pool, each waiting for its slowest world
            (``benchmarks/crawler_throughput.py``). Results do not depend on it (``Batch`` is
            bit-identical at any thread count).
        disable: MJCF option flags to disable, e.g. ``("limit", "frictionloss")``.
        mjcf: optional MJCF text per robot replacing :func:`robots.mjcf.to_mjcf`.

    Tensors: float64, padded (:class:`_PaddedState`).
    """

    def __init__(
        self,
        robots: Sequence[Robot],
        worlds_per_robot: int | Sequence[int] = 1,
        *,
        nthread: int | None = None,
        disable: Iterable[str] = (),
        mjcf: Sequence[str] | None = None,
    ):
        compiled = compile_robots(robots, disable, mjcf)
        self._init_layout(compiled, worlds_per_robot, torch.float64)
        self.nthread = int(nthread or os.cpu_count() or 1)
        if self.nthread < 1:
            raise ValueError(f"nthread must be >= 1, got {nthread}")
        buckets: dict[tuple, list[int]] = {}
        for w, r in enumerate(self._wr):
            c = compiled[r]
            buckets.setdefault((group_key(c.model), c.robot.options.frame_skip), []).append(w)
        self._groups: list[_Group] = []
        pieces = []
        piece = max(1, -(-self.nworld // (self.nthread * CHUNKS_PER_THREAD)))
        for (_, frame_skip), worlds in buckets.items():
            n = 1 if self.nthread == 1 else -(-len(worlds) // piece)
            pieces += [(frame_skip, p) for p in np.array_split(np.asarray(worlds), n)]
        pieces.sort(key=lambda fp: -len(fp[1]))  # largest first: the threads finish together
        for frame_skip, worlds in pieces:
            worlds = np.asarray(worlds, dtype=np.int64)
            models = [compiled[self._wr[w]].model for w in worlds]
            b = mj_batch.Batch(models[0], nsim=len(worlds), nthread=1)
            b.set_models(models)
            c0 = compiled[self._wr[worlds[0]]]
            sites = np.stack([compiled[self._wr[w]].site_ids for w in worlds])
            self._groups.append(
                _Group(
                    worlds=worlds,
                    batch=b,
                    frame_skip=int(frame_skip),
                    nq=c0.nq,
                    nv=c0.nv,
                    nu=c0.nu,
                    site_ids=sites,
                    qpos=b.bind("qpos"),
                    qvel=b.bind("qvel"),
                    ctrl=b.bind("ctrl"),
                    site_xpos=b.bind("site_xpos"),
                    time=b.bind("time"),
                )
            )
        self._pool = (ThreadPoolExecutor(max_workers=self.nthread - 1)
                      if self.nthread > 1 and len(self._groups) > 1 else None)
        self._lock = threading.Lock()
        self.reset()

    @property
    def groups(self) -> list[np.ndarray]:
        """World indices of each batch (robots stepped together)."""
        return [g.worlds for g in self._groups]

    def _pull(self, g: _Group, local: np.ndarray) -> None:
        """Copy the group's state of local worlds ``local`` into the padded tensors."""
        if len(local) == 0:
            return
        w = g.worlds[local]
        self._qpos[w, : g.nq] = g.qpos[local]
        self._qvel[w, : g.nv] = g.qvel[local]
        ns = g.site_ids.shape[1]
        self._site[w, :ns] = np.take_along_axis(
            g.site_xpos[local], g.site_ids[local][:, :, None], axis=1
        )

    def reset(self, mask: torch.Tensor | None = None, qpos=None, qvel=None) -> None:
        ids, qp, qv, pos_in_ids, sel = self._reset_selection(mask, qpos, qvel)
        for g in self._groups:
            local = np.flatnonzero(sel[g.worlds])
            if len(local) == 0:
                continue
            rows = pos_in_ids[g.worlds[local]]
            g.batch.reset(local, stage=mujoco.mjtStage.mjSTAGE_NONE)
            if qp is not None:
                g.qpos[local] = qp[rows, : g.nq]
            if qv is not None:
                g.qvel[local] = qv[rows, : g.nv]
            g.batch.warning[:, _BAD_WARNINGS, 1] = 0
            g.batch.forward(local, stage=mujoco.mjtStage.mjSTAGE_POS)
            bad = g.batch.warning[local][:, _BAD_WARNINGS, 1].any(axis=1)
            self._bad[g.worlds[local]] = bad
            if bad.any():
                # MuJoCo rejected (and reset) these states: show them as given, frozen
                w = g.worlds[local[bad]]
                if qp is not None:
                    self._qpos[w, : g.nq] = qp[rows[bad], : g.nq]
                if qv is not None:
                    self._qvel[w, : g.nv] = qv[rows[bad], : g.nv]
            self._pull(g, local[~bad])
        self._ctrl[ids] = 0.0

    def step(self, ctrl: torch.Tensor) -> None:
        c = self._check_ctrl(ctrl)
        self._ctrl[~self._bad] = np.clip(c, self._ctrl_lo, self._ctrl_hi)[~self._bad]
        if self._pool is None:
            for g in self._groups:
                self._step_group(g, c)
            return
        todo = iter(self._groups)

        def work() -> None:
            while True:
                with self._lock:
                    g = next(todo, None)
                if g is None:
                    return
                self._step_group(g, c)

        futures = [self._pool.submit(work) for _ in range(1, self.nthread)]
        work()
        for f in futures:
            f.result()

    def _step_group(self, g: _Group, c: np.ndarray) -> None:
        # Groups own disjoint rows of the padded arrays, so threads may run them at once.
        local = np.flatnonzero(~self._bad[g.worlds])
        if len(local) == 0:
            return
        g.ctrl[local] = c[g.worlds[local], : g.nu]
        warn = g.batch.warning
        warn[:, _BAD_WARNINGS, 1] = 0
        failed = np.zeros(0, dtype=np.int64)
        try:
            g.batch.step(local, nstep=g.frame_skip, stage=mujoco.mjtStage.mjSTAGE_POS)
        except mj_batch.SimulationError as exc:
            failed = np.asarray(exc.ids, dtype=np.int64)
        bad = warn[local][:, _BAD_WARNINGS, 1].any(axis=1)
        bad |= np.isin(local, failed)
        if bad.any():
            # MuJoCo reset these worlds; keep their pre-step state frozen instead.
            self._bad[g.worlds[local[bad]]] = True
            local = local[~bad]
        self._pull(g, local)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __del__(self):
        pool = getattr(self, "_pool", None)
        if pool is not None:
            pool.shutdown(wait=False)


class MujocoWorld(_PaddedState, Simulator):
    """One world of one robot on MuJoCo C: ``mj_step`` on one ``MjData`` in the calling thread.

    The single-robot gymnasium env's simulator. :class:`MujocoSimulator` hands every call to a
    ``mujoco.batch.Batch`` thread pool, which costs several times a one-world step of the small
    models here (docs/sim.md, "MuJoCo C backend: why mujoco.batch"). The results are the same
    bit for bit (a ``Batch`` is a loop of ``mj_step`` over state rows;
    ``tests/test_single_fast.py``), and so are the semantics: controls clamped by MuJoCo,
    ``site_xpos`` at the new state, a world whose step raises MuJoCo's bad-state warnings
    keeps its pre-step state, is frozen and listed by :meth:`bad_worlds` until reset.

    Args:
        robot: the robot.
        disable: MJCF option flags to disable (see :func:`compile_robots`).
        mjcf: optional MJCF text replacing :func:`robots.mjcf.to_mjcf`.

    Tensors (float64, views of numpy buffers refreshed after every ``step``/``reset``):
    ``qpos`` (1, nq), ``qvel`` (1, nv), ``ctrl`` (1, nu), ``site_xpos`` (1, nsite, 3).
    """

    def __init__(self, robot: Robot, *, disable: Iterable[str] = (), mjcf: str | None = None):
        compiled = compile_robots([robot], disable, None if mjcf is None else [mjcf])
        self._init_layout(compiled, 1, torch.float64)
        c = compiled[0]
        self.model = c.model
        self.data = mujoco.MjData(c.model)
        self.frame_skip = int(robot.options.frame_skip)
        self._site_ids = c.site_ids
        self._lo, self._hi = c.ctrl_lo, c.ctrl_hi
        # views into the MjData (its buffers live as long as it does)
        d = self.data
        self._d_qpos, self._d_qvel, self._d_ctrl = d.qpos, d.qvel, d.ctrl
        self._d_site = d.site_xpos
        self._warn_stats = [d.warning[i] for i in _BAD_WARNINGS]
        self._ctrl_row = self._ctrl[0]
        self.reset()

    def reset(self, mask: torch.Tensor | None = None, qpos=None, qvel=None) -> None:
        ids = self._mask_ids(mask)
        if len(ids) == 0:
            return
        qp = self._rows(qpos, ids, self._qpos.shape[1], "qpos")
        qv = self._rows(qvel, ids, self._qvel.shape[1], "qvel")
        self.reset_row(None if qp is None else qp[0], None if qv is None else qv[0])

    def reset_row(self, qpos: np.ndarray | None = None, qvel: np.ndarray | None = None) -> bool:
        """:meth:`reset` of the world to rows already checked, without torch: ``qpos`` (nq,)
        and ``qvel`` (nv,) finite float64 (None: the model's default). Returns whether MuJoCo
        rejected the state (the world is then bad, frozen until the next reset). Used by the
        single-robot env."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        if qpos is not None:
            self._d_qpos[:] = qpos[: m.nq]
        if qvel is not None:
            self._d_qvel[:] = qvel[: m.nv]
        self._clear_warnings()
        # as Batch.forward: MuJoCo's state checks, then the position stages
        mujoco.mj_checkPos(m, d)
        mujoco.mj_checkVel(m, d)
        mujoco.mj_fwdPosition(m, d)
        bad = self._warned()
        self._bad[0] = bad
        if bad:
            if qpos is not None:
                self._qpos[0] = qpos
            if qvel is not None:
                self._qvel[0] = qvel
        else:
            self._pull()
        self._ctrl[0] = 0.0
        return bad

    def _clear_warnings(self) -> None:
        for w in self._warn_stats:
            w.number = 0

    def _warned(self) -> bool:
        for w in self._warn_stats:
            if w.number:
                return True
        return False

    def _pull(self) -> None:
        self._qpos[0] = self._d_qpos
        self._qvel[0] = self._d_qvel
        self._site[0] = self._d_site[self._site_ids]

    def step(self, ctrl: torch.Tensor) -> None:
        self.step_row(self._check_ctrl(ctrl)[0])

    def step_row(self, ctrl: np.ndarray) -> bool:
        """:meth:`step` for controls already checked: ``ctrl`` (nu,) finite float64. Returns
        whether the world is bad (frozen) after the step."""
        if self._bad[0]:
            return True
        m, d = self.model, self.data
        np.minimum(np.maximum(ctrl, self._lo), self._hi, out=self._ctrl_row)
        self._d_ctrl[:] = ctrl
        self._clear_warnings()
        mujoco.mj_step(m, d, self.frame_skip)
        if self._warned():
            # MuJoCo reset the data; keep the pre-step state frozen instead (as MujocoSimulator)
            self._bad[0] = True
            return True
        mujoco.mj_kinematics(m, d)
        self._pull()
        return False
