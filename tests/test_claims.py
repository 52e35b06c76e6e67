"""analysis.claims: Welch (unpaired) and paired t intervals over seeds and the yes / no /
unresolved verdicts, against values computed by hand (t(0.975, 2) = 4.302653 and
t(0.975, 4) = 2.776445 from a printed t table) and against scipy.stats.ttest_ind
(equal_var=False) as a second implementation of Welch's interval."""

import math

import pytest
from scipy import stats

from analysis.claims import (
    interval_verdict,
    mean_interval,
    paired_t,
    ranking_claim,
    t_975,
    welch_t,
    win_count,
)

T2 = 4.302653  # t(0.975, 2), printed tables give 4.303
T4 = 2.776445  # t(0.975, 4), printed tables give 2.776


def _scipy_welch(a, b):
    ci = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    return float(ci.low), float(ci.high)


def test_welch_by_hand_integer_df():
    # equal n = 3 and equal variances 1: se^2 = 1/3 + 1/3, df = (2/3)^2 / (2 (1/3)^2 / 2) = 4,
    # half width 2.776445 sqrt(2/3) = 2.266958
    d = welch_t([1.0, 2.0, 3.0], [5.0, 6.0, 7.0], "A", "B")
    assert d.df == pytest.approx(4.0, abs=1e-12)
    assert (d.low, d.high) == pytest.approx((-4.0 - 2.266958, -4.0 + 2.266958), abs=1e-6)
    assert d.sign == -1 and d.kind == "welch" and (d.n, d.n_b) == (3, 3)


def test_welch_by_hand_fractional_df_and_against_scipy():
    # va/na = 1/3, vb/nb = 4/3: df = (5/3)^2 / ((1/9 + 16/9) / 2) = 50/17 = 2.941176
    d = welch_t([1.0, 2.0, 3.0], [4.0, 6.0, 8.0])
    assert d.df == pytest.approx(50 / 17, abs=1e-12)
    assert d.mean == pytest.approx(-4.0)
    assert (d.low, d.high) == pytest.approx(_scipy_welch([1, 2, 3], [4, 6, 8]), abs=1e-9)
    # unequal seed counts
    a, b = [1.0, 2.0, 3.5, 4.0], [10.0, 14.0]
    assert (welch_t(a, b).low, welch_t(a, b).high) == pytest.approx(_scipy_welch(a, b),
                                                                    abs=1e-9)


def test_welch_does_not_depend_on_the_seed_order_but_pairing_does():
    a, b = [10.0, 11.0, 12.0], [5.0, 6.0, 8.0]
    w1, w2 = welch_t(a, b), welch_t(a, b[::-1])
    assert (w1.low, w1.high) == (w2.low, w2.high)
    assert (w1.low, w1.high) == pytest.approx(_scipy_welch(a, b), abs=1e-9)
    # paired: d = (5, 5, 4) resolves, d = (2, 5, 7) (the other matching of seeds) does not
    assert paired_t(a, b).sign == 1 and paired_t(a, b[::-1]).sign == 0


def test_welch_against_a_baseline_without_seeds_is_one_sample():
    # a - 1 = (1, 2, 3): mean 2, sd 1, df 2: 2 +- 4.302653 / sqrt(3) = 2 +- 2.484138
    d = welch_t([2.0, 3.0, 4.0], 1.0)
    assert d.kind == "one-sample" and d.df == pytest.approx(2.0) and d.n_b == 0
    assert (d.low, d.high) == pytest.approx((2.0 - 2.484138, 2.0 + 2.484138), abs=1e-6)
    e = welch_t(1.0, [2.0, 3.0, 4.0])
    assert (e.low, e.high) == pytest.approx((-2.0 - 2.484138, -2.0 + 2.484138), abs=1e-6)


def test_welch_degenerate_cases():
    one = welch_t([5.0], [1.0, 2.0, 3.0])  # one seed: its spread is unknown
    assert math.isinf(one.low) and one.sign == 0
    exact = welch_t([0.3, 0.3], [0.0, 0.0])
    assert exact.low == exact.high == pytest.approx(0.3) and exact.sign == 1
    # one side without spread: df = n_other - 1 (scipy gives the same)
    d = welch_t([11.0, 12.0, 13.0], [10.0, 10.0, 10.0])
    assert d.df == pytest.approx(2.0)
    assert (d.low, d.high) == pytest.approx((2.0 - 2.484138, 2.0 + 2.484138), abs=1e-6)
    with pytest.raises(ValueError, match="not finite"):
        welch_t([1.0, float("nan")], [1.0, 2.0])
    with pytest.raises(ValueError, match="seeds on at least one side"):
        welch_t(1.0, 2.0)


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
    # unpaired (Welch) over seeds: CASNET-HCP-I: means 11 and 6.333, se^2 = 1/3 + 7/9,
    # df = (10/9)^2 / ((1/3)^2/2 + (7/9)^2/2) = 3.448276; HCP-I-Expert: 6.333 - 0.667,
    # se^2 = 7/9 + 1/9, df = (8/9)^2 / ((7/9)^2/2 + (1/9)^2/2) = 2.56; both resolved
    ours = {"CASNET": {1: 10.0, 2: 11.0, 3: 12.0}, "HCP-I": {1: 5.0, 2: 6.0, 3: 8.0},
            "Expert": {1: 0.0, 2: 1.0, 3: 1.0}}
    c = ranking_claim(ours, PAPER)
    assert c.verdict == "yes"
    assert c.paper_order == ("CASNET", "HCP-I", "Expert")
    by = {(p.a, p.b): p for p in c.pairs}
    assert set(by) == {("CASNET", "HCP-I"), ("CASNET", "Expert"), ("HCP-I", "Expert")}
    assert by["CASNET", "HCP-I"].df == pytest.approx(100 / 29, abs=1e-9)  # 3.448276
    assert by["HCP-I", "Expert"].df == pytest.approx(2.56, abs=1e-9)
    assert (by["CASNET", "HCP-I"].low, by["CASNET", "HCP-I"].high) == pytest.approx(
        _scipy_welch([10, 11, 12], [5, 6, 8]), abs=1e-9)
    assert c.text().startswith("yes (paper CASNET > HCP-I > Expert; CASNET−HCP-I +4.7 [")


def test_ranking_no_when_one_pair_is_resolved_against_the_paper():
    # HCP-I-Expert = (-5, -5, -7): resolved below 0; CASNET-HCP-I resolved above
    ours = {"CASNET": {1: 10.0, 2: 11.0, 3: 12.0}, "HCP-I": {1: 5.0, 2: 6.0, 3: 8.0},
            "Expert": {1: 10.0, 2: 11.0, 3: 15.0}}
    assert ranking_claim(ours, PAPER).verdict == "no"


def test_ranking_unresolved_when_a_pair_is_not_resolved():
    # CASNET-HCP-I: HCP-I has no spread, so Welch is the one-sample interval of (1, 2, 3):
    # [-0.48, 4.48] (the hand value above); nothing resolved against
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
