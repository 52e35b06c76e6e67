"""Out-of-distribution robot generators (the paper's section on robots drawn from outside the
training domain).

* :func:`ood_reachers`: reachers with a DOF count the training family never had (the paper's
  three extra 6-DOF reachers; here any number, from a seed), link lengths inside the DOV
  limits (or widened ones).
* :func:`widened`: robots of any family with the continuous DOV limits widened by a percentage
  (the paper widens in 25 % steps). "Widened by p %" is :meth:`robots.dov.Interval.widened`:
  each interval grows by p % of its centre on both sides (manipulators: nominal +- 25 % becomes
  nominal +- (25 + p) %; reacher link lengths [0.07, 0.17] become
  [0.07 - 0.0012 p, 0.17 + 0.0012 p]; crawler link lengths [0.16, 0.80] (the span of the
  authors' crawler files) become [0.16 - 0.0048 p, 0.80 + 0.0048 p] and joint spans
  [20, 100] deg become [20 - 0.6 p, 100 + 0.6 p] deg), floored at 10 % of the centre; discrete
  DOVs (DOF counts, number of legs, DOF per leg, symmetry) keep the paper's sets.

Every robot carries ``tags["widened_percent"]`` (so :func:`robots.dov.check_dov_limits`
checks it against the widened limits), ``tags["ood"] = True``, ``tags["seed"]`` and
``tags["group"]``. Generation is deterministic: one ``numpy.random.default_rng(seed)`` per
call, robots drawn in order, so ``(family, percent, n, seed)`` fixes the list and a longer
list starts with the shorter one.
"""

from __future__ import annotations

import math

import numpy as np

from robots.crawler import Mod, make_crawler
from robots.dov import DOVLimits, Interval, check_dov_limits, paper_limits
from robots.manipulator import make_manipulator
from robots.model import Robot, ValidationError
from robots.reacher import make_reacher

__all__ = ["ood_reachers", "widened", "outside_limits"]

MAX_TRIES = 10_000  # rejection sampling for outside=True


def _check_n_seed(n: int, seed: int) -> None:
    if not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"n must be an integer >= 0, got {n!r}")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")


def _check_percent(percent: float) -> float:
    p = float(percent)
    if not math.isfinite(p) or p < 0:
        raise ValueError(f"percent must be a finite number >= 0, got {percent!r}")
    return p


def _pct_name(p: float) -> str:
    return f"{p:g}".replace(".", "p")


def _uniform(rng: np.random.Generator, iv: Interval, size: int) -> np.ndarray:
    return rng.uniform(iv.lo, iv.hi, size=size)


def ood_reachers(n: int, seed: int = 0, dof: int = 6, percent: float = 0.0) -> list[Robot]:
    """``n`` planar reachers with ``dof`` links (default 6, outside the paper's DOF [1, 5]).

    Link lengths are uniform in the reacher link-length limits, widened by ``percent`` %.
    Names: ``Reacher-ood<dof>-s<seed>-<i>`` (``-w<percent>`` inserted when widened).
    """
    _check_n_seed(n, seed)
    p = _check_percent(percent)
    if not isinstance(dof, (int, np.integer)) or dof < 1:
        raise ValueError(f"dof must be an integer >= 1, got {dof!r}")
    lim = paper_limits("reacher").widened(p) if p else paper_limits("reacher")
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        lengths = _uniform(rng, lim.link_length, dof)
        w = f"-w{_pct_name(p)}" if p else ""
        tags = {"group": "ood-dof", "ood": True, "seed": int(seed), "widened_percent": p}
        out.append(make_reacher(f"Reacher-ood{dof}{w}-s{seed}-{i:03d}", lengths, tags=tags))
    return out


def outside_limits(robot: Robot, limits: DOVLimits | None = None) -> bool:
    """Whether any continuous DOV of ``robot`` lies outside ``limits`` (default: the paper's
    limits of its family)."""
    lim = limits or paper_limits(robot.family)
    try:
        check_dov_limits(robot, lim)
    except ValidationError:
        return True
    return False


def _sample_reacher(rng, lim: DOVLimits, name: str, tags: dict) -> Robot:
    dof = int(rng.choice(lim.dof))
    return make_reacher(name, _uniform(rng, lim.link_length, dof), tags=tags)


def _sample_manipulator(rng, lim: DOVLimits, name: str, tags: dict) -> Robot:
    dof = int(rng.choice(lim.dof))
    vals = [_uniform(rng, iv, dof) for iv in (lim.link_length, lim.damping, lim.frictionloss,
                                                lim.gear)]
    return make_manipulator(name, *vals, tags=tags)


def _sample_crawler(rng, lim: DOVLimits, name_prefix: str, tags: dict) -> Robot:
    n_legs = int(rng.choice(lim.n_legs))
    symmetry = str(rng.choice(["radial", "bilateral"]))
    mods: list[Mod] = []
    leg_dofs = []
    for k in range(1, n_legs + 1):
        dof = int(rng.choice(lim.dof_per_leg))
        leg_dofs.append(dof)
        mods.append(Mod("dof", f"L{k}", dof))
        parts = ("C", "F", "T") if dof == 3 else ("C", "T")
        for part in parts:
            mods.append(Mod("length", f"{part}{k}", float(_uniform(rng, lim.link_length, 1)[0])))
            mods.append(Mod("span", f"{part}{k}", float(_uniform(rng, lim.joint_span, 1)[0])))
    kind = "Quadruped" if n_legs == 4 else "Hexapod"
    # The DOF per leg is drawn leg by leg; the tag says "mixed" unless all legs agree.
    per_leg = leg_dofs[0] if len(set(leg_dofs)) == 1 else "mixed"
    return make_crawler(
        f"{kind}-{name_prefix}",
        n_legs,
        symmetry,
        dof_per_leg=2,
        mods=tuple(mods),
        tags={**tags, "dof_per_leg": per_leg},
    )


_SAMPLERS = {
    "reacher": _sample_reacher,
    "manipulator": _sample_manipulator,
    "crawler": _sample_crawler,
}
_PREFIX = {"reacher": "Reacher-", "manipulator": "Manipulator-", "crawler": ""}


def widened(
    family: str, percent: float, n: int, seed: int = 0, outside: bool = False
) -> list[Robot]:
    """``n`` robots of ``family`` sampled with its DOV limits widened by ``percent`` %.

    Args:
        family: ``"reacher"``, ``"crawler"`` or ``"manipulator"``.
        percent: widening (>= 0), e.g. 25, 50, 75 (see the module docstring).
        n: number of robots.
        seed: seed of the ``numpy.random.Generator``.
        outside: if true, resample until each robot has at least one DOV outside the paper's
            limits (needs ``percent > 0``).

    Sampling per robot: a DOF count uniform from the family's set, then every continuous DOV
    uniform in its widened interval. Reachers: DOF, link lengths. Manipulators: DOF, lengths,
    dampings, friction losses, gears (one array each). Crawlers: legs (4/6), symmetry
    (radial/bilateral), then per leg its DOF (2/3) and per link its length and range span;
    a span is a range of that width about the nominal range's centre (hip and knee 0, ankle
    50 deg).

    Names: ``<Kind>-w<percent>-s<seed>-<i>``, e.g. ``Reacher-w25-s0-007``, ``Hexapod-w50-s1-003``.
    """
    if family not in _SAMPLERS:
        raise KeyError(f"no family {family!r}; families: {', '.join(_SAMPLERS)}")
    _check_n_seed(n, seed)
    p = _check_percent(percent)
    if outside and p == 0:
        raise ValueError("outside=True needs percent > 0: the paper's limits leave no room")
    paper = paper_limits(family)
    lim = paper.widened(p)
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        name = f"{_PREFIX[family]}w{_pct_name(p)}-s{seed}-{i:03d}"
        tags = {"group": f"widened-{p:g}", "ood": True, "seed": int(seed), "widened_percent": p}
        for _ in range(MAX_TRIES):
            robot = _SAMPLERS[family](rng, lim, name, tags)
            if not outside or outside_limits(robot, paper):
                break
        else:  # pragma: no cover - probability ~0 for any percent > 0
            raise RuntimeError(f"no robot outside the paper's limits in {MAX_TRIES} draws")
        out.append(robot)
    return out

