"""Side-by-side runs of the legged warp simulator and MuJoCo C on the same MJCF.

The validation scenarios of ``tests/test_sim_warp_legged.py`` and
``benchmarks/legged_vs_mujoco.py`` (docs/sim.md, "Floating base and ground contact"):
``"stand"`` (zero control from each robot's initial pose), ``"drop"`` (the same from
``DROP_HEIGHT`` higher) and ``"gait"`` (a fixed open-loop sinusoid, :func:`gait_ctrl`), each
``seconds`` long. Returns per-robot gap metrics; nothing is printed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from robots.model import Robot

#: Extra start height of the drop scenario, m.
DROP_HEIGHT = 0.4
SCENARIOS = ("stand", "drop", "gait")


def gait_ctrl(robot: Robot, t: float, amplitude: float = 0.5, freq: float = 1.0) -> np.ndarray:
    """(nu,) the open-loop gait at time t (s): per leg ``A sin(w t + phi)`` on the coxa and
    ``A cos(w t + phi)`` on the other joints, ``phi = pi`` on every second leg (a trot for the
    quadrupeds, alternating tripods for the hexapods)."""
    u = []
    ph = 2.0 * math.pi * freq * t
    for li, limb in enumerate(robot.limbs):
        phi = math.pi * (li % 2)
        for k, link in enumerate(limb.links):
            if link.actuator is None:
                continue
            u.append(amplitude * (math.sin(ph + phi) if k == 0 else math.cos(ph + phi)))
    return np.asarray(u, dtype=np.float64)


def yaw(quat: np.ndarray) -> float:
    """Heading (rad) of a (w, x, y, z) quaternion's x axis about +z."""
    w, x, y, z = quat
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def tilt_between(qa: np.ndarray, qb: np.ndarray) -> float:
    """Angle (rad) between the torso up axes of two (w, x, y, z) quaternions."""
    def up(q):
        w, x, y, z = q / np.linalg.norm(q)
        return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])

    c = float(np.clip(up(qa) @ up(qb), -1.0, 1.0))
    return math.acos(c)


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def compare(
    sim, scenario: str, seconds: float = 2.0, mujoco_tolerance: float | None = None,
    amplitude: float = 0.5,
) -> list[dict[str, float]]:
    """Run ``scenario`` on every world of ``sim`` (a LeggedWarpSimulator, one world per robot)
    and on MuJoCo C (``mujoco.mj_step`` on ``to_mjcf(robot)``); ``amplitude``: the gait's
    (:func:`gait_ctrl`).

    Returns:
        one dict per world: ``z_final`` / ``z_final_mj`` (torso height at the end, m),
        ``dz_final``, ``dz_max`` (max |height difference| over the env steps, after the first
        MuJoCo contact for ``"drop"``), ``tilt_final`` (angle between the torso up axes,
        rad), ``dyaw_final`` (rad, wrapped), ``travel`` / ``travel_mj`` (horizontal distance
        from the start, m), ``dxy_final`` (distance between the torso positions, m) and for
        ``"drop"`` ``freefall_err`` (max |qpos, qvel difference| over the env steps before
        MuJoCo's first contact) and ``freefall_steps``.
    """
    import mujoco

    from robots.mjcf import to_mjcf

    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}: use one of {', '.join(SCENARIOS)}")
    robots: Sequence[Robot] = [sim.robots[int(i)] for i in sim.world_robot]
    dt = sim.dtype
    T = int(round(seconds / (sim.robots[0].options.timestep * sim.frame_skip)))
    models = []
    qp = sim.initial_qpos()
    for w, r in enumerate(robots):
        m = mujoco.MjModel.from_xml_string(to_mjcf(r))
        if mujoco_tolerance is not None:
            m.opt.tolerance = mujoco_tolerance
        d = mujoco.MjData(m)
        if scenario == "drop":
            d.qpos[2] += DROP_HEIGHT
            qp[w, 2] += DROP_HEIGHT
        mujoco.mj_forward(m, d)
        models.append((m, d, d.qpos.copy()))
    sim.reset(qpos=qp)
    out = [
        {"dz_max": 0.0, "freefall_err": 0.0, "freefall_steps": 0, "contact": False}
        for _ in robots
    ]
    tdt = torch.float32 if dt == "float32" else torch.float64
    for t in range(T):
        c = torch.zeros(sim.nworld, sim.nu_max, dtype=tdt)
        for w, r in enumerate(robots):
            m, d, _ = models[w]
            u = gait_ctrl(r, t * sim.frame_skip * m.opt.timestep, amplitude) if (
                scenario == "gait") else np.zeros(m.nu)
            d.ctrl[:] = u
            for _ in range(sim.frame_skip):
                mujoco.mj_step(m, d)
            c[w, : m.nu] = torch.as_tensor(u, dtype=tdt)
        sim.step(c)
        for w, _r in enumerate(robots):
            m, d, q0 = models[w]
            o = out[w]
            q = sim.qpos[w, : m.nq].double().numpy()
            v = sim.qvel[w, : m.nv].double().numpy()
            if d.ncon > 0:
                o["contact"] = True
            if scenario == "drop" and not o["contact"]:
                o["freefall_err"] = max(
                    o["freefall_err"], float(np.abs(q - d.qpos).max()),
                    float(np.abs(v - d.qvel).max()),
                )
                o["freefall_steps"] += 1
            if scenario != "drop" or o["contact"]:
                o["dz_max"] = max(o["dz_max"], abs(float(q[2] - d.qpos[2])))
    res = []
    for w, _r in enumerate(robots):
        m, d, q0 = models[w]
        q = sim.qpos[w, : m.nq].double().numpy()
        o = out[w]
        res.append({
            "z_final": float(q[2]),
            "z_final_mj": float(d.qpos[2]),
            "dz_final": abs(float(q[2] - d.qpos[2])),
            "dz_max": o["dz_max"],
            "tilt_final": tilt_between(q[3:7], d.qpos[3:7]),
            "dyaw_final": abs(_wrap(yaw(q[3:7]) - yaw(d.qpos[3:7]))),
            "yaw": yaw(q[3:7]),
            "yaw_mj": yaw(d.qpos[3:7]),
            "travel": float(np.linalg.norm(q[:2] - q0[:2])),
            "travel_mj": float(np.linalg.norm(d.qpos[:2] - q0[:2])),
            "dxy_final": float(np.linalg.norm(q[:2] - d.qpos[:2])),
            "freefall_err": o["freefall_err"],
            "freefall_steps": o["freefall_steps"],
        })
    return res


__all__ = ["DROP_HEIGHT", "SCENARIOS", "compare", "gait_ctrl", "tilt_between", "yaw"]
