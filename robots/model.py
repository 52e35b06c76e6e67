"""Morphology model: a robot is a base (fixed or a free-floating torso) carrying limbs, each
limb a serial chain of links, each link driven by one hinge joint.

This is the single source of truth that every other layer reads: the MJCF and URDF writers,
the Warp simulator and the observation builders all take their numbers from here, so the
simulator and MuJoCo (fed the generated MJCF) see identical masses, inertias and joint
parameters.

Geometry conventions (all lengths in metres, angles in radians):

* A limb is attached to the base at ``Limb.base_pos`` with orientation ``Limb.base_quat``
  (w, x, y, z), both in the base frame.
* Link ``i`` of a limb has its body frame at its joint. The first link's frame is the limb's
  base frame rotated by ``Link.quat``; link ``i + 1``'s frame sits at the end of link ``i``,
  i.e. at ``links[i].length * links[i].direction`` in link ``i``'s frame, rotated by
  ``links[i + 1].quat``.
* The link's geometry is a capsule of ``Link.radius`` from the frame origin to its end (a
  sphere for a zero-length link: consecutive joints at one point, as in a spherical wrist).
* The limb's end effector (fingertip / foot) is a site at ``length + tip_offset`` along the
  last link's direction.
* Inertial properties are explicit (mass, centre of mass and full inertia tensor about the
  centre of mass, in the link frame); :func:`capsule_inertial` computes them from geometry.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

IDENTITY_QUAT: Quat = (1.0, 0.0, 0.0, 0.0)


class ValidationError(ValueError):
    """A morphology field holds a value outside what the model allows.

    The message names the field (with the path to it), the value and the allowed range.
    """

    def __init__(self, field_path: str, value: Any, allowed: str):
        self.field_path = field_path
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field_path} = {value!r} is invalid: allowed {allowed}")


def _check_finite(path: str, value: float) -> None:
    if not math.isfinite(float(value)):
        raise ValidationError(path, value, "a finite number")


def _check_range(path: str, value: float, lo: float, hi: float, lo_open=False, hi_open=False):
    _check_finite(path, value)
    ok_lo = value > lo if lo_open else value >= lo
    ok_hi = value < hi if hi_open else value <= hi
    if not (ok_lo and ok_hi):
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ValidationError(path, value, f"{lb}{lo}, {hi}{rb}")


def _check_unit(path: str, v: tuple[float, ...], n: int) -> None:
    if len(v) != n:
        raise ValidationError(path, v, f"a sequence of {n} numbers")
    for x in v:
        _check_finite(path, x)
    norm = math.sqrt(sum(x * x for x in v))
    if abs(norm - 1.0) > 1e-6:
        raise ValidationError(path, v, "a unit-norm vector (|v| = 1 within 1e-6)")


def _check_vec(path: str, v: tuple[float, ...], n: int) -> None:
    if len(v) != n:
        raise ValidationError(path, v, f"a sequence of {n} numbers")
    for x in v:
        _check_finite(path, x)


@dataclass(frozen=True)
class Joint:
    """A hinge joint driving one link.

    Attributes:
        axis: rotation axis in the link frame, unit norm.
        range: (lower, upper) position limits in rad, or ``None`` for an unlimited joint.
        damping: viscous damping, N m s / rad (>= 0).
        frictionloss: dry friction torque, N m (>= 0).
        armature: rotor inertia added to the diagonal of the mass matrix, kg m^2 (>= 0).
        stiffness: joint spring, N m / rad (>= 0): the passive torque
            ``-stiffness * (q - springref)`` (MuJoCo's ``stiffness``).
        springref: the spring's rest angle, rad (MuJoCo's ``springref``).
        actuatorfrcrange: (lower, upper) clamp of the total actuator torque on the joint,
            N m (MuJoCo's ``actuatorfrcrange``; after the actuator's gear), or ``None``.
            It must contain 0 (MuJoCo clamps even a passive joint's zero torque into it).
    """

    axis: Vec3 = (0.0, 0.0, 1.0)
    range: tuple[float, float] | None = None
    damping: float = 0.0
    frictionloss: float = 0.0
    armature: float = 0.0
    stiffness: float = 0.0
    springref: float = 0.0
    actuatorfrcrange: tuple[float, float] | None = None

    def validate(self, path: str = "joint") -> None:
        _check_unit(f"{path}.axis", self.axis, 3)
        if self.range is not None:
            lo, hi = self.range
            _check_finite(f"{path}.range[0]", lo)
            _check_finite(f"{path}.range[1]", hi)
            if not lo < hi:
                raise ValidationError(f"{path}.range", self.range, "lower < upper")
        _check_range(f"{path}.damping", self.damping, 0.0, math.inf)
        _check_range(f"{path}.frictionloss", self.frictionloss, 0.0, math.inf)
        _check_range(f"{path}.armature", self.armature, 0.0, math.inf)
        _check_range(f"{path}.stiffness", self.stiffness, 0.0, math.inf)
        _check_finite(f"{path}.springref", self.springref)
        if self.actuatorfrcrange is not None:
            _check_frc_range(f"{path}.actuatorfrcrange", self.actuatorfrcrange)

    @property
    def limited(self) -> bool:
        return self.range is not None

    @property
    def span(self) -> float:
        """Width of the joint range (rad); ``inf`` when unlimited."""
        return math.inf if self.range is None else self.range[1] - self.range[0]

    #: The joint's name in robot files (a vendor's ``"j1"``); ``None``: the generated
    #: ``"<link>_joint"`` (see :attr:`Link.joint_name`). Only naming, no physics.
    name: str | None = None


def _check_frc_range(path: str, rng: tuple[float, float]) -> None:
    if len(rng) != 2:
        raise ValidationError(path, rng, "a (lower, upper) pair")
    lo, hi = rng
    _check_finite(f"{path}[0]", lo)
    _check_finite(f"{path}[1]", hi)
    if not lo <= 0.0 <= hi or not lo < hi:
        raise ValidationError(path, rng, "lower <= 0 <= upper and lower < upper")


#: Actuator kinds, as MuJoCo's ``<motor>``, ``<position>``, ``<velocity>`` and ``<general>``.
ACTUATOR_KINDS = ("motor", "position", "velocity", "general")


@dataclass(frozen=True)
class Actuator:
    """An actuator on a joint, MuJoCo's joint transmission without activation dynamics.

    Its scalar force is ``gain * u + bias[0] + bias[1] * (gear q) + bias[2] * (gear qd)``
    with ``u = clamp(ctrl, ctrlrange)`` (clamped to ``forcerange`` if given); the joint gets
    ``gear`` times it (clamped to the joint's ``actuatorfrcrange`` if given). Per kind:

    * ``"motor"``: gain 1, no bias: torque = gear * u.
    * ``"position"`` (a PD servo towards ``u`` in units of ``gear q``): gain ``kp``, bias
      ``(0, -kp, -kv)``.
    * ``"velocity"``: gain ``kv``, bias ``(0, 0, -kv)``.
    * ``"general"``: MuJoCo's fixed gain ``gain`` (``gainprm[0]``) and affine bias ``bias``
      (``biasprm[0:3]``).

    Attributes:
        gear: transmission ratio (> 0); a motor's torque per unit control, N m.
        ctrlrange: (lower, upper) control clamp.
        kind: one of :data:`ACTUATOR_KINDS`.
        kp: position gain (``"position"`` only, > 0), N m / rad at gear 1.
        kv: velocity gain (``"position"``: >= 0, ``"velocity"``: > 0), N m s / rad at gear 1.
        gain: ``"general"`` only: the fixed gain.
        bias: ``"general"`` only: the affine bias (b0, b1, b2).
        forcerange: (lower, upper) clamp of the scalar force (before gear), or ``None``.
    """

    gear: float = 1.0
    ctrlrange: tuple[float, float] = (-1.0, 1.0)
    kind: Literal["motor", "position", "velocity", "general"] = "motor"
    kp: float = 0.0
    kv: float = 0.0
    gain: float = 1.0
    bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    forcerange: tuple[float, float] | None = None

    def validate(self, path: str = "actuator") -> None:
        _check_range(f"{path}.gear", self.gear, 0.0, math.inf, lo_open=True)
        lo, hi = self.ctrlrange
        _check_finite(f"{path}.ctrlrange[0]", lo)
        _check_finite(f"{path}.ctrlrange[1]", hi)
        if not lo < hi:
            raise ValidationError(f"{path}.ctrlrange", self.ctrlrange, "lower < upper")
        if self.kind not in ACTUATOR_KINDS:
            raise ValidationError(f"{path}.kind", self.kind,
                                  ", ".join(map(repr, ACTUATOR_KINDS)))
        _check_finite(f"{path}.kp", self.kp)
        _check_finite(f"{path}.kv", self.kv)
        _check_finite(f"{path}.gain", self.gain)
        _check_vec(f"{path}.bias", self.bias, 3)
        k = self.kind
        if k == "position":
            _check_range(f"{path}.kp", self.kp, 0.0, math.inf, lo_open=True)
            _check_range(f"{path}.kv", self.kv, 0.0, math.inf)
        elif k == "velocity":
            _check_range(f"{path}.kv", self.kv, 0.0, math.inf, lo_open=True)
            if self.kp != 0.0:
                raise ValidationError(f"{path}.kp", self.kp, "0 for a velocity actuator")
        else:
            for name in ("kp", "kv"):
                if getattr(self, name) != 0.0:
                    raise ValidationError(f"{path}.{name}", getattr(self, name),
                                          f"0 for a {k} actuator (gains of position and "
                                          "velocity servos)")
        if k != "general":
            if self.gain != 1.0:
                raise ValidationError(f"{path}.gain", self.gain,
                                      f"1 for a {k} actuator (gain is the general kind's)")
            if tuple(self.bias) != (0.0, 0.0, 0.0):
                raise ValidationError(f"{path}.bias", self.bias,
                                      f"(0, 0, 0) for a {k} actuator (bias is the general "
                                      "kind's)")
        if self.forcerange is not None:
            fr = self.forcerange
            if len(fr) != 2:
                raise ValidationError(f"{path}.forcerange", fr, "a (lower, upper) pair")
            _check_finite(f"{path}.forcerange[0]", fr[0])
            _check_finite(f"{path}.forcerange[1]", fr[1])
            if not fr[0] < fr[1]:
                raise ValidationError(f"{path}.forcerange", fr, "lower < upper")

    def gain_bias(self) -> tuple[float, tuple[float, float, float]]:
        """MuJoCo's (``gainprm[0]``, ``biasprm[0:3]``) of this actuator."""
        if self.kind == "motor":
            return 1.0, (0.0, 0.0, 0.0)
        if self.kind == "position":
            return self.kp, (0.0, -self.kp, -self.kv)
        if self.kind == "velocity":
            return self.kv, (0.0, 0.0, -self.kv)
        return self.gain, tuple(float(b) for b in self.bias)

    @property
    def is_motor(self) -> bool:
        """A plain torque motor: torque = gear * clamp(ctrl), no state feedback, no clamp
        of the force (the fast path of the Warp kernels)."""
        return self.kind == "motor" and self.forcerange is None

    @property
    def torque_limit(self) -> float:
        """Largest torque magnitude the actuator applies at rest (N m): a motor's
        ``gear * max |ctrlrange|``; a servo's ``gear * |gain u + bias[0]|`` at the control
        extremes (its force at zero joint state), within ``forcerange`` if given."""
        g, b = self.gain_bias()
        f = max(abs(g * u + b[0]) for u in self.ctrlrange)
        if self.forcerange is not None:
            f = min(f, max(abs(x) for x in self.forcerange))
        return self.gear * f


@dataclass(frozen=True)
class Inertial:
    """Mass properties of a body in its own frame.

    Attributes:
        mass: kg (> 0).
        com: centre of mass, (3,).
        inertia: full inertia tensor about the centre of mass, (ixx, iyy, izz, ixy, ixz, iyz).
    """

    mass: float
    com: Vec3
    inertia: tuple[float, float, float, float, float, float]

    def validate(self, path: str = "inertial") -> None:
        _check_range(f"{path}.mass", self.mass, 0.0, math.inf, lo_open=True)
        _check_vec(f"{path}.com", self.com, 3)
        _check_vec(f"{path}.inertia", self.inertia, 6)
        eig = np.linalg.eigvalsh(self.matrix())
        if eig.min() <= 0:
            raise ValidationError(f"{path}.inertia", self.inertia, "a positive-definite tensor")
        a, b, c = sorted(eig)
        if a + b < c * (1 - 1e-9):
            raise ValidationError(
                f"{path}.inertia", self.inertia, "principal moments satisfying a + b >= c"
            )

    def matrix(self) -> np.ndarray:
        ixx, iyy, izz, ixy, ixz, iyz = self.inertia
        return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]], dtype=np.float64)


def capsule_inertial(length: float, radius: float, density: float, direction: Vec3) -> Inertial:
    """Mass properties of a capsule from the origin to ``length * direction``.

    Uses the same formula as MuJoCo for a capsule geom (cylinder plus two hemispheres, the
    hemispheres' centres of mass offset from the cylinder's ends), so a link written with
    explicit inertia and one whose inertia MuJoCo infers from the geom agree.
    """
    r, h = float(radius), float(length) / 2.0  # h: half-length of the cylinder part
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    vol_cyl = math.pi * r * r * 2.0 * h
    vol_sph = 4.0 / 3.0 * math.pi * r**3
    m_cyl = density * vol_cyl
    m_sph = density * vol_sph
    mass = m_cyl + m_sph
    # Moments about the capsule centre, axis a (along direction) and transverse t.
    i_axial = m_cyl * r * r / 2.0 + m_sph * 2.0 * r * r / 5.0
    i_cyl_t = m_cyl * (3.0 * r * r + 4.0 * h * h) / 12.0
    # Two hemispheres: each about its own centre of mass (83/320 m r^2), then shifted to the
    # capsule centre by (h + 3r/8).
    i_sph_t = m_sph * (83.0 / 320.0 * r * r + (h + 3.0 * r / 8.0) ** 2)
    i_trans = i_cyl_t + i_sph_t
    # Tensor in link frame: I = i_t * (E - d d^T) + i_a * d d^T
    dd = np.outer(d, d)
    mat = i_trans * (np.eye(3) - dd) + i_axial * dd
    com = tuple(float(x) for x in d * h)
    inertia = (mat[0, 0], mat[1, 1], mat[2, 2], mat[0, 1], mat[0, 2], mat[1, 2])
    return Inertial(mass=mass, com=com, inertia=tuple(float(x) for x in inertia))


def box_inertial(half: Vec3, density: float) -> Inertial:
    """Mass properties of a solid box of half extents ``half`` centred at the origin."""
    a, b, c = (float(x) for x in half)
    m = density * 8.0 * a * b * c
    return Inertial(mass=m, com=(0.0, 0.0, 0.0),
                    inertia=(m * (b * b + c * c) / 3.0, m * (a * a + c * c) / 3.0,
                             m * (a * a + b * b) / 3.0, 0.0, 0.0, 0.0))


def sphere_inertial(radius: float, density: float | None = None, mass: float | None = None):
    """Mass properties of a solid sphere centred at the origin (give density or mass)."""
    vol = 4.0 / 3.0 * math.pi * radius**3
    m = float(mass) if mass is not None else float(density) * vol
    i = 2.0 / 5.0 * m * radius * radius
    return Inertial(mass=m, com=(0.0, 0.0, 0.0), inertia=(i, i, i, 0.0, 0.0, 0.0))


@dataclass(frozen=True)
class Link:
    """One actuator-link pair: a rigid link turned by a hinge joint at its frame origin.

    Attributes:
        name: unique within the robot.
        length: distance from this joint to the next one (or to the limb end), m (>= 0; 0 for
            two joints at one point, e.g. a spherical wrist, where ``direction`` is arbitrary).
        joint: the hinge at the link's origin.
        actuator: the motor on the joint, or ``None`` for a passive joint.
        direction: unit vector along which the link extends, in the link frame.
        quat: orientation of the link frame relative to the parent frame (w, x, y, z).
        radius: capsule radius for geometry and contact, m.
        inertial: explicit mass properties; ``None`` means "from the capsule at ``density``".
        density: kg/m^3 used when ``inertial`` is ``None``.
    """

    name: str
    length: float
    joint: Joint = field(default_factory=Joint)
    actuator: Actuator | None = field(default_factory=Actuator)
    direction: Vec3 = (1.0, 0.0, 0.0)
    quat: Quat = IDENTITY_QUAT
    radius: float = 0.01
    inertial: Inertial | None = None
    density: float = 1000.0

    def validate(self, path: str | None = None) -> None:
        path = path or f"link {self.name!r}"
        if not self.name:
            raise ValidationError(f"{path}.name", self.name, "a non-empty string")
        _check_range(f"{path}.length", self.length, 0.0, math.inf)
        _check_range(f"{path}.radius", self.radius, 0.0, math.inf, lo_open=True)
        _check_range(f"{path}.density", self.density, 0.0, math.inf, lo_open=True)
        _check_unit(f"{path}.direction", self.direction, 3)
        _check_unit(f"{path}.quat", self.quat, 4)
        self.joint.validate(f"{path}.joint")
        if self.actuator is not None:
            self.actuator.validate(f"{path}.actuator")
        self.mass_properties().validate(f"{path}.inertial")

    @property
    def joint_name(self) -> str:
        """The hinge's name in MJCF / URDF: ``joint.name``, else ``"<link>_joint"``."""
        return self.joint.name or f"{self.name}_joint"

    def mass_properties(self) -> Inertial:
        if self.inertial is not None:
            return self.inertial
        return capsule_inertial(self.length, self.radius, self.density, self.direction)

    @property
    def end(self) -> np.ndarray:
        """Position of the link's end (next joint) in the link frame, (3,)."""
        return self.length * np.asarray(self.direction, dtype=np.float64)


@dataclass(frozen=True)
class Limb:
    """A serial chain of links attached to the base: a leg of a crawler, the arm of a reacher.

    Attributes:
        name: unique within the robot (e.g. ``"leg1"``, ``"arm"``).
        links: the chain, from the base outward (at least one).
        base_pos: attachment point on the base, in the base frame (a leg's base location).
        base_quat: orientation of the limb frame in the base frame (w, x, y, z).
        tip_offset: distance of the end-effector site beyond the last link's end, m.
    """

    name: str
    links: tuple[Link, ...]
    base_pos: Vec3 = (0.0, 0.0, 0.0)
    base_quat: Quat = IDENTITY_QUAT
    tip_offset: float = 0.0

    def validate(self, path: str | None = None) -> None:
        path = path or f"limb {self.name!r}"
        if not self.name:
            raise ValidationError(f"{path}.name", self.name, "a non-empty string")
        if len(self.links) == 0:
            raise ValidationError(f"{path}.links", self.links, "at least one link")
        _check_vec(f"{path}.base_pos", self.base_pos, 3)
        _check_unit(f"{path}.base_quat", self.base_quat, 4)
        _check_range(f"{path}.tip_offset", self.tip_offset, 0.0, math.inf)
        for i, link in enumerate(self.links):
            link.validate(f"{path}.links[{i}] ({link.name!r})")

    @property
    def dof(self) -> int:
        return len(self.links)

    @property
    def tip_site(self) -> str:
        """The end-effector site (MJCF) / tip link (URDF): ``tip_name``, else ``"<limb>_tip"``."""
        return self.tip_name or f"{self.name}_tip"

    #: The end effector's name in robot files (a vendor's ``"attachment_site"``); ``None``: the
    #: generated ``"<limb>_tip"``. Only naming.
    tip_name: str | None = None


@dataclass(frozen=True)
class Base:
    """The body the limbs hang from.

    Attributes:
        floating: ``True`` for a free-floating torso (crawlers), ``False`` for a fixed base.
        pos: initial position of the base in the world, m.
        radius: radius of the torso sphere (floating) or of the base marker geom (fixed).
        inertial: mass properties of the torso (required when ``floating``).
        box: half extents (3,) of a box torso centred at the origin, m, or ``None`` for the
            sphere of ``radius`` (a box torso's contact and geometry is the box; ``radius``
            is then only a size hint).
        damping, armature: a floating base's free-joint damping (N s/m on the 3 translational
            dofs, N m s/rad on the 3 rotational ones) and armature (kg on the translational,
            kg m^2 on the rotational dofs), one value on all 6 dofs as a MuJoCo ``<joint
            type="free" damping=... armature=...>`` gives them: damping force ``-damping *
            qvel`` on each free dof (linear velocity in the world frame, angular in the torso
            frame), armature added to the mass matrix's diagonal there. 0 for a fixed base.
    """

    floating: bool = False
    pos: Vec3 = (0.0, 0.0, 0.0)
    radius: float = 0.02
    inertial: Inertial | None = None
    box: Vec3 | None = None

    def validate(self, path: str = "base") -> None:
        _check_vec(f"{path}.pos", self.pos, 3)
        _check_range(f"{path}.radius", self.radius, 0.0, math.inf, lo_open=True)
        if self.box is not None:
            _check_vec(f"{path}.box", self.box, 3)
            for i, h in enumerate(self.box):
                _check_range(f"{path}.box[{i}]", h, 0.0, math.inf, lo_open=True)
        if self.floating and self.inertial is None:
            raise ValidationError(f"{path}.inertial", None, "mass properties for a floating base")
        for attr in ("damping", "armature"):
            value = getattr(self, attr)
            if self.floating:
                _check_range(f"{path}.{attr}", value, 0.0, math.inf)
            elif value != 0.0:
                raise ValidationError(f"{path}.{attr}", value, "0 for a fixed base (it has no "
                                      "joint)")
        if self.inertial is not None:
            self.inertial.validate(f"{path}.inertial")

    @property
    def body_name(self) -> str:
        """The base body / root link in MJCF / URDF: ``name``, else ``"torso"`` (floating) or
        ``"base"``."""
        return self.name or ("torso" if self.floating else "base")

    @property
    def free_joint_name(self) -> str:
        """A floating base's free joint in MJCF: ``joint_name``, else ``"root"``."""
        return self.joint_name or "root"

    #: Names in robot files (a vendor's ``"base_link"``, ``"floating_base_joint"``); ``None``:
    #: the generated ones (:attr:`body_name`, :attr:`free_joint_name`). Only naming.
    name: str | None = None
    joint_name: str | None = None
    #: The free joint's damping and armature (see above); 0: none, as generated robots.
    damping: float = 0.0
    armature: float = 0.0


@dataclass(frozen=True)
class SimOptions:
    """Simulation settings written into the MJCF ``<option>`` and used by every backend.

    Attributes:
        timestep: physics step, s.
        integrator: ``"RK4"`` or ``"Euler"`` (MuJoCo's semi-implicit Euler).
        frame_skip: physics steps per environment step.
        gravity: (3,) m/s^2.
        ground: whether a ground plane exists (crawlers).
    """

    timestep: float = 0.01
    integrator: Literal["RK4", "Euler"] = "RK4"
    frame_skip: int = 1
    gravity: Vec3 = (0.0, 0.0, -9.81)
    ground: bool = False

    def validate(self, path: str = "options") -> None:
        _check_range(f"{path}.timestep", self.timestep, 0.0, 1.0, lo_open=True)
        if self.integrator not in ("RK4", "Euler"):
            raise ValidationError(f"{path}.integrator", self.integrator, "'RK4' or 'Euler'")
        if not isinstance(self.frame_skip, int) or self.frame_skip < 1:
            raise ValidationError(f"{path}.frame_skip", self.frame_skip, "an integer >= 1")
        _check_vec(f"{path}.gravity", self.gravity, 3)


#: Physical plausibility bounds of a robot's values (SI units). Values beyond them are
#: refused: they are typing errors or hostile input, not robots, and make the simulation
#: diverge at once (gear 1e30, mass 1e300), make an episode take forever (frame skip 1e9), or
#: cannot be compiled by MuJoCo (a mass of 1e-300 is below its mjMINVAL = 1e-15).
LIMITS: dict[str, tuple[float, float]] = {
    "frame_skip": (1, 1000),
    "mass": (1e-6, 1e5),            # kg, every link and the base
    "inertia": (1e-14, 1e5),        # kg m^2, the diagonal of every inertia tensor
    "length": (0.0, 100.0),         # m, link lengths, radii, tip offsets, positions
    "density": (0.0, 1e5),          # kg/m^3 (osmium: 22,600)
    "gear": (0.0, 1e4),             # N m per unit of control
    "joint": (0.0, 1e4),            # damping, frictionloss, armature
    "ctrl": (0.0, 1e6),             # |ctrlrange| bounds
    "stiffness": (0.0, 1e6),        # N m / rad, joint springs
    "servo": (0.0, 1e6),            # kp, kv, gain, bias, forcerange, actuatorfrcrange,
                                    # springref
    "gravity": (0.0, 1e3),          # m/s^2, |gravity|
    "links_per_limb": (1, 200),     # MJCF nests a limb's bodies; robot files nest <= 256 deep
}


def _limit(path: str, value: float, kind: str) -> None:
    lo, hi = LIMITS[kind]
    if not lo <= abs(value) <= hi:
        raise ValidationError(path, value, f"|value| in [{lo:g}, {hi:g}] (robots.model.LIMITS"
                                           f"[{kind!r}])")


def _check_limits(robot: Robot, path: str) -> None:
    o = robot.options
    _limit(f"{path}.options.frame_skip", o.frame_skip, "frame_skip")
    _limit(f"{path}.options.gravity", math.sqrt(sum(g * g for g in o.gravity)), "gravity")
    b = robot.base
    for i, x in enumerate(b.pos):
        _limit(f"{path}.base.pos[{i}]", x, "length")
    _limit(f"{path}.base.radius", b.radius, "length")
    for i, h in enumerate(b.box or ()):
        _limit(f"{path}.base.box[{i}]", h, "length")
    for where, inertial in [(f"{path}.base.inertial", b.inertial)] + [
            (f"{path}.limbs[{i}] ({lb.name!r}).links[{k}] ({lk.name!r}).inertial",
             lk.mass_properties()) for i, lb in enumerate(robot.limbs)
            for k, lk in enumerate(lb.links)]:
        if inertial is None:
            continue
        _limit(f"{where}.mass", inertial.mass, "mass")
        for j in range(3):
            _limit(f"{where}.inertia[{j}]", inertial.inertia[j], "inertia")
    for i, lb in enumerate(robot.limbs):
        lp = f"{path}.limbs[{i}] ({lb.name!r})"
        _limit(f"{lp}.links (count)", len(lb.links), "links_per_limb")
        _limit(f"{lp}.tip_offset", lb.tip_offset, "length")
        for j, x in enumerate(lb.base_pos):
            _limit(f"{lp}.base_pos[{j}]", x, "length")
        for k, lk in enumerate(lb.links):
            p = f"{lp}.links[{k}] ({lk.name!r})"
            _limit(f"{p}.length", lk.length, "length")
            _limit(f"{p}.radius", lk.radius, "length")
            _limit(f"{p}.density", lk.density, "density")
            for key in ("damping", "frictionloss", "armature"):
                _limit(f"{p}.joint.{key}", getattr(lk.joint, key), "joint")
            _limit(f"{p}.joint.stiffness", lk.joint.stiffness, "stiffness")
            _limit(f"{p}.joint.springref", lk.joint.springref, "servo")
            for j, x in enumerate(lk.joint.actuatorfrcrange or ()):
                _limit(f"{p}.joint.actuatorfrcrange[{j}]", x, "servo")
            a = lk.actuator
            if a is not None:
                _limit(f"{p}.actuator.gear", a.gear, "gear")
                for j in range(2):
                    _limit(f"{p}.actuator.ctrlrange[{j}]", a.ctrlrange[j], "ctrl")
                for key in ("kp", "kv", "gain"):
                    _limit(f"{p}.actuator.{key}", getattr(a, key), "servo")
                for j in range(3):
                    _limit(f"{p}.actuator.bias[{j}]", a.bias[j], "servo")
                for j, x in enumerate(a.forcerange or ()):
                    _limit(f"{p}.actuator.forcerange[{j}]", x, "servo")


@dataclass(frozen=True)
class Robot:
    """A complete robot: base, limbs and simulation options.

    Attributes:
        name: registry name, e.g. ``"Reacher-v21"``.
        family: ``"reacher"``, ``"crawler"``, ``"manipulator"`` or ``"custom"``.
        limbs: for crawlers, in the domain's ordering rule (clockwise about +z).
        base: the torso or fixed base.
        options: simulation settings.
        split: ``"train"``, ``"test"`` or ``None`` (not part of a paper split).
        tags: free-form metadata (DOV group, design modifications, ...).
    """

    name: str
    family: str
    limbs: tuple[Limb, ...]
    base: Base = field(default_factory=Base)
    options: SimOptions = field(default_factory=SimOptions)
    split: Literal["train", "test"] | None = None
    tags: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        path = f"robot {self.name!r}"
        if not self.name:
            raise ValidationError("robot.name", self.name, "a non-empty string")
        if len(self.limbs) == 0:
            raise ValidationError(f"{path}.limbs", self.limbs, "at least one limb")
        if self.split not in (None, "train", "test"):
            raise ValidationError(f"{path}.split", self.split, "'train', 'test' or None")
        self.base.validate(f"{path}.base")
        self.options.validate(f"{path}.options")
        names: set[str] = set()
        for i, limb in enumerate(self.limbs):
            limb.validate(f"{path}.limbs[{i}] ({limb.name!r})")
            for n in [limb.name] + [lk.name for lk in limb.links]:
                if n in names:
                    raise ValidationError(f"{path}: name", n, "names unique within the robot")
                names.add(n)
        # Names from files: a named base body among the links, tip sites, joints: each once.
        bodies = ([self.base.name] if self.base.name else []) + [lk.name for lk in self.links]
        joints = [lk.joint_name for lk in self.links] + (
            [self.base.free_joint_name] if self.base.floating else [])
        for kind, group in (("body", bodies), ("tip site", [lb.tip_site for lb in self.limbs]),
                            ("joint", joints)):
            dup = sorted({n for n in group if group.count(n) > 1})
            if dup:
                raise ValidationError(f"{path}: {kind} names", dup, "names unique within the "
                                                                   "robot")
        _check_limits(self, path)

    # --- convenience -------------------------------------------------------------------
    @property
    def links(self) -> tuple[Link, ...]:
        """All links, limb by limb, in order (the order of qpos / ctrl entries)."""
        return tuple(lk for limb in self.limbs for lk in limb.links)

    @property
    def dof(self) -> int:
        """Number of hinge joints (excludes a floating base's 6 DOF)."""
        return sum(limb.dof for limb in self.limbs)

    @property
    def nu(self) -> int:
        return sum(1 for lk in self.links if lk.actuator is not None)

    @property
    def n_legs(self) -> int:
        return len(self.limbs)

    def replace(self, **changes: Any) -> Robot:
        return replace(self, **changes)

    def map_links(self, fn: Callable[[int, Link], Link]) -> Robot:
        """This robot with every link replaced by ``fn(i, link)``, ``i`` counting the links in
        :attr:`links` order (limb by limb); everything else unchanged."""
        i = 0
        limbs = []
        for limb in self.limbs:
            links = []
            for lk in limb.links:
                links.append(fn(i, lk))
                i += 1
            limbs.append(replace(limb, links=tuple(links)))
        return replace(self, limbs=tuple(limbs))


def quat_to_mat(q: Quat) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def axis_angle_quat(axis: Vec3, angle: float) -> Quat:
    """Unit quaternion (w, x, y, z) of a rotation by ``angle`` about ``axis``."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    s = math.sin(angle / 2.0)
    return (math.cos(angle / 2.0), float(a[0] * s), float(a[1] * s), float(a[2] * s))


def forward_kinematics(robot: Robot, qpos: np.ndarray, base_pos=None, base_quat=None):
    """Reference forward kinematics in numpy (float64), for tests and tools.

    Args:
        robot: the robot.
        qpos: (robot.dof,) hinge angles, limb by limb.
        base_pos: (3,) world position of the base (default ``robot.base.pos``).
        base_quat: (4,) world orientation of the base (default identity).

    Returns:
        dict name -> (pos (3,), rot (3, 3)) for every link frame and every limb tip site
        (rotation of the tip site equals its link's).
    """
    qpos = np.asarray(qpos, dtype=np.float64)
    if qpos.shape != (robot.dof,):
        raise ValueError(f"qpos must have shape ({robot.dof},), got {qpos.shape}")
    p0 = np.asarray(robot.base.pos if base_pos is None else base_pos, dtype=np.float64)
    r0 = quat_to_mat(IDENTITY_QUAT if base_quat is None else base_quat)
    out = {}
    k = 0
    for limb in robot.limbs:
        pos = p0 + r0 @ np.asarray(limb.base_pos)
        rot = r0 @ quat_to_mat(limb.base_quat)
        prev_end = np.zeros(3)
        for link in limb.links:
            pos = pos + rot @ prev_end
            rot = rot @ quat_to_mat(link.quat)
            rot = rot @ quat_to_mat(axis_angle_quat(link.joint.axis, qpos[k]))
            out[link.name] = (pos.copy(), rot.copy())
            prev_end = link.end
            k += 1
        last = limb.links[-1]
        d = np.asarray(last.direction)
        out[limb.tip_site] = (pos + rot @ (d * (last.length + limb.tip_offset)), rot.copy())
    return out
