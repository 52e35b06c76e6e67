"""What the two Warp simulators share: stepping a batch of worlds in chunks on threads
(optionally replayed from captured CPU graphs), health reporting and the rollout hooks.

:class:`~casnet_warp.sim.warp_backend.WarpSimulator` (fixed base) and
:class:`~casnet_warp.sim.warp_legged.LeggedWarpSimulator` (floating base) derive from
:class:`WarpBatch`; each provides its step kernel (``self._k.step``, from
:func:`casnet_warp.sim.kernels.step.step_kernel`), the kernel's arguments over a range of
worlds (``_step_args(lo, hi)``) and its differentiable ``rollout``.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch
import warp as wp

from casnet_warp.sim.autograd import run_rollout, time_forward_backward
from casnet_warp.sim.base import SimulationError, Simulator


def warp_device(device) -> str:
    """Warp's name of ``device`` (a torch device or a name: ``"cpu"``, ``"cuda"``,
    ``"cuda:1"``), checked to exist here."""
    name = str(device)
    try:
        return str(wp.get_device(name))
    except Exception as exc:  # Warp raises a bare RuntimeError / ValueError
        raise ValueError(f"device {name!r} is not available to Warp on this machine: {exc}") \
            from None

#: Below this many worlds per thread the hand-off to a second thread (tens of microseconds per
#: step) outweighs what it saves (a world-step costs about a microsecond).
MIN_WORLDS_PER_THREAD = 64
#: With several threads, the batch is cut into this many chunks per thread, taken by the
#: threads in turn: a thread that the OS deschedules (a shared machine) then delays only its
#: current chunk instead of half of the step.
CHUNKS_PER_THREAD = 4


class WarpBatch(Simulator):
    """Chunked, threaded stepping of a Warp simulator's batch (a base class).

    Warp releases the GIL while a kernel runs and every world is one Warp thread with no
    cross-world reads, so the worlds can be cut into contiguous chunks stepped by several
    CPU threads; the result does not depend on the split. Subclasses set ``nworld``,
    ``nu_max``, ``nsite_max``, ``robots``, ``world_robot``, call :meth:`_set_kernels` (the
    kernels, ``max_qvel``, ``raise_on_bad``) and :meth:`_alloc_state` (the state arrays and
    their torch views), then :meth:`_init_stepping`.
    """

    def _set_kernels(self, kernels, max_qvel: float, raise_on_bad: bool) -> None:
        """The velocity clamp, the health policy and the built kernels (``_k``, their scalar
        ``_S`` and its torch dtype)."""
        self.max_qvel = float(max_qvel)
        if not self.max_qvel > 0:
            raise ValueError(f"max_qvel must be positive, got {max_qvel!r}")
        self.raise_on_bad = bool(raise_on_bad)
        self._k = kernels
        self._S = kernels.scalar
        self._torch_dtype = torch.float32 if self.dtype == "float32" else torch.float64

    def _alloc_state(self, nq: int, nv: int) -> None:
        """Zeroed state arrays (``nq`` positions, ``nv`` velocities per world), controls,
        health flags, constraint warm starts and sites, and their torch / numpy views."""
        nw, S = self.nworld, self._S
        self._qpos = wp.zeros((nw, nq), dtype=S, device=self.wp_device)
        self._qvel = wp.zeros((nw, nv), dtype=S, device=self.wp_device)
        self._ctrl_in = wp.zeros((nw, self.nu_max), dtype=S, device=self.wp_device)
        self._ctrl = wp.zeros((nw, self.nu_max), dtype=S, device=self.wp_device)
        self._bad = wp.zeros(nw, dtype=int, device=self.wp_device)
        self._cls = wp.zeros(nw, dtype=wp.vec3i, device=self.wp_device)  # constraint warm start
        self._site = wp.zeros((nw, self.nsite_max), dtype=self._k.vec3, device=self.wp_device)
        self.qpos = wp.to_torch(self._qpos)
        self.qvel = wp.to_torch(self._qvel)
        self.ctrl = wp.to_torch(self._ctrl)
        self._ctrl_in_t = wp.to_torch(self._ctrl_in)
        self._bad_t = wp.to_torch(self._bad)
        # numpy views alias the arrays on the CPU only (step_row's fast path)
        on_cpu = self.wp_device == "cpu"
        self._ctrl_in_np = self._ctrl_in.numpy() if on_cpu else None
        self._bad_np = self._bad.numpy() if on_cpu else None
        self.site_xpos = wp.to_torch(self._site)

    # --- reset ---------------------------------------------------------------------------------
    def _state_layout(self) -> tuple:
        """``(state, name, width, valid, default)`` of qpos and of qvel: the (nworld, width)
        torch view, its (nworld, width) bool mask of real entries and its reset value
        (nworld, width) (None: zeros). Abstract: each Warp simulator gives its layout."""
        raise NotImplementedError

    def _positions(self) -> None:
        """Recompute what follows from qpos alone (sites, link frames). Abstract: each Warp
        simulator launches its own kinematics kernel."""
        raise NotImplementedError

    def _rows(self, x, mask: torch.Tensor, name: str, width: int) -> torch.Tensor:
        """``x`` as the rows of the masked worlds: accepts (nworld, width) or (masked, width)."""
        t = torch.as_tensor(x, dtype=self._torch_dtype)
        nm = int(mask.sum())
        if t.ndim != 2 or t.shape[1] != width or t.shape[0] not in (self.nworld, nm):
            raise ValueError(
                f"{name} must have shape ({self.nworld}, {width}) or ({nm}, {width}) for the "
                f"masked worlds, got {tuple(t.shape)}"
            )
        return t[mask] if t.shape[0] == self.nworld and nm != self.nworld else t

    def reset(self, mask: torch.Tensor | None = None, qpos=None, qvel=None) -> None:
        if mask is None:
            mask = torch.ones(self.nworld, dtype=torch.bool)
        else:
            mask = torch.as_tensor(mask, dtype=torch.bool)
            if mask.shape != (self.nworld,):
                raise ValueError(f"mask must have shape ({self.nworld},), got {tuple(mask.shape)}")
        layout = zip(self._state_layout(), (qpos, qvel), strict=True)
        for (state, name, width, valid, default), val in layout:
            if val is None:
                state[mask] = 0.0 if default is None else default[mask]
                continue
            t = self._rows(val, mask, name, width)
            state[mask] = torch.where(valid[mask], t, torch.zeros((), dtype=t.dtype))
        self.ctrl[mask] = 0.0
        self._bad_t[mask] = 0
        wp.to_torch(self._cls)[mask] = 0
        self._positions()

    def _init_stepping(self, nthread: int | None, capture: bool) -> None:
        """Cut the batch into chunks for ``nthread`` threads (default: 2, or the CPU count
        if smaller, with at least ``2 * MIN_WORLDS_PER_THREAD`` worlds, else 1)."""
        nw = self.nworld
        if self.wp_device != "cpu":  # a GPU runs the whole batch in one launch
            nthread = 1
        if nthread is None:
            cpus = os.cpu_count() or 1
            nthread = min(2, cpus) if nw >= 2 * MIN_WORLDS_PER_THREAD else 1
        self.nthread = max(1, min(int(nthread), nw))
        nchunk = 1 if self.nthread == 1 else min(self.nthread * CHUNKS_PER_THREAD, nw)
        bounds = np.linspace(0, nw, nchunk + 1).round().astype(int)
        self._chunks = [(int(bounds[i]), int(bounds[i + 1])) for i in range(nchunk)]
        self._chunk_args = [self._step_args(lo, hi) for lo, hi in self._chunks]
        self._chunk_lock = threading.Lock()
        self._pool = ThreadPoolExecutor(max_workers=self.nthread - 1) if self.nthread > 1 else None
        self._capture = bool(capture)
        self._graphs: list | None = None

    def _step_args(self, lo: int, hi: int) -> list:
        """The step kernel's arguments over worlds [lo, hi) (views of the full arrays).
        Abstract: each Warp simulator passes its own arrays."""
        raise NotImplementedError

    # ------------------------------------------------------------------ stepping
    def step(self, ctrl: torch.Tensor) -> None:
        """Advance every world by ``frame_skip`` physics steps holding ``ctrl``.

        Args:
            ctrl: (nworld, nu_max) controls, clamped to each actuator's ctrlrange; padded
                columns are ignored.
        """
        ctrl = torch.as_tensor(ctrl)
        if ctrl.shape != (self.nworld, self.nu_max):
            raise ValueError(
                f"ctrl must have shape ({self.nworld}, {self.nu_max}), got {tuple(ctrl.shape)}"
            )
        self._ctrl_in_t.copy_(ctrl)
        self._launch_step()

    def step_row(self, ctrl: np.ndarray) -> bool:
        """:meth:`step` of a one-world simulator for controls already checked, without torch:
        ``ctrl`` (nu,) finite numpy. Returns whether the world is bad (frozen) after the
        step. Used by the single-robot env."""
        if self.nworld != 1:
            raise ValueError(f"step_row needs a one-world simulator, this one has {self.nworld}")
        if self._ctrl_in_np is None:  # a GPU: through the torch views
            self._ctrl_in_t[0, : ctrl.shape[0]] = torch.as_tensor(ctrl, dtype=self._torch_dtype)
            self._launch_step()
            return bool(self._bad_t[0])
        self._ctrl_in_np[0, : ctrl.shape[0]] = ctrl
        self._launch_step()
        return bool(self._bad_np[0])

    def _launch_step(self) -> None:
        if self._capture and self._graphs is None:
            # Compile before capturing (loading a module inside a capture is not allowed).
            wp.load_module(self._k.step.module, device=self.wp_device)
            self._capture_graphs()
        if self._pool is None:
            self._launch_chunk(0)
        else:
            todo = iter(range(len(self._chunks)))
            futures = [self._pool.submit(self._work, todo) for _ in range(1, self.nthread)]
            self._work(todo)
            for f in futures:
                f.result()
        if self.raise_on_bad:
            self.check()

    def _capture_graphs(self) -> None:
        graphs = []
        for i, (lo, hi) in enumerate(self._chunks):
            with wp.ScopedCapture(device=self.wp_device) as cap:
                wp.launch(self._k.step, dim=hi - lo, inputs=self._chunk_args[i],
                          device=self.wp_device)
            graphs.append(cap.graph)
        self._graphs = graphs

    def _launch_chunk(self, i: int) -> None:
        if self._graphs is not None:
            wp.capture_launch(self._graphs[i])
            return
        lo, hi = self._chunks[i]
        wp.launch(self._k.step, dim=hi - lo, inputs=self._chunk_args[i], device=self.wp_device)

    def _work(self, todo) -> None:
        while True:
            with self._chunk_lock:
                i = next(todo, None)
            if i is None:
                return
            self._launch_chunk(i)

    # ------------------------------------------------------------------ health
    def bad_worlds(self) -> list[tuple[int, str]]:
        idx = torch.nonzero(self._bad_t).flatten().tolist()
        names = [r.name for r in self.robots]
        return [(int(w), names[int(self.world_robot[w])]) for w in idx]

    def check(self) -> None:
        """Raise :class:`SimulationError` naming every bad world (non-finite or
        |qvel| > ``max_qvel``); bad worlds stay frozen until ``reset``."""
        bad = self.bad_worlds()
        if bad:
            raise SimulationError(bad, what=f"non-finite state or |qvel| > {self.max_qvel:g}")

    # ------------------------------------------------------------------ gradients
    #: Rollout hooks (:func:`casnet_warp.sim.autograd.run_rollout`): the parameters a rollout
    #: can differentiate, in the order of the autograd function's arguments; the words naming
    #: the simulator in the unknown-parameter error; the link-frame output's width per world.
    _rollout_names: tuple[str, ...] = ()
    _rollout_kind = ""
    _xpos_width = 1

    def _rollout_widths(self) -> tuple[int, int, int]:
        """Per-world widths of a rollout's ``qpos0``, ``qvel0`` and of each parameter.
        Abstract: each Warp simulator gives its own."""
        raise NotImplementedError

    def _rollout_kernels(self):
        """The differentiable kernels (``backward=True``) of this simulator's configuration.
        Abstract: each Warp simulator builds its own."""
        raise NotImplementedError

    def _rollout_model(self, k, params: dict[str, wp.array]):
        """The model struct of a rollout (called on its tape), with the rollout's own
        parameter arrays ``params`` (empty: the simulator's model as it is)."""
        return self.model_struct(overrides=params)

    def rollout(self, ctrl_seq, qpos0=None, qvel0=None, params=None, *, sites=False,
                check=True):
        """Differentiable rollout of ``T = ctrl_seq.shape[0]`` environment steps
        (:func:`casnet_warp.sim.autograd.rollout` documents it; the state and parameter
        widths are the simulator's: see its class)."""
        return run_rollout(self, ctrl_seq, qpos0, qvel0, params, sites, check)

    def forward_backward(self, ctrl_seq: torch.Tensor, repeats: int = 1) -> dict[str, float]:
        """Timing hook for benchmarks: a differentiable rollout of ``ctrl_seq`` (T, nworld,
        nu_max) from the current state and its backward pass (loss: sum of final qpos^2).

        Returns:
            dict with median ``forward_s`` and ``backward_s`` over ``repeats`` runs and
            ``world_steps`` (T * frame_skip * nworld physics world-steps per run);
            :func:`casnet_warp.sim.autograd.time_forward_backward`.
        """
        return time_forward_backward(self, ctrl_seq, repeats)

    def close(self) -> None:
        """Stop the stepping threads (the simulator keeps working on one thread)."""
        self._graphs = None
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
            self.nthread = 1
            self._chunks = [(0, self.nworld)]
            self._chunk_args = [self._step_args(0, self.nworld)]

    def __del__(self):
        pool = getattr(self, "_pool", None)
        if pool is not None:
            pool.shutdown(wait=False)


__all__ = ["CHUNKS_PER_THREAD", "MIN_WORLDS_PER_THREAD", "WarpBatch"]
