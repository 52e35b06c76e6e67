"""Crawling robots: the paper's 56 quadrupeds and hexapods (appendix tables "Crawling robot
environments" and "Crawling robot environments with multiple DOVs"), built as the authors
built them.

The paper gives symmetry, legs, DOF per leg and the design modifications but no dimensions.
The numbers here are those of the authors' robot files (``CustomEnvs/Model xmls/2.
Crawlers/<Kind>_<nn>.xml`` in github.com/Ashish017/CASNET, commit 73ec542c): every crawler is
a modification of gymnasium's Ant. ``docs/robots.md`` ("Crawlers") lists the facts and where
the files and the paper's tables disagree.

The nominal designs:

* Radial (Ant): torso a sphere of radius 0.25 m; leg ``k`` attached at distance
  ``0.2 sqrt 2`` from the torso centre at azimuth ``90 deg - (k + 1/2) 360 deg / n``, pointing
  away from the centre.
* Bilateral: torso a box of half extents (0.25, 0.55, 0.07) m; legs attached at
  (+-0.25, +-0.55) (and (+-0.25, 0) for the middle legs of a hexapod), pointing sideways.
* Every leg: a hip hinge about the vertical (range -30..30 deg) turning a capsule of length
  ``0.2 sqrt 2`` (radial) / 0.3 (bilateral), then for a 3-DOF leg a knee hinge (pitch,
  -30..30 deg) turning a capsule of the same length, then the ankle hinge (pitch, 10..90 deg,
  positive = foot down) turning a capsule of twice the hip's length. All capsules have
  radius 0.06; all geometry has density 5 kg/m^3 and the inertia of its shape.
* Joints: armature 1, damping 1, no friction loss; motors gear 150, ctrlrange -1..1.
  Integrator RK4, timestep 0.01 s, 5 physics steps per env step, friction 1; the torso
  starts at z = 0.75 m.

The authors' files also carry a fixed capsule from the torso centre to each leg's attachment
point. It is part of the torso here: its mass and inertia are merged into the torso's; its
ground contact is implied by the torso geom (which contains its inner end) and the hip
capsule (whose inner end sphere is its outer end), since a capsule touches a plane first at
one of its end spheres.

Frames and ordering:

* Forward is +y, up is +z. ``L1 .. L6`` of the tables are the limbs ``leg1 .. leg6``,
  clockwise seen from above starting with the front-right leg (the authors' order).
* Leg frame: x along the leg's heading (horizontal, outward), z up. The hip turns about
  +z for legs on the +x side and about -z on the -x side (the authors' mirror convention);
  knee and ankle turn about the leg frame's +y (positive = tip down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from robots import model as rm
from robots.geometry import merge_inertial

#: Where the numbers come from (a comment in each robot's tags names its file).
AUTHORS_REPO = "github.com/Ashish017/CASNET"
AUTHORS_COMMIT = "73ec542c4c3fa1f97686796f0c385c71cad3e8d5"
AUTHORS_DIR = "CustomEnvs/Model xmls/2. Crawlers"

# --- Nominal design (the authors' files) -----------------------------------------------------
DENSITY = 5.0  # kg/m^3, every geom
TORSO_RADIUS = 0.25  # m, radial designs: sphere
TORSO_BOX = (0.25, 0.55, 0.07)  # m, bilateral designs: box half extents
LEG_RADIUS = 0.06  # m, every capsule
START_Z = 0.75  # m, torso centre at the start

RADIAL_ATTACH = 0.2 * math.sqrt(2.0)  # m, distance of a radial leg's hip from the centre
RADIAL_HIP = 0.2 * math.sqrt(2.0)  # m
BILATERAL_HIP = 0.3  # m
BILATERAL_ATTACH = {4: ((0.25, 0.55), (0.25, -0.55), (-0.25, -0.55), (-0.25, 0.55)),
                    6: ((0.25, 0.55), (0.25, 0.0), (0.25, -0.55), (-0.25, -0.55),
                        (-0.25, 0.0), (-0.25, 0.55))}

HIP_RANGE = (-math.radians(30.0), math.radians(30.0))
KNEE_RANGE = (-math.radians(30.0), math.radians(30.0))
ANKLE_RANGE = (math.radians(10.0), math.radians(90.0))

ARMATURE = 1.0  # kg m^2
DAMPING = 1.0  # N m s / rad
FRICTIONLOSS = 0.0
GEAR = 150.0  # N m at |ctrl| = 1
CTRLRANGE = (-1.0, 1.0)

TIMESTEP = 0.01
FRAME_SKIP = 5

#: Torso-centre height below which a crawler is "unhealthy" (the authors' env: the survival
#: bonus and the episode end when ``z < 0.2``; no upper bound).
HEALTHY_MIN_Z = 0.2

CRAWLER_OPTIONS = rm.SimOptions(
    timestep=TIMESTEP, integrator="RK4", frame_skip=FRAME_SKIP, ground=True
)

PART_NAME = {"C": "coxa", "F": "femur", "T": "tibia"}
NOMINAL_RANGE = {"C": HIP_RANGE, "F": KNEE_RANGE, "T": ANKLE_RANGE}


@dataclass(frozen=True)
class Mod:
    """One concrete design modification of the nominal design.

    Attributes:
        kind: ``"dof"`` (leg ``part`` gets ``value`` joints: 3 adds a knee link of the hip's
            length and range, 2 removes it), ``"range"`` (joint ``part`` gets the limits
            ``value = (lower, upper)`` rad), ``"span"`` (joint ``part`` gets a range of
            width ``value`` rad about its nominal centre), ``"length"`` (link ``part`` gets
            length ``value`` m) or ``"base"`` (leg ``part``'s hip moves to ``value = (x, y)``
            m in the torso frame; its heading is unchanged, as in the authors' files).
        part: ``"L<k>"`` for dof/base, ``"C<k>"``, ``"F<k>"`` or ``"T<k>"`` otherwise.
        value: see ``kind``.
    """

    kind: Literal["dof", "range", "span", "length", "base"]
    part: str
    value: float | tuple[float, float]

    def describe(self) -> str:
        if self.kind == "dof":
            return f"{int(self.value)}-DOF in {self.part}"
        if self.kind == "range":
            lo, hi = self.value
            return f"{self.part} range {math.degrees(lo):g}..{math.degrees(hi):g} deg"
        if self.kind == "span":
            return f"{self.part} range span {self.value:g} rad"
        if self.kind == "length":
            return f"{self.part} length {self.value:g} m"
        x, y = self.value
        return f"{self.part} base at ({x:g}, {y:g}) m"


def _dof(leg: int, to: int) -> Mod:
    return Mod("dof", f"L{leg}", to)


def _rng(part: str, lo_deg: float, hi_deg: float) -> Mod:
    return Mod("range", part, (math.radians(lo_deg), math.radians(hi_deg)))


def _len(part: str, length: float) -> Mod:
    return Mod("length", part, length)


def _base(leg: int, x: float, y: float) -> Mod:
    return Mod("base", f"L{leg}", (x, y))


@dataclass(frozen=True)
class CrawlerRow:
    """One row of the paper's crawler tables with the authors' file's modifications."""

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

    @property
    def source(self) -> str:
        return f"{AUTHORS_DIR}/{self.kind}_{self.suffix}.xml"


R, B = "radial", "bilateral"
Q, H = "Quadruped", "Hexapod"

# The paper's crawler tables in table order, each row with the modifications of the
# authors' file for it (relative to the nominal design of its symmetry and DOF per leg).
CRAWLER_TABLE: tuple[CrawlerRow, ...] = (
    CrawlerRow(Q, "10", R, 2, True, (),
        "None"),
    CrawlerRow(Q, "11", R, 2, True, (_dof(1, 3),),
        "3-DOF in L1"),
    CrawlerRow(Q, "12", R, 2, False, (_dof(1, 3), _dof(2, 3)),
        "3-DOF in L1, L2"),
    CrawlerRow(Q, "13", R, 3, False, (_dof(4, 2),),
        "2-DOF in L4"),
    CrawlerRow(Q, "14", R, 3, False, (),
        "None"),
    CrawlerRow(Q, "20", B, 2, False, (),
        "None"),
    CrawlerRow(Q, "21", B, 2, True, (_dof(1, 3),),
        "3-DOF in L1"),
    CrawlerRow(Q, "22", B, 2, True, (_dof(2, 3),),
        "3-DOF in L2"),
    CrawlerRow(Q, "23", B, 2, False, (_dof(3, 3),),
        "3-DOF in L3"),
    CrawlerRow(Q, "24", B, 2, False, (_dof(4, 3),),
        "3-DOF in L4"),
    CrawlerRow(Q, "25", B, 3, False, (_dof(1, 2), _dof(3, 2)),
        "2-DOF in L2, L4",
        note="the file's 2-DOF legs are L1, L3"),
    CrawlerRow(Q, "26", B, 3, True, (),
        "None"),
    CrawlerRow(Q, "31", B, 2, False, (_rng("C1", -20, 20), _rng("T1", 30, 90), _rng("T4", 15, 85)),
        "Modified C1,T1,T4 ranges"),
    CrawlerRow(Q, "32", B, 2, True, (
         _rng("T2", -10, 90), _rng("C3", -10, 10), _rng("C4", -50, 50),),
        "Modified C3,C4,T2 ranges"),
    CrawlerRow(Q, "33", B, 2, True, (
         _rng("C1", -10, 20), _rng("C2", -20, 10), _rng("C3", -40, 35),),
        "Modified C1,C2,C3 ranges"),
    CrawlerRow(Q, "34", B, 2, False, (
         _rng("C3", -40, 20), _rng("C4", -40, 40), _rng("T4", 30, 60),),
        "Modified C3,C4,T4 ranges"),
    CrawlerRow(Q, "35", B, 2, False, (_rng("T1", -20, 60), _rng("C2", 0, 40), _rng("T2", 0, 75)),
        "Modified C2,T1,T2 ranges"),
    CrawlerRow(Q, "41", R, 2, False, (_len("C1", 0.3203), _len("T3", 0.7637), _len("T4", 0.396)),
        "Modified C1,T3,T4 lengths"),
    CrawlerRow(Q, "42", R, 2, False, (_len("C2", 0.198), _len("C3", 0.4243), _len("T3", 0.792)),
        "Modified C2,C3,T3 lengths"),
    CrawlerRow(Q, "43", R, 2, True, (_len("C1", 0.396), _len("T2", 0.4808), _len("C4", 0.4384)),
        "Modified C1,C2,T4 lengths",
        note="the file modifies C1, C4, T2"),
    CrawlerRow(Q, "44", R, 2, True, (_len("T2", 0.495), _len("C4", 0.3536), _len("T4", 0.6505)),
        "Modified C1,T2,T4 lengths",
        note="the file modifies C4, T2, T4"),
    CrawlerRow(Q, "45", R, 2, False, (_len("T1", 0.5233), _len("C2", 0.3253), _len("C3", 0.2404)),
        "Modified C2,C3,T1 lengths"),
    CrawlerRow(H, "10", R, 2, True, (),
        "None"),
    CrawlerRow(H, "11", R, 2, True, (_dof(2, 3),),
        "3-DOF in L2"),
    CrawlerRow(H, "12", R, 2, False, (_dof(2, 3), _dof(6, 3)),
        "3-DOF in L2, L6"),
    CrawlerRow(H, "13", R, 2, False, (_dof(2, 3), _dof(4, 3), _dof(6, 3)),
        "3-DOF in L2, L4, L6"),
    CrawlerRow(H, "14", R, 3, False, (_dof(3, 2), _dof(5, 2)),
        "2-DOF in L3, L5"),
    CrawlerRow(H, "15", R, 3, False, (_dof(5, 2),),
        "2-DOF in L5"),
    CrawlerRow(H, "16", R, 3, True, (),
        "None"),
    CrawlerRow(H, "20", B, 2, False, (),
        "None"),
    CrawlerRow(H, "21", B, 2, True, (_dof(1, 3),),
        "3-DOF in L1"),
    CrawlerRow(H, "22", B, 2, True, (_dof(1, 3), _dof(3, 3)),
        "3-DOF in L1, L3"),
    CrawlerRow(H, "23", B, 3, False, (_dof(2, 2), _dof(4, 2), _dof(6, 2)),
        "2-DOF in L2, L4, L6"),
    CrawlerRow(H, "24", B, 3, False, (_dof(4, 2), _dof(6, 2)),
        "2-DOF in L4, L6"),
    CrawlerRow(H, "25", B, 3, True, (_dof(6, 2),),
        "2-DOF in L6"),
    CrawlerRow(H, "26", B, 3, False, (),
        "None"),
    CrawlerRow(H, "31", R, 2, False, (_rng("C1", -40, 45), _rng("T2", 0, 60), _rng("C6", -10, 20)),
        "Modified C1,C6,T2 ranges"),
    CrawlerRow(H, "32", R, 2, True, (_rng("C3", -10, 40), _rng("T3", 20, 80), _rng("T4", 10, 40)),
        "Modified C3,T3,T4 ranges"),
    CrawlerRow(H, "33", R, 2, True, (_rng("T1", 25, 80), _rng("T3", 30, 75), _rng("T5", 20, 90)),
        "Modified T1,T3,T5 ranges"),
    CrawlerRow(H, "34", R, 2, False, (
         _rng("T1", 25, 80), _rng("C2", -25, 25), _rng("T3", 30, 75), _rng("C5", -50, 45),
         _rng("T5", 20, 90), _rng("T6", 25, 75),),
        "Modified C2,C5,T6 ranges",
        note="the file also has Hexapod-v33's T1, T3, T5 ranges"),
    CrawlerRow(H, "35", R, 2, False, (_rng("T2", 0, 90), _rng("C3", -40, 50), _rng("T4", -10, 70)),
        "Modified C2,T3,T4 ranges",
        note="the file modifies C3, T2, T4"),
    CrawlerRow(H, "41", B, 2, False, (_len("C1", 0.21), _len("C2", 0.37), _len("C6", 0.42)),
        "Modified C1,C2,C6 lengths"),
    CrawlerRow(H, "42", B, 2, False, (_len("T3", 0.34), _len("T5", 0.72), _len("C6", 0.18)),
        "Modified C6,T3,T5 lengths"),
    CrawlerRow(H, "43", B, 2, True, (_len("C3", 0.25), _len("C4", 0.39), _len("T4", 0.44)),
        "Modified C3,C4,T4 lengths"),
    CrawlerRow(H, "44", B, 2, True, (_len("T1", 0.23), _len("C5", 0.55), _len("T6", 0.8)),
        "Modified C5,T1,T6 lengths"),
    CrawlerRow(H, "45", B, 2, False, (_len("C1", 0.45), _len("T2", 0.45), _len("T5", 0.53)),
        "Modified C1,T2,T5 lengths"),
    CrawlerRow(Q, "51", R, 2, False, (
         _base(1, 0.24, 0.27), _len("T1", 0.6788), _rng("C3", -38, 20), _rng("T4", 30, 80),),
        "L1 base location; T1 length; C3, T4 ranges"),
    CrawlerRow(Q, "52", B, 2, False, (
         _rng("T1", 20, 70), _rng("C2", -43, 46), _dof(3, 3), _len("F3", 0.36), _len("C4", 0.21),),
        "3 DOF L3; F3 length; C2, T1 ranges",
        note="the file also shortens C4"),
    CrawlerRow(Q, "53", R, 3, False, (
         _rng("F2", -50, 50), _len("F2", 0.3394), _base(3, -0.25, -0.29), _base(4, -0.29, 0.21),
         _dof(4, 2),),
        "2 DOF L4; F3 length; L3, L4 base location; F1 range",
        note="the file modifies F2 (length, range), not F3 / F1"),
    CrawlerRow(Q, "54", R, 3, False, (
         _len("F1", 0.1697), _rng("T2", 20, 65), _base(3, -0.23, -0.23), _len("T4", 0.6223),),
        "L3 base location; F1 length; T2 range",
        note="the file also lengthens T4"),
    CrawlerRow(Q, "55", B, 3, False, (
         _dof(1, 2), _rng("T1", 0, 80), _rng("C2", -50, 20), _dof(3, 2), _rng("F4", -50, 50),
         _len("F4", 0.4),),
        "2 DOF L1,L3; F4 length; C2, T1, F4 ranges",
        note="the file's design is bilateral (box torso)"),
    CrawlerRow(H, "51", R, 2, False, (
         _rng("C1", -37, 37), _dof(2, 3), _len("T2", 0.65), _len("T4", 0.6786), _dof(6, 3),
         _rng("F6", -10, 25),),
        "3 DOF L2, L6; T2, C4 lengths; C1, F6 ranges",
        note="the file lengthens T2, T4 (not C4)"),
    CrawlerRow(H, "52", R, 2, False, (
         _dof(2, 3), _len("F2", 0.35), _rng("T5", -5, 65), _len("T5", 0.4),
         _base(6, -0.1979, 0.3428),),
        "3 DOF L2; F2 length; T5 range",
        note="the file also shortens T5 and moves L6's base"),
    CrawlerRow(H, "53", R, 2, False, (
         _dof(1, 3), _rng("C1", -50, 40), _rng("T1", 0, 70), _dof(2, 3), _len("F2", 0.4),
         _dof(3, 3), _dof(4, 3), _base(5, -0.4242, 0), _dof(5, 3), _dof(6, 3),),
        "L5 base location; F2 length; C1, T1 range",
        note="every leg of the file is 3-DOF (the table: 2 DOF per leg)"),
    CrawlerRow(H, "54", B, 3, False, (
         _dof(2, 2), _rng("C3", -35, 35), _len("F3", 0.45), _rng("T3", -5, 75),
         _base(4, -0.325, -0.715), _dof(4, 2), _dof(6, 2),),
        "L4 base location; 2 DOF L2,L4,L6; F3 length; C3, T3 range"),
    CrawlerRow(H, "55", B, 3, False, (
         _rng("F2", -20, 35), _base(6, -0.3, 0.66), _dof(6, 2), _len("T6", 0.73),),
        "L6 base location; C3, T3 range; F2 range",
        note="the file modifies F2's range, moves L6's base, makes L6 2-DOF and lengthens T6"),
)


@dataclass
class _LegSpec:
    dof: int
    attach: tuple[float, float]
    heading: float
    lengths: dict[str, float]
    ranges: dict[str, tuple[float, float]]

    def parts(self) -> tuple[str, ...]:
        return ("C", "F", "T") if self.dof == 3 else ("C", "T")


def leg_azimuths(n_legs: int) -> list[float]:
    """Azimuths (rad, from +x, counter-clockwise) of the radial legs, in leg order:
    clockwise from the front right, ``pi/2 - (k + 1/2) 2 pi / n``, wrapped to (-pi, pi]."""
    out = []
    for k in range(n_legs):
        a = math.pi / 2.0 - (k + 0.5) * 2.0 * math.pi / n_legs
        out.append(math.atan2(math.sin(a), math.cos(a)))
    return out


def _bilateral_attach(n_legs: int) -> list[tuple[float, float]]:
    if n_legs in BILATERAL_ATTACH:
        return list(BILATERAL_ATTACH[n_legs])
    # Other leg counts (not in the paper): evenly along the box's long sides, clockwise.
    per_side = (n_legs + 1) // 2
    ys = [TORSO_BOX[1] * (1 - 2 * i / max(per_side - 1, 1)) for i in range(per_side)]
    right = [(TORSO_BOX[0], y) for y in ys]
    left = [(-TORSO_BOX[0], -y) for y in ys][: n_legs - per_side]
    return right + left


def _nominal_legs(n_legs: int, symmetry: str, dof: int) -> list[_LegSpec]:
    if symmetry == "radial":
        hip = RADIAL_HIP
        places = [((RADIAL_ATTACH * math.cos(a), RADIAL_ATTACH * math.sin(a)), a)
                  for a in leg_azimuths(n_legs)]
    else:
        hip = BILATERAL_HIP
        places = [(p, 0.0 if p[0] > 0 else math.pi) for p in _bilateral_attach(n_legs)]
    lengths = {"C": hip, "F": hip, "T": 2.0 * hip}
    return [_LegSpec(dof, p, h, dict(lengths), dict(NOMINAL_RANGE)) for p, h in places]


def _apply(legs: list[_LegSpec], mod: Mod, robot: str) -> None:
    k = int(mod.part[1:]) - 1
    if not 0 <= k < len(legs):
        raise ValueError(f"{robot}: modification {mod} names a leg that does not exist")
    leg = legs[k]
    part = mod.part[0]
    if mod.kind == "dof":
        if int(mod.value) not in (2, 3):
            raise ValueError(f"{robot}: modification {mod}: a leg has 2 or 3 joints")
        leg.dof = int(mod.value)
        return
    if mod.kind == "base":
        leg.attach = (float(mod.value[0]), float(mod.value[1]))
        return
    if part not in leg.parts():
        raise ValueError(f"{robot}: modification {mod} names a link leg {k + 1} lacks")
    if mod.kind == "length":
        leg.lengths[part] = float(mod.value)
    elif mod.kind == "range":
        leg.ranges[part] = (float(mod.value[0]), float(mod.value[1]))
    else:  # span about the nominal centre
        lo, hi = NOMINAL_RANGE[part]
        c, h = 0.5 * (lo + hi), 0.5 * float(mod.value)
        leg.ranges[part] = (c - h, c + h)


def _link(leg_name: str, part: str, spec: _LegSpec) -> rm.Link:
    if part == "C":
        # The authors' mirror convention: the hip turns about -z on the -x side.
        axis = (0.0, 0.0, 1.0) if spec.attach[0] >= 0 else (0.0, 0.0, -1.0)
    else:
        axis = (0.0, 1.0, 0.0)
    return rm.Link(
        name=f"{leg_name}_{PART_NAME[part]}",
        length=spec.lengths[part],
        joint=rm.Joint(axis=axis, range=spec.ranges[part], damping=DAMPING,
                       frictionloss=FRICTIONLOSS, armature=ARMATURE),
        actuator=rm.Actuator(gear=GEAR, ctrlrange=CTRLRANGE),
        direction=(1.0, 0.0, 0.0),
        radius=LEG_RADIUS,
        density=DENSITY,
    )


def torso_inertial(symmetry: str, attach: list[tuple[float, float]]) -> rm.Inertial:
    """Mass properties of the torso geom (sphere or box at DENSITY) with the fixed capsules
    from its centre to each leg's attachment point merged in (torso frame)."""
    if symmetry == "radial":
        out = rm.sphere_inertial(TORSO_RADIUS, density=DENSITY)
    else:
        out = rm.box_inertial(TORSO_BOX, DENSITY)
    for x, y in attach:
        n = math.hypot(x, y)
        if n > 0:
            leg = rm.capsule_inertial(n, LEG_RADIUS, DENSITY, (x / n, y / n, 0.0))
            out = merge_inertial(out, leg)
    return out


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
) -> rm.Robot:
    """A crawler of the nominal design (module docstring) with the modifications applied in
    order.

    Args:
        name: registry name.
        n_legs: number of legs (the paper: 4 or 6).
        symmetry: ``"radial"`` (sphere torso, legs pointing out) or ``"bilateral"`` (box
            torso, legs pointing sideways).
        dof_per_leg: joints per leg before modifications (2 or 3).
        mods: concrete modifications (see :class:`Mod`).
        split: ``"train"``, ``"test"`` or ``None``.
        tags: extra metadata merged over the generated tags.
        lengths, spans: per-part overrides of every leg's link lengths (m) / range widths
            (rad, about the nominal centre), keys ``"C"``, ``"F"``, ``"T"`` (the OOD
            generators use them).
    """
    if symmetry not in ("radial", "bilateral"):
        raise ValueError(f"crawler {name!r}: symmetry must be 'radial' or 'bilateral', "
                         f"got {symmetry!r}")
    if dof_per_leg not in (2, 3):
        raise ValueError(f"crawler {name!r}: dof_per_leg must be 2 or 3, got {dof_per_leg!r}")
    if n_legs < 1:
        raise ValueError(f"crawler {name!r}: needs at least one leg, got {n_legs}")
    legs = _nominal_legs(n_legs, symmetry, dof_per_leg)
    for spec in legs:
        spec.lengths.update(lengths or {})
        for p, s in (spans or {}).items():
            lo, hi = NOMINAL_RANGE[p]
            spec.ranges[p] = (0.5 * (lo + hi) - 0.5 * s, 0.5 * (lo + hi) + 0.5 * s)
    for mod in mods:
        _apply(legs, mod, name)

    limbs = tuple(
        rm.Limb(
            name=f"leg{k}",
            links=tuple(_link(f"leg{k}", p, spec) for p in spec.parts()),
            base_pos=(spec.attach[0], spec.attach[1], 0.0),
            base_quat=rm.axis_angle_quat((0.0, 0.0, 1.0), spec.heading),
            tip_offset=LEG_RADIUS,
        )
        for k, spec in enumerate(legs, start=1)
    )
    all_tags = {
        "symmetry": symmetry,
        "n_legs": n_legs,
        "dof_per_leg": dof_per_leg,
        "leg_dofs": [s.dof for s in legs],
        "modifications": [m.describe() for m in mods],
        "healthy_min_z": HEALTHY_MIN_Z,
    }
    all_tags.update(tags or {})
    attach = [s.attach for s in legs]
    return rm.Robot(
        name=name,
        family="crawler",
        limbs=limbs,
        base=rm.Base(
            floating=True,
            pos=(0.0, 0.0, START_Z),
            radius=TORSO_RADIUS if symmetry == "radial" else min(TORSO_BOX),
            box=None if symmetry == "radial" else TORSO_BOX,
            inertial=torso_inertial(symmetry, attach),
        ),
        options=CRAWLER_OPTIONS,
        split=split,
        tags=all_tags,
    )


def paper_crawlers() -> list[rm.Robot]:
    """The 56 crawlers of the paper's two tables, in table order (starred = train)."""
    robots = []
    for row in CRAWLER_TABLE:
        tags = {
            "dov_group": f"{row.kind}-v{row.suffix[0]}x",
            "paper_starred": row.starred,
            "paper_modifications": row.paper,
            "multi_dov": row.suffix[0] == "5",
            "source": f"{AUTHORS_REPO} {AUTHORS_COMMIT[:8]} {row.source}",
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
