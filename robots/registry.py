"""Registry of the paper's robot families: reachers, crawlers and manipulators.

    >>> from robots import registry
    >>> registry.get("Reacher-v21").dof
    2
    >>> registry.names(family="reacher", split="train")
    ['Reacher-v10', 'Reacher-v20', 'Reacher-v30', 'Reacher-v40', 'Reacher-v50']

Families are built on first use and cached; robots are frozen dataclasses, so the cached
instances are shared (treat ``Robot.tags`` as read-only too).

Splits: ``"train"`` and ``"test"`` are the paper's splits (``Robot.split``); ``"ood"`` selects
the robots outside the paper's DOV limits that the registry holds (``tags["ood"]``): the three
6-DOF reachers of the new-DOF-count study. Generated out-of-distribution robots live in
:mod:`robots.ood`, not in the registry.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache

from robots.crawler import paper_crawlers
from robots.dov import DOVLimits, distance, dov_family, paper_limits
from robots.manipulator import paper_manipulators
from robots.model import Robot
from robots.reacher import paper_reachers

__all__ = ["Family", "get", "names", "family", "families", "all_robots",
           "nearest_train_distance", "SPLITS"]

SPLITS = ("train", "test", "ood")


@dataclass(frozen=True)
class Family:
    """One robot family of the paper.

    Attributes:
        name: ``"reacher"``, ``"crawler"`` or ``"manipulator"``.
        robots: every registered robot of the family, in the paper's table order.
        dov_limits: the paper's DOV limits (:class:`robots.dov.DOVLimits`).
    """

    name: str
    robots: list[Robot]
    dov_limits: DOVLimits
    _by_name: dict[str, Robot] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        self._by_name.update({r.name: r for r in self.robots})
        if len(self._by_name) != len(self.robots):
            raise ValueError(f"family {self.name!r} has duplicate robot names")

    @property
    def train(self) -> list[Robot]:
        return [r for r in self.robots if r.split == "train"]

    @property
    def test(self) -> list[Robot]:
        return [r for r in self.robots if r.split == "test"]

    @property
    def ood(self) -> list[Robot]:
        return [r for r in self.robots if r.tags.get("ood")]

    def split(self, split: str | None) -> list[Robot]:
        """Robots of one split (``"train"``, ``"test"``, ``"ood"``; ``None``: all)."""
        if split is None:
            return list(self.robots)
        if split == "train":
            return self.train
        if split == "test":
            return self.test
        if split == "ood":
            return self.ood
        raise ValueError(f"unknown split {split!r}; use one of {SPLITS} or None")

    def names(self, split: str | None = None) -> list[str]:
        return [r.name for r in self.split(split)]

    def get(self, name: str) -> Robot:
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(_unknown(name, list(self._by_name), f"family {self.name!r}")) from None

    def __len__(self) -> int:
        return len(self.robots)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name


def _unknown(name: str, known: list[str], where: str) -> str:
    close = difflib.get_close_matches(name, known, n=5, cutoff=0.5)
    msg = f"no robot named {name!r} in {where}"
    if close:
        msg += f"; close names: {', '.join(close)}"
    else:
        msg += f"; {len(known)} names are registered, e.g. {', '.join(known[:3])}"
    return msg


def _build_reachers() -> list[Robot]:
    return paper_reachers()


def _build_crawlers() -> list[Robot]:
    return paper_crawlers()


def _build_manipulators() -> list[Robot]:
    return paper_manipulators()


_BUILDERS: dict[str, Callable[[], list[Robot]]] = {
    "reacher": _build_reachers,
    "crawler": _build_crawlers,
    "manipulator": _build_manipulators,
}


@cache
def _family(name: str) -> Family:
    return Family(name=name, robots=_BUILDERS[name](), dov_limits=paper_limits(name))


def _family_of_robot(name: str) -> str | None:
    for prefix, fam in (("Reacher-", "reacher"), ("Manipulator-", "manipulator")):
        if name.startswith(prefix):
            return fam
    if name.startswith(("Quadruped-", "Hexapod-")):
        return "crawler"
    return None


def families() -> list[str]:
    """Names of the registered families."""
    return list(_BUILDERS)


def family(name: str) -> Family:
    """A family by its name (``"reacher"``, ...) or the family of a registered robot name."""
    if name in _BUILDERS:
        return _family(name)
    fam = _family_of_robot(name)
    if fam is not None and name in _family(fam):
        return _family(fam)
    raise KeyError(
        f"no family named {name!r} (families: {', '.join(_BUILDERS)}) and no robot of that name"
    )


def get(name: str) -> Robot:
    """The registered robot called ``name`` (e.g. ``"Reacher-v21"``, ``"Hexapod-v26"``)."""
    if not isinstance(name, str):
        raise TypeError(f"robot name must be a str, got {type(name).__name__}")
    fam = _family_of_robot(name)
    if fam is not None:
        # A known prefix: close names come from that family only (no need to build others).
        return _family(fam).get(name)
    known = [n for f in _BUILDERS for n in _family(f).names()]
    raise KeyError(_unknown(name, known, "the registry"))


def names(family: str | None = None, split: str | None = None) -> list[str]:
    """Registered robot names, optionally of one family and one split.

    Args:
        family: a family name or ``None`` for all families.
        split: ``"train"``, ``"test"``, ``"ood"`` (registered robots outside the paper's DOV
            limits: the 6-DOF reachers) or ``None`` for all.
    """
    if split is not None and split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; use one of {SPLITS} or None")
    if family is not None and family not in _BUILDERS:
        raise KeyError(f"no family named {family!r}; families: {', '.join(_BUILDERS)}")
    fams = list(_BUILDERS) if family is None else [family]
    return [n for f in fams for n in _family(f).names(split)]


def all_robots(family: str | None = None, split: str | None = None) -> list[Robot]:
    """Like :func:`names` but the robots themselves."""
    return [get(n) for n in names(family, split)]


def nearest_train_distance(robot: Robot, family: str | None = None) -> tuple[float, str]:
    """(distance, name) of the training robot of the registry family closest to ``robot`` in
    DOV space (:func:`robots.dov.distance`); ``family`` places a robot of another family."""
    fam = dov_family(robot, family)
    best = (math.inf, "")
    for r in _family(fam).train:
        d = distance(robot, r, fam)
        if d < best[0]:
            best = (d, r.name)
    return best
