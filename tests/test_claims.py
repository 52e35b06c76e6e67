"""analysis.claims: paired t intervals over seeds and the yes / no / unresolved verdicts,
against values computed by hand (t(0.975, 2) = 4.302653 from a printed t table)."""

import math

import pytest

from analysis.claims import (
    interval_verdict,
    mean_interval,
    paired_t,
    ranking_claim,
    t_975,
    win_count,
)

T2 = 4.302653  # t(0.975, 2), printed tables give 4.303


def test_t_quantiles_match_the_printed_table():
    assert t_975(1) == pytest.approx(12.706, abs=1e-3)
    assert t_975(2) == pytest.approx(T2, abs=1e-6)
    assert t_975(4) == pytest.approx(2.776, abs=1e-3)
    with pytest.raises(ValueError):
        t_975(0)


def test_paired_t_by_hand_unresolved():
    # d = (1, 2, 3): mean 2, sd 1, half width 4.302653 / sqrt(3) = 2.484138
    d = paired_t([11.0, 12.0, 13.0], [10.0, 10.0, 10.0], "A", "B")
    assert d.mean == pytest.approx(2.0)
    assert d.low == pytest.approx(2.0 - 2.484138, abs=1e-6)
    assert d.high == pytest.approx(2.0 + 2.484138, abs=1e-6)
    assert d.n == 3 and d.sign == 0
    assert d.text() == "A−B +2.0 [-0.5, +4.5]"


def test_paired_t_by_hand_resolved_both_ways():
    # d = (2, 3, 4): [3 - 2.484138, 3 + 2.484138] = [0.515862, 5.484138]
    up = paired_t([2.0, 3.0, 4.0], [0.0, 0.0, 0.0])
    assert up.low == pytest.approx(0.515862, abs=1e-6) and up.sign == 1
    down = paired_t([0.0, 0.0, 0.0], [2.0, 3.0, 4.0])
    assert down.high == pytest.approx(-0.515862, abs=1e-6) and down.sign == -1


def test_baseline_without_seeds_pairs_with_every_seed():
    d = paired_t([2.0, 3.0, 4.0], 1.0)
    assert d.mean == pytest.approx(2.0) and d.sign == 0  # d = (1, 2, 3), as above


def test_one_seed_resolves_nothing_and_zero_spread_is_exact():
    one = paired_t([5.0], [1.0])
    assert math.isinf(one.low) and one.sign == 0
    same = paired_t([0.3, 0.3], [0.0, 0.0])
    assert same.low == same.high == pytest.approx(0.3) and same.sign == 1
    tie = paired_t([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert tie.sign == 0


PAPER = {"Expert": -68.1, "CASNET": -48.6, "HCP-I": -62.1}  # CASNET > HCP-I > Expert


def test_ranking_yes():
    # CASNET-HCP-I = (5, 5, 4): mean 4.667, sd 0.5774, half 1.4342 -> [3.23, 6.10]
    # HCP-I-Expert = (5, 5, 7): mean 5.667, sd 1.1547, half 2.8684 -> [2.80, 8.54]
    # CASNET-Expert = (10, 10, 11): resolved as well
    ours = {"CASNET": {1: 10.0, 2: 11.0, 3: 12.0}, "HCP-I": {1: 5.0, 2: 6.0, 3: 8.0},
            "Expert": {1: 0.0, 2: 1.0, 3: 1.0}}
    c = ranking_claim(ours, PAPER)
    assert c.verdict == "yes"
    assert c.paper_order == ("CASNET", "HCP-I", "Expert")
    by = {(p.a, p.b): p for p in c.pairs}
    assert set(by) == {("CASNET", "HCP-I"), ("CASNET", "Expert"), ("HCP-I", "Expert")}
    assert by["CASNET", "HCP-I"].low == pytest.approx(4.666667 - 1.434218, abs=1e-5)
    assert by["HCP-I", "Expert"].high == pytest.approx(5.666667 + 2.868435, abs=1e-5)
    assert c.text().startswith("yes (paper CASNET > HCP-I > Expert; CASNET−HCP-I +4.7 [+3.2,")


def test_ranking_no_when_one_pair_is_resolved_against_the_paper():
    # HCP-I-Expert = (-5, -5, -7): resolved below 0; CASNET-HCP-I resolved above
    ours = {"CASNET": {1: 10.0, 2: 11.0, 3: 12.0}, "HCP-I": {1: 5.0, 2: 6.0, 3: 8.0},
            "Expert": {1: 10.0, 2: 11.0, 3: 15.0}}
    assert ranking_claim(ours, PAPER).verdict == "no"


def test_ranking_unresolved_when_a_pair_is_not_resolved():
    # CASNET-HCP-I = (1, 2, 3): [-0.48, 4.48] (the hand value above); nothing resolved against
    ours = {"CASNET": {1: 11.0, 2: 12.0, 3: 13.0}, "HCP-I": {1: 10.0, 2: 10.0, 3: 10.0},
            "Expert": {1: 0.0, 2: 0.0, 3: 1.0}}
    c = ranking_claim(ours, PAPER)
    assert c.verdict == "unresolved"
    assert [p.sign for p in c.pairs] == [0, 1, 1]


def test_ranking_incomplete_and_paper_ties():
    assert ranking_claim({"CASNET": {1: 1.0}}, PAPER).verdict == "incomplete"
    c = ranking_claim({"A": {1: 2.0, 2: 3.0, 3: 4.0}, "B": 0.0}, {"A": 1.0, "B": 1.0})
    assert c.pairs == () and c.verdict == "unresolved"


def test_win_count():
    rows = [paired_t([2.0, 3.0, 4.0], 0.0, "CASNET", "HCP-I"),   # resolved win
            paired_t([1.0, 2.0, 3.0], 0.0, "CASNET", "HCP-I"),   # win, unresolved
            paired_t([0.0, 0.0, 0.0], [2.0, 3.0, 4.0], "CASNET", "HCP-I")]  # resolved loss
    w = win_count(rows)
    assert (w.rows, w.wins, w.resolved_wins, w.resolved_losses) == (3, 2, 1, 1)
    assert w.text("groups") == ("CASNET > HCP-I in 2 of 3 groups (1 resolved; 1 resolved the "
                                "other way)")


def test_interval_verdict_and_mean_interval():
    m = mean_interval([1.0, 2.0, 3.0])
    assert (m.low, m.high) == pytest.approx((2.0 - 2.484138, 2.0 + 2.484138), abs=1e-6)
    assert interval_verdict(m.low, m.high, 1.27).startswith("unresolved")
    assert interval_verdict(m.low, m.high, 5.0) == "no (ours smaller)"
    assert interval_verdict(m.low, m.high, -1.0) == "no (ours larger)"
