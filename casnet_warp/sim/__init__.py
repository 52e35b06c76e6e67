"""Batched physics for families of robots, behind one interface (:class:`Simulator`).

Backends (docs/design.md, "Physics"; docs/sim.md for each model):

* ``"warp"``: the project's own Warp kernels, differentiable: fixed-base robots without contact
  (:mod:`casnet_warp.sim.warp_backend`) and floating-base legged robots with smooth ground
  contact, the crawlers (:mod:`casnet_warp.sim.warp_legged`; a penalty contact model, not
  MuJoCo's constraint solver: docs/sim.md gives the measured gap).
* ``"mjwarp"``: MuJoCo Warp (:mod:`casnet_warp.sim.mjwarp_backend`), every family including the
  crawlers with ground contact; float32, not differentiable.
* ``"mujoco"``: MuJoCo C on all cores (:mod:`casnet_warp.sim.mujoco_backend`), every family;
  float64, the ground truth of the tests and the baseline of the benchmarks.

:func:`default_backend` is the one place that picks a backend when none is named
(``make_simulator(robots, backend="auto")``, ``FamilyVecEnv(..., backend=None)``): ``"mujoco"``
when any robot has contact (a floating base or a ground plane: the crawlers), since on a CPU
MuJoCo C is several times faster than MuJoCo Warp there, and ``"warp"`` for fixed-base robots.
"""

from __future__ import annotations

from collections.abc import Sequence

from casnet_warp.config import BACKENDS
from casnet_warp.sim.base import SimulationError, Simulator, expand_worlds, quiet_warp
from robots.model import Robot

__all__ = [
    "BACKENDS",
    "Simulator",
    "SimulationError",
    "default_backend",
    "expand_worlds",
    "has_contact",
    "make_simulator",
    "quiet_warp",
]

# BACKENDS (the one table of backend names) is casnet_warp.config's; "auto" picks one of them.


def has_contact(robot: Robot) -> bool:
    """Whether a robot needs contact dynamics (a floating base or a ground plane)."""
    return bool(robot.base.floating or robot.options.ground)


def default_backend(robots: Sequence[Robot]) -> str:
    """The backend for ``robots`` when none is named: ``"mujoco"`` if any robot has contact
    (crawlers), else ``"warp"``."""
    return "mujoco" if any(has_contact(r) for r in robots) else "warp"


def make_simulator(
    robots: Sequence[Robot],
    worlds_per_robot: int | Sequence[int] = 1,
    backend: str = "auto",
    device: str = "cpu",
    **kw,
) -> Simulator:
    """A simulator for ``worlds_per_robot`` worlds of each robot.

    Args:
        robots: the robots (a mixed list).
        worlds_per_robot: worlds of each robot (an int for all, or one per robot).
        backend: ``"auto"`` (:func:`default_backend`), ``"warp"``, ``"mjwarp"`` or
            ``"mujoco"``.
        device: where the physics runs: ``"cpu"``, or a CUDA device (``"cuda"``,
            ``"cuda:1"``) for the Warp and MuJoCo Warp backends (their arrays, kernels and
            captured graphs, and the torch views of their state, live there). MuJoCo C runs on
            the CPU only.
        **kw: passed to the backend's constructor.

    Returns:
        The :class:`Simulator`.
    """
    robots = list(robots)
    if not robots:
        raise ValueError("make_simulator needs at least one robot")
    for i, r in enumerate(robots):
        if not isinstance(r, Robot):
            raise TypeError(f"robots[{i}] is a {type(r).__name__}, not a robots.model.Robot")
    if backend != "auto" and backend not in BACKENDS:
        raise ValueError(
            f"unknown backend {backend!r}: use one of auto, {', '.join(BACKENDS)}")
    if backend == "auto":
        backend = default_backend(robots)
    device = str(device)
    if backend == "mujoco" and device != "cpu":
        raise ValueError(f"backend 'mujoco' (MuJoCo C) runs on the CPU only, not on {device!r}: "
                         "use backend='warp' or 'mjwarp' for a GPU")
    if backend != "mujoco":
        kw["device"] = device
    if backend == "warp":
        floating = [r.name for r in robots if r.base.floating]
        if floating:
            fixed = [r.name for r in robots if not r.base.floating]
            if fixed:
                raise ValueError(
                    "the warp backend cannot mix floating-base robots "
                    f"({', '.join(floating[:3])}) and fixed-base robots ({', '.join(fixed[:3])}) "
                    "in one simulator: make one simulator per kind"
                )
            from casnet_warp.sim.warp_legged import LeggedWarpSimulator

            return LeggedWarpSimulator(robots, worlds_per_robot, **kw)
        contact = [r.name for r in robots if has_contact(r)]
        if contact:
            raise ValueError(
                f"the warp backend simulates fixed-base robots without contact and floating-"
                f"base robots with ground contact; {', '.join(contact[:5])} have a fixed base "
                "and a ground plane: use backend='mujoco' or 'mjwarp'"
            )
        from casnet_warp.sim.warp_backend import WarpSimulator

        return WarpSimulator(robots, worlds_per_robot, **kw)
    if backend == "mjwarp":
        from casnet_warp.sim.mjwarp_backend import MjWarpSimulator

        return MjWarpSimulator(robots, worlds_per_robot, **kw)
    from casnet_warp.sim.mujoco_backend import MujocoSimulator

    return MujocoSimulator(robots, worlds_per_robot, **kw)
