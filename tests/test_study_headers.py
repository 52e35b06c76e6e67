"""What a study table's header says about its job records: the success rule the records were
evaluated under, the update clock they ran with and the fraction of the paper's protocol,
read from the records, not from today's settings."""

from __future__ import annotations

from pathlib import Path

from experiments import studies
from experiments.core import Context


def _record(final: bool, hparams: dict | None = None, steps: int = 625_000) -> dict:
    robot = {"robot": "Manipulator-v5-80", "returns": [1.0, 2.0], "successes": [1.0, 0.0],
             "final_distances": [0.02, 0.3]}
    if final:
        robot["final_successes"] = [0.0, 0.0]
    config = {"total_steps": steps, "worlds_per_robot": 1}
    if hparams is not None:
        config["hparams"] = hparams
    return {"params": {"config": config, "eval": [{"episodes": 2}]},
            "evals": {"test": {"robots": [robot]}}}


def test_the_success_rule_is_read_from_the_records():
    # records with final_successes beside successes were evaluated under the any-step rule
    assert studies.success_rule({"casnet-s1": _record(True)}) == "any"
    # records without it predate that rule: their successes are last-step outcomes
    assert studies.success_rule({"casnet-s1": _record(False)}) == "last"
    assert studies.success_rule({"casnet-s1": _record(True),
                                 "hcp_i-s1": _record(False)}) == "mixed"
    assert "last step only" in studies.RULE_TEXT["last"]
    assert "not comparable" in studies.RULE_TEXT["mixed"]


def test_the_header_counts_updates_by_the_clock_the_jobs_ran_with(tmp_path: Path):
    ctx = Context("manipulators", tmp_path, (1,))
    su = studies.setup("manipulator", ctx)
    # today's protocol counts updates per episode of all training robots
    today = studies._steps_text(su)
    assert "gradient updates" in today and "the authors' protocol" in today
    # a record from before it ran 2.5 updates per world episode: no protocol update count
    old = studies._recorded_setup(su, {"casnet-s1": _record(False, {
        "updates_per_world_episode": 2.5, "batch_size": 128})})
    assert old.hparams["updates_per_world_episode"] == 2.5
    text = studies._steps_text(old)
    assert text == "625,000 env steps per CASNET/HCP-I run (1 world per robot)"
    # the fraction of the paper's protocol: 625k of 625k steps x 240 training arms
    assert "0.417 % of the paper's protocol" in studies._scale_text(old)
    assert "(625,000 of 150,000,000" in studies._scale_text(old)
