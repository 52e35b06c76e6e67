"""A failed Expert (below the zero-action policy on its own robot) is retried with a new seed,
a bounded number of times, and the job record says so (experiments.jobs)."""

from __future__ import annotations

import pytest
from support import TINY_TRAIN

from experiments import jobs as J


def _ev(**robots: list[float]) -> dict:
    return {"robots": [{"robot": k, "returns": v} for k, v in robots.items()]}


def test_below_zero_by_hand():
    evals = {"test": _ev(A=[-10.0, -12.0], B=[-1.0], C=[-5.0])}
    zero = {"test": _ev(A=[-5.0], B=[-3.0], C=[-5.0])}
    # A: mean -11 < -5 fails; B above; C equal (not below) passes
    assert J.below_zero(evals, zero) == [("test", "A", -11.0, -5.0)]
    assert J.below_zero(evals, {}) == []  # no baseline for the tag: nothing judged


def _job(retries: int) -> dict:
    cfg = dict(family="reacher", algo="ppo", policy="expert", seed=1, robots=["Reacher-v10"],
               **{**TINY_TRAIN, "worlds_per_robot": 1, "total_steps": 20})
    return {"key": "expert-s1", "kind": "train_eval",
            "params": {"config": cfg, "expert_retries": retries,
                       "eval": [{"tag": "test", "robots": ["Reacher-v10"], "episodes": 1,
                                 "seed": 12345}]}}


@pytest.mark.parametrize("retry_passes", [True, False])
def test_failed_expert_is_retried_with_a_new_seed(tmp_path, monkeypatch, retry_passes):
    real = J._evaluate
    calls = []

    def rigged(run_dir, entries, note, random_cfg=None, baseline="random"):
        # Real evaluations of real (tiny) runs; the Expert's first run is then made to fail
        # (and its retries to pass or fail) by shifting its returns against the zero action's.
        out = real(run_dir, entries, note, random_cfg=random_cfg, baseline=baseline)
        if random_cfg is None:
            retry = "retry" in str(run_dir)
            shift = 1e3 if retry and retry_passes else -1e3
            calls.append(str(run_dir))
            for ev in out.values():
                for r in ev["robots"]:
                    r["returns"] = [x + shift for x in r["returns"]]
        return out

    monkeypatch.setattr(J, "_evaluate", rigged)
    J.worker_init(1)
    job = _job(retries=2)
    res = J._train_eval(job, tmp_path, lambda _m: None)
    (rec,) = res["expert_retries"]
    assert rec["robot"] == "Reacher-v10" and rec["return"] < rec["zero"]
    assert rec["zero"] == res["zero_check"]["test"]["Reacher-v10"]
    ret = res["evals"]["test"]["robots"][0]["returns"][0]
    if retry_passes:
        assert [a["seed"] for a in rec["attempts"]] == [1001]
        assert rec["replaced"] and rec["attempts"][0]["ok"]
        assert ret > rec["zero"]  # the retry's evaluation replaced the failed one
    else:
        # bounded: two retries with two new seeds, both failed; the failed result is kept
        assert [a["seed"] for a in rec["attempts"]] == [1001, 2001]
        assert not rec["replaced"] and not any(a["ok"] for a in rec["attempts"])
        assert ret == pytest.approx(rec["return"])
    assert len(calls) == 1 + len(rec["attempts"])
    for a in rec["attempts"]:
        assert (tmp_path / "runs" / f"expert-s1-retry{a['seed'] // 1000}-Reacher-v10"
                / "checkpoint").is_dir()
