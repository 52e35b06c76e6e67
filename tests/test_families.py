"""The paper's robot families: counts, tables, splits, physical values, modifications, leg
ordering, DOV limits, manipulator sampling and a MuJoCo standing check for crawlers.

The paper's tables are transcribed here independently of robots/reacher.py and
robots/crawler.py (the modification cells as the paper prints them, parsed by this file).
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from robots import registry
from robots.dov import check_dov_limits, paper_limits
from robots.model import Link, Robot, ValidationError, quat_to_mat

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


# --- the paper's crawler tables ---------------------------------------------------------------
PAPER_CRAWLERS_SINGLE = """
Quadruped|10*|Radial|2|None
Quadruped|11*|Radial|2|3-DOF in L1
Quadruped|12|Radial|2|3-DOF in L1, L2
Quadruped|13|Radial|3|2-DOF in L4
Quadruped|14|Radial|3|None
Quadruped|20|Bilateral|2|None
Quadruped|21*|Bilateral|2|3-DOF in L1
Quadruped|22*|Bilateral|2|3-DOF in L2
Quadruped|23|Bilateral|2|3-DOF in L3
Quadruped|24|Bilateral|2|3-DOF in L4
Quadruped|25|Bilateral|3|2-DOF in L2, L4
Quadruped|26*|Bilateral|3|None
Quadruped|31|Bilateral|2|Modified C1,T1,T4 ranges
Quadruped|32*|Bilateral|2|Modified C3,C4,T2 ranges
Quadruped|33*|Bilateral|2|Modified C1,C2,C3 ranges
Quadruped|34|Bilateral|2|Modified C3,C4,T4 ranges
Quadruped|35|Bilateral|2|Modified C2,T1,T2 ranges
Quadruped|41|Radial|2|Modified C1,T3,T4 lengths
Quadruped|42|Radial|2|Modified C2,C3,T3 lengths
Quadruped|43*|Radial|2|Modified C1,C2,T4 lengths
Quadruped|44*|Radial|2|Modified C1,T2,T4 lengths
Quadruped|45|Radial|2|Modified C2,C3,T1 lengths
Hexapod|10*|Radial|2|None
Hexapod|11*|Radial|2|3-DOF in L2
Hexapod|12|Radial|2|3-DOF in L2, L6
Hexapod|13|Radial|2|3-DOF in L2, L4, L6
Hexapod|14|Radial|3|2-DOF in L3, L5
Hexapod|15|Radial|3|2-DOF in L5
Hexapod|16*|Radial|3|None
Hexapod|20|Bilateral|2|None
Hexapod|21*|Bilateral|2|3-DOF in L1
Hexapod|22*|Bilateral|2|3-DOF in L1, L3
Hexapod|23|Bilateral|3|2-DOF in L2, L4, L6
Hexapod|24|Bilateral|3|2-DOF in L4, L6
Hexapod|25*|Bilateral|3|2-DOF in L6
Hexapod|26|Bilateral|3|None
Hexapod|31|Radial|2|Modified C1,C6,T2 ranges
Hexapod|32*|Radial|2|Modified C3,T3,T4 ranges
Hexapod|33*|Radial|2|Modified T1,T3,T5 ranges
Hexapod|34|Radial|2|Modified C2,C5,T6 ranges
Hexapod|35|Radial|2|Modified C2,T3,T4 ranges
Hexapod|41|Bilateral|2|Modified C1,C2,C6 lengths
Hexapod|42|Bilateral|2|Modified C6,T3,T5 lengths
Hexapod|43*|Bilateral|2|Modified C3,C4,T4 lengths
Hexapod|44*|Bilateral|2|Modified C5,T1,T6 lengths
Hexapod|45|Bilateral|2|Modified C1,T2,T5 lengths
"""

# Second table (multiple DOVs), as structured data: leg DOF changes, moved leg bases, changed
# lengths, changed ranges. Hexapod-v53's "F2 length" is T2 here: its L2 has no femur (the
# project's documented reading).
PAPER_CRAWLERS_MULTI = {
    "Quadruped-v51": ("Radial", 2, {}, {1}, {"T1"}, {"C3", "T4"}),
    "Quadruped-v52": ("Bilateral", 2, {3: 3}, set(), {"F3"}, {"C2", "T1"}),
    "Quadruped-v53": ("Radial", 3, {4: 2}, {3, 4}, {"F3"}, {"F1"}),
    "Quadruped-v54": ("Radial", 3, {}, {3}, {"F1"}, {"T2"}),
    "Quadruped-v55": ("Radial", 3, {1: 2, 3: 2}, set(), {"F4"}, {"C2", "T1", "F4"}),
    "Hexapod-v51": ("Radial", 2, {2: 3, 6: 3}, set(), {"T2", "C4"}, {"C1", "F6"}),
    "Hexapod-v52": ("Radial", 2, {2: 3}, set(), {"F2"}, {"T5"}),
    "Hexapod-v53": ("Radial", 2, {}, {5}, {"T2"}, {"C1", "T1"}),
    "Hexapod-v54": ("Bilateral", 3, {2: 2, 4: 2, 6: 2}, {4}, {"F3"}, {"C3", "T3"}),
    "Hexapod-v55": ("Bilateral", 3, {}, {6}, set(), {"C3", "T3", "F2"}),
}


def _parse_single(cell: str):
    """(leg dof changes, moved bases, lengths, ranges) of a single-DOV modification cell."""
    if cell == "None":
        return {}, set(), set(), set()
    m = re.fullmatch(r"([23])-DOF in (.+)", cell)
    if m:
        return {int(x.strip()[1:]): int(m.group(1)) for x in m.group(2).split(",")}, set(), \
            set(), set()
    m = re.fullmatch(r"Modified (.+) (ranges|lengths)", cell)
    assert m, cell
    parts = {x.strip() for x in m.group(1).split(",")}
    return {}, set(), parts if m.group(2) == "lengths" else set(), \
        parts if m.group(2) == "ranges" else set()


def _paper_crawlers():
    rows = {}
    for line in PAPER_CRAWLERS_SINGLE.strip().splitlines():
        kind, suffix, sym, dof, cell = line.split("|")
        name = f"{kind}-v{suffix.rstrip('*')}"
        rows[name] = (sym.lower(), int(dof), suffix.endswith("*"), *_parse_single(cell))
    for name, (sym, dof, dofs, bases, lengths, ranges) in PAPER_CRAWLERS_MULTI.items():
        rows[name] = (sym.lower(), dof, False, dofs, bases, lengths, ranges)
    return rows


PAPER_CRAWLER_ROWS = _paper_crawlers()
REFERENCE = {  # unmodified design per (kind, symmetry, dof per leg)
    ("Quadruped", "radial", 2): "Quadruped-v10",
    ("Quadruped", "radial", 3): "Quadruped-v14",
    ("Quadruped", "bilateral", 2): "Quadruped-v20",
    ("Quadruped", "bilateral", 3): "Quadruped-v26",
    ("Hexapod", "radial", 2): "Hexapod-v10",
    ("Hexapod", "radial", 3): "Hexapod-v16",
    ("Hexapod", "bilateral", 2): "Hexapod-v20",
    ("Hexapod", "bilateral", 3): "Hexapod-v26",
}
PART = {"coxa": "C", "femur": "F", "tibia": "T"}


def _part_of(link: Link, leg_index: int) -> str:
    return PART[link.name.rsplit("_", 1)[1]] + str(leg_index)


# --- reachers ---------------------------------------------------------------------------------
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


# --- crawlers ---------------------------------------------------------------------------------
def test_crawler_counts_and_splits():
    fam = registry.family("crawler")
    assert len(fam.robots) == 56
    assert sum(1 for r in fam.robots if not r.tags["multi_dov"]) == 46
    assert [r.name for r in fam.robots] == list(PAPER_CRAWLER_ROWS)
    starred = {n for n, row in PAPER_CRAWLER_ROWS.items() if row[2]}
    assert len(starred) == 19
    assert {r.name for r in fam.train} == starred
    assert len(fam.test) == 37
    assert all(r.split == "test" for r in fam.robots if r.tags["multi_dov"])
    assert set(registry.names("crawler", "train")) == starred
    assert registry.names("crawler", "ood") == []


@pytest.mark.parametrize("name", list(PAPER_CRAWLER_ROWS))
def test_crawler_matches_table(name):
    sym, dof, _, dofs, bases, lengths, ranges = PAPER_CRAWLER_ROWS[name]
    r = registry.get(name)
    kind = name.split("-")[0]
    n_legs = 4 if kind == "Quadruped" else 6
    assert r.n_legs == n_legs and r.family == "crawler"
    assert r.tags["symmetry"] == sym and r.tags["dof_per_leg"] == dof
    assert r.tags["n_legs"] == n_legs
    assert r.tags["dov_group"] == f"{kind}-v{name[-2]}x"
    expected_dofs = [dofs.get(k, dof) for k in range(1, n_legs + 1)]
    assert [limb.dof for limb in r.limbs] == expected_dofs
    assert r.tags["leg_dofs"] == expected_dofs
    for k, limb in enumerate(r.limbs, start=1):
        roles = [lk.name.rsplit("_", 1)[1] for lk in limb.links]
        assert roles == (["coxa", "femur", "tibia"] if limb.dof == 3 else ["coxa", "tibia"])
        assert limb.name == f"leg{k}"

    # Modifications are real: listed parts differ from the unmodified design, the rest agree.
    ref = registry.get(REFERENCE[(kind, sym, dof)])
    nominal_3dof = registry.get(REFERENCE[(kind, sym, 3)])
    for k, (limb, ref_limb) in enumerate(zip(r.limbs, ref.limbs, strict=True), start=1):
        moved = not np.allclose(limb.base_pos, ref_limb.base_pos, atol=1e-12)
        assert moved == (k in bases), (name, k)
        assert limb.base_quat == pytest.approx(ref_limb.base_quat)  # heading never changes
        ref_links = {lk.name.rsplit("_", 1)[1]: lk for lk in ref_limb.links}
        ref_links.update(
            {lk.name.rsplit("_", 1)[1]: lk for lk in nominal_3dof.limbs[k - 1].links
             if lk.name.endswith("femur")}
        )
        for lk in limb.links:
            part = _part_of(lk, k)
            nom = ref_links[lk.name.rsplit("_", 1)[1]]
            assert (abs(lk.length - nom.length) > 1e-9) == (part in lengths), (name, part)
            span_changed = abs(lk.joint.span - nom.joint.span) > 1e-9
            assert span_changed == (part in ranges), (name, part)
            if part in ranges:  # the nominal pose q = 0 stays inside the changed range
                assert lk.joint.range[0] < 0 < lk.joint.range[1]
            assert lk.joint.axis == nom.joint.axis and lk.quat == pytest.approx(nom.quat)


def test_quadruped_v11_first_leg_gets_a_femur():
    r = registry.get("Quadruped-v11")
    assert [len(limb.links) for limb in r.limbs] == [3, 2, 2, 2]
    assert r.dof == 9


def _azimuth(limb) -> float:
    return math.atan2(limb.base_pos[1], limb.base_pos[0])


@pytest.mark.parametrize("name", registry.names("crawler"))
def test_legs_clockwise_from_front_right(name):
    r = registry.get(name)
    # clockwise angle from +y (forward), in (0, 360): strictly increasing with the leg index
    cw = [math.degrees(math.pi / 2 - _azimuth(limb)) % 360.0 for limb in r.limbs]
    assert all(0 < a < 360 for a in cw)
    assert cw == sorted(cw) and len(set(np.round(cw, 9))) == len(cw), cw
    # L1 is front right: x > 0, y > 0
    assert r.limbs[0].base_pos[0] > 0 and r.limbs[0].base_pos[1] > 0


@pytest.mark.parametrize("name", registry.names("crawler"))
def test_symmetry(name):
    r = registry.get(name)
    heads = []
    for limb in r.limbs:
        x = quat_to_mat(limb.base_quat)[:, 0]
        assert abs(x[2]) < 1e-12  # legs start horizontal
        heads.append(math.atan2(x[1], x[0]))
    moved = any("base moved" in m for m in r.tags["modifications"])
    if r.tags["symmetry"] == "radial":
        for limb, h in zip(r.limbs, heads, strict=True):
            if not moved:
                assert math.cos(h - _azimuth(limb)) == pytest.approx(1.0)
    else:
        for limb, h in zip(r.limbs, heads, strict=True):
            side = 1.0 if limb.base_pos[0] > 0 else -1.0
            assert (math.cos(h), math.sin(h)) == pytest.approx((side, 0.0), abs=1e-12)
    if not moved:
        # evenly spaced around the torso, mirror-symmetric about the y-z plane
        az = sorted(_azimuth(limb) % (2 * math.pi) for limb in r.limbs)
        gaps = np.diff(az + [az[0] + 2 * math.pi])
        assert gaps == pytest.approx([2 * math.pi / r.n_legs] * r.n_legs)
        pts = {(round(limb.base_pos[0], 9), round(limb.base_pos[1], 9)) for limb in r.limbs}
        assert pts == {(round(-x, 9) + 0.0, y) for x, y in pts}


def test_crawler_physical_values():
    for r in registry.family("crawler").robots:
        o = r.options
        assert (o.timestep, o.integrator, o.frame_skip, o.ground) == (0.01, "RK4", 5, True)
        assert o.gravity[2] < 0
        assert r.base.floating and r.base.inertial is not None
        lo, hi = r.tags["healthy_min_z"], r.tags["healthy_max_z"]
        assert r.base.radius < lo < STAND_MIN_Z < r.base.pos[2] < hi
        for lk in r.links:
            assert lk.actuator is not None and lk.actuator.ctrlrange == (-1.0, 1.0)
            assert lk.joint.limited
            axis = lk.joint.axis
            assert axis == ((0.0, 0.0, 1.0) if lk.name.endswith("coxa") else (0.0, 1.0, 0.0))


def test_crawler_range_interpretation_matches_authors_ant():
    # The DOV "joint angle limits [0.7-1.6]" read as the span of a joint range: the authors' Ant
    # hip -30..30 deg and ankle 10..90 deg lie inside.
    lim = paper_limits("crawler").joint_span
    assert lim.contains(math.radians(60)) and lim.contains(math.radians(80))
    r = registry.get("Quadruped-v10")
    coxa = r.limbs[0].links[0]
    assert coxa.joint.span == pytest.approx(math.radians(60))


def test_crawler_can_support_its_weight():
    # torque vs weight, by hand: half the legs must hold the robot at a joint whose horizontal
    # moment arm is at most the leg's horizontal reach.
    for r in registry.family("crawler").robots:
        mass = r.base.inertial.mass + sum(lk.mass_properties().mass for lk in r.links)
        # worst case: femur and tibia stretched out horizontally
        reach = max(sum(lk.length for lk in limb.links[1:]) for limb in r.limbs)
        torque_needed = mass * 9.81 / (r.n_legs / 2) * reach
        assert min(lk.actuator.gear for lk in r.links) > 1.5 * torque_needed, r.name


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
STAND_MIN_Z = 0.10  # docs/robots.md: every paper crawler stays above this for 2 s at zero control


def _mujoco_model(r: Robot):
    import mujoco

    from robots.mjcf import to_mjcf

    return mujoco, mujoco.MjModel.from_xml_string(to_mjcf(r))


def test_crawlers_stand_under_zero_control():
    from robots.crawler import START_CLEARANCE, TORSO_RADIUS

    for r in registry.family("crawler").robots:
        mujoco, m = _mujoco_model(r)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        # the robot starts just above the ground: lowest capsule point from MuJoCo's kinematics
        low = math.inf
        for g in range(m.ngeom):
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
                ax = d.geom_xmat[g].reshape(3, 3)[:, 2] * m.geom_size[g][1]
                c = d.geom_xpos[g]
                low = min(low, c[2] - abs(ax[2]) - m.geom_size[g][0])
        assert low == pytest.approx(START_CLEARANCE, abs=1e-9), r.name
        zs = []
        for _ in range(int(2.0 / m.opt.timestep)):
            mujoco.mj_step(m, d)
            zs.append(d.qpos[2])
        assert np.isfinite(d.qpos).all(), r.name
        assert min(zs) > STAND_MIN_Z > TORSO_RADIUS, (r.name, min(zs))


def test_crawler_holds_itself_up_at_a_taller_pose():
    # A P-controller drives every leg to a taller pose (tibia vertical; femurs 0.5 rad down);
    # the motors must carry the weight there: the torso height matches the height from the
    # model's forward kinematics (foot below the torso + capsule radius).
    from robots.crawler import LEG_RADIUS, TIBIA_PITCH
    from robots.model import forward_kinematics

    for name in ("Quadruped-v10", "Quadruped-v14", "Hexapod-v10", "Hexapod-v16", "Hexapod-v26"):
        r = registry.get(name)
        target = []
        for limb in r.limbs:
            femur = 0.5 if limb.dof == 3 else 0.0
            target += [0.0] + ([femur] if limb.dof == 3 else []) + [
                math.pi / 2 - TIBIA_PITCH - femur]
        target = np.array(target)
        fk = forward_kinematics(r, target, base_pos=(0.0, 0.0, 0.0))
        feet = [fk[limb.links[-1].name][0] + fk[limb.links[-1].name][1] @ limb.links[-1].end
                for limb in r.limbs]
        expected = -min(f[2] for f in feet) + LEG_RADIUS
        mujoco, m = _mujoco_model(r)
        d = mujoco.MjData(m)
        for _ in range(100):
            mujoco.mj_step(m, d)
        z_stand = d.qpos[2]
        for _ in range(200):
            d.ctrl[:] = np.clip(20.0 * (target - d.qpos[7:]), -1.0, 1.0)
            mujoco.mj_step(m, d)
        assert d.qpos[2] == pytest.approx(expected, abs=0.01), name
        assert d.qpos[2] > z_stand + 0.005, name
