"""Crawling robots: the paper's 56 quadrupeds and hexapods (appendix tables "Crawling robot
environments" and "Crawling robot environments with multiple DOVs").

The paper gives symmetry, legs, DOF per leg and the design modifications but no dimensions;
the values here are this project's choices for a small Ant-like robot inside the DOV limits
(link lengths 0.07-0.17 m, joint range spans 0.7-1.6 rad). ``docs/robots.md`` explains each.

Frames and ordering:

* Forward is +y, up is +z. Legs attach on the torso sphere, on the circle LEG_ATTACH_Z below
  its centre, at azimuths
  ``90 deg - (k + 1/2) * 360 deg / n`` (k = 0..n-1), i.e. clockwise about +z seen from above,
  starting with the first leg clockwise from the forward direction (front right). ``L1 ..
  L6`` of the tables are the limbs ``leg1 .. leg6`` in this order.
* Radial symmetry: each leg points away from the torso centre (heading = azimuth).
  Bilateral symmetry: the same attachment points, legs pointing sideways (heading 0 for
  legs with x > 0, 180 deg for x < 0), mirror-symmetric about the y-z plane.
* Leg frame: x along the leg's heading (horizontal, outward), z up. The coxa turns about the
  leg frame's z (yaw, positive = counter-clockwise seen from above) and extends horizontally
  along x. The femur (3-DOF legs) and the tibia turn about the y axis of their frame
  (pitch, positive = tip down). The femur is horizontal at q = 0; the tibia's frame is pitched
  down by ``TIBIA_PITCH`` relative to its parent, so at q = 0 every foot is at the same depth
  below the hip, whatever the DOF of the leg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from robots.model import (
    Actuator,
    Base,
    Joint,
    Limb,
    Link,
    Robot,
    SimOptions,
    axis_angle_quat,
    forward_kinematics,
    sphere_inertial,
)

# --- Nominal design (docs/robots.md, "Crawlers") ----------------------------------------------
TORSO_RADIUS = 0.08  # m, sphere
TORSO_MASS = 0.5  # kg (a shell with electronics; inertia of a uniform sphere of this mass)
LEG_RADIUS = 0.012  # m, capsule radius of every leg link
LEG_DENSITY = 1000.0  # kg/m^3
# Legs start on the torso's surface, 0.03 m below its centre (a belly mount: the torso then
# rides higher than the hips, which keeps it off the ground when the legs sag).
LEG_ATTACH_Z = -0.03
LEG_ATTACH_RADIUS = (TORSO_RADIUS**2 - LEG_ATTACH_Z**2) ** 0.5

COXA_LENGTH = 0.08
FEMUR_LENGTH = 0.10
TIBIA_LENGTH = 0.14
# Ranges (rad). Spans: coxa 1.047 (the authors' Ant hip, -30..30 deg), femur 1.0, tibia 1.2,
# all inside the DOV limits [0.7, 1.6]. The pitch ranges allow less travel tip-up than
# tip-down, so that under zero control the robot settles on its joint limits with the torso
# clear of the ground (docs/robots.md derives the resting height).
COXA_RANGE = (-math.pi / 6.0, math.pi / 6.0)
FEMUR_RANGE = (-0.1, 0.9)
TIBIA_RANGE = (-0.35, 0.85)
TIBIA_PITCH = 1.2  # rad, the tibia points 68.8 deg below its parent at q = 0

ARMATURE = 0.005  # kg m^2
DAMPING = 0.1  # N m s / rad
FRICTIONLOSS = 0.02
GEAR = 3.0  # N m at |ctrl| = 1 (docs/robots.md: torque vs weight)
CTRLRANGE = (-1.0, 1.0)

TIMESTEP = 0.01
FRAME_SKIP = 5
START_CLEARANCE = 0.005  # m, lowest point of the robot above the ground at the start

# Torso-centre heights of a "healthy" crawler (the survival reward's "not too close or far from
# the surface"; the authors' Ant uses z > 0.2): lying on its belly the torso centre is at
# TORSO_RADIUS = 0.08, standing at q = 0 at 0.1725, legs fully pushed down below 0.26.
HEALTHY_Z_RANGE = (0.09, 0.40)

# Design modifications in concrete numbers.
WIDE_COXA_SPAN = 1.5
NARROW_SPAN = 0.8
WIDE_TIBIA_SPAN = 1.6
BASE_SHIFT = math.radians(15.0)  # a moved leg base: 15 deg counter-clockwise

CRAWLER_OPTIONS = SimOptions(
    timestep=TIMESTEP, integrator="RK4", frame_skip=FRAME_SKIP, ground=True
)

NOMINAL_LENGTH = {"C": COXA_LENGTH, "F": FEMUR_LENGTH, "T": TIBIA_LENGTH}
NOMINAL_RANGE = {"C": COXA_RANGE, "F": FEMUR_RANGE, "T": TIBIA_RANGE}
PART_NAME = {"C": "coxa", "F": "femur", "T": "tibia"}


@dataclass(frozen=True)
class Mod:
    """One concrete design modification.

    Attributes:
        kind: ``"dof"`` (leg ``part`` gets ``value`` joints: 3 adds a femur, 2 removes it),
            ``"range"`` (joint ``part`` gets span ``value`` rad, both limits scaled by
            ``value / nominal span`` so q = 0 stays inside), ``"length"`` (link ``part`` gets
            length ``value`` m) or ``"base"`` (leg ``part``'s attachment moves ``value`` rad
            counter-clockwise along the attachment circle; its heading is unchanged).
        part: ``"L<k>"`` for dof/base, ``"C<k>"``, ``"F<k>"`` or ``"T<k>"`` for range/length.
        value: see ``kind``.
    """

    kind: Literal["dof", "range", "length", "base"]
    part: str
    value: float

    def describe(self) -> str:
        if self.kind == "dof":
            return f"{int(self.value)}-DOF in {self.part}"
        if self.kind == "range":
            return f"{self.part} range span {self.value:g} rad"
        if self.kind == "length":
            return f"{self.part} length {self.value:g} m"
        return f"{self.part} base moved {math.degrees(self.value):g} deg counter-clockwise"


def _dof(*legs: int, to: int) -> tuple[Mod, ...]:
    return tuple(Mod("dof", f"L{k}", to) for k in legs)


def _rng(part: str, span: float) -> Mod:
    return Mod("range", part, span)


def _len(part: str, length: float) -> Mod:
    return Mod("length", part, length)


def _base(*legs: int) -> tuple[Mod, ...]:
    return tuple(Mod("base", f"L{k}", BASE_SHIFT) for k in legs)


W_C, W_T, N = WIDE_COXA_SPAN, WIDE_TIBIA_SPAN, NARROW_SPAN


@dataclass(frozen=True)
class CrawlerRow:
    """One row of the paper's crawler tables, with the modifications made concrete."""

    kind: Literal["Quadruped", "Hexapod"]
    suffix: str
    symmetry: Literal["radial", "bilateral"]
    dof_per_leg: int
    starred: bool
    mods: tuple[Mod, ...]
    paper: str  # the table's "Design modifications" cell
    note: str = ""

    @property
    def name(self) -> str:
        return f"{self.kind}-v{self.suffix}"

    @property
    def n_legs(self) -> int:
        return 4 if self.kind == "Quadruped" else 6


R, B = "radial", "bilateral"
Q, H = "Quadruped", "Hexapod"

# The single place where the paper's crawler tables live (table order). Ranges: the first
# listed joint is widened, the second narrowed, the third widened (femurs are only narrowed,
# see docs/robots.md); lengths: coxae get longer (0.12 or 0.15), tibiae shorter (0.10) or
# longer (0.16), femurs longer (0.13) or shorter (0.08).
CRAWLER_TABLE: tuple[CrawlerRow, ...] = (
    # --- single DOV: DOF per leg -----------------------------------------------------------
    CrawlerRow(Q, "10", R, 2, True, (), "None"),
    CrawlerRow(Q, "11", R, 2, True, _dof(1, to=3), "3-DOF in L1"),
    CrawlerRow(Q, "12", R, 2, False, _dof(1, 2, to=3), "3-DOF in L1, L2"),
    CrawlerRow(Q, "13", R, 3, False, _dof(4, to=2), "2-DOF in L4"),
    CrawlerRow(Q, "14", R, 3, False, (), "None"),
    CrawlerRow(Q, "20", B, 2, False, (), "None"),
    CrawlerRow(Q, "21", B, 2, True, _dof(1, to=3), "3-DOF in L1"),
    CrawlerRow(Q, "22", B, 2, True, _dof(2, to=3), "3-DOF in L2"),
    CrawlerRow(Q, "23", B, 2, False, _dof(3, to=3), "3-DOF in L3"),
    CrawlerRow(Q, "24", B, 2, False, _dof(4, to=3), "3-DOF in L4"),
    CrawlerRow(Q, "25", B, 3, False, _dof(2, 4, to=2), "2-DOF in L2, L4"),
    CrawlerRow(Q, "26", B, 3, True, (), "None"),
    # --- single DOV: joint ranges ----------------------------------------------------------
    CrawlerRow(Q, "31", B, 2, False, (_rng("C1", W_C), _rng("T1", N), _rng("T4", W_T)),
               "Modified C1,T1,T4 ranges"),
    CrawlerRow(Q, "32", B, 2, True, (_rng("C3", W_C), _rng("C4", N), _rng("T2", W_T)),
               "Modified C3,C4,T2 ranges"),
    CrawlerRow(Q, "33", B, 2, True, (_rng("C1", W_C), _rng("C2", N), _rng("C3", W_C)),
               "Modified C1,C2,C3 ranges"),
    CrawlerRow(Q, "34", B, 2, False, (_rng("C3", W_C), _rng("C4", N), _rng("T4", W_T)),
               "Modified C3,C4,T4 ranges"),
    CrawlerRow(Q, "35", B, 2, False, (_rng("C2", W_C), _rng("T1", N), _rng("T2", W_T)),
               "Modified C2,T1,T2 ranges"),
    # --- single DOV: link lengths ----------------------------------------------------------
    CrawlerRow(Q, "41", R, 2, False, (_len("C1", 0.12), _len("T3", 0.10), _len("T4", 0.16)),
               "Modified C1,T3,T4 lengths"),
    CrawlerRow(Q, "42", R, 2, False, (_len("C2", 0.12), _len("C3", 0.15), _len("T3", 0.16)),
               "Modified C2,C3,T3 lengths"),
    CrawlerRow(Q, "43", R, 2, True, (_len("C1", 0.12), _len("C2", 0.15), _len("T4", 0.10)),
               "Modified C1,C2,T4 lengths"),
    CrawlerRow(Q, "44", R, 2, True, (_len("C1", 0.12), _len("T2", 0.10), _len("T4", 0.16)),
               "Modified C1,T2,T4 lengths"),
    CrawlerRow(Q, "45", R, 2, False, (_len("C2", 0.12), _len("C3", 0.15), _len("T1", 0.10)),
               "Modified C2,C3,T1 lengths"),
    # --- hexapods, single DOV: DOF per leg -------------------------------------------------
    CrawlerRow(H, "10", R, 2, True, (), "None"),
    CrawlerRow(H, "11", R, 2, True, _dof(2, to=3), "3-DOF in L2"),
    CrawlerRow(H, "12", R, 2, False, _dof(2, 6, to=3), "3-DOF in L2, L6"),
    CrawlerRow(H, "13", R, 2, False, _dof(2, 4, 6, to=3), "3-DOF in L2, L4, L6"),
    CrawlerRow(H, "14", R, 3, False, _dof(3, 5, to=2), "2-DOF in L3, L5"),
    CrawlerRow(H, "15", R, 3, False, _dof(5, to=2), "2-DOF in L5"),
    CrawlerRow(H, "16", R, 3, True, (), "None"),
    CrawlerRow(H, "20", B, 2, False, (), "None"),
    CrawlerRow(H, "21", B, 2, True, _dof(1, to=3), "3-DOF in L1"),
    CrawlerRow(H, "22", B, 2, True, _dof(1, 3, to=3), "3-DOF in L1, L3"),
    CrawlerRow(H, "23", B, 3, False, _dof(2, 4, 6, to=2), "2-DOF in L2, L4, L6"),
    CrawlerRow(H, "24", B, 3, False, _dof(4, 6, to=2), "2-DOF in L4, L6"),
    CrawlerRow(H, "25", B, 3, True, _dof(6, to=2), "2-DOF in L6"),
    CrawlerRow(H, "26", B, 3, False, (), "None"),
    # --- hexapods, single DOV: joint ranges ------------------------------------------------
    CrawlerRow(H, "31", R, 2, False, (_rng("C1", W_C), _rng("C6", N), _rng("T2", W_T)),
               "Modified C1,C6,T2 ranges"),
    CrawlerRow(H, "32", R, 2, True, (_rng("C3", W_C), _rng("T3", N), _rng("T4", W_T)),
               "Modified C3,T3,T4 ranges"),
    CrawlerRow(H, "33", R, 2, True, (_rng("T1", W_T), _rng("T3", N), _rng("T5", W_T)),
               "Modified T1,T3,T5 ranges"),
    CrawlerRow(H, "34", R, 2, False, (_rng("C2", W_C), _rng("C5", N), _rng("T6", W_T)),
               "Modified C2,C5,T6 ranges"),
    CrawlerRow(H, "35", R, 2, False, (_rng("C2", W_C), _rng("T3", N), _rng("T4", W_T)),
               "Modified C2,T3,T4 ranges"),
    # --- hexapods, single DOV: link lengths ------------------------------------------------
    CrawlerRow(H, "41", B, 2, False, (_len("C1", 0.12), _len("C2", 0.15), _len("C6", 0.12)),
               "Modified C1,C2,C6 lengths"),
    CrawlerRow(H, "42", B, 2, False, (_len("C6", 0.12), _len("T3", 0.10), _len("T5", 0.16)),
               "Modified C6,T3,T5 lengths"),
    CrawlerRow(H, "43", B, 2, True, (_len("C3", 0.12), _len("C4", 0.15), _len("T4", 0.10)),
               "Modified C3,C4,T4 lengths"),
    CrawlerRow(H, "44", B, 2, True, (_len("C5", 0.12), _len("T1", 0.10), _len("T6", 0.16)),
               "Modified C5,T1,T6 lengths"),
    CrawlerRow(H, "45", B, 2, False, (_len("C1", 0.12), _len("T2", 0.10), _len("T5", 0.16)),
               "Modified C1,T2,T5 lengths"),
    # --- multiple DOVs (second table) ------------------------------------------------------
    CrawlerRow(Q, "51", R, 2, False,
               (*_base(1), _len("T1", 0.10), _rng("C3", W_C), _rng("T4", N)),
               "L1 base location; T1 length; C3, T4 ranges"),
    CrawlerRow(Q, "52", B, 2, False,
               (*_dof(3, to=3), _len("F3", 0.13), _rng("C2", W_C), _rng("T1", N)),
               "3 DOF L3; F3 length; C2, T1 ranges"),
    CrawlerRow(Q, "53", R, 3, False,
               (*_dof(4, to=2), _len("F3", 0.08), *_base(3, 4), _rng("F1", N)),
               "2 DOF L4; F3 length; L3, L4 base location; F1 range"),
    CrawlerRow(Q, "54", R, 3, False,
               (*_base(3), _len("F1", 0.13), _rng("T2", W_T)),
               "L3 base location; F1 length; T2 range"),
    CrawlerRow(Q, "55", R, 3, False,
               (*_dof(1, 3, to=2), _len("F4", 0.08), _rng("C2", W_C), _rng("T1", N),
                _rng("F4", N)),
               "2 DOF L1,L3; F4 length; C2, T1, F4 ranges"),
    CrawlerRow(H, "51", R, 2, False,
               (*_dof(2, 6, to=3), _len("T2", 0.10), _len("C4", 0.12), _rng("C1", W_C),
                _rng("F6", N)),
               "3 DOF L2, L6; T2, C4 lengths; C1, F6 ranges"),
    CrawlerRow(H, "52", R, 2, False,
               (*_dof(2, to=3), _len("F2", 0.13), _rng("T5", W_T)),
               "3 DOF L2; F2 length; T5 range"),
    CrawlerRow(H, "53", R, 2, False,
               (*_base(5), _len("T2", 0.10), _rng("C1", W_C), _rng("T1", N)),
               "L5 base location; F2 length; C1, T1 range",
               note="L2 of this 2-DOF design has no femur: the paper's 'F2 length' is applied "
               "to L2's distal link, the tibia T2"),
    CrawlerRow(H, "54", B, 3, False,
               (*_base(4), *_dof(2, 4, 6, to=2), _len("F3", 0.13), _rng("C3", W_C),
                _rng("T3", N)),
               "L4 base location; 2 DOF L2,L4,L6; F3 length; C3, T3 range"),
    CrawlerRow(H, "55", B, 3, False,
               (*_base(6), _rng("C3", W_C), _rng("T3", N), _rng("F2", N)),
               "L6 base location; C3, T3 range; F2 range"),
)


@dataclass
class _LegSpec:
    dof: int
    azimuth: float
    heading: float
    lengths: dict[str, float]
    spans: dict[str, float]

    def parts(self) -> tuple[str, ...]:
        return ("C", "F", "T") if self.dof == 3 else ("C", "T")


def _scaled_range(nominal: tuple[float, float], span: float) -> tuple[float, float]:
    k = span / (nominal[1] - nominal[0])
    return (nominal[0] * k, nominal[1] * k)


def leg_azimuths(n_legs: int) -> list[float]:
    """Azimuths (rad, from +x, counter-clockwise) of the leg attachments, in leg order:
    clockwise from the front right, ``pi/2 - (k + 1/2) 2 pi / n``, wrapped to (-pi, pi]."""
    out = []
    for k in range(n_legs):
        a = math.pi / 2.0 - (k + 0.5) * 2.0 * math.pi / n_legs
        out.append(math.atan2(math.sin(a), math.cos(a)))
    return out


def _heading(symmetry: str, azimuth: float) -> float:
    if symmetry == "radial":
        return azimuth
    # Bilateral: sideways, towards the side the leg is on. No attachment sits on the y axis
    # (azimuths are offset by half a leg spacing from +y), so the side is always defined.
    return 0.0 if math.cos(azimuth) > 0 else math.pi


def _apply(legs: list[_LegSpec], mod: Mod, robot: str) -> None:
    k = int(mod.part[1:]) - 1
    if not 0 <= k < len(legs):
        raise ValueError(f"{robot}: modification {mod} names a leg that does not exist")
    leg = legs[k]
    part = mod.part[0]
    if mod.kind == "dof":
        leg.dof = int(mod.value)
    elif mod.kind == "base":
        leg.azimuth += mod.value
    else:
        if part not in leg.parts():
            raise ValueError(f"{robot}: modification {mod} names a link leg {k + 1} lacks")
        (leg.lengths if mod.kind == "length" else leg.spans)[part] = float(mod.value)


def _link(leg_name: str, part: str, spec: _LegSpec) -> Link:
    axis = (0.0, 0.0, 1.0) if part == "C" else (0.0, 1.0, 0.0)
    quat = axis_angle_quat((0.0, 1.0, 0.0), TIBIA_PITCH) if part == "T" else (1.0, 0.0, 0.0, 0.0)
    return Link(
        name=f"{leg_name}_{PART_NAME[part]}",
        length=spec.lengths[part],
        joint=Joint(
            axis=axis,
            range=_scaled_range(NOMINAL_RANGE[part], spec.spans[part]),
            damping=DAMPING,
            frictionloss=FRICTIONLOSS,
            armature=ARMATURE,
        ),
        actuator=Actuator(gear=GEAR, ctrlrange=CTRLRANGE),
        direction=(1.0, 0.0, 0.0),
        quat=quat,
        radius=LEG_RADIUS,
        density=LEG_DENSITY,
    )


def _lowest_point(limbs: tuple[Limb, ...]) -> float:
    """Lowest z of any leg capsule at q = 0 with the torso centre at the origin."""
    probe = Robot(name="probe", family="crawler", limbs=limbs,
                  base=Base(floating=True, radius=TORSO_RADIUS,
                            inertial=sphere_inertial(TORSO_RADIUS, mass=TORSO_MASS)))
    fk = forward_kinematics(probe, [0.0] * probe.dof, base_pos=(0.0, 0.0, 0.0))
    low = -TORSO_RADIUS
    for limb in limbs:
        for link in limb.links:
            pos, rot = fk[link.name]
            end = pos + rot @ link.end
            low = min(low, pos[2] - link.radius, end[2] - link.radius)
    return float(low)


def make_crawler(
    name: str,
    n_legs: int,
    symmetry: str,
    dof_per_leg: int,
    mods: tuple[Mod, ...] = (),
    split: str | None = None,
    tags: dict | None = None,
    lengths: dict[str, float] | None = None,
    spans: dict[str, float] | None = None,
) -> Robot:
    """A crawler of the nominal design with the given modifications applied in order.

    Args:
        name: registry name.
        n_legs: number of legs (the paper: 4 or 6).
        symmetry: ``"radial"`` or ``"bilateral"``.
        dof_per_leg: joints per leg before modifications (2 or 3).
        mods: concrete modifications (see :class:`Mod`).
        split: ``"train"``, ``"test"`` or ``None``.
        tags: extra metadata merged over the generated tags.
        lengths, spans: per-part overrides of the nominal link lengths / range spans for
            every leg, keys ``"C"``, ``"F"``, ``"T"`` (used by the OOD generators).
    """
    if symmetry not in ("radial", "bilateral"):
        raise ValueError(f"crawler {name!r}: symmetry must be 'radial' or 'bilateral', "
                         f"got {symmetry!r}")
    if dof_per_leg not in (2, 3):
        raise ValueError(f"crawler {name!r}: dof_per_leg must be 2 or 3, got {dof_per_leg!r}")
    if n_legs < 1:
        raise ValueError(f"crawler {name!r}: needs at least one leg, got {n_legs}")
    base_len = dict(NOMINAL_LENGTH, **(lengths or {}))
    base_span = {p: r[1] - r[0] for p, r in NOMINAL_RANGE.items()}
    base_span.update(spans or {})
    legs = [
        _LegSpec(dof_per_leg, az, _heading(symmetry, az), dict(base_len), dict(base_span))
        for az in leg_azimuths(n_legs)
    ]
    for mod in mods:
        _apply(legs, mod, name)

    limbs = []
    for k, spec in enumerate(legs, start=1):
        leg_name = f"leg{k}"
        limbs.append(
            Limb(
                name=leg_name,
                links=tuple(_link(leg_name, p, spec) for p in spec.parts()),
                base_pos=(
                    LEG_ATTACH_RADIUS * math.cos(spec.azimuth),
                    LEG_ATTACH_RADIUS * math.sin(spec.azimuth),
                    LEG_ATTACH_Z,
                ),
                base_quat=axis_angle_quat((0.0, 0.0, 1.0), spec.heading),
                tip_offset=LEG_RADIUS,
            )
        )
    limbs_t = tuple(limbs)
    z0 = -_lowest_point(limbs_t) + START_CLEARANCE
    all_tags = {
        "symmetry": symmetry,
        "n_legs": n_legs,
        "dof_per_leg": dof_per_leg,
        "leg_dofs": [s.dof for s in legs],
        "modifications": [m.describe() for m in mods],
        "healthy_min_z": HEALTHY_Z_RANGE[0],
        "healthy_max_z": HEALTHY_Z_RANGE[1],
    }
    all_tags.update(tags or {})
    return Robot(
        name=name,
        family="crawler",
        limbs=limbs_t,
        base=Base(
            floating=True,
            pos=(0.0, 0.0, z0),
            radius=TORSO_RADIUS,
            inertial=sphere_inertial(TORSO_RADIUS, mass=TORSO_MASS),
        ),
        options=CRAWLER_OPTIONS,
        split=split,
        tags=all_tags,
    )


def paper_crawlers() -> list[Robot]:
    """The 56 crawlers of the paper's two tables, in table order (starred = train)."""
    robots = []
    for row in CRAWLER_TABLE:
        tags = {
            "dov_group": f"{row.kind}-v{row.suffix[0]}x",
            "paper_starred": row.starred,
            "paper_modifications": row.paper,
            "multi_dov": row.suffix[0] == "5",
        }
        if row.note:
            tags["note"] = row.note
        robots.append(
            make_crawler(
                row.name,
                row.n_legs,
                row.symmetry,
                row.dof_per_leg,
                row.mods,
                split="train" if row.starred else "test",
                tags=tags,
            )
        )
    return robots
