"""The five studies of the paper's experiments section, each a list of jobs and a report step.

- ``reachers``: PPO; CASNET and HCP-I trained on the 5 training reachers, Expert = one MLP per
  test reacher trained on that robot alone; zero-shot on the 10 test reachers (Table
  "Performance comparison: Reacher domain").
- ``crawlers``: SAC; 19 training crawlers, 37 test crawlers, rows grouped by DOV group
  (Hexapod-v1x ... Quadruped-v5x) as the paper's crawler table.
- ``manipulators``: DDPG+HER; 240 training arms, success ratio per DOF group (5x, 6x, 7x) on
  the 30 held-out arms.
- ``new-dof``: CASNET on the three 6-DOF reachers zero-shot, then retrained on Reacher-v60
  alone with 1.5 % of the original training steps; change on the 15 earlier reachers
  (retraining loss), all as percent of expert performance (0 % = random policy).
- ``dov-sweep``: reacher DOV limits widened 0-100 % in 25 % steps, 30 new robots per step,
  100 episodes per DOF; CASNET vs HCP-I as percent of expert performance.
- ``dov-sweep-manipulators``: the same on the manipulator family, from its +- 25 % training
  limits (the paper's "gradually increased from 25 %") to +- 125 %; success per cent and final
  distance.

Budgets and the throughput they were sized with: :mod:`experiments.budgets`. The new-DOF and
DOV-sweep studies reuse the reachers study's (the manipulator sweep: the manipulators study's)
finished runs when it sits beside them (``<out>/../reachers``) with the same configuration
(``link`` jobs), else train their own.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis.claims import (
    PAIRED,
    UNPAIRED,
    Diff,
    interval_verdict,
    mean_interval,
    ranking_claim,
    seed_values,
    welch_t,
    win_count,
)
from analysis.tables import Stat, mean_std
from analysis.transfer import retraining_loss, sweep_summary
from casnet_warp.config import (
    AUTHORS_PROTOCOL,
    METHOD_NAMES,
    RANDOM_METHOD,
    TUNED_HPARAMS,
    ZERO_METHOD,
)
from casnet_warp.rundir import CHECKPOINT_DIR
from experiments import budgets, paper
from experiments.core import Context, Job, command_line, fmt_s, read_job, simulate_schedule
from experiments.report import (
    bar_png,
    eval_rows,
    fmt_stat,
    row_stats,
    write_csv,
)
from experiments.timing import PARTS
from robots import registry

# The checkpoint manifest's name (casnet_warp.algos) and the task defaults (casnet_warp.envs)
# are imported where used: both load torch, which listing or describing a study does not need.

__all__ = ["STUDIES", "Study"]

# Method names are casnet_warp.config's (METHOD_NAMES); short names for the tables' code.
ZERO = ZERO_METHOD
RANDOM = RANDOM_METHOD
METHOD = METHOD_NAMES
EVAL_SEED = 12345
#: DOV-sweep levels (percent widening of the training limits) and robots per level.
SWEEP_LEVELS = (0.0, 25.0, 50.0, 75.0, 100.0)
SWEEP_ROBOTS = 30
SWEEP_EPISODES_PER_DOF = 100
SWEEP_SEED = 2024
#: Retraining budget of the new-DOF study, percent of the base run's steps (the paper's 1.5 %).
RETRAIN_PCT = paper.RETRAINING_DATA_PCT
RETRAIN_ROBOT = "Reacher-v60"


@dataclass
class Setup:
    """Sizes of one family's runs in a study (full or smoke)."""

    family: str
    train: list[str]
    test: list[str]
    ood: list[str]
    steps: int
    worlds: int
    episodes: int
    task: dict
    hparams: dict
    checkpoint_every: int
    #: Off-policy Experts (SAC, DDPG+HER): replay samples per robot in each gradient step.
    #: All experts of a seed train in one run on one replay batch, each on its own robot's
    #: share (the authors' Expert batch: 256 crawler, 64 arm); None: no change (PPO's
    #: minibatches already hold the same samples per robot as a run on that robot alone).
    #: With the update clock counting steps of all the job's robots (``update_unit =
    #: "all_robots"``) every Expert makes the authors' one SAC update per step of its robot,
    #: or 40 DDPG+HER updates per episode of it.
    expert_batch_per_robot: int | None = None
    #: Hyperparameters of the Expert jobs beyond ``hparams`` (the authors' Expert trainers,
    #: ``casnet_warp.config.AUTHORS_PROTOCOL``), and settings per Expert, times its robots.
    expert_hparams: dict = dataclasses.field(default_factory=dict)
    expert_per_robot: dict = dataclasses.field(default_factory=dict)
    #: Experts trained to convergence (their own budget, not the shared policy's per-robot
    #: share): ``{"max_factor": F, "window": 0.1, "tol": 0.01, "growth": 1.5}``: start at the
    #: shared policy's per-robot share, then keep training (x ``growth`` each round, resumed
    #: from the checkpoint) until the training return improved by less than ``tol`` (relative)
    #: over the last ``window`` of training (:func:`experiments.jobs.return_converged`), at
    #: most ``max_factor`` times the share. None: the share, fixed.
    expert_convergence: dict | None = None
    #: the study's ``--device`` (``Context.device``); written into a job's config only when
    #: it is not the CPU, so CPU job records keep their parameters
    device: str = "cpu"

    def config(self, policy: str, seed: int, robots: list[str], steps: int) -> dict:
        hp = dict(self.hparams)
        if policy == "expert":
            hp.update(self.expert_hparams)
            hp.update({k: int(v) * len(robots) for k, v in self.expert_per_robot.items()})
            if self.expert_batch_per_robot:
                hp["batch_size"] = int(self.expert_batch_per_robot) * len(robots)
        cfg = {
            "family": self.family, "policy": policy, "seed": int(seed), "robots": list(robots),
            "total_steps": int(steps), "worlds_per_robot": self.worlds, "task": dict(self.task),
            "hparams": hp, "checkpoint_every": self.checkpoint_every,
            "log_formats": ["csv"], "eval_splits": [], "save_representations": False,
            # the pool runs jobs side by side, one core each (experiments.jobs.worker_init)
            "threads": 1,
            "eval_seed": EVAL_SEED,
        }
        if self.family == "crawler":
            # Pinned: the crawler budget was sized on MuJoCo C (the crawlers' default today;
            # the differentiable legged Warp backend is another, slower-to-compile engine).
            cfg["backend"] = "mujoco"
        if self.device != "cpu":
            cfg["device"] = self.device
        return cfg


def setup(family: str, ctx: Context) -> Setup:
    full = budgets.SMOKE[family] if ctx.smoke else budgets.BUDGETS[family]
    names = {s: registry.names(family, s) for s in ("train", "test", "ood")}
    task: dict = {}
    hp: dict = {}
    exp_hp: dict = {}
    exp_per: dict = {}
    if family == "reacher":
        hp = dict(TUNED_HPARAMS["reacher"])
        ckpt = 20
    else:
        # the authors' protocol (casnet_warp.config.AUTHORS_PROTOCOL; docs/experiments.md,
        # "The authors' protocol"); the algorithms' defaults are their settings
        proto = AUTHORS_PROTOCOL[family]
        hp, exp_hp, exp_per = (dict(proto["hparams"]), dict(proto["expert"]),
                               dict(proto["expert_per_robot"]))
        ckpt = 50 if family == "crawler" else 10
    if ctx.smoke:
        ckpt = 1
        if family == "reacher":
            names = {"train": ["Reacher-v10", "Reacher-v20"],
                     "test": ["Reacher-v11", "Reacher-v21"], "ood": ["Reacher-v60"]}
            task, hp = {"max_steps": 30}, {**hp, "n_steps": 30}
        elif family == "crawler":
            names = {"train": ["Quadruped-v10", "Hexapod-v16"],
                     "test": ["Quadruped-v12", "Hexapod-v12"], "ood": []}
            task = {"max_steps": 20}
            # the protocol's clock (one update per step of all training robots), small sizes
            hp = {**hp, "learning_starts": 8, "batch_size": 8, "steps_per_iteration": 5,
                  "buffer_size": 10_000}
            exp_per = {"buffer_size": 5_000, "learning_starts": 4}
        else:
            names = {"train": ["Manipulator-v5-00", "Manipulator-v7-00"],
                     "test": ["Manipulator-v5-80", "Manipulator-v7-80"], "ood": []}
            task = {"max_steps": 10}
            # the protocol's clock (40 updates, one soft target update per cycle), smaller
            hp = {**hp, "episode_steps": 10, "updates_per_episode": 4.0,
                  "target_update_every": 4, "batch_size": 16, "buffer_episodes": 1000}
    if "steps_per_robot" in full:
        full_steps = full["steps_per_robot"] * len(names["train"])
    else:
        full_steps = full["steps"]
    steps = max(1, int(round(full_steps * ctx.budget_scale)))
    return Setup(family, names["train"], names["test"], names["ood"], steps, full["worlds"],
                 full["episodes"], task, hp, ckpt, full.get("expert_batch_per_robot"),
                 exp_hp, exp_per, full.get("expert_convergence"), ctx.device)


def _ev(tag: str, robots: list, episodes: int) -> dict:
    return {"tag": tag, "robots": list(robots), "episodes": int(episodes), "seed": EVAL_SEED}


def _convergence(su: Setup, steps: int) -> dict | None:
    """The Expert job's convergence parameters (``Setup.expert_convergence``) in env steps
    per robot, from ``steps`` per robot."""
    c = su.expert_convergence
    if not c:
        return None
    return {"min_steps": int(steps), "max_steps": int(round(steps * float(c["max_factor"]))),
            "window": float(c.get("window", 0.1)), "tol": float(c.get("tol", 0.01)),
            "growth": float(c.get("growth", 1.5))}


def _train_job(ctx: Context, su: Setup, policy: str, seed: int, robots: list[str], steps: int,
               evals: list[dict], key: str | None = None, reuse: str | None = None,
               convergence: dict | None = None) -> Job:
    key = key or f"{policy}-s{seed}"
    cfg = su.config(policy, seed, robots, steps)
    params = {"config": cfg, "eval": evals}
    if policy == "expert" and ctx.smoke:
        # a smoke run's Experts train a few iterations and end below zero action: retrying
        # them would only multiply the smoke run's time (tests/test_expert_retry.py checks it)
        params["expert_retries"] = 0
    label = f"{METHOD[policy]} seed {seed}, {len(robots)} {su.family}s, {steps:,} steps"
    if convergence:
        params["convergence"] = dict(convergence)
        steps = int(convergence["max_steps"]) * len(robots)  # the cost estimate: worst case
        label += f" until converged (at most {steps:,})"
    n_up = _updates(su, policy, robots, steps) or 0
    job = Job(key, "train_eval", params,
              cost_s=budgets.estimate_s(su.family, policy, steps, n_up)
              + _eval_cost(su, policy, evals),
              label=label)
    if reuse:
        src = ctx.out.parent / reuse
        doc = read_job(src, key)
        # Only while the run itself is there: a copy of the results without the (untracked)
        # run directories holds the job records but no policy to evaluate or retrain.
        if doc is not None and doc.get("params") == job.params and _has_checkpoint(doc):
            return Job(key, "link", {"source": str(src / "jobs" / f"{key}.json")}, cost_s=1.0,
                       label=f"{job.label} (from {reuse})")
    return job


def _has_checkpoint(doc: Mapping) -> bool:
    """Whether a finished job's run directory still holds its final checkpoint."""
    from casnet_warp.algos.checkpoint import MANIFEST

    run_dir = doc.get("run_dir")
    return bool(run_dir) and (Path(run_dir) / CHECKPOINT_DIR / MANIFEST).is_file()


def _eval_cost(su: Setup, policy: str, evals: list[dict]) -> float:
    """Estimated seconds of evaluating ``evals`` (widened-robot entries: 5 DOFs x their
    episodes per DOF)."""
    from casnet_warp.envs.tasks import make_task

    T = make_task(su.family, **su.task).max_steps
    steps = 0
    for e in evals:
        if e.get("per_dof_episodes"):
            steps += 5 * int(e["per_dof_episodes"]) * T
        else:
            steps += len(e["robots"]) * int(e["episodes"]) * T
    return budgets.eval_estimate_s(su.family, policy, steps)


def _profile_jobs(ctx: Context, su: Setup, policies: list[tuple[str, list[str], int]]) -> list:
    """One ``profile`` job per method (seed 1): where a training iteration's time goes."""
    out = []
    for policy, robots, steps in policies:
        cfg = su.config(policy, ctx.seeds[0], robots, steps)
        out.append(Job(f"profile-{policy}", "profile",
                       {"config": cfg, "iterations": 1 if ctx.smoke else 3}, cost_s=30.0,
                       label=f"time breakdown of {METHOD[policy]}"))
    return out


def _breakdowns(results: Mapping[str, dict]) -> dict:
    return {k.removeprefix("profile-"): r["breakdown"] for k, r in results.items()
            if k.startswith("profile-") and "breakdown" in r}


def _breakdown_md(bd: Mapping[str, dict]) -> list[str]:
    if not bd:
        return []

    lines = ["", "**Where the training time goes** (a few iterations of each method, "
             "`experiments/timing.py`; share of wall time):", "",
             "| method | env steps/s | " + " | ".join(PARTS) + " |",
             "|---|---:|" + "---:|" * len(PARTS)]
    for pol, b in bd.items():
        lines.append(f"| {METHOD.get(pol, pol)} | {b['steps_per_s']:,.0f} | "
                     + " | ".join(f"{100 * b['fractions'][p]:.0f} %" for p in PARTS) + " |")
    return lines


def _header(ctx: Context, title: str, su: Setup, extra: list[str] | None = None,
            results: Mapping[str, dict] | None = None, budget: str | None = None) -> list[str]:
    """Title, command, budget (from the job records where given: what ran, not what the
    current code would run; ``budget`` replaces the line for a study without Experts) and
    provenance lines of a study's table.md."""
    if results is not None:
        su = _recorded_setup(su, results)
    regen = ""
    if ctx.report_only:
        regen = (f" Tables regenerated from `jobs/` without training by `casnet-warp experiment "
                 f"{ctx.name} --report-only --out {ctx.out}`.")
    lines = [f"# {title}", "",
             f"Written by `{command_line(ctx.argv or None)}` (seeds "
             f"{', '.join(map(str, ctx.seeds))}{', smoke run' if ctx.smoke else ''}); "
             "`meta.json` has the package versions, commit and wall time of every job, "
             f"`log.txt` the progress, `results.csv` every (method, seed, robot).{regen}", "",
             budget or f"Budget: {_steps_text(su)}, {_expert_budget(su)}; {su.episodes} "
             f"evaluation episodes per robot (seed {EVAL_SEED}, the same goals for every "
             "method)."]
    lines += ["", _scale_text(su)]
    if results is not None:
        lines += ["", _provenance(ctx, results)]
    return lines + (extra or [])


def _scale_text(su: Setup) -> str:
    """What fraction of the paper's protocol the shared policies' runs got: their env steps
    (summed over the training robots) against the paper's on the family's full training set
    (``budgets.BUDGETS``, the budget at ``--budget-scale 1``)."""
    full = budgets.BUDGETS[su.family]
    n_train = len(registry.names(su.family, "train"))
    paper_steps = (full["steps_per_robot"] * n_train if "steps_per_robot" in full
                   else full["steps"])
    frac = su.steps / paper_steps
    pct = f"{100 * frac:.3g} %"
    return (f"Scale: the CASNET/HCP-I runs got {pct} of the paper's protocol in env steps "
            f"({su.steps:,} of {paper_steps:,}, the budget of `--budget-scale 1` on the "
            f"{n_train} training {su.family}s).")


def _recorded_setup(su: Setup, results: Mapping[str, dict]) -> Setup:
    """``su`` with the steps, worlds, episodes and Expert budget the job records ran with."""
    def cfg(key: str) -> dict:
        return ((results.get(key) or {}).get("params") or {}).get("config") or {}

    exp = [results[k] for k in results if k.startswith("expert-")]
    conv = su.expert_convergence
    if exp:
        # trained to convergence: the job had convergence parameters and its result says
        # whether it converged (a link job keeps the result, not the parameters)
        conv = su.expert_convergence if any(
            "converged" in r or (r.get("params") or {}).get("convergence") for r in exp) else None
    seed_keys = sorted(k for k in results if k.startswith("casnet-s"))
    c = cfg(seed_keys[0]) if seed_keys else {}
    if not c:  # a link job: the steps are the study's own (the link requires the same config)
        return dataclasses.replace(su, expert_convergence=conv)
    ev = (results[seed_keys[0]].get("params") or {}).get("eval") or []
    return dataclasses.replace(
        su, steps=int(c.get("total_steps", su.steps)),
        worlds=int(c.get("worlds_per_robot", su.worlds)),
        episodes=int(ev[0]["episodes"]) if ev and "episodes" in ev[0] else su.episodes,
        # the update clock the jobs ran with (records from before the authors' protocol
        # carry their own ratios: the header must not count updates by today's settings)
        hparams=dict(c["hparams"]) if isinstance(c.get("hparams"), dict) else su.hparams,
        expert_convergence=conv)


def success_rule(results: Mapping[str, dict]) -> str:
    """Which success rule a goal study's job records were evaluated under: ``"any"`` (the
    authors' rule: the goal reached after any step; such records carry ``final_successes``,
    the last-step outcome, beside ``successes``), ``"last"`` (records evaluated before the
    any-step rule: their ``successes`` are last-step outcomes and there is no any-step
    figure) or ``"mixed"``."""
    kinds = set()
    for r in results.values():
        for ev in (r.get("evals") or {}).values():
            for rr in ev.get("robots", []):
                if "successes" in rr:
                    kinds.add("any" if "final_successes" in rr else "last")
    return kinds.pop() if len(kinds) == 1 else ("mixed" if kinds else "any")


#: The success rule's words in a table header, by :func:`success_rule`.
RULE_TEXT = {
    "any": "the goal reached after any step of the episode: the authors' rule, as the paper's "
           "values",
    "last": "the goal reached at the episode's last step: these runs were evaluated before the "
            "authors' any-step rule was adopted, so they count the last step only and are not "
            "the paper's metric (a rerun gives both)",
    "mixed": "MIXED RULES: some runs counted any step (the authors' rule), others only the "
             "last step (evaluated before the any-step rule); the rows are not comparable",
}


def _short(commit: str | None) -> str:
    return "unknown" if not commit else commit[:7] + ("+dirty" if commit.endswith("+dirty")
                                                      else "")


def _provenance(ctx: Context, results: Mapping[str, dict]) -> str:
    """Which commits the jobs ran at (each job's record; jobs that predate per-job records
    have only the study's commit in meta.json), and whether their package versions differ."""
    by: dict[str, list[str]] = {}
    for k, r in results.items():
        by.setdefault(r.get("commit") or "", []).append(k)
    meta_commit = None
    mp = ctx.out / "meta.json"
    if mp.is_file():
        try:
            meta_commit = json.loads(mp.read_text()).get("git_commit")
        except (json.JSONDecodeError, AttributeError):
            meta_commit = None
    old = by.pop("", [])
    parts = []
    if old:
        parts.append(f"{'all' if not by else len(old)} jobs without a commit of their own "
                     f"(commit recorded per study only: meta.json's {_short(meta_commit)}, the "
                     "commit of the last invocation that ran the study command"
                     + (", not necessarily of every job" if not by else "") + ")")
    for c, keys in sorted(by.items(), key=lambda kv: -len(kv[1])):
        parts.append(f"{', '.join(sorted(keys)) if len(keys) <= 3 else f'{len(keys)} jobs'} "
                     f"at {_short(c)}")
    n_commits = len(by) + (1 if old else 0)
    vers = {json.dumps(r.get("versions"), sort_keys=True) for r in results.values()
            if r.get("versions")}
    head = ("Provenance: the jobs span commits: " if n_commits > 1
            else "Provenance: ")
    tail = "; package versions differ between jobs (jobs/*.json)" if len(vers) > 1 else ""
    return head + "; ".join(parts) + tail + "."


def _updates(su: Setup, policy: str, robots: list[str], steps: int) -> int | None:
    """Gradient steps a job of ``su`` (``policy`` on ``robots``, ``steps`` env steps) makes
    when its update clock counts per step (or episode) of all the job's robots (the authors'
    protocol); None for other clocks or algorithms. SAC: one per tick from the vector step at
    which the replay first holds ``learning_starts`` transitions (that step included),
    DDPG+HER: ``updates_per_episode`` per episode of every robot."""
    from casnet_warp.config import TrainConfig

    job = su.config(policy, 1, list(robots), int(steps))
    cfg = TrainConfig.from_dict({**job, "out": "unused"}).algo_config()
    if not hasattr(cfg, "schedule"):
        return None
    ratio, unit = cfg.schedule()
    if unit != "all_robots":
        return None
    n, w = max(1, len(robots)), max(1, su.worlds)
    vec = math.ceil(int(steps) / (n * w))  # vector steps
    if hasattr(cfg, "episode_steps"):
        ticks = (vec // int(cfg.episode_steps)) * w
    else:
        start = math.ceil(int(cfg.learning_starts) / (n * w))
        ticks = max(0, vec - start + 1) * w
    return int(math.floor(ratio * ticks + 1e-9))


def _steps_text(su: Setup) -> str:
    """The shared policies' budget: env steps, and for the authors' protocol the steps of
    every training robot and the gradient updates they give."""
    worlds = f"{su.worlds} world{'' if su.worlds == 1 else 's'} per robot"
    per = su.steps / max(1, len(su.train))
    n_up = _updates(su, "casnet", su.train, su.steps)
    if n_up is None:
        return f"{su.steps:,} env steps per CASNET/HCP-I run ({worlds})"
    return (f"the authors' protocol: {per:,.0f} steps of every training robot per CASNET/HCP-I "
            f"run ({su.steps:,} env steps over the {len(su.train)} robots, {worlds}), "
            f"{n_up:,} gradient updates ({_clock_text(su)})")


def _clock_text(su: Setup) -> str:
    from casnet_warp.config import TrainConfig

    cfg = TrainConfig(family=su.family, hparams=dict(su.hparams)).algo_config()
    ratio = f"{cfg.schedule()[0]:g}"
    if su.family == "crawler":
        return (f"{ratio} per step of all training robots once the replay holds the "
                "random-action warm-up")
    return f"{ratio} per episode of all training robots, then one soft target update"


def _expert_budget(su: Setup) -> str:
    """The Experts' budget as the table header states it."""
    share = su.steps / max(1, len(su.train))
    if not su.expert_convergence:
        n_up = _updates(su, "expert", su.test, int(round(share)) * len(su.test))
        if n_up is not None:
            return (f"each Expert the same {share:,.0f} steps of its own robot and {n_up:,} "
                    f"updates of its own batch of {su.expert_batch_per_robot}")
        return f"Expert the same steps per robot ({share:,.0f})"
    c = _convergence(su, int(round(share)))
    return (f"Expert trained to convergence: from {c['min_steps']:,} steps per robot until the "
            f"training return improved < {100 * c['tol']:g} % over the last "
            f"{100 * c['window']:g} % of training, at most {c['max_steps']:,} per robot (each "
            "Expert job's `steps` and `converged` in `jobs/` say where it stopped)")


# ----------------------------------------------------------------------------------------------
# Study objects


@dataclass
class Study:
    name: str
    summary: str
    budget: str
    jobs: Callable[[Context], list[Job]]
    report: Callable[[Context, list[Job], dict[str, dict]], dict]


def _comparison_jobs(ctx: Context, su: Setup) -> list[Job]:
    jobs: list[Job] = []
    per_robot = su.steps / max(1, len(su.train))
    exp_steps = max(1, int(round(per_robot * len(su.test))))
    for seed in ctx.seeds:
        evals_c = [_ev("test", su.test, su.episodes), _ev("train", su.train, su.episodes)]
        if su.ood:
            evals_c.append(_ev("ood", su.ood, su.episodes))
        jobs.append(_train_job(ctx, su, "casnet", seed, su.train, su.steps, evals_c))
        jobs.append(_train_job(ctx, su, "hcp_i", seed, su.train, su.steps, evals_c[:2]))
        jobs.append(_train_job(ctx, su, "expert", seed, su.test, exp_steps,
                               [_ev("test", su.test, su.episodes)],
                               convergence=_convergence(su, int(round(per_robot)))))
    tags = [_ev("test", su.test, su.episodes), _ev("train", su.train, su.episodes)]
    if su.ood:
        tags.append(_ev("ood", su.ood, su.episodes))
    jobs.append(Job("random", "random", {"config": su.config("casnet", 1, su.train, 1),
                                         "eval": tags}, cost_s=_eval_cost(su, "random", tags),
                    label="random policy on the same episodes"))
    # standing still: a crawler's survival bonus without walking, a reacher or an arm held
    # where it starts
    jobs.append(_zero_job(su, "zero", tags))
    jobs += _profile_jobs(ctx, su, [("casnet", su.train, su.steps), ("hcp_i", su.train, su.steps),
                                    ("expert", su.test, exp_steps)])
    return jobs


def _zero_job(su: Setup, key: str, tags: list[dict]) -> Job:
    what = "stand still" if su.family == "crawler" else "hold"
    return Job(key, "random", {"config": su.config("casnet", 1, su.train, 1), "eval": tags,
                               "policy": "zero"}, cost_s=_eval_cost(su, "random", tags),
               label=f"zero-action policy ({what}) on the same episodes")


def _rows(ctx: Context, results: Mapping[str, dict]) -> list[dict]:
    rows = []
    for key, r in results.items():
        if "evals" not in r:
            continue
        if key == "random" or key.startswith("random"):
            method, seed = RANDOM, None
        elif key == "zero" or key.startswith("zero-"):
            method, seed = ZERO, None
        else:
            pol, _, s = key.rpartition("-s")
            method = METHOD.get(pol.split("-")[0], pol)
            seed = int(s) if s.isdigit() else None
        for tag, ev in r["evals"].items():
            split = tag if tag in ("train", "test", "ood") else None
            rows += eval_rows(ctx.name, method, seed, tag, ev, split)
    return rows


def failed_experts(results: Mapping[str, dict]) -> dict[tuple[str, str], dict]:
    """Expert evaluations that end below the zero-action baseline on their own robot (mean
    return over the same evaluation episodes, ``zero*`` job of the study): failed jobs, left
    out of every mean and listed under the table. (job key, robot) -> {job, seed, tag, robot,
    return, zero, retries}; ``retries``: the attempts the runner made for that robot (job
    records written before the retry rule have none)."""
    zero: dict[tuple[str, str], float] = {}
    for k, r in results.items():
        if (k == "zero" or k.startswith("zero-")) and "evals" in r:
            for tag, ev in r["evals"].items():
                for rr in ev["robots"]:
                    zero[(tag, rr["robot"])] = float(np.mean(rr["returns"]))
    out: dict[tuple[str, str], dict] = {}
    for k, r in results.items():
        if not k.startswith("expert") or "evals" not in r:
            continue
        _, _, sd = k.rpartition("-s")
        tries = {t["robot"]: t for t in r.get("expert_retries", [])}
        for tag, ev in r["evals"].items():
            for rr in ev["robots"]:
                z = zero.get((tag, rr["robot"]))
                m = float(np.mean(rr["returns"]))
                if z is not None and m < z:
                    out[(k, rr["robot"])] = {
                        "job": k, "seed": int(sd) if sd.isdigit() else None, "tag": tag,
                        "robot": rr["robot"], "return": m, "zero": z,
                        "retries": len((tries.get(rr["robot"]) or {}).get("attempts", []))}
    return out


def _failed_md(failed: Mapping[tuple[str, str], dict], what: str = "return") -> list[str]:
    """The list of failed Expert evaluations under a table (empty: nothing)."""
    if not failed:
        return []
    items = sorted(failed.values(), key=lambda f: (f["robot"], f["seed"] or 0))
    return ["", f"**Failed Experts** ({len(items)} (robot, seed) evaluations, left out of every "
            f"Expert mean and interval above): an Expert whose mean {what} on its own robot ends "
            "below the zero-action policy's on the same episodes is a failed training job; "
            "retried with a new seed by the runner where its record says so (job records "
            "written before that rule were not retried): "
            + "; ".join(f"{f['robot']} seed {f['seed']} {f['return']:.1f} vs zero action "
                        f"{f['zero']:.1f}" + (f" after {f['retries']} retries" if f["retries"]
                                              else "")
                        for f in items) + "."]


def _drop_failed(rows: list[dict], failed: Mapping[tuple[str, str], dict]) -> list[dict]:
    """``rows`` without the failed Experts' (robot, seed) rows (results.csv keeps them,
    marked in its ``failed`` column)."""
    bad = {(f["seed"], f["robot"], f["tag"]) for f in failed.values()}
    for r in rows:
        if r["method"] == "Expert" and (r["seed"], r["robot"], r["tag"]) in bad:
            r["failed"] = 1
    return [r for r in rows if not r.get("failed")]


def _per_seed(rows: list[dict], method: str, row_key: str, value: str,
              order: list[str]) -> dict[str, dict[int, float] | float]:
    """Row name (and "Cumulative") -> {seed: that seed's mean over the row's test robots} of
    ``method``; a baseline without seeds (one run) gives one float per row. Cumulative: the
    mean over the rows, per seed (as the cumulative row's mean is the mean of the rows')."""
    acc: dict[str, dict] = {}
    for r in rows:
        v = r.get(value)
        if r["method"] != method or r["tag"] != "test" or v in ("", None):
            continue
        acc.setdefault(str(r[row_key]), {}).setdefault(r["seed"], []).append(float(v))
    per = {n: {sd: float(np.mean(v)) for sd, v in acc[n].items()} for n in order if n in acc}
    if per:
        seeds = set.intersection(*(set(d) for d in per.values()))
        per["Cumulative"] = {sd: float(np.mean([d[sd] for d in per.values()])) for sd in seeds}
    return {n: (d[""] if set(d) == {""} else {int(k): v for k, v in d.items() if k != ""})
            for n, d in per.items()}


def _claims_md(ctx: Context, what: str) -> str:
    n = len(ctx.seeds)
    return (f"**agrees?** judges the paper's ranking of the three (the order of its means) by a "
            f"{UNPAIRED} interval ({n} seeds) of each pair's difference of means (a "
            f"seed's value: its mean {what} over the row's test robots; the cumulative row: "
            "over the rows). Unpaired: seed k of one method and seed k of another are unrelated "
            "runs. A baseline without seeds (Random, Zero action: one run on the same episodes) "
            "against a method: a one-sample t of the method's seeds. **yes** = every pair the "
            "paper orders is resolved in its direction, **no** = at least one is resolved "
            "against it, **unresolved** otherwise; the cell lists each pair's mean difference "
            "and 95 % interval (`analysis.claims`). The paper's ± are its stds and are not "
            "used.")


def _paper_table(ctx: Context, rows: list[dict], row_key: str, order: list[str],
                 paper_rows: Mapping[str, Mapping[str, tuple[float, float]]], value: str,
                 decimals: int, label: str, all_rows: list[dict] | None = None
                 ) -> tuple[list[str], dict]:
    methods = ["Expert", "CASNET", "HCP-I"]
    stats, totals = {}, {}
    base = [RANDOM] + ([ZERO] if any(r["method"] == ZERO for r in rows) else [])
    for m in methods + base:
        sel = [r for r in rows if r["method"] == m and r["tag"] == "test"]
        stats[m], totals[m] = row_stats(sel, row_key, value, order)
    per = {m: _per_seed(rows, m, row_key, value, order) for m in methods + base}
    lines = [f"| {label} | Expert | CASNET | HCP-I | " + " | ".join(base)
             + f" | paper Expert | paper CASNET | paper HCP-I | agrees? ({UNPAIRED}) |",
             "|---|---:|---:|---:|" + "---:|" * len(base) + "---:|---:|---:|---|"]
    n_failed: dict[str, int] = {}
    for r in all_rows or []:
        if r.get("failed") and r["tag"] == "test":
            n_failed[str(r[row_key])] = n_failed.get(str(r[row_key]), 0) + 1
    n_failed["Cumulative"] = sum(n_failed.values())

    def expert_cell(name: str, st) -> str:
        k = n_failed.get(name, 0)
        return fmt_stat(st, decimals) + (f" ({k} failed)" if k else "")

    agree = {}
    for name in order + ["Cumulative"]:
        ours = {m: (totals[m] if name == "Cumulative" else stats[m].get(name)) for m in methods}
        bs = [totals[b] if name == "Cumulative" else stats[b].get(name) for b in base]
        pp = paper_rows.get(name, {})
        verdict = ""
        if pp:
            claim = ranking_claim({m: per[m][name] for m in methods if name in per[m]},
                                  {m: v[0] for m, v in pp.items()})
            verdict = claim.text(decimals)
            agree[name] = claim.verdict
        nm = f"**{name}**" if name == "Cumulative" else name
        lines.append(f"| {nm} | " + " | ".join(expert_cell(name, ours[m]) if m == "Expert"
                                               else fmt_stat(ours[m], decimals) for m in methods)
                     + " | " + " | ".join(fmt_stat(b, decimals) for b in bs) + " | "
                     + " | ".join(fmt_stat(pp.get(m), decimals) for m in methods)
                     + f" | {verdict} |")
    counts = [v for v in agree.values()]
    lines += ["", f"Verdicts over the {len(order)} {label.lower()}s (cumulative row apart): "
              + ", ".join(f"{sum(1 for k, v in agree.items() if k != 'Cumulative' and v == w)} "
                          f"{w}" for w in ("yes", "no", "unresolved", "incomplete")) + "."]
    wins = {}
    pairs = [("CASNET", "HCP-I"), ("CASNET", "Expert"), ("HCP-I", "Expert")]
    pairs += [(m, b) for m in methods for b in base]
    for a, b in pairs:
        diffs = [welch_t(seed_values(per[a][n]), seed_values(per[b][n]), a, b) for n in order
                 if n in per[a] and n in per[b]]
        if diffs:
            wins[f"{a} > {b}"] = win_count(diffs)
    if wins:
        lines += ["", f"Win counts over the {len(order)} {label.lower()}s by the mean, with how "
                  f"many the seeds resolve ({UNPAIRED}, as above): "
                  + "; ".join(w.text(f"{label.lower()}s") for w in wins.values()) + "."]
    return lines, {"stats": stats, "totals": totals, "agrees": agree, "verdicts": counts,
                   "wins": {k: dataclasses.asdict(w) for k, w in wins.items()}}


def _write_common(ctx: Context, rows: list[dict], md: list[str]) -> None:
    write_csv(ctx.out / "results.csv", rows)
    (ctx.out / "table.md").write_text("\n".join(md) + "\n")


# -- reachers ------------------------------------------------------------------------------------


def _reachers_jobs(ctx: Context) -> list[Job]:
    return _comparison_jobs(ctx, setup("reacher", ctx))


def _reachers_report(ctx: Context, job_list: list[Job], results: dict[str, dict]) -> dict:
    su = setup("reacher", ctx)
    all_rows = _rows(ctx, results)
    failed = failed_experts(results)
    rows = _drop_failed(all_rows, failed)
    order = [r for r in paper.REACHERS if r != "Cumulative" and r in su.test] or su.test
    table, info = _paper_table(ctx, rows, "robot", order, paper.REACHERS, "mean_return", 1,
                               "Robot", all_rows)
    table += _failed_md(failed)
    md = _header(ctx, "Reachers (PPO): CASNET vs HCP-I vs Expert, zero-shot on the test "
                 "reachers", su, results=results)
    md += ["", "Average return ± std over seeds of each seed's mean return (the paper's "
           "format; Expert: one MLP per test robot trained on that robot alone; CASNET and "
           "HCP-I never saw these robots; the reward scale is ours, so compare rankings, not "
           "values; Random and Zero action (hold: every control 0): one run each, no training "
           "seed, so ± 0).", "", _claims_md(ctx, "return"), ""]
    md += table
    # CASNET on its training robots and the 6-DOF reachers (no HCP-I: it cannot act for 6).
    extra = []
    base = [RANDOM] + ([ZERO] if any(r["method"] == ZERO for r in rows) else [])
    for tag in ("train", "ood"):
        cols = ["CASNET", "HCP-I"] + base
        sel = [r for r in rows if r["tag"] == tag and r["method"] in cols]
        if not sel:
            continue
        st = {m: row_stats([r for r in sel if r["method"] == m], "robot")[0] for m in cols}
        names = sorted({r["robot"] for r in sel})
        extra += ["", f"{'Training' if tag == 'train' else '6-DOF (never seen)'} reachers:", "",
                  "| Robot | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
        extra += [f"| {n} | " + " | ".join(fmt_stat(st[m].get(n)) for m in st) + " |"
                  for n in names]
    md += extra + _breakdown_md(_breakdowns(results)) + ["", "![](returns.png)"]
    _write_common(ctx, all_rows, md)
    (ctx.out / "returns.png").write_bytes(bar_png(
        order, ["Expert", "CASNET", "HCP-I"] + base, info["stats"], "average return",
        "Test reachers (zero-shot for CASNET and HCP-I)"))
    return {"agrees": info["agrees"], "wins": info["wins"], "breakdown": _breakdowns(results)}


# -- crawlers / manipulators ------------------------------------------------------------------


def _group_order(family: str, names: list[str]) -> list[str]:
    groups = []
    for n in names:
        g = registry.get(n).tags.get("dov_group")
        if g not in groups:
            groups.append(g)
    ref = list(paper.CRAWLERS if family == "crawler" else paper.MANIPULATORS)
    return sorted(groups, key=lambda g: ref.index(g) if g in ref else len(ref))


def _grouped_report(family: str, title: str, value: str, decimals: int, paper_rows: dict):
    def report(ctx: Context, job_list: list[Job], results: dict[str, dict]) -> dict:
        su = setup(family, ctx)
        all_rows = _rows(ctx, results)
        failed = failed_experts(results)
        rows = _drop_failed(all_rows, failed)
        order = _group_order(family, su.test)
        table, info = _paper_table(ctx, rows, "group", order, paper_rows, value, decimals,
                                   "Group", all_rows)
        table += _failed_md(failed)
        what = "success ratio" if value == "success_ratio" else "average return"
        rule = f" ({RULE_TEXT[success_rule(results)]})" if value == "success_ratio" else ""
        md = _header(ctx, title, su, results=results)
        still = "stand still" if family == "crawler" else "hold"
        md += ["", f"{what.capitalize()}{rule} ± std per DOV group over the (robot, seed) "
               "means of its test robots (Expert: one MLP per test robot trained on it alone; "
               f"Random and Zero action ({still}: every control 0): one run each, no training "
               "seed).", "",
               _claims_md(ctx, what), ""]
        md += table + _distance_md(rows, order, success_rule(results)) + _walk_md(rows, order)
        md += _breakdown_md(_breakdowns(results))
        md += ["", "![](groups.png)"]
        _write_common(ctx, all_rows, md)
        (ctx.out / "groups.png").write_bytes(bar_png(
            order, [*paper.METHODS, RANDOM]
            + ([ZERO] if info["stats"].get(ZERO) else []), info["stats"], what,
            f"Test {family}s by DOV group"))
        return {"agrees": info["agrees"], "wins": info["wins"],
                "breakdown": _breakdowns(results)}

    return report


def _distance_md(rows: list[dict], order: list[str], rule: str = "any") -> list[str]:
    """Goal tasks: the fingertip's mean distance to the goal at the episode's end (m) per DOV
    group, on the test robots and (CASNET, HCP-I) the training robots: it shows how close a
    policy comes where the success ratio is 0. ``rule``: :func:`success_rule` of the
    records (with ``"last"`` the table above is the last-step ratio already)."""
    have = [r for r in rows if r.get("final_distance") not in ("", None)]
    if not have:
        return []
    methods = [*paper.METHODS, RANDOM, ZERO]
    above = ("the table above counts an episode whose fingertip came that close after any "
             "step, the authors' rule" if rule == "any" else
             "the table above already counts the last step only: its runs were evaluated "
             "before the any-step rule")
    out = ["", "At the episode's last step: success ratio (fingertip < 0.05 m from the goal "
           f"after the episode's last step; {above}) and the fingertip's distance to "
           "the goal (m); mean ± std over the (robot, seed) means (runs evaluated before the "
           "last-step ratio was recorded show as —):", "",
           "| Group | split | metric | " + " | ".join(methods) + " |",
           "|---|---|---|" + "---:|" * len(methods)]
    for tag in ("test", "train"):
        for value, label in (("final_success_ratio", "success, last step"),
                             ("final_distance", "distance m")):
            st = {m: row_stats([r for r in have if r["method"] == m and r["tag"] == tag],
                               "group", value, order) for m in methods}
            if not any(s[0] for s in st.values()):
                continue
            out += _group_rows(st, order, methods, [tag, label])
    return out


def _group_rows(st: dict, order: list[str], methods: list[str], labels: list[str]) -> list[str]:
    """Markdown rows, one per DOV group of ``order`` and a bold cumulative row: ``labels``
    after the group name, then each method's ``row_stats`` cell (``st[method]``)."""
    out = []
    for name in order + ["Cumulative"]:
        cells = [fmt_stat(st[m][1] if name == "Cumulative" else st[m][0].get(name), 3)
                 for m in methods]
        nm = f"**{name}**" if name == "Cumulative" else name
        out.append(f"| {nm} | " + "".join(f"{x} | " for x in labels) + " | ".join(cells) + " |")
    return out


def _walk_md(rows: list[dict], order: list[str]) -> list[str]:
    """Crawlers: forward distance (m) and mean speed (m/s) per DOV group, test and training
    robots, with the zero-action ("stand still") and random rows: what a walker is judged by
    (a return can come from the survival bonus alone)."""
    have = [r for r in rows if r.get("forward_distance") not in ("", None)]
    if not have:
        return []
    methods = [*paper.METHODS, RANDOM, ZERO]
    out = ["", "Forward travel of the torso along +y per episode (m) and mean forward speed "
           "(m/s), mean ± std over the (robot, seed) means (methods evaluated before these "
           "were recorded show as —):", "",
           "| Group | split | metric | " + " | ".join(methods) + " |",
           "|---|---|---|" + "---:|" * len(methods)]
    for tag in ("test", "train"):
        for value, label in (("forward_distance", "distance m"), ("mean_speed", "speed m/s")):
            st = {m: row_stats([r for r in have if r["method"] == m and r["tag"] == tag],
                               "group", value, order) for m in methods}
            if not any(s[0] for s in st.values()):
                continue
            out += _group_rows(st, order, methods, [tag, label])
    return out


def _crawlers_jobs(ctx: Context) -> list[Job]:
    return _comparison_jobs(ctx, setup("crawler", ctx))


def _manipulators_jobs(ctx: Context) -> list[Job]:
    return _comparison_jobs(ctx, setup("manipulator", ctx))


# -- percent of expert ------------------------------------------------------------------------


def _score(r: float, rnd: float, exp: float) -> float:
    if exp == rnd:
        return float("nan")
    return 100.0 * (r - rnd) / (exp - rnd)


def _means(ev: Mapping) -> dict[str, float]:
    return {r["robot"]: float(np.mean(r["returns"])) for r in ev["robots"]}


# -- new DOF ----------------------------------------------------------------------------------


def _retrain_robot(su: Setup) -> str:
    return RETRAIN_ROBOT if RETRAIN_ROBOT in su.ood else su.ood[0]


def _reacher_expert_job(ctx: Context, su: Setup, seed: int) -> Job:
    """The reachers study's Expert job of ``seed`` (trained to convergence on the test
    reachers), so new-dof and dov-sweep score "% of expert" against the Experts of the reachers
    table and take its finished runs when it sits beside."""
    per_robot = su.steps / max(1, len(su.train))
    return _train_job(ctx, su, "expert", seed, su.test,
                      max(1, int(round(per_robot * len(su.test)))),
                      [_ev("test", su.test, su.episodes)], reuse="reachers",
                      convergence=_convergence(su, int(round(per_robot))))


def _new_dof_jobs(ctx: Context) -> list[Job]:
    su = setup("reacher", ctx)
    jobs: list[Job] = []
    per_robot = su.steps / max(1, len(su.train))
    retrain_steps = max(1, int(round(su.steps * RETRAIN_PCT / 100.0)))
    robot = _retrain_robot(su)
    all_evals = [_ev("test", su.test, su.episodes), _ev("train", su.train, su.episodes),
                 _ev("ood", su.ood, su.episodes)]
    for seed in ctx.seeds:
        jobs.append(_train_job(ctx, su, "casnet", seed, su.train, su.steps, all_evals,
                               reuse="reachers"))
        jobs.append(_reacher_expert_job(ctx, su, seed))
        more = su.train + su.ood
        jobs.append(_train_job(ctx, su, "expert", seed, more,
                               max(1, int(round(per_robot * len(more)))),
                               [_ev("train", su.train, su.episodes),
                                _ev("ood", su.ood, su.episodes)], key=f"expert-more-s{seed}",
                               convergence=_convergence(su, int(round(per_robot)))))
        jobs.append(Job(f"retrain-s{seed}", "retrain",
                        {"base_job": f"casnet-s{seed}", "robots": [robot],
                         "steps": retrain_steps, "worlds": su.worlds, "eval": all_evals},
                        deps=(f"casnet-s{seed}",),
                        cost_s=budgets.estimate_s("reacher", "casnet", retrain_steps)
                        + _eval_cost(su, "casnet", all_evals),
                        label=f"retrain CASNET seed {seed} on {robot}, {retrain_steps:,} steps "
                              f"({RETRAIN_PCT:g} % of {su.steps:,})"))
    jobs.append(Job("random", "random", {"config": su.config("casnet", 1, su.train, 1),
                                         "eval": all_evals},
                    cost_s=_eval_cost(su, "random", all_evals),
                    label="random policy on the same episodes"))
    jobs.append(_zero_job(su, "zero", all_evals))
    return jobs


def _mean_or_nan(v: list[float]) -> float:
    return float(np.mean(v)) if v else float("nan")


def _new_dof_report(ctx: Context, job_list: list[Job], results: dict[str, dict]) -> dict:
    su = setup("reacher", ctx)
    rnd = {}
    for ev in results["random"]["evals"].values():
        rnd.update(_means(ev))
    zero = {}
    for ev in (results.get("zero") or {}).get("evals", {}).values():
        zero.update(_means(ev))
    earlier = su.train + su.test
    per_seed = []
    per_seed_ret: list[float] = []
    gain_seed: list[float] = []
    rows = []
    failed = failed_experts(results)
    bad = {(f["seed"], f["robot"]) for f in failed.values()}
    for seed in ctx.seeds:
        exp = {}
        for k in (f"expert-s{seed}", f"expert-more-s{seed}"):
            for ev in results[k]["evals"].values():
                exp.update(_means(ev))
        ok = [n for n in earlier if (seed, n) not in bad]  # robots with a working Expert
        before, after = {}, {}
        for ev in results[f"casnet-s{seed}"]["evals"].values():
            before.update(_means(ev))
        for ev in results[f"retrain-s{seed}"]["evals"].values():
            after.update(_means(ev))
        for n in earlier + su.ood:
            group = "6-DOF" if n in su.ood else ("train" if n in su.train else "test")
            fail = (seed, n) in bad  # no score against a failed Expert (listed instead)
            rows.append({"study": ctx.name, "seed": seed, "robot": n, "group": group,
                         "random_return": rnd[n], "expert_return": exp[n],
                         "casnet_before_return": before[n], "casnet_after_return": after[n],
                         "score_before_pct": "" if fail else _score(before[n], rnd[n], exp[n]),
                         "score_after_pct": "" if fail else _score(after[n], rnd[n], exp[n]),
                         "zero_return": zero.get(n, ""),
                         "score_zero_pct": _score(zero[n], rnd[n], exp[n])
                         if n in zero and not fail else "",
                         "expert_failed": 1 if fail else ""})
        # no robot with a working Expert of this seed: no score, the seed is left out
        loss = retraining_loss([before[n] for n in ok], [after[n] for n in ok],
                               [rnd[n] for n in ok], [exp[n] for n in ok])[0] if ok \
            else float("nan")
        per_seed.append(loss)
        # the paper's unit: the drop in per cent of each earlier robot's return magnitude
        per_seed_ret.append(float(np.mean([100.0 * (before[n] - after[n]) / abs(before[n])
                                           for n in earlier])))
        gains = [_score(after[n], rnd[n], exp[n]) - _score(before[n], rnd[n], exp[n])
                 for n in su.ood if (seed, n) not in bad]
        gain_seed.append(float(np.mean(gains)) if gains else float("nan"))
    cols = ["study", "seed", "robot", "group", "random_return", "expert_return",
            "casnet_before_return", "casnet_after_return", "score_before_pct",
            "score_after_pct", "zero_return", "score_zero_pct", "expert_failed"]
    write_csv(ctx.out / "results.csv", rows, cols)

    def stat(name: str, col: str):
        vals = [r[col] for r in rows if r["robot"] == name and r[col] != ""]
        return mean_std(vals) if vals else None

    retrain_steps = max(1, int(round(su.steps * RETRAIN_PCT / 100.0)))
    md = _header(ctx, "New DOF count: CASNET on 6-DOF reachers, zero-shot and after "
                 "retraining on one of them", su, results=results)
    md += ["", f"Retraining: {retrain_steps:,} env steps ({RETRAIN_PCT:g} % of the "
           f"{su.steps:,} training steps) on {_retrain_robot(su)}"
           " alone, starting from the CASNET policy of each seed (fresh Adam state). Score = "
           "100 (R - R_random) / (R_expert - R_random): 100 % = an Expert MLP trained on that "
           "robot alone, 0 % = random actions; mean ± std over seeds. Zero action (hold: every "
           "control 0; one run, scored against each seed's Expert).", "",
           "| Robot | zero-shot score % | after retraining % | change (points) | zero action "
           "score % |", "|---|---:|---:|---:|---:|"]
    for n in su.ood:
        b, a = stat(n, "score_before_pct"), stat(n, "score_after_pct")
        z = fmt_stat(stat(n, "score_zero_pct"))
        md.append(f"| {n}{' (retrained on)' if n == _retrain_robot(su) else ''} | {fmt_stat(b)} | "
                  f"{fmt_stat(a)} | {(a.mean - b.mean) if a and b else float('nan'):+.1f} | {z} |")
    for grp in ("train", "test"):
        names = su.train if grp == "train" else su.test
        # each robot's mean over the seeds with a working Expert, then over the robots
        b = _mean_or_nan([x.mean for n in names if (x := stat(n, "score_before_pct"))])
        a = _mean_or_nan([x.mean for n in names if (x := stat(n, "score_after_pct"))])
        zs = [stat(n, "score_zero_pct") for n in names]
        z = f"{np.mean([x.mean for x in zs]):.1f}" if all(zs) else "—"
        md.append(f"| mean of the {len(names)} {grp} reachers | {b:.1f} | {a:.1f} | "
                  f"{a - b:+.1f} | {z} |")
    per_seed = [x for x in per_seed if math.isfinite(x)]  # seeds with a working Expert
    gain_seed = [x for x in gain_seed if math.isfinite(x)]
    loss_m = _mean_or_nan(per_seed)
    loss_s = float(np.std(per_seed)) if per_seed else float("nan")
    ood_gain = _mean_or_nan(gain_seed)
    # The paper gives one number, in per cent of return; ours: per-seed losses with a 95 % t
    # interval over seeds, in both units (analysis.claims).
    nan = Diff("value", "0", float("nan"), -math.inf, math.inf, 0)
    ci_pts = mean_interval(per_seed) if per_seed else nan
    ci_ret = mean_interval(per_seed_ret)
    gain = mean_interval(gain_seed) if gain_seed else nan
    verdict_loss = interval_verdict(ci_ret.low, ci_ret.high, paper.RETRAINING_LOSS_PCT)
    gain_verdict = {1: "yes", -1: "no", 0: "unresolved"}[gain.sign]
    n = len(ctx.seeds)
    md += _failed_md(failed)
    md += ["", f"Intervals: {PAIRED} (t(0.975, {n - 1}); `analysis.claims`): each seed's "
           "value compares the same CASNET run before and after its retraining, so the design "
           "pairs them. Retraining loss of a seed: the mean over the "
           f"{len(earlier)} earlier reachers of the drop of their return in per cent of its "
           "magnitude (100 (R_before - R_after) / |R_before|, the paper's unit), and of their "
           "score in points (robots whose Expert of that seed failed left out); positive = "
           "lost.", "",
           "| claim | paper | ours | agrees? |", "|---|---|---|---|",
           f"| retraining loss on the earlier robots, % of return | "
           f"{paper.RETRAINING_LOSS_PCT} % | {ci_ret.mean:.2f} % [{ci_ret.low:.2f}, "
           f"{ci_ret.high:.2f}]; seeds {', '.join(f'{x:.1f}' for x in per_seed_ret)} % | "
           f"{verdict_loss} |",
           f"| the same loss in score points | — | {ci_pts.mean:.2f} [{ci_pts.low:.2f}, "
           f"{ci_pts.high:.2f}] (± std {loss_s:.2f}) | — |",
           f"| retraining improves the 6-DOF reachers (score points) | yes (figure) | "
           f"{gain.mean:+.1f} [{gain.low:+.1f}, {gain.high:+.1f}] | {gain_verdict} |",
           f"| retraining data | {paper.RETRAINING_DATA_PCT} % | {RETRAIN_PCT:g} % | by "
           "construction |", "", "![](new_dof.png)"]
    (ctx.out / "table.md").write_text("\n".join(md) + "\n")

    st = {"zero-shot": {n: stat(n, "score_before_pct") for n in su.ood},
          "retrained": {n: stat(n, "score_after_pct") for n in su.ood}}
    # a robot whose every seed's Expert failed has no score (listed under the table)
    st = {k: {n: Stat(v.mean, v.std, v.n) for n, v in d.items() if v is not None}
          for k, d in st.items()}
    (ctx.out / "new_dof.png").write_bytes(bar_png(su.ood, ["zero-shot", "retrained"], st,
                                                  "% of expert (0 % = random)",
                                                  "CASNET on 6-DOF reachers"))
    def fin(x: float) -> float | None:  # meta.json is strict JSON: one seed gives +-inf
        return float(x) if math.isfinite(x) else None

    return {"retraining_loss_pct": fin(loss_m), "retraining_loss_std": fin(loss_s),
            "retraining_loss_points_ci": [fin(ci_pts.low), fin(ci_pts.high)],
            "retraining_loss_return_pct": ci_ret.mean,
            "retraining_loss_return_pct_ci": [fin(ci_ret.low), fin(ci_ret.high)],
            "ood_gain_points": fin(ood_gain), "ood_gain_ci": [fin(gain.low), fin(gain.high)]}


# -- DOV sweep --------------------------------------------------------------------------------


def _sweep_levels(ctx: Context) -> tuple[tuple[float, ...], int, int]:
    if ctx.smoke:
        return (0.0, 50.0), 2, 2
    return SWEEP_LEVELS, SWEEP_ROBOTS, SWEEP_EPISODES_PER_DOF


def _sweep_entries(ctx: Context, family: str = "reacher") -> list[dict]:
    levels, n, per_dof = _sweep_levels(ctx)
    # HCP-I cannot act for more actuators than its training robots had (the smoke run trains
    # on 1- and 2-DOF reachers only; the full one on 1-5 DOF, all that widened() draws).
    cap = max(registry.get(r).dof for r in setup(family, ctx).train)
    return [{"tag": f"w{lv:g}", "robots": [{"widened": {"family": family, "percent": lv,
                                                        "n": n, "seed": SWEEP_SEED + i,
                                                        "max_dof": cap}}],
             "per_dof_episodes": per_dof, "seed": EVAL_SEED} for i, lv in enumerate(levels)]


def _sweep_eval_jobs(ctx: Context, su: Setup, seed: int, entries: list[dict]) -> list[Job]:
    """CASNET's and HCP-I's run of ``seed`` evaluated on the widened robots."""
    return [Job(f"sweep-{pol}-s{seed}", "eval", {"run_job": f"{pol}-s{seed}", "eval": entries},
                deps=(f"{pol}-s{seed}",), cost_s=_eval_cost(su, pol, entries),
                label=f"{METHOD[pol]} seed {seed} on the widened {su.family}s")
            for pol in ("casnet", "hcp_i")]


def _sweep_baseline_jobs(su: Setup, entries: list[dict]) -> list[Job]:
    return [Job("random-sweep", "random",
                {"config": su.config("casnet", 1, su.train, 1), "eval": entries},
                cost_s=_eval_cost(su, "random", entries),
                label=f"random policy on the widened {su.family}s"),
            _zero_job(su, "zero-sweep", entries)]


def _shared_runs(ctx: Context, su: Setup, seed: int, reuse: str) -> list[Job]:
    """CASNET's and HCP-I's training job of ``seed`` with the evaluation lists of the
    comparison study ``reuse`` (``_comparison_jobs``): the same parameters, so its finished
    runs are linked when it sits beside."""
    evals_c = [_ev("test", su.test, su.episodes), _ev("train", su.train, su.episodes)]
    return [_train_job(ctx, su, "casnet", seed, su.train, su.steps,
                       evals_c + ([_ev("ood", su.ood, su.episodes)] if su.ood else []),
                       reuse=reuse),
            _train_job(ctx, su, "hcp_i", seed, su.train, su.steps, evals_c, reuse=reuse)]


def _dov_sweep_jobs(ctx: Context) -> list[Job]:
    su = setup("reacher", ctx)
    jobs: list[Job] = []
    entries = _sweep_entries(ctx)
    for seed in ctx.seeds:
        jobs += _shared_runs(ctx, su, seed, "reachers")
        jobs.append(_reacher_expert_job(ctx, su, seed))
        jobs += _sweep_eval_jobs(ctx, su, seed, entries)
    return jobs + _sweep_baseline_jobs(su, entries)


def _manip_sweep_jobs(ctx: Context) -> list[Job]:
    """The manipulator DOV sweep: CASNET and HCP-I trained as in the manipulators study (the
    same job parameters, so its finished runs are taken when it sits beside with its run
    directories), evaluated on arms drawn from the widened limits. No Experts: the sweep is
    scored in success ratio, the manipulator family's own unit."""
    su = setup("manipulator", ctx)
    entries = _sweep_entries(ctx, "manipulator")
    jobs: list[Job] = []
    for seed in ctx.seeds:
        jobs += _shared_runs(ctx, su, seed, "manipulators")
        jobs += _sweep_eval_jobs(ctx, su, seed, entries)
    return jobs + _sweep_baseline_jobs(su, entries)


def _ci(summ: Mapping, method: str, i: int) -> str:
    if method not in summ:
        return "—"
    s = summ[method]
    return f"{s.mean[i]:.1f} [{s.ci_low[i]:.1f}, {s.ci_high[i]:.1f}]"


def _seed_level_means(keyed: Mapping[tuple, float], seed, levels) -> list[tuple[float, float]]:
    """(level, mean over DOFs) of one seed's (seed, level, DOF) -> value mapping."""
    out = []
    for lv in levels:
        v = [x for (s2, l2, _), x in keyed.items() if s2 == seed and l2 == lv]
        if v:
            out.append((float(lv), float(np.mean(v))))
    return out


def _sweep_claims(ctx: Context, levels, summ: Mapping, keyed: Mapping, what: str):
    """The paper's two sweep claims from per-(seed, level, DOF) values of CASNET and HCP-I,
    unpaired over seeds (`analysis.claims`): per level the Welch t interval of the difference
    of the two methods' per-seed values (a seed's mean over DOFs), its text, the claim rows of
    the table, whether CASNET is better at every level, and whether the gap grows: each seed's
    slope of its value against the widening (least squares over the levels' means), the Welch
    interval of CASNET's slopes minus HCP-I's ("yes" only if it is > 0)."""
    gaps, gap_ci, gap_txt = [], [], []
    for i, lv in enumerate(levels):
        c = summ["CASNET"].mean[i] if "CASNET" in summ else float("nan")
        h = summ["HCP-I"].mean[i] if "HCP-I" in summ else float("nan")
        gaps.append(float(c - h))
        per = {m: [v for sd in ctx.seeds
                   for lv2, v in _seed_level_means(keyed[m], sd, [lv]) if lv2 == lv]
               for m in ("CASNET", "HCP-I")}
        d = welch_t(per["CASNET"], per["HCP-I"], "CASNET", "HCP-I") \
            if per["CASNET"] and per["HCP-I"] else None
        gap_ci.append(d)
        gap_txt.append(f"{d.mean:+.1f} [{d.low:+.1f}, {d.high:+.1f}]" if d is not None else "—")
    signs = [d.sign for d in gap_ci if d is not None]
    better_verdict = ("no" if -1 in signs else "yes" if signs and all(x == 1 for x in signs)
                      else "unresolved")
    slopes: dict[str, list[float]] = {"CASNET": [], "HCP-I": []}
    for m in slopes:
        for sd in ctx.seeds:
            pts = _seed_level_means(keyed[m], sd, levels)
            if len(pts) >= 2:
                x, y = np.array(pts).T
                slopes[m].append(float(np.polyfit(x, y, 1)[0]))
    trend = (welch_t(slopes["CASNET"], slopes["HCP-I"], "CASNET", "HCP-I")
             if slopes["CASNET"] and slopes["HCP-I"] else None)
    if trend is None:
        growing, grow_txt, grow_verdict = False, "too few points for a slope", "n/a"
    else:
        growing = bool(trend.low > 0)
        grow_txt = (f"slope of the gap {25 * trend.mean:+.1f} points per 25 % widening, 95 % "
                    f"Welch interval over the seeds' slopes [{25 * trend.low:+.1f}, "
                    f"{25 * trend.high:+.1f}] ({trend.n} and {trend.n_b} seeds' slopes of "
                    f"their {what} against the widening)")
        grow_verdict = ("yes" if growing else "no (it shrinks)" if trend.high < 0
                        else "unresolved (flat within the interval)")
    claims = ["", "| claim (paper, figure \"Performance on robots drawn from outside the "
              "training domain\") | ours | agrees? |", "|---|---|---|",
              "| CASNET better than HCP-I at every widening | gaps "
              f"{', '.join(f'{g:+.1f}' for g in gaps)}; resolved over seeds (Welch) at "
              f"{sum(x == 1 for x in signs)} of {len(levels)} levels | {better_verdict} |",
              f"| the gap grows with the widening | {grow_txt} | {grow_verdict} |"]
    return gap_txt, claims, better_verdict == "yes", growing, gaps


def _dov_sweep_report(ctx: Context, job_list: list[Job], results: dict[str, dict]) -> dict:
    from analysis.plots import sweep_png
    su = setup("reacher", ctx)
    levels, n_robots, per_dof = _sweep_levels(ctx)
    rnd = results["random-sweep"]["evals"]
    rows = []
    scores: dict[str, dict[float, list[float]]] = {"CASNET": {}, "HCP-I": {}}
    keyed: dict[str, dict[tuple, float]] = {"CASNET": {}, "HCP-I": {}}
    pols = ["casnet", "hcp_i"] + (["zero"] if results.get("zero-sweep") else [])
    for seed in ctx.seeds:
        exp_by_dof: dict[int, list[float]] = {}
        for r in results[f"expert-s{seed}"]["evals"]["test"]["robots"]:
            exp_by_dof.setdefault(int(r["dof"]), []).append(float(np.mean(r["returns"])))
        for pol in pols:
            # the zero-action run has no seed: scored against each seed's Expert
            evs = (results["zero-sweep"] if pol == "zero"
                   else results[f"sweep-{pol}-s{seed}"])["evals"]
            for lv in levels:
                tag = f"w{lv:g}"
                rr = {r["robot"]: r for r in rnd[tag]["robots"]}
                by_dof: dict[int, list[tuple[float, float]]] = {}
                for r in evs[tag]["robots"]:
                    m = float(np.mean(r["returns"]))
                    mr = float(np.mean(rr[r["robot"]]["returns"]))
                    by_dof.setdefault(int(r["dof"]), []).append((m, mr))
                    if pol == "zero" and seed != ctx.seeds[0]:
                        continue  # one row per zero-action robot in results.csv
                    rows.append({"study": ctx.name, "method": METHOD[pol],
                                 "seed": "" if pol == "zero" else seed,
                                 "level_pct": lv, "robot": r["robot"], "dof": int(r["dof"]),
                                 "episodes": len(r["returns"]), "mean_return": m,
                                 "random_return": mr})
                for dof, vals in sorted(by_dof.items()):
                    if dof not in exp_by_dof:
                        continue
                    e = float(np.mean(exp_by_dof[dof]))
                    m = float(np.mean([v[0] for v in vals]))
                    mr = float(np.mean([v[1] for v in vals]))
                    s = _score(m, mr, e)
                    if math.isfinite(s):
                        scores.setdefault(METHOD[pol], {}).setdefault(lv, []).append(s)
                        keyed.setdefault(METHOD[pol], {})[(seed, lv, dof)] = s
    cols = ["study", "method", "seed", "level_pct", "robot", "dof", "episodes", "mean_return",
            "random_return"]
    write_csv(ctx.out / "results.csv", rows, cols)
    summ = {m: sweep_summary(v) for m, v in scores.items() if v}
    md = _header(ctx, "DOV-limit sweep: CASNET vs HCP-I on reachers drawn from widened limits",
                 su, results=results)
    md += ["", f"Levels: the reacher DOV limits widened by {', '.join(f'{lv:g}' for lv in levels)}"
           f" % (`robots.ood.widened`), {n_robots} new robots per level, {per_dof} episodes "
           "per DOF. Score per (seed, DOF) = 100 (R - R_random) / (R_expert - R_random) with R "
           "and R_random averaged over that level's robots of that DOF (random policy on the "
           "same episodes) and R_expert the mean Expert return on the test reachers of that DOF "
           "(experts cannot be trained on unregistered robots through `train`, and 150 of them "
           "would not fit the budget). Mean over (seed, DOF) with a 95 % bootstrap interval. "
           "Zero action (hold: every control 0): one run, scored against each seed's Expert. "
           f"CASNET - HCP-I: the difference of the two methods' means over the "
           f"{len(ctx.seeds)} seeds of each seed's mean score over DOFs, with its {UNPAIRED} "
           "interval (`analysis.claims`: seed k of CASNET and of HCP-I are unrelated runs).",
           "", "| widening % | CASNET score % | HCP-I score % | zero action score % | "
           f"CASNET - HCP-I ({UNPAIRED}) |", "|---:|---:|---:|---:|---:|"]
    gap_txt, claims, better, growing, gaps = _sweep_claims(ctx, levels, summ, keyed, "scores")
    for i, lv in enumerate(levels):
        md.append(f"| {lv:g} | {_ci(summ, 'CASNET', i)} | {_ci(summ, 'HCP-I', i)} | "
                  f"{_ci(summ, ZERO, i)} | {gap_txt[i]} |")
    md += claims + ["", "![](sweep.png)"]
    (ctx.out / "table.md").write_text("\n".join(md) + "\n")
    if summ:
        (ctx.out / "sweep.png").write_bytes(sweep_png(
            summ, xlabel="DOV limit widening over training (%)",
            ylabel="% of expert (0 % = random)", title="Reachers from widened DOV limits"))
    return {"gaps": gaps, "casnet_better_everywhere": better, "gap_grows": growing}


def _manip_sweep_report(ctx: Context, job_list: list[Job], results: dict[str, dict]) -> dict:
    """Success (per cent of episodes) and final distance per widening level, CASNET vs HCP-I,
    random and zero action beside them; per (seed, DOF) the mean over that level's arms of
    that DOF, mean over (seed, DOF) with a 95 % bootstrap interval."""
    from analysis.plots import sweep_png
    su = setup("manipulator", ctx)
    levels, n_robots, per_dof = _sweep_levels(ctx)
    runs = {"casnet": "sweep-casnet-s{}", "hcp_i": "sweep-hcp_i-s{}"}
    keyed: dict[str, dict[tuple, float]] = {}  # method -> (seed, level, DOF) -> success %
    dist: dict[str, dict[tuple, float]] = {}  # method -> (seed, level, DOF) -> final distance
    last: dict[str, dict[tuple, float]] = {}  # method -> (seed, level, DOF) -> last-step %
    rows = []
    sources = [(pol, seed, results[runs[pol].format(seed)]) for seed in ctx.seeds
               for pol in runs]
    sources += [("random", None, results["random-sweep"])]
    if results.get("zero-sweep"):
        sources.append(("zero", None, results["zero-sweep"]))
    for pol, seed, res in sources:
        name = METHOD.get(pol, RANDOM)
        for lv in levels:
            by_dof: dict[int, list[tuple[float, float]]] = {}
            for r in res["evals"][f"w{lv:g}"]["robots"]:
                # any step (the authors' rule) where final_successes is recorded beside it;
                # else the last step (records from before that rule: success_rule)
                sr = 100.0 * float(np.mean(r["successes"]))
                fd = float(np.mean(r["final_distances"]))
                # last step (None: evaluated before it was recorded)
                ls = (None if r.get("final_successes") is None
                      else 100.0 * float(np.mean(r["final_successes"])))
                by_dof.setdefault(int(r["dof"]), []).append((sr, fd, ls))
                rows.append({"study": ctx.name, "method": name,
                             "seed": "" if seed is None else seed, "level_pct": lv,
                             "robot": r["robot"], "dof": int(r["dof"]),
                             "episodes": len(r["returns"]),
                             "mean_return": float(np.mean(r["returns"])),
                             "success_pct": sr, "final_success_pct": "" if ls is None else ls,
                             "final_distance_m": fd})
            for dof, vals in sorted(by_dof.items()):
                k = (seed, lv, dof)
                keyed.setdefault(name, {})[k] = float(np.mean([v[0] for v in vals]))
                dist.setdefault(name, {})[k] = float(np.mean([v[1] for v in vals]))
                if all(v[2] is not None for v in vals):
                    last.setdefault(name, {})[k] = float(np.mean([v[2] for v in vals]))
    write_csv(ctx.out / "results.csv", rows,
              ["study", "method", "seed", "level_pct", "robot", "dof", "episodes",
               "mean_return", "success_pct", "final_success_pct", "final_distance_m"])

    def by_level(d: Mapping[tuple, float]) -> dict[float, list[float]]:
        out: dict[float, list[float]] = {}
        for (_, lv, _), v in d.items():
            out.setdefault(lv, []).append(v)
        return out

    summ = {m: sweep_summary(by_level(v)) for m, v in keyed.items() if v}
    dsumm = {m: sweep_summary(by_level(v)) for m, v in dist.items() if v}
    lsumm = {m: sweep_summary(by_level(v)) for m, v in last.items() if v}
    paper_limit = [25 + lv for lv in levels]
    rsu = _recorded_setup(su, results)  # what the jobs ran with
    md = _header(ctx, "DOV-limit sweep: CASNET vs HCP-I on manipulators drawn from widened "
                 "limits", su, results=results,
                 budget=f"Budget: {rsu.steps:,} env steps per CASNET/HCP-I run ({rsu.worlds} "
                 f"world{'' if rsu.worlds == 1 else 's'} per arm, the manipulators study's "
                 "runs); no Experts (the sweep is scored in success, the family's own unit).")
    md += ["", "Levels: the manipulator DOV limits (nominal +- 25 % in the paper, the training "
           f"limits) widened by {', '.join(f'{lv:g}' for lv in levels)} %, i.e. nominal +- "
           f"{', '.join(f'{x:g}' for x in paper_limit)} % (`robots.ood.widened`; lengths, "
           f"dampings, friction losses and gears), {n_robots} new arms per level, {per_dof} "
           "episodes per DOF. Success % per (seed, DOF) = the share of episodes whose fingertip "
           f"came within the goal tolerance ({RULE_TEXT[success_rule(results)]}), averaged "
           "over that level's arms of that DOF; mean over "
           "(seed, DOF) with a 95 % bootstrap interval. Random and zero action (hold: every "
           "control 0) are one run each. CASNET - HCP-I: the difference of the two methods' "
           f"means over the {len(ctx.seeds)} seeds of each seed's success (percentage points, "
           f"mean over DOFs), with its {UNPAIRED} interval (`analysis.claims`). At the last "
           "step: success % within the tolerance after the episode's last step (— for runs "
           "evaluated before it was recorded) and the hand's distance to the goal then, metres.",
           "", "| widening % | limits | CASNET success % | HCP-I success % | random | "
           f"zero action | CASNET - HCP-I ({UNPAIRED}) | last-step success % CASNET / "
           "HCP-I | final distance CASNET / HCP-I / zero (m) |",
           "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    gap_txt, claims, better, growing, gaps = _sweep_claims(ctx, levels, summ, keyed,
                                                           "success values")

    def dcell(m: str, i: int) -> str:
        return f"{dsumm[m].mean[i]:.3f}" if m in dsumm else "—"

    def lcell(m: str, i: int) -> str:
        return f"{lsumm[m].mean[i]:.1f}" if m in lsumm else "—"

    for i, lv in enumerate(levels):
        md.append(f"| {lv:g} | +- {paper_limit[i]:g} % | {_ci(summ, 'CASNET', i)} | "
                  f"{_ci(summ, 'HCP-I', i)} | {_ci(summ, RANDOM, i)} | {_ci(summ, ZERO, i)} "
                  f"| {gap_txt[i]} | {lcell('CASNET', i)} / {lcell('HCP-I', i)} | "
                  f"{dcell('CASNET', i)} / {dcell('HCP-I', i)} / {dcell(ZERO, i)} |")
    md += claims + ["", "![](sweep.png)"]
    (ctx.out / "table.md").write_text("\n".join(md) + "\n")
    plot = {m: summ[m] for m in (METHOD["casnet"], METHOD["hcp_i"], RANDOM, ZERO) if m in summ}
    if plot:
        (ctx.out / "sweep.png").write_bytes(sweep_png(
            plot, xlabel="DOV limit widening over training (%)", ylabel="success (%)",
            title="Manipulators from widened DOV limits", reference_lines=(0.0,)))
    return {"gaps": gaps, "casnet_better_everywhere": better, "gap_grows": growing}


STUDIES: dict[str, Study] = {
    "reachers": Study("reachers", "PPO: CASNET vs HCP-I vs Expert on the 10 test reachers",
                      "<= 1 h 30 min", _reachers_jobs, _reachers_report),
    "crawlers": Study("crawlers", "SAC: 19 training, 37 test crawlers, by DOV group",
                      "the authors' protocol: 200 k steps of all 19 crawlers, 200 k updates "
                      "per run", _crawlers_jobs,
                      _grouped_report("crawler", "Crawlers (SAC): CASNET vs HCP-I vs Expert by "
                                      "DOV group", "mean_return", 1, paper.CRAWLERS)),
    "manipulators": Study("manipulators", "DDPG+HER: success ratio per DOF group (5x, 6x, 7x)",
                          "the authors' protocol: 625 k steps of all 240 arms, 500 k updates "
                          "per run", _manipulators_jobs,
                          _grouped_report("manipulator", "Manipulators (DDPG+HER): success "
                                          "ratio by DOF group", "success_ratio", 2,
                                          paper.MANIPULATORS)),
    "new-dof": Study("new-dof", "CASNET on 6-DOF reachers zero-shot and after 1.5 % retraining",
                     "<= 4 h",
                     _new_dof_jobs, _new_dof_report),
    "dov-sweep": Study("dov-sweep", "reacher DOV limits widened 0-100 %: CASNET vs HCP-I",
                       "<= 4 h",
                       _dov_sweep_jobs, _dov_sweep_report),
    "dov-sweep-manipulators": Study(
        "dov-sweep-manipulators", "manipulator DOV limits widened 0-100 %: CASNET vs HCP-I",
        "the manipulators study's runs", _manip_sweep_jobs, _manip_sweep_report),
}


def default_out(name: str) -> Path:
    return Path("results") / name


def describe() -> list[tuple[str, str, str]]:
    """(name, what, budget and projected wall time) per study, for ``casnet-warp experiment
    --list`` (projection: seeds 1-3, 2 workers, measured throughput, nothing reused)."""
    out = []
    for s in STUDIES.values():
        ctx = Context(name=s.name, out=Path("/nonexistent") / s.name, seeds=(1, 2, 3))
        t = simulate_schedule(s.jobs(ctx), 2)
        out.append((s.name, s.summary, f"budget {s.budget}, projected {fmt_s(t)}"))
    return out
