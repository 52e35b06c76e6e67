"""The five studies end to end in their smoke versions (a few robots, tiny budgets, one seed,
one worker), the files they write, skipping finished jobs and resuming an interrupted one.

Reference values are recomputed here from the lowest-level data (results.csv, the job files'
episode returns, a direct call of the random policy, an uninterrupted run), not read from the
tables the studies write."""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

import experiments
from casnet_warp.api import evaluate_random, train
from casnet_warp.config import TrainConfig

CSV_COLUMNS = ["study", "method", "seed", "tag", "robot", "split", "group", "dof", "episodes",
               "mean_return", "std_return", "success_ratio", "final_success_ratio",
               "final_distance", "forward_distance", "mean_speed", "dov_distance", "failed"]


def _csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _cell(md: str, row: str, col: int) -> tuple[float, float]:
    """(mean, std) of a markdown table cell "m ± s" (col 0 = first column after the name)."""
    for line in md.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and cells[0] == row:
            # an Expert cell may add how many failed Experts it left out: "m ± s (k failed)"
            m = re.match(r"^(-?[\d.]+) ± ([\d.]+)( \(\d+ failed\))?$", cells[col + 1].strip("*"))
            assert m, f"no 'mean ± std' in row {row}, column {col}: {cells}"
            return float(m.group(1)), float(m.group(2))
    raise AssertionError(f"no row {row!r} in the table")


def _meta(out: Path) -> dict:
    return json.loads((out / "meta.json").read_text())


def _check_common(out: Path, n_jobs: int) -> dict:
    for f in ("results.csv", "table.md", "meta.json", "log.txt"):
        assert (out / f).is_file(), f
    pngs = list(out.glob("*.png"))
    assert pngs and all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    meta = _meta(out)
    for k in ("command", "seeds", "versions", "git_commit", "wall_s", "jobs", "invocations"):
        assert k in meta, k
    assert meta["seeds"] == [1] and meta["smoke"] is True
    assert {"torch", "warp-lang", "mujoco", "casnet-warp"} <= set(meta["versions"])
    assert len(meta["jobs"]) == n_jobs
    assert all(j["wall_s"] is not None and j["wall_s"] >= 0 for j in meta["jobs"].values())
    assert meta["wall_s"] > 0
    return meta


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    """All studies side by side, as under results/ (new-dof and dov-sweep reuse reachers)."""
    return tmp_path_factory.mktemp("results")


@pytest.fixture(scope="module")
def reachers(base) -> Path:
    return experiments.run("reachers", out=base / "reachers", seeds=(1,), smoke=True, jobs=1)


def test_list_and_bad_names(capsys):
    from casnet_warp.cli import main

    assert main(["experiment", "--list"]) == 0
    out = capsys.readouterr().out
    for name in ("reachers", "crawlers", "manipulators", "new-dof", "dov-sweep",
                 "dov-sweep-manipulators"):
        assert re.search(rf"^{name}\s", out, re.M), name
    with pytest.raises(ValueError, match="unknown study 'reacher'.*reachers"):
        experiments.run("reacher", smoke=True)
    with pytest.raises(ValueError, match="seeds must be distinct"):
        experiments.run("reachers", seeds=(1, 1), smoke=True)


def test_reachers_smoke_files_and_values(reachers):
    out = reachers
    meta = _check_common(out, n_jobs=8)  # 3 methods, random, zero action, 3 profiles
    rows = _csv(out / "results.csv")
    assert list(rows[0]) == CSV_COLUMNS
    assert all(math.isfinite(float(r["mean_return"])) for r in rows)
    methods = {(r["method"], r["tag"]) for r in rows}
    assert {("CASNET", "test"), ("HCP-I", "test"), ("Expert", "test"), ("Random", "test"),
            ("CASNET", "ood")} <= methods
    md = (out / "table.md").read_text()
    test_robots = ["Reacher-v11", "Reacher-v21"]
    # Every cell equals mean +- std (over the one seed: 0) of that robot's mean return in the
    # CSV, which in turn is the mean of the job file's episode returns.
    job = json.loads((out / "jobs" / "casnet-s1.json").read_text())
    for col, method in enumerate(["Expert", "CASNET", "HCP-I", "Random"]):
        means = []
        for robot in test_robots:
            (r,) = [x for x in rows if x["method"] == method and x["tag"] == "test"
                    and x["robot"] == robot]
            if r["failed"]:
                # a smoke Expert below zero action: a failed job, shown as such, not averaged
                assert method == "Expert"
                (line,) = [ln for ln in md.splitlines() if ln.startswith(f"| {robot} |")]
                assert line.split("|")[2].strip() == "— (1 failed)"
                assert f"{robot} seed 1 " in md  # listed under the table
                continue
            m, s = _cell(md, robot, col)
            assert m == pytest.approx(float(r["mean_return"]), abs=0.051) and s == 0.0
            means.append(float(r["mean_return"]))
            if method == "CASNET":
                (e,) = [x for x in job["evals"]["test"]["robots"] if x["robot"] == robot]
                assert len(e["returns"]) == 2
                assert float(r["mean_return"]) == pytest.approx(np.mean(e["returns"]), rel=1e-5)
        if not means:
            continue
        # Cumulative by hand: mean of the rows, sqrt(mean(std^2) + var(means)) with std 0.
        cm, cs = _cell(md, "**Cumulative**", col)
        assert cm == pytest.approx(np.mean(means), abs=0.051)
        assert cs == pytest.approx(np.std(means), abs=0.051)
    # The random baseline is what evaluate_random gives for those robots and episodes.
    cfg = TrainConfig(**{k: v for k, v in job["params"]["config"].items()})
    direct = evaluate_random(cfg.replace(out=str(out / "x")), test_robots, episodes=2,
                             seed=12345)
    for robot in test_robots:
        (r,) = [x for x in rows if x["method"] == "Random" and x["tag"] == "test"
                and x["robot"] == robot]
        assert float(r["mean_return"]) == pytest.approx(direct[robot].mean, rel=1e-5)
    # The Expert trained on the test robots themselves, CASNET and HCP-I on the others.
    expert_cfg = json.loads((out / "runs" / "expert-s1" / "config.json").read_text())
    assert expert_cfg["robots"] == test_robots and expert_cfg["policy"] == "expert"
    assert json.loads((out / "runs" / "hcp_i-s1" / "config.json").read_text())["robots"] == [
        "Reacher-v10", "Reacher-v20"]
    # Time breakdown: parts add up to the measured total.
    bd = meta["summary"]["breakdown"]
    assert set(bd) == {"casnet", "hcp_i", "expert"}
    for b in bd.values():
        assert sum(b["seconds"].values()) == pytest.approx(b["total_s"], rel=1e-6)
        assert b["steps"] > 0 and b["seconds"]["backward"] > 0 and b["seconds"]["sim"] > 0
    assert "[job 1/8] start" in (out / "log.txt").read_text()


def test_rerun_skips_finished_jobs(reachers):
    before = _meta(reachers)["invocations"]
    first = before[0]
    t = experiments.run("reachers", out=reachers, seeds=(1,), smoke=True, jobs=1)
    meta = _meta(t)
    last = meta["invocations"][-1]
    assert len(meta["invocations"]) == len(before) + 1
    assert last["ran"] == [] and len(last["skipped"]) == 8
    assert last["wall_s"] < first["wall_s"] / 2
    assert "8/8 jobs already finished" in (reachers / "log.txt").read_text()


def test_rerun_with_other_parameters_is_refused_and_loses_nothing(reachers, tmp_path):
    """A finished record is a job's result only if it ran with the job's parameters: the same
    directory under another budget is refused before anything runs (neither skipped, which
    would mix budgets in one table, nor overwritten), naming the job and the field."""
    import shutil

    out = tmp_path / "reachers"
    shutil.copytree(reachers / "jobs", out / "jobs")
    before = {p.name: p.read_bytes() for p in (out / "jobs").iterdir()}
    with pytest.raises(ValueError, match=r"casnet-s1 \(params\.config\.total_steps: "
                                         r"recorded 1,200, now 2,400\)") as e:
        experiments.run("reachers", out=out, seeds=(1,), smoke=True, jobs=1, budget_scale=2)
    assert "another --out" in str(e.value) and "random" not in str(e.value)
    assert {p.name: p.read_bytes() for p in (out / "jobs").iterdir()} == before
    assert not (out / "runs").exists()

@pytest.mark.slow  # a long study integration test: the slow tier (pyproject addopts)
def test_interrupted_job_resumes_to_the_same_result(reachers, tmp_path):
    """A CASNET job stopped after a checkpoint half way (its run directory trained to half the
    budget, as a killed job leaves it) continues from there and ends where the uninterrupted
    job ended (exact resume on the Warp reachers)."""
    job = json.loads((reachers / "jobs" / "casnet-s1.json").read_text())
    full = job["params"]["config"]["total_steps"]
    out = tmp_path / "reachers"
    run_dir = out / "runs" / "casnet-s1"
    cfg = TrainConfig(**{**job["params"]["config"], "out": str(run_dir)})
    train(cfg.replace(total_steps=full // 2))
    experiments.run("reachers", out=out, seeds=(1,), smoke=True, jobs=1)
    again = json.loads((out / "jobs" / "casnet-s1.json").read_text())
    assert again["resumed_from"] == full // 2 and again["steps"] == full
    assert "resuming from its checkpoint at step 600" in (out / "log.txt").read_text()
    steps = [float(r["time/steps"]) for r in _csv(run_dir / "progress.csv")]
    assert steps == sorted(set(steps)) and steps[-1] == full
    for tag in ("test", "train", "ood"):
        a = {r["robot"]: r["returns"] for r in job["evals"][tag]["robots"]}
        b = {r["robot"]: r["returns"] for r in again["evals"][tag]["robots"]}
        assert a.keys() == b.keys()
        for k in a:
            np.testing.assert_allclose(b[k], a[k], rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize(("name", "groups", "value"), [
    # the crawler smoke study (MuJoCo C crawlers, SAC) runs in the slow tier; the manipulator
    # one covers the grouped report in the default run
    pytest.param("crawlers", ["Hexapod-v1x", "Quadruped-v1x"], "mean_return",
                 marks=pytest.mark.slow),
    ("manipulators", ["Manipulator-v5x", "Manipulator-v7x"], "success_ratio"),
])
def test_grouped_studies_smoke(base, name, groups, value):
    out = experiments.run(name, out=base / name, seeds=(1,), smoke=True, jobs=1)
    _check_common(out, n_jobs=8)  # 3 methods, random, zero action, 3 profiles
    rows = _csv(out / "results.csv")
    assert list(rows[0]) == CSV_COLUMNS
    assert all(math.isfinite(float(r[value])) for r in rows)
    if value == "success_ratio":
        assert all(0.0 <= float(r[value]) <= 1.0 for r in rows)
    md = (out / "table.md").read_text()
    for col, method in enumerate(["Expert", "CASNET", "HCP-I"]):
        for g in groups:
            got = [r for r in rows
                   if r["method"] == method and r["tag"] == "test" and r["group"] == g]
            assert len(got) == 1  # smoke: one test robot per group, one seed
            if got[0]["failed"]:  # a smoke Expert below zero action: failed, not averaged
                assert method == "Expert" and "**Failed Experts**" in md
                continue
            sel = [float(got[0][value])]
            m, s = _cell(md, g, col)
            assert m == pytest.approx(sel[0], abs=0.006 if value == "success_ratio" else 0.051)
            assert s == 0.0
    assert "paper Expert" in md and "**Cumulative**" in md
    # the zero-action ("stand still") column beside Random, same numbers as results.csv
    for g in groups:
        (z,) = [float(r[value]) for r in rows
                if r["method"] == "Zero action" and r["tag"] == "test" and r["group"] == g]
        assert _cell(md, g, 4)[0] == pytest.approx(z, abs=0.006 if value == "success_ratio"
                                                   else 0.051)
    fwd = [r["forward_distance"] for r in rows]
    if value == "mean_return":
        # every crawler evaluation records forward travel and speed; standing still hardly moves
        assert all(math.isfinite(float(d)) for d in fwd)
        assert all(abs(float(r["forward_distance"])) < 0.2 for r in rows
                   if r["method"] == "Zero action")
        assert "Forward travel of the torso" in md
    else:
        assert all(d == "" for d in fwd) and "Forward travel" not in md
    # Goal tasks also report success at the last step and how close each policy came (m);
    # the others leave both empty. Success at any step is at least the last step's.
    dists = [r["final_distance"] for r in rows]
    if value == "success_ratio":
        assert all(0.0 < float(d) < 3.0 for d in dists)
        assert all(float(r["success_ratio"]) >= float(r["final_success_ratio"]) for r in rows)
        assert "At the episode's last step" in md and "the authors' rule" in md
        sel = [float(r["final_distance"]) for r in rows if r["method"] == "CASNET"
               and r["tag"] == "test" and r["group"] == groups[0]]
        line = next(ln for ln in md.splitlines()
                    if ln.startswith(f"| {groups[0]} | test | distance m |"))
        assert float(line.split("|")[5].split("±")[0]) == pytest.approx(sel[0], abs=6e-4)
    else:
        assert all(d == "" for d in dists) and "last step" not in md
        assert all(r["final_success_ratio"] == "" for r in rows)
    # The authors' protocol: no convergence rounds; every Expert gets the shared policies'
    # steps per robot of its own robot (smoke: 150 crawler, 200 arm steps).
    exp_job = json.loads((out / "jobs" / "expert-s1.json").read_text())
    assert "convergence" not in exp_job["params"] and "converged" not in exp_job
    per_robot = 150 if name == "crawlers" else 200
    assert exp_job["params"]["config"]["total_steps"] == per_robot * 2
    assert "steps of every training robot" in md
    # One replay batch feeds all experts: it holds expert_batch_per_robot (smoke: 8) per robot.
    cfg = json.loads((out / "runs" / "expert-s1" / "config.json").read_text())
    assert cfg["policy"] == "expert" and len(cfg["robots"]) == 2
    assert cfg["hparams"]["batch_size"] == 8 * 2
    casnet_hp = json.loads((out / "runs" / "casnet-s1" / "config.json").read_text())["hparams"]
    assert casnet_hp["batch_size"] == (8 if name == "crawlers" else 16)  # the smoke batch
    assert casnet_hp["update_unit"] == cfg["hparams"]["update_unit"] == "all_robots"
    from casnet_warp.algos.checkpoint import load_checkpoint

    for key in ("casnet-s1", "expert-s1"):
        t = load_checkpoint(out / "runs" / key / "checkpoint")[1]["model"]
        if name == "crawlers":
            # one gradient step per step of both robots (2 transitions), counted from the
            # vector step that filled the buffer to learning_starts (8; Experts: 4 per robot)
            learned = int(t["algo/learn_transitions"])
            assert int(t["algo/n_updates"]) == learned // 2 and learned > 0
            assert learned == (per_robot - 4 + 1) * 2  # the buffer holds 8 after 4 steps
        else:
            # 4 updates per cycle (one 10-step episode of both arms): 20 cycles
            assert int(t["algo/world_episodes"]) == 2 * per_robot // 10
            assert int(t["algo/n_updates"]) == 4 * per_robot // 10
    if name == "crawlers":
        assert cfg["hparams"]["tau"] == 0.005 and casnet_hp["tau"] == 0.05  # authors' Experts
        assert cfg["hparams"]["learning_starts"] == 4 * 2


@pytest.mark.slow  # a long study integration test: the slow tier (pyproject addopts)
def test_new_dof_smoke(base, reachers):
    out = experiments.run("new-dof", out=base / "new-dof", seeds=(1,), smoke=True, jobs=1)
    meta = _check_common(out, n_jobs=6)
    # The base CASNET and the test-robot experts come from the reachers study beside it.
    assert meta["jobs"]["casnet-s1"]["linked_from"].endswith("reachers/jobs/casnet-s1.json")
    rows = _csv(out / "results.csv")
    assert {r["robot"] for r in rows} == {"Reacher-v10", "Reacher-v20", "Reacher-v11",
                                          "Reacher-v21", "Reacher-v60"}
    for r in rows:
        rnd, exp = float(r["random_return"]), float(r["expert_return"])
        if r["expert_failed"]:  # no score against a failed Expert
            assert r["score_before_pct"] == r["score_after_pct"] == ""
            continue
        for before_after in ("before", "after"):
            ret = float(r[f"casnet_{before_after}_return"])
            assert float(r[f"score_{before_after}_pct"]) == pytest.approx(
                100 * (ret - rnd) / (exp - rnd), rel=1e-4, abs=1e-3)
    # Before = the reachers study's CASNET on the same episodes.
    base_job = json.loads((reachers / "jobs" / "casnet-s1.json").read_text())
    v60 = [x for x in base_job["evals"]["ood"]["robots"] if x["robot"] == "Reacher-v60"][0]
    (r60,) = [r for r in rows if r["robot"] == "Reacher-v60"]
    assert float(r60["casnet_before_return"]) == pytest.approx(np.mean(v60["returns"]), rel=1e-5)
    # Retraining ran on Reacher-v60 alone for ~1.5 % of the steps and changed the policy.
    rj = json.loads((out / "jobs" / "retrain-s1.json").read_text())
    assert json.loads((out / "runs" / "retrain-s1" / "config.json").read_text())["robots"] == [
        "Reacher-v60"]
    assert rj["steps"] >= rj["steps_asked"] == round(0.015 * 1200)
    assert float(r60["casnet_after_return"]) != float(r60["casnet_before_return"])
    md = (out / "table.md").read_text()
    assert "Reacher-v60 (retrained on)" in md and "1.27 %" in md
    # robots whose Expert failed (smoke Experts may end below zero action) have no score
    earlier = [r for r in rows if r["robot"] != "Reacher-v60" and not r["expert_failed"]]
    if earlier:
        loss = np.mean([float(r["score_before_pct"]) - float(r["score_after_pct"])
                        for r in earlier])
        assert meta["summary"]["retraining_loss_pct"] == pytest.approx(loss, rel=1e-4,
                                                                       abs=1e-3)
    else:
        assert meta["summary"]["retraining_loss_pct"] is None


@pytest.mark.slow  # a long study integration test: the slow tier (pyproject addopts)
def test_results_without_their_runs_are_not_reused(reachers, tmp_path):
    """A copy of the reachers results without the run directories (a clone of the repository:
    runs/ is not tracked) has job records but no policies: new-dof trains its own base CASNET
    and retrains it instead of failing on a missing checkpoint."""
    import shutil

    shutil.copytree(reachers / "jobs", tmp_path / "reachers" / "jobs")
    for doc_path in (tmp_path / "reachers" / "jobs").glob("*.json"):
        doc = json.loads(doc_path.read_text())
        if doc.get("run_dir"):
            doc["run_dir"] = str(tmp_path / "reachers" / "runs" / doc["key"])  # not there
            doc_path.write_text(json.dumps(doc))
    out = experiments.run("new-dof", out=tmp_path / "new-dof", seeds=(1,), smoke=True, jobs=1)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["jobs"]["casnet-s1"]["linked_from"] is None
    assert meta["jobs"]["casnet-s1"]["kind"] == "train_eval"
    assert meta["jobs"]["retrain-s1"]["steps"] > 0


@pytest.mark.slow  # a long study integration test: the slow tier (pyproject addopts)
def test_dov_sweep_smoke(base, reachers):
    out = experiments.run("dov-sweep", out=base / "dov-sweep", seeds=(1,), smoke=True, jobs=1)
    meta = _check_common(out, n_jobs=7)
    rows = _csv(out / "results.csv")
    assert {float(r["level_pct"]) for r in rows} == {0.0, 50.0}
    for method in ("CASNET", "HCP-I"):
        for lv in (0.0, 50.0):
            sel = [r for r in rows if r["method"] == method and float(r["level_pct"]) == lv]
            assert len(sel) == 2 and all(int(r["dof"]) <= 2 for r in sel)
            assert all(math.isfinite(float(r["mean_return"])) for r in sel)
    # The robots of each level are the first ones robots.ood.widened draws with <= 2 DOF.
    from robots.ood import widened

    for i, lv in enumerate((0.0, 50.0)):
        names = [r["robot"] for r in rows if float(r["level_pct"]) == lv
                 and r["method"] == "CASNET"]
        drawn = [r.name for r in widened("reacher", lv, 64, 2024 + i) if r.dof <= 2][:2]
        assert sorted(names) == sorted(drawn)
    md = (out / "table.md").read_text()
    assert re.search(r"^\| 0 \|", md, re.M) and re.search(r"^\| 50 \|", md, re.M)
    assert len(meta["summary"]["gaps"]) == 2



def _level_mean(rows: list[dict], method: str, lv: float, col: str) -> float:
    """Mean over DOFs of the per-DOF mean of ``col`` over one level's robots (one seed)."""
    by: dict[int, list[float]] = {}
    for r in rows:
        if r["method"] == method and float(r["level_pct"]) == lv:
            by.setdefault(int(r["dof"]), []).append(float(r[col]))
    return float(np.mean([np.mean(v) for v in by.values()]))


def test_dov_sweep_manipulators_smoke(base):
    # the manipulators study beside it: the sweep takes its CASNET and HCP-I runs
    experiments.run("manipulators", out=base / "manipulators", seeds=(1,), smoke=True, jobs=1)
    out = experiments.run("dov-sweep-manipulators", out=base / "dov-sweep-manipulators",
                          seeds=(1,), smoke=True, jobs=1)
    meta = _check_common(out, n_jobs=6)  # 2 linked runs, 2 sweep evaluations, random, zero
    for pol in ("casnet", "hcp_i"):
        assert meta["jobs"][f"{pol}-s1"]["linked_from"].endswith(
            f"manipulators/jobs/{pol}-s1.json")
    rows = _csv(out / "results.csv")
    from robots.ood import widened

    for i, lv in enumerate((0.0, 50.0)):
        drawn = sorted(r.name for r in widened("manipulator", lv, 2, 2024 + i))
        for method in ("CASNET", "HCP-I", "Random", "Zero action"):
            sel = [r for r in rows if r["method"] == method and float(r["level_pct"]) == lv]
            assert sorted(r["robot"] for r in sel) == drawn, (method, lv)
    # success % and final distance per robot are the job record's episodes, averaged
    job = json.loads((out / "jobs" / "sweep-casnet-s1.json").read_text())
    for r in job["evals"]["w50"]["robots"]:
        (row,) = [x for x in rows if x["method"] == "CASNET" and x["robot"] == r["robot"]]
        assert float(row["success_pct"]) == pytest.approx(100 * np.mean(r["successes"]))
        assert float(row["final_distance_m"]) == pytest.approx(np.mean(r["final_distances"]),
                                                               rel=1e-4)
        assert 0.0 <= float(row["success_pct"]) <= 100.0
    md = (out / "table.md").read_text()
    for lv, limit in ((0.0, 25), (50.0, 75)):
        (line,) = [x for x in md.splitlines() if x.startswith(f"| {lv:g} | +- {limit} % |")]
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        for col, method in ((2, "CASNET"), (3, "HCP-I"), (4, "Random"), (5, "Zero action")):
            m = float(cells[col].split(" [")[0])
            assert m == pytest.approx(_level_mean(rows, method, lv, "success_pct"), abs=0.051)
        dists = [float(x) for x in cells[8].split(" / ")]  # after the last-step column
        for d, method in zip(dists, ("CASNET", "HCP-I", "Zero action"), strict=True):
            assert d == pytest.approx(_level_mean(rows, method, lv, "final_distance_m"),
                                      abs=6e-4)
    assert "nominal +- 25, 75 %" in md and "CASNET better than HCP-I" in md
    assert len(meta["summary"]["gaps"]) == 2

@pytest.mark.slow  # a long study integration test: the slow tier (pyproject addopts)
def test_killed_study_stops_its_workers_and_resumes(tmp_path):
    """SIGTERM to a running `casnet-warp experiment` (as `kill PID` sends it) ends the command
    and its worker processes; rerunning the command resumes the interrupted training jobs from
    their checkpoints."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "r"
    args = [sys.executable, "-m", "casnet_warp.cli", "experiment", "reachers", "--smoke",
            "--seeds", "1", "--jobs", "2", "--budget-scale", "4", "--out", str(out), "--quiet"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    manifests = [out / "runs" / k / "checkpoint" / "checkpoint.json"
                 for k in ("casnet-s1", "hcp_i-s1", "expert-s1")]
    t0 = time.time()
    while not any(m.is_file() for m in manifests) and time.time() - t0 < 120:
        assert proc.poll() is None, "the study ended before any checkpoint"
        time.sleep(0.2)
    ps = subprocess.run(["ps", "-o", "pid=,args=", "--ppid", str(proc.pid)],
                        capture_output=True, text=True).stdout.splitlines()
    # The job workers and the queue manager; the resource tracker leaves by itself.
    workers = [line.split()[0] for line in ps if "multiprocessing.spawn" in line]
    assert workers, f"the study runs its jobs in worker processes: {ps}"
    os.kill(proc.pid, signal.SIGTERM)
    assert proc.wait(timeout=30) == 130

    def alive() -> list[str]:
        return [w for w in workers if subprocess.run(["ps", "-p", w, "-o", "stat="],
                                                     capture_output=True, text=True
                                                     ).stdout.strip() not in ("", "Z")]

    t1 = time.time()
    while alive() and time.time() - t1 < 10:
        time.sleep(0.2)
    assert not alive(), f"worker processes {alive()} survived the SIGTERM"
    assert "interrupted: stopping" in (out / "log.txt").read_text()
    killed = [m.parent.parent.name for m in manifests if m.is_file()]
    experiments.run("reachers", out=out, seeds=(1,), smoke=True, jobs=1, budget_scale=4)
    for key in killed:
        doc = json.loads((out / "jobs" / f"{key}.json").read_text())
        assert doc["resumed_from"] is not None and 0 < doc["resumed_from"] < doc["steps"]
        assert doc["steps"] >= doc["params"]["config"]["total_steps"]


@pytest.mark.slow  # a long study integration test: the slow tier (pyproject addopts)
def test_ray_executor_gives_the_pools_results(reachers, tmp_path):
    """The same smoke study with every job a Ray task on a local Ray (started by the run,
    stopped after it) writes byte for byte the results.csv of the process pool; a rerun skips
    every job without starting Ray."""
    import ray

    out = tmp_path / "reachers"
    experiments.run("reachers", out=out, seeds=(1,), smoke=True, jobs=2, executor="ray")
    assert (out / "results.csv").read_bytes() == (reachers / "results.csv").read_bytes()
    assert not ray.is_initialized()
    log = (out / "log.txt").read_text()
    assert "executor: Ray tasks on a local Ray (2 CPUs)" in log and "FAILED" not in log
    assert _meta(out)["executor"] == "ray"
    experiments.run("reachers", out=out, seeds=(1,), smoke=True, jobs=2, executor="ray")
    assert "8/8 jobs already finished" in (out / "log.txt").read_text()
    assert _meta(out)["invocations"][-1]["ran"] == []
    with pytest.raises(ValueError, match="unknown executor 'slurm'"):
        experiments.run("reachers", out=out, smoke=True, executor="slurm")
    with pytest.raises(ValueError, match="address is for the ray executor"):
        experiments.run("reachers", out=out, smoke=True, address="auto")


def test_ray_job_failure_is_reported_with_its_traceback(tmp_path):
    """A job that raises in its Ray task is logged with the task's traceback; the job beside it
    finishes, the job depending on it does not start, and the run ends with an error naming
    both."""
    from experiments.core import Context, Job, run_jobs, write_json
    from experiments.executors import job_cpus

    src = write_json(tmp_path / "done.json", {"status": "done", "key": "x", "evals": {}})
    ctx = Context(name="t", out=tmp_path / "study", seeds=(1,), jobs=2, executor="ray")
    jobs = [Job("good", "link", {"source": str(src)}),
            Job("bad", "link", {"source": str(tmp_path / "missing.json")}),
            Job("after", "link", {"source": str(src)}, deps=("bad",))]
    with pytest.raises(RuntimeError, match=r"bad: FileNotFoundError.*after: a job it depends"):
        run_jobs(ctx, jobs)
    log = (ctx.out / "log.txt").read_text()
    assert "FAILED bad" in log and "Traceback (most recent call last)" in log
    assert 'in _link' in log and "missing.json" in log and "\x1b[" not in log
    assert json.loads((ctx.out / "jobs" / "good.json").read_text())["linked_from"] == str(src)
    assert not (ctx.out / "jobs" / "bad.json").exists()
    assert not (ctx.out / "jobs" / "after.json").exists()
    # Per-job resources: a Ray task reserves the job's torch threads as CPUs.
    assert job_cpus({"params": {"config": {"threads": 3}}}) == 3
    assert job_cpus({"params": {"source": "x"}}) == 1


def test_study_device_goes_into_training_configs_only_off_the_cpu(tmp_path):
    """``--device``: a CPU study's job parameters stay as before (finished records match); a
    study on another device trains its networks there (``TrainConfig.device``) and so makes
    jobs with other parameters; a device this machine lacks stops the study before any job
    runs or any file is written."""
    import dataclasses

    from experiments.core import Context
    from experiments.studies import setup

    ctx = Context(name="t", out=tmp_path / "s", seeds=(1,), smoke=True)
    for family in ("reacher", "crawler", "manipulator"):
        su = setup(family, ctx)
        cfg = su.config("casnet", 1, su.train, su.steps)
        assert "device" not in cfg
        on_gpu = setup(family, dataclasses.replace(ctx, device="cuda")).config(
            "casnet", 1, su.train, su.steps)
        assert on_gpu == {**cfg, "device": "cuda"}
        assert TrainConfig.from_dict({**on_gpu, "out": str(tmp_path)}).device == "cuda"
    with pytest.raises(ValueError, match="cuda:99"):
        experiments.run("reachers", out=tmp_path / "gpu", seeds=(1,), smoke=True,
                        device="cuda:99")
    assert not (tmp_path / "gpu").exists()


def test_full_studies_train_by_the_authors_protocol(tmp_path):
    """At ``--budget-scale 1`` the crawler and manipulator studies' jobs are the authors'
    trainers in their units: steps of every training robot, SAC one update of batch 256 per
    such step (200,000), DDPG+HER 40 updates of batch 64 and one soft update per episode of
    every arm (250 x 50 cycles: 500,000), one world per robot; every Expert as many steps of
    its own robot and updates of its own batch (the authors' Expert trainers)."""
    from experiments.core import Context
    from experiments.studies import _updates, setup

    ctx = Context(name="t", out=tmp_path / "s", seeds=(1,))
    cr = setup("crawler", ctx)
    assert (len(cr.train), len(cr.test), cr.worlds) == (19, 37, 1)
    assert cr.steps == 200_000 * 19 == 3_800_000
    # one per step of all 19 from the 135th, whose random actions fill the replay to 2,565
    assert _updates(cr, "casnet", cr.train, cr.steps) == 200_000 - 135 + 1 == 199_866
    # an Expert's clock starts after its 10,000 random steps
    assert _updates(cr, "expert", cr.test, 200_000 * 37) == 190_001
    hp = TrainConfig.from_dict({**cr.config("casnet", 1, cr.train, cr.steps),
                                "out": str(tmp_path)}).resolved().hparams
    assert (hp["lr"], hp["batch_size"], hp["tau"], hp["gamma"], hp["alpha"], hp["learn_alpha"],
            hp["learning_starts"], hp["buffer_size"], hp["updates_per_step"],
            hp["update_unit"], hp["updates_per_env_step"]) == (
        3e-4, 256, 0.05, 0.99, 0.2, False, 2560, 1_500_000, 1.0, "all_robots", None)
    ex = cr.config("expert", 1, cr.test, 200_000 * 37)
    assert ex["hparams"]["batch_size"] == 256 * 37 and ex["hparams"]["tau"] == 0.005
    assert ex["hparams"]["buffer_size"] == 100_000 * 37
    assert ex["hparams"]["learning_starts"] == 10_000 * 37
    mp = setup("manipulator", ctx)
    assert (len(mp.train), len(mp.test), mp.worlds) == (240, 30, 1)
    assert mp.steps == 625_000 * 240 == 250 * 50 * 50 * 240
    assert _updates(mp, "casnet", mp.train, mp.steps) == 250 * 50 * 40 == 500_000
    assert _updates(mp, "expert", mp.test, 625_000 * 30) == 500_000
    hp = TrainConfig.from_dict({**mp.config("casnet", 1, mp.train, mp.steps),
                                "out": str(tmp_path)}).resolved().hparams
    assert (hp["lr_actor"], hp["lr_critic"], hp["batch_size"], hp["gamma"], hp["polyak"],
            hp["replay_k"], hp["noise_eps"], hp["random_eps"], hp["action_l2"],
            hp["episode_steps"], hp["updates_per_episode"], hp["update_unit"],
            hp["target_update_every"], hp["updates_per_world_episode"]) == (
        1e-4, 1e-4, 64, 0.98, 0.95, 4, 0.2, 0.3, 1.0, 50, 40.0, "all_robots", 40, None)
    assert mp.config("expert", 1, mp.test, 1)["hparams"]["batch_size"] == 64 * 30
    # the tables say so
    from experiments.studies import _steps_text

    assert "200,000 steps of every training robot" in _steps_text(cr)
    assert "500,000 gradient updates" in _steps_text(mp)
    assert "199,866 gradient updates" in _steps_text(cr)
