"""The paper's robot families: counts, tables, splits, physical values, modifications, leg
ordering, DOV limits and manipulator sampling (crawlers: tests/test_crawlers.py).

The paper's tables are transcribed here independently of robots/reacher.py and
robots/crawler.py (the modification cells as the paper prints them, parsed by this file).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from robots import registry
from robots.dov import check_dov_limits
from robots.model import Link, ValidationError

# --- the paper's reacher table (link lengths in cm) ----------------------------------------
PAPER_REACHERS = """
10* 10
11 15
12 09
20* 12 12
21 09 14
22 13 15
30* 15 17 09
31 08 11 12
32 10 10 15
40* 10 16 13 09
41 13 14 07 07
42 08 15 09 11
50* 10 10 10 10 10
51 15 08 09 11 13
52 10 09 12 10 14
60* 10 08 15 15 10 09
61 08 09 07 13 14 07
62 10 12 08 13 07 14
"""


def _paper_reachers():
    rows = {}
    for line in PAPER_REACHERS.strip().splitlines():
        suffix, *cm = line.split()
        rows["Reacher-v" + suffix.rstrip("*")] = ([int(c) / 100 for c in cm], suffix.endswith("*"))
    return rows


def test_reacher_table_matches_the_paper():
    paper = _paper_reachers()
    fam = registry.family("reacher")
    assert [r.name for r in fam.robots] == list(paper)
    assert len(fam.robots) == 18
    for name, (lengths, starred) in paper.items():
        r = registry.get(name)
        assert r.family == "reacher"
        assert [lk.length for lk in r.links] == pytest.approx(lengths, abs=1e-12)
        assert r.dof == len(lengths) and r.n_legs == 1
        assert r.tags["paper_starred"] == starred


def test_reacher_splits():
    paper = _paper_reachers()
    train = [n for n, (ls, s) in paper.items() if s and len(ls) <= 5]
    test = [n for n, (ls, s) in paper.items() if not s and len(ls) <= 5]
    ood = [n for n, (ls, _) in paper.items() if len(ls) == 6]
    assert registry.names("reacher", "train") == train == [f"Reacher-v{d}0" for d in range(1, 6)]
    assert registry.names("reacher", "test") == test and len(test) == 10
    assert registry.names("reacher", "ood") == ood == ["Reacher-v60", "Reacher-v61", "Reacher-v62"]
    assert registry.names(split="ood") == ood
    fam = registry.family("reacher")
    assert [r.name for r in fam.train] == train and [r.name for r in fam.test] == test
    for n in ood:
        r = registry.get(n)
        assert r.split is None and r.tags["group"] == "ood-dof"
        assert r.tags["retrain"] == (n == "Reacher-v60")


def test_reacher_physical_values():
    for r in registry.family("reacher").robots:
        o = r.options
        assert (o.timestep, o.integrator, o.frame_skip, o.ground) == (0.01, "RK4", 2, False)
        assert not r.base.floating and r.base.pos == (0.0, 0.0, 0.0)
        (limb,) = r.limbs
        assert limb.tip_offset == 0.01 and limb.base_pos == (0.0, 0.0, 0.0)
        for i, lk in enumerate(limb.links):
            assert lk.joint.axis == (0.0, 0.0, 1.0) and lk.direction == (1.0, 0.0, 0.0)
            assert lk.quat == (1.0, 0.0, 0.0, 0.0)
            assert lk.joint.range == (None if i == 0 else (-3.0, 3.0))
            assert (lk.joint.armature, lk.joint.damping, lk.joint.frictionloss) == (1, 1, 0)
            assert (lk.radius, lk.density, lk.inertial) == (0.01, 1000.0, None)
            assert (lk.actuator.gear, lk.actuator.ctrlrange) == (20.0, (-1.0, 1.0))
            # inertia from geometry: capsule mass by hand
            m = 1000 * (math.pi * 0.01**2 * lk.length + 4 / 3 * math.pi * 0.01**3)
            assert lk.mass_properties().mass == pytest.approx(m, rel=1e-12)


# --- manipulators -------------------------------------------------------------------------
def test_manipulator_counts_and_splits():
    fam = registry.family("manipulator")
    assert len(fam.robots) == 270
    for dof in (5, 6, 7):
        rs = [r for r in fam.robots if r.dof == dof]
        assert len(rs) == 90
        assert [r.name for r in rs] == [f"Manipulator-v{dof}-{i:02d}" for i in range(90)]
        assert [r.name for r in rs if r.split == "test"] == [
            f"Manipulator-v{dof}-{i}" for i in range(80, 90)
        ]
        assert all(r.tags["dov_group"] == f"Manipulator-v{dof}x" for r in rs)
    assert len(fam.test) == 30 and len(fam.train) == 240


def test_manipulator_sampling_is_the_documented_seeded_draw():
    # A second implementation of the documented sampling rule.
    lim = {"len": (0.225, 0.375), "damp": (22.5, 37.5), "fric": (7.5, 12.5), "gear": (60.0, 100.0)}
    for dof in (5, 6, 7):
        rng = np.random.default_rng([2021, dof])
        for i in range(90):
            draws = [np.round(rng.uniform(lo, hi, size=dof), 4) for lo, hi in lim.values()]
            r = registry.get(f"Manipulator-v{dof}-{i:02d}")
            assert [lk.length for lk in r.links] == pytest.approx(draws[0], abs=1e-12)
            assert [lk.joint.damping for lk in r.links] == pytest.approx(draws[1], abs=1e-12)
            assert [lk.joint.frictionloss for lk in r.links] == pytest.approx(draws[2], abs=1e-12)
            assert [lk.actuator.gear for lk in r.links] == pytest.approx(draws[3], abs=1e-12)


def test_manipulator_rebuild_is_deterministic():
    from robots.manipulator import paper_manipulators

    a, b = paper_manipulators(), paper_manipulators()
    assert a == b
    assert a != paper_manipulators(seed=7)


def test_manipulator_structure():
    axes = {5: "zyyxy", 6: "zyyxyx", 7: "zyyxyxy"}
    vec = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
    for r in registry.family("manipulator").robots:
        assert r.options.gravity == (0.0, 0.0, 0.0)
        assert (r.options.integrator, r.options.timestep) == ("RK4", 0.01)
        assert not r.base.floating and r.n_legs == 1
        assert [lk.joint.axis for lk in r.links] == [vec[c] for c in axes[r.dof]]
        for lk in r.links:
            assert lk.joint.range == pytest.approx((-math.pi / 2, math.pi / 2))


# --- every family -------------------------------------------------------------------------------
def test_every_registered_robot_is_inside_its_dov_limits():
    for fam in registry.families():
        for r in registry.family(fam).robots:
            r.validate()
            check_dov_limits(r)
            if r.tags.get("group") != "ood-dof":
                check_dov_limits(r, fam)  # the paper's limits themselves


def test_six_dof_reachers_break_only_the_dof_limit():
    for name in registry.names("reacher", "ood"):
        r = registry.get(name)
        with pytest.raises(ValidationError, match=r"\.dof = 6 .*\{1, 2, 3, 4, 5\}"):
            check_dov_limits(r, "reacher")
        check_dov_limits(r)  # the registry's limits for the new-DOF-count study


def test_limit_violation_names_field_value_and_range():
    r = registry.get("Reacher-v21")
    links = list(r.limbs[0].links)
    links[1] = Link(**{**links[1].__dict__, "length": 0.2})
    bad = r.replace(limbs=(r.limbs[0].__class__(**{**r.limbs[0].__dict__,
                                                   "links": tuple(links)}),))
    with pytest.raises(ValidationError) as e:
        check_dov_limits(bad)
    assert e.value.field_path.endswith(".links[1] ('link1').length")
    assert e.value.value == 0.2 and "[0.07, 0.17]" in e.value.allowed

    c = registry.get("Hexapod-v10")
    limb = c.limbs[2]
    lk = limb.links[0]
    wide = Link(**{**lk.__dict__, "joint": lk.joint.__class__(
        **{**lk.joint.__dict__, "range": (-1.0, 1.0)})})
    limbs = list(c.limbs)
    limbs[2] = limb.__class__(**{**limb.__dict__, "links": (wide, *limb.links[1:])})
    with pytest.raises(ValidationError, match=r"limbs\[2\] \('leg3'\)\.links\[0\].*joint\.span"):
        check_dov_limits(c.replace(limbs=tuple(limbs)))


def test_registry_api():
    assert registry.families() == ["reacher", "crawler", "manipulator"]
    assert len(registry.names()) == 18 + 56 + 270
    assert registry.family("Hexapod-v26").name == "crawler"
    assert registry.family("manipulator").get("Manipulator-v7-89").dof == 7
    assert registry.get("Reacher-v21") is registry.get("Reacher-v21")  # cached
    with pytest.raises(KeyError, match="Reacher-v1"):
        registry.get("Reacher-v19")
    with pytest.raises(KeyError, match="Hexapod-v26"):
        registry.get("Hexapod-v62")
    with pytest.raises(KeyError, match="families"):
        registry.family("swimmer")
    with pytest.raises(ValueError, match="split"):
        registry.names(split="validation")
    with pytest.raises(TypeError):
        registry.get(3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        registry.get("Reacher-v10").name = "x"


def test_public_names_exported():
    import robots

    for n in ("Robot", "Link", "Family", "get", "names", "family", "families", "distance",
              "nearest_train_distance", "check_dov_limits", "widened", "ood_reachers"):
        assert hasattr(robots, n), n


# --- MuJoCo -------------------------------------------------------------------------------------
