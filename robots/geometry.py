"""Rotations and mass properties shared by the robot-file readers and writers and by the
simulators: quaternions are (w, x, y, z) tuples, rotation matrices (3, 3), inertia tensors
:class:`robots.model.Inertial` (six entries about the centre of mass)."""

from __future__ import annotations

import math

import numpy as np

from robots.model import IDENTITY_QUAT, Inertial, quat_to_mat

__all__ = [
    "clean_quat",
    "inertial_of",
    "mat_to_quat",
    "merge_inertial",
    "principal_inertial",
    "quat_conj",
    "quat_mul",
    "rotated_inertial",
    "unit_vector",
]


def quat_mul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    """Hamilton product a * b of quaternions (w, x, y, z)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def mat_to_quat(r: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (3, 3)."""
    r = np.asarray(r, dtype=np.float64)
    t = np.trace(r)
    if t > 0.0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    qa = np.asarray(q)
    qa = qa / np.linalg.norm(qa)
    if qa[0] < 0:
        qa = -qa
    return tuple(float(x) for x in qa)  # type: ignore[return-value]


def quat_conj(q):
    """The conjugate (the inverse of a unit quaternion)."""
    return (q[0], -q[1], -q[2], -q[3])


def clean_quat(q) -> tuple[float, float, float, float]:
    """``q`` normalised; exactly the identity where it is within 1e-14 of it."""
    qa = np.asarray(q, dtype=np.float64)
    qa = qa / np.linalg.norm(qa)
    # The sign stays as written (q and -q are the same rotation), so a round trip keeps it.
    if np.abs(qa - np.array(IDENTITY_QUAT)).max() < 1e-14:
        return IDENTITY_QUAT
    return tuple(float(x) for x in qa)  # type: ignore[return-value]


def unit_vector(v) -> tuple[float, float, float]:
    """``v`` normalised, with entries below 1e-15 set to exactly 0."""
    v = np.asarray(v, dtype=np.float64)
    v = v / np.linalg.norm(v)
    # Exact axis-aligned units stay exact (normalisation can leave 1 - 1e-17 otherwise).
    v = np.where(np.abs(v) < 1e-15, 0.0, v)
    return tuple(float(x) for x in v)  # type: ignore[return-value]


def inertial_of(mass: float, com, full: np.ndarray) -> Inertial:
    """Inertial from a mass, a centre (3,) and a full tensor (3, 3), all in one frame."""
    full = 0.5 * (np.asarray(full, dtype=np.float64) + np.asarray(full, dtype=np.float64).T)
    six = (full[0, 0], full[1, 1], full[2, 2], full[0, 1], full[0, 2], full[1, 2])
    return Inertial(
        mass=float(mass),
        com=tuple(float(x) for x in com),  # type: ignore[arg-type]
        inertia=tuple(float(x) for x in six),  # type: ignore[arg-type]
    )


def rotated_inertial(part: Inertial, rot: np.ndarray, pos=(0.0, 0.0, 0.0)) -> Inertial:
    """``part`` expressed in a parent frame where its own frame is at ``pos`` rotated ``rot``."""
    c = np.asarray(pos, dtype=np.float64) + rot @ np.asarray(part.com)
    return inertial_of(part.mass, c, rot @ part.matrix() @ rot.T)


def principal_inertial(mass, ipos, inertia, iquat) -> Inertial:
    """Inertial from principal moments (3,) whose axes are rotated ``iquat``, centre ``ipos``."""
    r = quat_to_mat(tuple(float(x) for x in iquat))
    return inertial_of(mass, ipos, r @ np.diag(np.asarray(inertia, dtype=np.float64)) @ r.T)


def merge_inertial(a: Inertial, b: Inertial) -> Inertial:
    """Mass properties of two rigidly joined parts, both given in the same frame."""
    m = a.mass + b.mass
    ca, cb = np.asarray(a.com), np.asarray(b.com)
    c = (a.mass * ca + b.mass * cb) / m

    def shifted(part: Inertial, cp: np.ndarray) -> np.ndarray:
        d = cp - c
        return part.matrix() + part.mass * (np.dot(d, d) * np.eye(3) - np.outer(d, d))

    return inertial_of(m, c, shifted(a, ca) + shifted(b, cb))
