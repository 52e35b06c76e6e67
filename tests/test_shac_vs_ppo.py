"""The arithmetic of ``benchmarks/shac_vs_ppo.py`` (target, steps to target, ratio bounds and
intervals) on hand-made curves, with the values worked out by hand."""

from __future__ import annotations

import math

import pytest


@pytest.fixture(scope="module")
def svp(load_benchmark):
    return load_benchmark("shac_vs_ppo")


def _run(curve, final):
    return {"curve": curve, "final": final, "steps": curve[-1][0], "train_s": curve[-1][1],
            "stop": "cap"}


def test_target_hits_and_ratios(svp):
    # standing still -100; finals: PPO -60 (mean of -58, -62), SHAC -50 (-50, -50)
    res = {"idle_return": -100.0, "runs": {
        "ppo": {"0": _run([(0, 0, -100), (1000, 10, -70), (4000, 40, -56)], -58.0),
                "1": _run([(0, 0, -100), (2000, 20, -56), (8000, 80, -55)], -62.0)},
        "shac": {"0": _run([(0, 0, -100), (100, 5, -57), (400, 20, -50)], -50.0),
                 "1": _run([(0, 0, -100), (200, 10, -57), (400, 20, -50)], -50.0)},
    }}
    s = svp.summarise(res, 0.4)
    # best = SHAC (-50); target = -100 + 0.4 * 50 = -80
    assert s["best"] == "shac"
    assert s["target"] == pytest.approx(-80.0)
    assert s["hits"]["ppo"][0]["steps"] == 1000 and s["hits"]["ppo"][1]["steps"] == 2000
    assert s["hits"]["shac"][0]["steps"] == 100 and s["hits"]["shac"][1]["steps"] == 200
    r = s["ratios"]["shac"]
    # per seed 1000/100 = 10 and 2000/200 = 10: geometric mean 10, zero spread
    assert r["per_seed"][0]["env_steps"] == pytest.approx(10.0)
    g, lo, hi = r["env_steps"]
    assert (g, lo, hi) == pytest.approx((10.0, 10.0, 10.0))
    # wall: 10/5 = 2 and 20/10 = 2
    assert r["wall_time"][0] == pytest.approx(2.0)
    # target -55.5 (f = 0.89): PPO reaches it in seed 1 only (-55 at 8000), SHAC in both
    s = svp.summarise(res, 0.89)
    assert s["target"] == pytest.approx(-55.5)
    assert s["hits"]["ppo"][0] is None and s["hits"]["ppo"][1]["steps"] == 8000
    r = s["ratios"]["shac"]
    assert r["per_seed"][1]["env_steps"] == pytest.approx(8000 / 400)
    # seed 0: PPO trained 4000 steps without reaching it, SHAC at 400: ratio > 10
    assert r["lower_bounds"][0]["env_steps"] == pytest.approx(10.0)
    assert r["env_steps"][0] == pytest.approx(20.0) and math.isnan(r["env_steps"][1])


def test_upper_bound_when_only_ppo_reaches(svp):
    res = {"idle_return": -100.0, "runs": {
        "ppo": {"0": _run([(0, 0, -100), (3000, 30, -40)], -40.0)},
        "apg": {"0": _run([(0, 0, -100), (500, 10, -90)], -90.0)},
    }}
    s = svp.summarise(res, 0.95)  # target -43: APG never reaches it
    r = s["ratios"]["apg"]
    assert r["env_steps"] is None
    assert r["upper_bounds"][0]["env_steps"] == pytest.approx(3000 / 500)


def test_log_interval_matches_student_t(svp):
    # log ratios ln 2, ln 8: mean ln 4, sd ln 4 * sqrt(2) ... worked by hand:
    # x = (0.6931, 2.0794), mean 1.3863, s = 0.9803, t(0.975, 1) = 12.706, h = 8.808
    g, lo, hi = svp.log_interval([2.0, 8.0])
    assert g == pytest.approx(4.0)
    assert math.log(hi) - math.log(g) == pytest.approx(12.7062 * 0.98026 / math.sqrt(2), rel=1e-4)
    assert lo == pytest.approx(g * g / hi)


def test_eval_points_grid_and_early(svp):
    pts = svp.eval_points(1000, 4, 2)
    assert pts[-4:] == [250, 500, 750, 1000]
    assert pts[:2] == [2, 24]  # geomspace(2.5, 250, 3)[:-1] = 2.5, 25.0 (- rounding), truncated


def test_report_names_the_commits_runs_span(svp):
    res = {"runs": {"ppo": {"0": {"commit": "aaa"}}, "shac": {"0": {"commit": "bbb"}},
                    "apg": {"0": {"commit": "aaa"}}}}
    assert svp._commits(res) == "Runs span commits: APG, PPO at aaa; SHAC at bbb."
    res["runs"]["shac"]["0"]["commit"] = "aaa"
    assert svp._commits(res) == "Commit aaa."
