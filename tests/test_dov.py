"""DOV limits, widening, the DOV distance and the OOD generators.

Expected values are derived by hand from the paper's DOV table and the documented formulas
(docs/robots.md).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from robots import registry
from robots.dov import (
    Interval,
    check_dov_limits,
    distance,
    dov_vector,
    limits_for,
    pairwise_distances,
    paper_limits,
)
from robots.model import Robot, ValidationError
from robots.ood import ood_reachers, outside_limits, widened
from robots.reacher import make_reacher
from robots.registry import nearest_train_distance


# --- limits and widening ------------------------------------------------------------------------
def test_paper_limits_transcribed():
    r, c, m = paper_limits("reacher"), paper_limits("crawler"), paper_limits("manipulator")
    assert r.dof == (1, 2, 3, 4, 5) and (r.link_length.lo, r.link_length.hi) == (0.07, 0.17)
    assert c.n_legs == (4, 6) and c.dof_per_leg == (2, 3)
    # the span of the authors' crawler files (docs/robots.md), not the paper's table
    assert (c.joint_span.lo, c.joint_span.hi) == (math.radians(20), math.radians(100))
    assert (c.link_length.lo, c.link_length.hi) == (0.16, 0.80)
    assert m.dof == (5, 6, 7)
    assert (m.link_length.lo, m.link_length.hi) == pytest.approx((0.225, 0.375))
    assert (m.damping.lo, m.damping.hi) == pytest.approx((22.5, 37.5))
    assert (m.frictionloss.lo, m.frictionloss.hi) == pytest.approx((7.5, 12.5))
    assert (m.gear.lo, m.gear.hi) == pytest.approx((60.0, 100.0))
    with pytest.raises(KeyError, match="known families"):
        paper_limits("swimmer")


@pytest.mark.parametrize(
    "family, dov, percent, expected",
    [
        ("manipulator", "link_length", 25, (0.15, 0.45)),  # 0.3 +- 50 %
        ("manipulator", "gear", 50, (20.0, 140.0)),  # 80 +- 75 %
        ("manipulator", "damping", 25, (15.0, 45.0)),
        ("reacher", "link_length", 25, (0.04, 0.20)),  # centre 0.12: +- 0.03 more
        ("crawler", "joint_span", 25, (0.1 * math.pi / 3, 5 * math.pi / 9 + math.pi / 12)),
        ("crawler", "link_length", 25, (0.048, 0.92)),  # centre 0.48: +- 0.12, floored at 0.048
        ("reacher", "link_length", 100, (0.012, 0.29)),  # lower bound floored at 0.1 * 0.12
        ("crawler", "joint_span", 1000, (0.1 * math.pi / 3, 2 * math.pi)),  # capped: full turn
    ],
)
def test_widening_by_hand(family, dov, percent, expected):
    iv = getattr(paper_limits(family).widened(percent), dov)
    assert (iv.lo, iv.hi) == pytest.approx(expected)


def test_widening_keeps_discrete_dovs_and_rejects_bad_input():
    w = paper_limits("crawler").widened(50)
    assert w.n_legs == (4, 6) and w.dof_per_leg == (2, 3) and w.widened_percent == 50
    with pytest.raises(ValueError, match="percent"):
        Interval(0.0, 1.0).widened(-5)
    with pytest.raises(ValueError):
        Interval(1.0, 1.0)


def test_check_against_widened_limits():
    r = make_reacher("long", [0.19, 0.1])
    with pytest.raises(ValidationError, match=r"length = 0\.19 .*\[0\.07, 0\.17\]"):
        check_dov_limits(r)
    check_dov_limits(r, paper_limits("reacher").widened(25))
    tagged = make_reacher("long", [0.19, 0.1], tags={"widened_percent": 25})
    check_dov_limits(tagged)  # uses the widened limits from the tag
    assert limits_for(tagged).link_length.hi == pytest.approx(0.20)
    with pytest.raises(ValidationError, match="widened by 10 %"):
        check_dov_limits(make_reacher("x", [0.19], tags={"widened_percent": 10}))


# --- DOV distance -------------------------------------------------------------------------------
def test_distance_by_hand_reachers():
    g = registry.get
    # same DOF: one link, u = (0.10 - 0.07) / 0.1 = 0.3 vs (0.15 - 0.07) / 0.1 = 0.8
    assert distance(g("Reacher-v10"), g("Reacher-v11")) == pytest.approx(0.5)
    # 1 vs 2 DOF: dof term 1/4; slot 0: 0.3 vs 0.5; slot 1: missing (0, 0.5) vs (1, 0.5)
    assert distance(g("Reacher-v10"), g("Reacher-v20")) == pytest.approx(
        math.sqrt(0.25**2 + 0.2**2 + 1.0)
    )


def test_distance_by_hand_crawlers():
    g = registry.get
    w = 0.64  # link-length width of the crawler limits, m
    span_lo, span_w = math.radians(20), math.radians(80)
    # radial vs bilateral quadruped: per leg the base (+-0.2, +-0.2) -> (+-0.25, +-0.55) m,
    # the heading 45 deg (weight 0.5) and the coxa / tibia lengths 0.2 sqrt 2 -> 0.3, 0.4 sqrt 2
    # -> 0.6 m; the ranges agree
    chord = 2 * math.sin(math.radians(45) / 2)
    per_leg = ((0.05 / w) ** 2 + (0.35 / w) ** 2 + (0.5 * chord) ** 2
               + ((0.3 - 0.2 * math.sqrt(2)) / w) ** 2 + ((0.6 - 0.4 * math.sqrt(2)) / w) ** 2)
    assert distance(g("Quadruped-v10"), g("Quadruped-v20")) == pytest.approx(
        math.sqrt(4 * per_leg)
    )
    # a knee added to L1: dof term 1/10, knee slot missing -> present (1, u_len, u_span)
    u_len = (0.2 * math.sqrt(2) - 0.16) / w
    u_span = (math.radians(60) - span_lo) / span_w
    expected = math.sqrt(0.1**2 + 1.0 + (u_len - 0.5) ** 2 + (u_span - 0.5) ** 2)
    assert distance(g("Quadruped-v10"), g("Quadruped-v11")) == pytest.approx(expected)
    # ranges of three joints: span changes only
    a, b = g("Quadruped-v20"), g("Quadruped-v31")
    d2 = sum(((la.joint.span - lb.joint.span) / span_w) ** 2
             for la, lb in zip(a.links, b.links, strict=True))
    assert distance(a, b) == pytest.approx(math.sqrt(d2))


def _all_registered():
    return [registry.get(n) for n in registry.names()]


def test_identity_and_positivity_within_each_family():
    for fam in registry.families():
        robots = registry.family(fam).robots
        if fam == "manipulator":
            robots = robots[::9]
        dm = pairwise_distances(robots)
        assert np.diag(dm) == pytest.approx(0.0)
        off = dm[~np.eye(len(robots), dtype=bool)]
        assert off.min() > 1e-3, fam  # no two registered robots share all DOVs
        for r in robots:
            assert distance(r, r) == 0.0


def test_symmetry_and_triangle_inequality_random_triples():
    rng = np.random.default_rng(0)
    pools = {
        "reacher": registry.family("reacher").robots + ood_reachers(5, seed=3)
        + widened("reacher", 50, 10, seed=4),
        "crawler": registry.family("crawler").robots + widened("crawler", 50, 10, seed=4),
        "manipulator": registry.family("manipulator").robots[::5]
        + widened("manipulator", 75, 10, seed=4),
    }
    for fam, pool in pools.items():
        for _ in range(300):
            a, b, c = (pool[i] for i in rng.choice(len(pool), 3, replace=False))
            ab, ba = distance(a, b), distance(b, a)
            assert ab == ba
            assert ab <= distance(a, c) + distance(c, b) + 1e-12, (fam, a.name, b.name, c.name)


def test_distance_across_dof_counts_and_legs_is_padding_invariant():
    a, b = registry.get("Quadruped-v10"), registry.get("Hexapod-v16")
    va = dov_vector(a, n_limbs=8, n_slots=5)
    vb = dov_vector(b, n_limbs=8, n_slots=5)
    assert np.linalg.norm(va - vb) == pytest.approx(distance(a, b))
    assert distance(a, b) > distance(a, registry.get("Quadruped-v14"))
    r1, r6 = registry.get("Reacher-v10"), registry.get("Reacher-v62")
    assert np.linalg.norm(dov_vector(r1, n_slots=9) - dov_vector(r6, n_slots=9)) == (
        pytest.approx(distance(r1, r6))
    )


def test_distance_errors():
    with pytest.raises(ValueError, match="different DOV spaces"):
        distance(registry.get("Reacher-v10"), registry.get("Hexapod-v10"))
    custom = Robot(name="mine", family="custom", limbs=registry.get("Reacher-v21").limbs)
    with pytest.raises(ValueError, match="family="):
        nearest_train_distance(custom)
    d, name = nearest_train_distance(custom, family="reacher")
    # lengths 0.09, 0.14 -> u = 0.2, 0.7; Reacher-v20's 0.12, 0.12 -> u = 0.5, 0.5
    assert name == "Reacher-v20" and d == pytest.approx(math.sqrt(0.3**2 + 0.2**2))
    with pytest.raises(ValueError, match="padding"):
        dov_vector(registry.get("Reacher-v50"), n_slots=2)


def test_nearest_train_distance():
    for name in registry.names("crawler", "train") + registry.names("reacher", "train"):
        assert nearest_train_distance(registry.get(name)) == (0.0, name)
    for name in registry.names("reacher", "test"):
        d, near = nearest_train_distance(registry.get(name))
        assert d > 0 and registry.get(near).split == "train"
        # by brute force
        dists = {t: distance(registry.get(name), registry.get(t))
                 for t in registry.names("reacher", "train")}
        assert d == pytest.approx(min(dists.values()))


# --- OOD generators -----------------------------------------------------------------------------
@pytest.mark.parametrize("family", ["reacher", "crawler", "manipulator"])
@pytest.mark.parametrize("percent", [25, 50, 75])
def test_widened_respects_widened_limits_and_exceeds_paper_limits(family, percent):
    robots = widened(family, percent, 30, seed=1)
    assert len(robots) == 30 and len({r.name for r in robots}) == 30
    lim = paper_limits(family).widened(percent)
    for r in robots:
        assert r.family == family and r.tags["widened_percent"] == percent and r.tags["ood"]
        check_dov_limits(r, lim)
        check_dov_limits(r)  # from the tag
    # uniform sampling over the wider box: some robots fall outside the paper's limits
    assert sum(outside_limits(r) for r in robots) >= 10
    # and the widened range is actually used beyond the paper's limits
    key = lim.link_length
    lengths = [lk.length for r in robots for lk in r.links]
    paper = paper_limits(family).link_length
    assert max(lengths) > paper.hi or min(lengths) < paper.lo
    assert key.lo <= min(lengths) and max(lengths) <= key.hi


@pytest.mark.parametrize("family", ["reacher", "crawler", "manipulator"])
def test_widened_outside_only_and_determinism(family):
    robots = widened(family, 25, 8, seed=2, outside=True)
    assert all(outside_limits(r) for r in robots)
    for r in robots:
        with pytest.raises(ValidationError):
            check_dov_limits(r, family)
    again = widened(family, 25, 8, seed=2, outside=True)
    assert robots == again
    other = widened(family, 25, 8, seed=3, outside=True)
    assert robots != other
    assert widened(family, 25, 3, seed=2) == widened(family, 25, 6, seed=2)[:3]
    with pytest.raises(ValueError, match="percent > 0"):
        widened(family, 0, 2, seed=0, outside=True)


def test_widened_zero_percent_stays_inside():
    for fam in ("reacher", "crawler", "manipulator"):
        for r in widened(fam, 0, 10, seed=5):
            check_dov_limits(r, fam)


def test_ood_reachers():
    rs = ood_reachers(7, seed=11)
    assert len(rs) == 7 and all(r.dof == 6 for r in rs)
    for r in rs:
        assert r.split is None and r.tags["group"] == "ood-dof"
        check_dov_limits(r)
        with pytest.raises(ValidationError, match=r"dof = 6"):
            check_dov_limits(r, "reacher")
        assert all(0.07 <= lk.length <= 0.17 for lk in r.links)
    assert rs == ood_reachers(7, seed=11)
    assert rs != ood_reachers(7, seed=12)
    assert ood_reachers(2, seed=0, dof=8)[0].dof == 8
    wide = ood_reachers(20, seed=0, percent=50)
    lengths = [lk.length for r in wide for lk in r.links]
    assert min(lengths) >= 0.01 - 1e-12 and max(lengths) <= 0.23 + 1e-12
    assert max(lengths) > 0.17 or min(lengths) < 0.07
    with pytest.raises(ValueError, match="n must"):
        ood_reachers(-1)
    with pytest.raises(ValueError, match="percent"):
        widened("reacher", float("nan"), 2)
    with pytest.raises(KeyError, match="families"):
        widened("swimmer", 25, 2)


def test_generated_robots_build_in_mujoco():
    import mujoco

    from robots.mjcf import to_mjcf

    robots = ood_reachers(2, seed=0) + list(itertools.chain.from_iterable(
        widened(f, 75, 2, seed=0) for f in ("reacher", "crawler", "manipulator")))
    for r in robots:
        m = mujoco.MjModel.from_xml_string(to_mjcf(r))
        assert m.nu == r.nu and m.njnt == r.dof + (1 if r.base.floating else 0)
