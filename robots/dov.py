"""Dimensions of variation (DOVs): the paper's DOV limits per family, limit checks, DOV vectors
and a distance between robots normalised by the limits.

The limits are the paper's table "envDetails"; ``docs/robots.md`` gives the interpretation of
every entry, the meaning of "widened by p %" and the math of :func:`distance`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from robots.model import Robot, ValidationError, quat_to_mat

__all__ = [
    "Interval",
    "DOVLimits",
    "PAPER_LIMITS",
    "paper_limits",
    "limits_for",
    "check_dov_limits",
    "dov_vector",
    "distance",
    "pairwise_distances",
    "dov_family",
]

# A widened lower bound of a positive quantity (length, span, gain) never goes below this
# fraction of the interval's centre, so every widened robot stays physical.
WIDEN_FLOOR_FRACTION = 0.1
# A hinge range wider than a full turn is meaningless.
MAX_JOINT_SPAN = 2.0 * math.pi
# Values exactly on a limit pass; this absorbs the rounding of cm -> m and similar.
LIMIT_TOL = 1e-9


@dataclass(frozen=True)
class Interval:
    """A closed interval ``[lo, hi]`` of one continuous DOV."""

    lo: float
    hi: float

    def __post_init__(self):
        if not (math.isfinite(self.lo) and math.isfinite(self.hi) and self.lo < self.hi):
            raise ValueError(f"Interval needs finite lo < hi, got [{self.lo}, {self.hi}]")

    @property
    def centre(self) -> float:
        return 0.5 * (self.lo + self.hi)

    @property
    def width(self) -> float:
        return self.hi - self.lo

    def contains(self, x: float, tol: float = LIMIT_TOL) -> bool:
        return self.lo - tol <= x <= self.hi + tol

    def widened(self, percent: float, cap: float | None = None) -> Interval:
        """The interval widened by ``percent`` % of its centre on each side.

        ``[c - h, c + h]`` becomes ``[c - h - c p/100, c + h + c p/100]``: for the manipulator
        limits "nominal +- 25 %" widening by 25 % gives "nominal +- 50 %", the paper's steps.
        The lower bound is floored at ``WIDEN_FLOOR_FRACTION * c`` (values stay positive) and
        the upper bound capped at ``cap`` when given.
        """
        if not math.isfinite(percent) or percent < 0:
            raise ValueError(f"widening percent must be a finite number >= 0, got {percent!r}")
        c = self.centre
        grow = abs(c) * percent / 100.0
        lo = max(self.lo - grow, WIDEN_FLOOR_FRACTION * c)
        hi = self.hi + grow
        if cap is not None:
            hi = min(hi, cap)
        return Interval(lo, hi)

    def __str__(self) -> str:
        return f"[{self.lo:.6g}, {self.hi:.6g}]"


@dataclass(frozen=True)
class DOVLimits:
    """The DOV limits of one family (paper table "envDetails"), in SI units.

    A field that is ``None`` is not a DOV of that family (it is fixed, or it does not exist).

    Attributes:
        family: ``"reacher"``, ``"crawler"`` or ``"manipulator"``.
        dof: allowed numbers of hinge joints of the whole robot (reacher, manipulator).
        dof_per_leg: allowed hinge counts per leg (crawler).
        n_legs: allowed numbers of legs (crawler).
        symmetry: allowed leg symmetries (crawler): ``"radial"``, ``"bilateral"``,
            ``"irregular"``.
        link_length: every link's length, m.
        joint_span: every hinge's range width ``upper - lower``, rad (crawler "joint angle
            limits [0.7-1.6]").
        damping: every joint's damping, N m s/rad.
        frictionloss: every joint's dry friction, N m.
        gear: every motor's gear = its torque limit at |ctrl| = 1, N m.
        widened_percent: 0 for the paper's limits, p for limits widened by p %.
    """

    family: str
    dof: tuple[int, ...] | None = None
    dof_per_leg: tuple[int, ...] | None = None
    n_legs: tuple[int, ...] | None = None
    symmetry: tuple[str, ...] | None = None
    link_length: Interval | None = None
    joint_span: Interval | None = None
    damping: Interval | None = None
    frictionloss: Interval | None = None
    gear: Interval | None = None
    widened_percent: float = 0.0

    def intervals(self) -> dict[str, Interval]:
        """The continuous DOVs of this family, name -> interval."""
        out = {}
        for name in ("link_length", "joint_span", "damping", "frictionloss", "gear"):
            iv = getattr(self, name)
            if iv is not None:
                out[name] = iv
        return out

    def widened(self, percent: float) -> DOVLimits:
        """These limits with every continuous DOV widened by ``percent`` % (see
        :meth:`Interval.widened`); discrete DOVs (DOF counts, legs, symmetry) are unchanged.
        Widening is relative to the paper's limits: ``widened(25).widened(25)`` is not
        ``widened(50)``, so always widen the paper's limits."""
        changes = {}
        for name, iv in self.intervals().items():
            cap = MAX_JOINT_SPAN if name == "joint_span" else None
            changes[name] = iv.widened(percent, cap=cap)
        return replace(self, widened_percent=self.widened_percent + percent, **changes)

    def with_dof(self, dof: tuple[int, ...]) -> DOVLimits:
        return replace(self, dof=tuple(dof))


PAPER_LIMITS: dict[str, DOVLimits] = {
    "reacher": DOVLimits(
        family="reacher",
        dof=(1, 2, 3, 4, 5),
        link_length=Interval(0.07, 0.17),
    ),
    "crawler": DOVLimits(
        family="crawler",
        dof_per_leg=(2, 3),
        n_legs=(4, 6),
        symmetry=("bilateral", "radial", "irregular"),
        # Not the paper's table ([0.7, 1.6] rad, [0.07, 0.17] m, which none of the authors'
        # crawler files use) but the span of the authors' 56 files: joint ranges 20..100 deg
        # wide, links 0.17..0.80 m (rounded out to 0.16); docs/robots.md, "Crawlers".
        joint_span=Interval(math.radians(20.0), math.radians(100.0)),
        link_length=Interval(0.16, 0.80),
    ),
    "manipulator": DOVLimits(
        family="manipulator",
        dof=(5, 6, 7),
        # The paper writes "3 +- 25 %" without a unit; read as 3 dm (docs/robots.md).
        link_length=Interval(0.3 * 0.75, 0.3 * 1.25),
        damping=Interval(30.0 * 0.75, 30.0 * 1.25),
        frictionloss=Interval(10.0 * 0.75, 10.0 * 1.25),
        gear=Interval(80.0 * 0.75, 80.0 * 1.25),
    ),
}


def paper_limits(family: str) -> DOVLimits:
    """The paper's DOV limits of ``family``."""
    try:
        return PAPER_LIMITS[family]
    except KeyError:
        raise KeyError(
            f"no DOV limits for family {family!r}; known families: {sorted(PAPER_LIMITS)}"
        ) from None


def limits_for(robot: Robot) -> DOVLimits:
    """The limits a robot of a paper family is meant to satisfy.

    The paper's limits, widened by ``robot.tags["widened_percent"]`` when an OOD generator
    made the robot, and with the DOF set extended to the robot's own DOF for the new-DOF-count
    study (``robot.tags["group"] == "ood-dof"``), whose robots keep every other limit.
    """
    lim = paper_limits(robot.family)
    pct = float(robot.tags.get("widened_percent", 0.0))
    if pct:
        lim = lim.widened(pct)
    if robot.tags.get("group") == "ood-dof" and lim.dof is not None:
        lim = lim.with_dof(tuple(sorted(set(lim.dof) | {robot.dof})))
    return lim


def _fmt_set(values: tuple) -> str:
    return "one of {" + ", ".join(str(v) for v in values) + "}"


def check_dov_limits(robot: Robot, limits: DOVLimits | str | None = None) -> None:
    """Raise :class:`~robots.model.ValidationError` if ``robot`` lies outside DOV limits.

    Args:
        robot: the robot to check.
        limits: a :class:`DOVLimits`, a family name (its paper limits), or ``None`` for
            :func:`limits_for` ``(robot)`` (paper limits, widened for widened robots).

    The error names the field (path into the robot), its value and the allowed range.
    """
    if limits is None:
        lim = limits_for(robot)
    elif isinstance(limits, str):
        lim = paper_limits(limits)
    else:
        lim = limits
    path = f"robot {robot.name!r}"
    suffix = f" ({lim.family} DOV limits"
    suffix += f", widened by {lim.widened_percent:g} %)" if lim.widened_percent else ")"

    if lim.dof is not None and robot.dof not in lim.dof:
        raise ValidationError(f"{path}.dof", robot.dof, _fmt_set(lim.dof) + suffix)
    if lim.n_legs is not None and robot.n_legs not in lim.n_legs:
        raise ValidationError(f"{path}.n_legs", robot.n_legs, _fmt_set(lim.n_legs) + suffix)
    if lim.symmetry is not None:
        sym = robot.tags.get("symmetry")
        if sym not in lim.symmetry:
            raise ValidationError(f"{path}.tags['symmetry']", sym, _fmt_set(lim.symmetry) + suffix)
    for i, limb in enumerate(robot.limbs):
        lpath = f"{path}.limbs[{i}] ({limb.name!r})"
        if lim.dof_per_leg is not None and limb.dof not in lim.dof_per_leg:
            raise ValidationError(f"{lpath}.dof", limb.dof, _fmt_set(lim.dof_per_leg) + suffix)
        for j, link in enumerate(limb.links):
            kpath = f"{lpath}.links[{j}] ({link.name!r})"
            checks: list[tuple[str, float | None, Interval | None]] = [
                ("length", link.length, lim.link_length),
                ("joint.span", link.joint.span, lim.joint_span),
                ("joint.damping", link.joint.damping, lim.damping),
                ("joint.frictionloss", link.joint.frictionloss, lim.frictionloss),
                ("actuator.gear", None if link.actuator is None else link.actuator.gear, lim.gear),
            ]
            for fname, value, iv in checks:
                if iv is None:
                    continue
                if value is None:
                    raise ValidationError(f"{kpath}.{fname}", None, f"a value in {iv}{suffix}")
                if not iv.contains(value):
                    raise ValidationError(f"{kpath}.{fname}", value, f"{iv}{suffix}")


# --- DOV space ---------------------------------------------------------------------------------
# Coordinates of the embedding phi(robot) (docs/robots.md, "DOV space and distance"). Every
# continuous DOV is normalised by its paper limit: u = (v - lo) / (hi - lo).
MISSING_LINK_COST = 1.0  # presence coordinate of a link slot
MISSING_LIMB_COST = 1.0  # presence coordinate of a limb slot
HEADING_WEIGHT = 0.5  # weight of a leg's heading unit vector
DOF_WEIGHT = 1.0  # weight of the normalised DOF count
LEG_COUNT_WEIGHT = 1.0  # weight of the normalised number of legs
MISSING_VALUE = 0.5  # normalised value given to every DOV of a missing slot (the centre)

# Per family: the link DOVs (Link attribute getters) and the widths that scale counts.
_LINK_DOVS: dict[str, tuple[str, ...]] = {
    "reacher": ("link_length",),
    "crawler": ("link_length", "joint_span"),
    "manipulator": ("link_length", "damping", "frictionloss", "gear"),
}
_DOF_WIDTH = {"reacher": 4.0, "manipulator": 2.0, "crawler": 10.0}  # 1..5, 5..7, 8..18
_LEG_WIDTH = 2.0  # 4 or 6 legs


def _link_value(link, dov: str) -> float:
    if dov == "link_length":
        return link.length
    if dov == "joint_span":
        return link.joint.span
    if dov == "damping":
        return link.joint.damping
    if dov == "frictionloss":
        return link.joint.frictionloss
    if dov == "gear":
        return 0.0 if link.actuator is None else link.actuator.gear
    raise KeyError(dov)


def _slots(n_links: int, family: str) -> list[int]:
    """Slot index of each link of a limb. Crawler legs align by role: a 2-link leg is
    (coxa, tibia) -> slots (0, 2), a 3-link leg (coxa, femur, tibia) -> (0, 1, 2); chains and
    other legs align link by link."""
    if family == "crawler" and n_links == 2:
        return [0, 2]
    return list(range(n_links))


def _heading(limb) -> tuple[float, float]:
    x = quat_to_mat(limb.base_quat)[:, 0]
    n = math.hypot(x[0], x[1])
    return (0.0, 0.0) if n < 1e-12 else (x[0] / n, x[1] / n)


def dov_family(robot: Robot, family: str | None = None) -> str:
    """The DOV space ``robot`` is placed in: ``family``, else the robot's own family."""
    fam = family or robot.family
    if fam not in _LINK_DOVS:
        raise ValueError(
            f"robot {robot.name!r} has family {robot.family!r}: give family= one of "
            f"{sorted(_LINK_DOVS)} to place it in that family's DOV space"
        )
    return fam


def _sizes(robot: Robot, family: str) -> tuple[int, int]:
    n_slots = max(max(_slots(limb.dof, family)) + 1 for limb in robot.limbs)
    if family == "crawler":
        n_slots = max(n_slots, 3)
    return robot.n_legs if family == "crawler" else 1, n_slots


def dov_vector(
    robot: Robot,
    family: str | None = None,
    n_limbs: int | None = None,
    n_slots: int | None = None,
) -> np.ndarray:
    """The robot's point phi(robot) in its family's DOV space, (D,) float64.

    Layout (docs/robots.md): ``[dof term, (leg-count term), then per limb slot: (presence,
    base_pos / w_len (3), heading (2)) for crawlers, then per link slot: presence, u_1..u_m]``
    where ``u`` are the link DOVs normalised by the paper limits. ``n_limbs`` / ``n_slots``
    pad with missing limbs / links (default: the robot's own sizes); two robots compared must
    use the same padding, :func:`distance` takes care of it.
    """
    fam = dov_family(robot, family)
    lim = paper_limits(fam)
    dovs = _LINK_DOVS[fam]
    ivs = [getattr(lim, d) for d in dovs]
    own_limbs, own_slots = _sizes(robot, fam)
    n_limbs = own_limbs if n_limbs is None else n_limbs
    n_slots = own_slots if n_slots is None else n_slots
    if fam != "crawler" and robot.n_legs != 1:
        raise ValueError(f"robot {robot.name!r}: a {fam} has one limb, got {robot.n_legs}")
    if n_limbs < own_limbs or n_slots < own_slots:
        raise ValueError(f"padding ({n_limbs}, {n_slots}) smaller than the robot's "
                         f"({own_limbs}, {own_slots})")
    w_len = lim.link_length.width
    out = [DOF_WEIGHT * robot.dof / _DOF_WIDTH[fam]]
    if fam == "crawler":
        out.append(LEG_COUNT_WEIGHT * robot.n_legs / _LEG_WIDTH)
    missing_link = [0.0] + [MISSING_VALUE] * len(dovs)
    for li in range(n_limbs):
        limb = robot.limbs[li] if li < robot.n_legs else None
        if fam == "crawler":
            if limb is None:
                out += [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            else:
                hx, hy = _heading(limb)
                out += [MISSING_LIMB_COST]
                out += [float(p) / w_len for p in limb.base_pos]
                out += [HEADING_WEIGHT * hx, HEADING_WEIGHT * hy]
        slots = [None] * n_slots
        if limb is not None:
            for link, s in zip(limb.links, _slots(limb.dof, fam), strict=True):
                slots[s] = link
        for link in slots:
            if link is None:
                out += missing_link
            else:
                out.append(MISSING_LINK_COST)
                pairs = zip(dovs, ivs, strict=True)
                out += [(_link_value(link, d) - iv.lo) / iv.width for d, iv in pairs]
    return np.asarray(out, dtype=np.float64)


def distance(a: Robot, b: Robot, family: str | None = None) -> float:
    """Distance between two robots in their family's DOV space: the Euclidean norm of
    ``dov_vector(a) - dov_vector(b)`` with both padded to the larger sizes.

    A metric on DOV values (identity, symmetry and the triangle inequality hold because it is
    a Euclidean distance of an embedding; padding adds only coordinates equal in both), zero
    for robots whose DOVs agree. Defined across DOF counts, legs per robot and links per leg.
    """
    fam_a = dov_family(a, family)
    fam_b = dov_family(b, family)
    if fam_a != fam_b:
        raise ValueError(
            f"robots {a.name!r} ({fam_a}) and {b.name!r} ({fam_b}) are in different DOV "
            "spaces; pass family= to compare them in one"
        )
    la, sa = _sizes(a, fam_a)
    lb, sb = _sizes(b, fam_a)
    nl, ns = max(la, lb), max(sa, sb)
    va = dov_vector(a, fam_a, nl, ns)
    vb = dov_vector(b, fam_a, nl, ns)
    return float(np.linalg.norm(va - vb))


def pairwise_distances(robots: list[Robot], family: str | None = None) -> np.ndarray:
    """(n, n) matrix of :func:`distance` between ``robots``."""
    n = len(robots)
    out = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            out[i, j] = out[j, i] = distance(robots[i], robots[j], family)
    return out
