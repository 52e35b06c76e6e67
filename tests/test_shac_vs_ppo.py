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


class _FakeAlgo:
    """learn() in iterations of 100 steps; the evaluation return is ``ret(num_steps)``."""

    def __init__(self):
        self.num_steps = 0

    def predict(self, obs):
        return obs

    def learn(self, total, callback):
        while self.num_steps < total:
            self.num_steps += 100
            if callback(self.num_steps, {}) is False:
                break


def _args(svp, until):
    a = svp.parse_args(["--grid", "10", "--early", "0", "--ceiling", "10",
                        "--until-plateau", *until])
    return a


@pytest.mark.parametrize("until", [["ppo"], []])
def test_past_the_cap_until_the_plateau(svp, monkeypatch, until):
    # the return improves linearly to step 3000, then stays flat; cap 1000, grid step 100
    algo = _FakeAlgo()
    monkeypatch.setattr(svp, "evaluate",
                        lambda env, pred: -100.0 + 50.0 * min(algo.num_steps, 3000) / 3000)
    run = svp.train_to_plateau("ppo", algo, 1000, None, _args(svp, until), lambda _m: None)
    if until:
        # not converged while it improves; flat from 3000: the rule (last quarter of the steps
        # vs the quarter before, < 1 %, twice running) holds once the quarter before lies
        # nearly all past 3000 (about S = 5600 by hand), well before the ceiling
        assert run["stop"] == "plateau" and 5000 < run["steps"] < 7000
        assert run["ceiling"] == 10_000
    else:
        assert run["stop"] == "cap" and run["steps"] == 1000


def test_ceiling_stops_a_run_that_never_plateaus(svp, monkeypatch):
    algo = _FakeAlgo()
    monkeypatch.setattr(svp, "evaluate", lambda env, pred: -100.0 + 0.01 * algo.num_steps)
    run = svp.train_to_plateau("ppo", algo, 1000, None, _args(svp, ["ppo"]), lambda _m: None)
    assert run["stop"] == "ceiling" and run["steps"] == 10_000
    assert [s for s, _, _ in run["curve"]][-3:] == [9800, 9900, 10_000]
