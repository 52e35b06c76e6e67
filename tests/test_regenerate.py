"""Tables from a study's job records without training (``--report-only``), the zero-action
baseline added to a finished study, per-job provenance and the claim columns of table.md."""

import csv
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

import experiments
from experiments.core import git_commit
from experiments.regenerate import BaselineMismatch, add_baseline, regenerate


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    return experiments.run("reachers", out=tmp_path_factory.mktemp("s") / "reachers",
                           seeds=(1, 2), smoke=True, jobs=1)


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("runs"))
    return dst


def test_every_job_records_its_commit_and_versions(study):
    meta = json.loads((study / "meta.json").read_text())
    for key, j in meta["jobs"].items():
        doc = json.loads((study / "jobs" / f"{key}.json").read_text())
        assert doc["commit"] == j["commit"] == git_commit(), key
        assert doc["versions"] == j["versions"] and "torch" in doc["versions"]
        assert j["params"] == doc["params"]
    md = (study / "table.md").read_text()
    line = next(ln for ln in md.splitlines() if ln.startswith("Provenance: "))
    assert "span" not in line and "per study only" not in line
    assert git_commit()[:7] in line


def test_claim_cells_and_baseline_columns(study):
    md = (study / "table.md").read_text()
    assert "Welch t, unpaired over seeds, 95 % interval (2 seeds)" in md
    assert "| Zero action |" in md.splitlines()[md.splitlines().index(
        next(ln for ln in md.splitlines() if ln.startswith("| Robot | Expert")))]
    rows = [ln for ln in md.splitlines() if ln.startswith("| Reacher-v11 |")]
    # a smoke run's Experts (a few iterations) may end below zero action: failed, left out,
    # and the row's ranking is then incomplete
    if "| incomplete |" in rows[0]:
        assert "**Failed Experts**" in md and "Reacher-v11 seed" in md
    else:
        assert re.search(r"\| (yes|no|unresolved) \(paper CASNET > HCP-I > Expert; "
                         r"CASNET−HCP-I ", rows[0])
    assert re.search(r"CASNET > HCP-I in \d of 2 robots \(\d resolved; \d resolved the other "
                     r"way\)", md)
    assert "CASNET > Zero action in" in md


def test_report_only_reproduces_the_tables(study, tmp_path):
    out = _copy(study, tmp_path / "reachers")
    before = {f: (out / f).read_text() for f in ("table.md", "results.csv")}
    meta0 = json.loads((out / "meta.json").read_text())
    (out / "table.md").unlink()
    (out / "results.csv").unlink()
    from casnet_warp.cli import main

    assert main(["experiment", "reachers", "--report-only", "--out", str(out), "--quiet"]) == 0
    assert (out / "results.csv").read_text() == before["results.csv"]
    regen = "Tables regenerated from `jobs/` without training by `casnet-warp experiment " \
            f"reachers --report-only --out {out}`."
    md = (out / "table.md").read_text()
    assert regen in md
    assert md.replace(" " + regen, "") == before["table.md"]
    meta = json.loads((out / "meta.json").read_text())
    assert meta["git_commit"] == meta0["git_commit"] and meta["command"] == meta0["command"]
    assert meta["invocations"][-1]["report_only"] is True
    assert meta["invocations"][-1]["command"] == (f"casnet-warp experiment reachers "
                                                 f"--report-only --out {out}")
    assert meta["invocations"][-1]["ran"] == []


def test_report_only_names_missing_jobs(study, tmp_path):
    out = _copy(study, tmp_path / "reachers")
    (out / "jobs" / "zero.json").unlink()
    with pytest.raises(RuntimeError, match="no finished record of the jobs zero"):
        regenerate("reachers", out)
    with pytest.raises(FileNotFoundError):
        regenerate("reachers", tmp_path / "nothing")


def test_add_baseline_gives_the_study_commands_zero_job(study, tmp_path):
    out = _copy(study, tmp_path / "reachers")
    ref = json.loads((out / "jobs" / "zero.json").read_text())
    (out / "jobs" / "zero.json").unlink()
    path = add_baseline(out)
    doc = json.loads(path.read_text())
    assert doc["params"] == ref["params"] and doc["kind"] == "random"
    assert doc["reproduces_random"]["max_abs_diff"] == 0.0
    for tag, ev in ref["evals"].items():
        for a, b in zip(ev["robots"], doc["evals"][tag]["robots"], strict=True):
            np.testing.assert_array_equal(a["returns"], b["returns"])
    # another task (shorter episodes) does not reproduce the recorded random returns
    (out / "jobs" / "zero.json").unlink()
    with pytest.raises(BaselineMismatch):
        add_baseline(out, task={"max_steps": 7})
    assert not (out / "jobs" / "zero.json").exists()


def test_jobs_from_an_older_commit_are_named_in_the_header(study, tmp_path):
    out = _copy(study, tmp_path / "reachers")
    for p in (out / "jobs").glob("*-s1.json"):
        doc = json.loads(p.read_text())
        doc.pop("commit")
        p.write_text(json.dumps(doc))
    regenerate("reachers", out)
    line = next(ln for ln in (out / "table.md").read_text().splitlines()
                if ln.startswith("Provenance: "))
    assert line.startswith("Provenance: the jobs span commits: 3 jobs without a commit")
    assert "commit recorded per study only" in line
    with open(out / "results.csv", newline="") as f:
        assert {r["method"] for r in csv.DictReader(f)} >= {"Zero action", "Random"}


def test_git_commit_is_dirty_for_code_changes_not_for_results(tmp_path):
    import subprocess

    def git(*a):
        subprocess.run(["git", "-C", str(tmp_path), *a], check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "table.md").write_text("a\n")
    (tmp_path / "code.py").write_text("x = 1\n")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "init")
    clean = git_commit(tmp_path)
    assert clean is not None and not clean.endswith("+dirty")
    (tmp_path / "results" / "table.md").write_text("b\n")
    assert git_commit(tmp_path) == clean
    (tmp_path / "code.py").write_text("x = 2\n")
    assert git_commit(tmp_path) == clean + "+dirty"


def test_a_job_records_the_commit_it_started_at(tmp_path, monkeypatch):
    """A commit made while a job runs is not the job's: its record names the commit at start."""
    import experiments.jobs as J

    head = ["aaaaaaa"]

    def commit_meanwhile(job, out, note):
        head[0] = "bbbbbbb"  # a commit lands while the job runs
        return {"evals": {}}

    monkeypatch.setattr(J, "git_commit", lambda *a, **k: head[0])
    monkeypatch.setitem(J.KINDS, "noop", commit_meanwhile)
    monkeypatch.setattr(J, "worker_init", lambda *a, **k: None)
    doc = J.execute({"key": "k", "kind": "noop", "params": {}, "deps": []}, str(tmp_path), None)
    assert doc["commit"] == "aaaaaaa"
    assert json.loads((tmp_path / "jobs" / "k.json").read_text())["commit"] == "aaaaaaa"
