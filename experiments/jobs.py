"""What a job does, by kind. Each function runs in a worker process and returns the JSON-able
part of the job's result document (``experiments.core`` adds status, key, params, wall time).

Kinds:

- ``train_eval``: ``casnet_warp.api.train`` (resumed from the run directory's checkpoint when
  one is there), then evaluation on the study's robot lists.
- ``random``: the random policy (``casnet_warp.api.evaluate_random``) on the same episodes;
  with ``"policy": "zero"`` in its params the zero-action policy (``evaluate_zero``, "stand
  still").
- ``eval``: evaluate the run of a finished job (or of another study) on more robots.
- ``retrain``: continue a trained CASNET on other robots (the new-DOF study): the networks and
  the observation normaliser of the base run, a fresh optimiser, a new run directory.
- ``link``: take a finished job of another study (same configuration) instead of training
  again.
- ``profile``: where the time of a few training iterations goes (:mod:`experiments.timing`).

Robot lists (``"robots"`` in an evaluation entry) hold registered names, split names, or
``{"widened": {"family", "percent", "n", "seed"[, "max_dof"]}}`` for robots drawn by
:func:`robots.ood.widened` (the first ``n`` with at most ``max_dof`` DOF).
``"per_dof_episodes": N`` splits the robots by DOF and gives each
DOF N episodes in all (at least one per robot), the paper's "100 episodes per DOF".
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from casnet_warp.config import TrainConfig
from casnet_warp.rundir import CHECKPOINT_DIR
from experiments.jobfiles import job_path, read_job, write_json
from experiments.provenance import git_commit, versions
from experiments.timing import profile_training
from robots import registry
from robots.ood import widened

# casnet_warp.api, the algorithms and torch are imported inside the job functions: the study's
# parent process imports this module (through experiments.executors) and never loads them.

__all__ = ["AUTHORS_RETRAIN", "EXPERT_RETRIES", "KINDS", "RETRAIN_RECIPES", "below_zero",
           "execute", "job_cpus", "resolve_robot_list", "retrain_run", "retrain_settings",
           "return_converged"]

Note = Callable[[str], None]
#: Seconds between progress lines of a training job.
NOTE_EVERY_S = 60.0


def resolve_robot_list(items: list) -> list:
    """Names and split names as they are; widened-robot specs as Robot objects."""
    out: list = []
    for it in items:
        if isinstance(it, dict) and "widened" in it:
            w = it["widened"]
            n, cap = int(w["n"]), w.get("max_dof")
            k = n
            while True:
                # A longer list starts with the shorter one, so the first n that pass the DOF
                # cap do not depend on how many were drawn.
                rs = widened(w["family"], float(w["percent"]), k, int(w["seed"]))
                keep = [r for r in rs if cap is None or r.dof <= int(cap)]
                if len(keep) >= n or k > 100 * n:
                    break
                k *= 2
            out += keep[:n]
        else:
            out.append(it)
    return out


def _progress(note: Note, what: str) -> Callable:
    last = [0.0]
    t0 = time.perf_counter()

    def fn(p) -> None:
        now = time.perf_counter()
        if p.phase != "train" or (now - last[0] < NOTE_EVERY_S and p.done < p.total):
            return
        last[0] = now
        ret = (p.metrics or {}).get("rollout/ep_return_mean")
        succ = (p.metrics or {}).get("rollout/success_rate")
        extra = f", return {ret:.1f}" if ret is not None else ""
        extra += f", success {succ:.2f}" if succ is not None else ""
        rate = p.done / max(now - t0, 1e-9)
        note(f"{what} {p.done:,}/{p.total:,} steps ({100 * p.done / max(p.total, 1):.0f}%)"
             f"{extra}, {rate:,.0f} steps/s in this session")

    return fn


def _evaluate(run_dir: Path, entries: list[dict], note: Note, random_cfg=None,
              baseline: str = "random") -> dict:
    """Evaluate ``run_dir`` (or the ``baseline`` policy, "random" or "zero", of
    ``random_cfg``) on each entry; returns tag -> EvalResults dict (robots of all calls of the
    entry concatenated)."""
    from casnet_warp.api import evaluate, evaluate_random, evaluate_zero

    out = {}
    for e in entries:
        robots = resolve_robot_list(list(e["robots"]))
        groups: list[tuple[list, int]]
        if e.get("per_dof_episodes"):
            def dof(r):
                return r.dof if not isinstance(r, str) else registry.get(r).dof

            by: dict[int, list] = {}
            for r in robots:
                by.setdefault(dof(r), []).append(r)
            groups = [(rs, max(1, math.ceil(int(e["per_dof_episodes"]) / len(rs))))
                      for _, rs in sorted(by.items())]
        else:
            groups = [(robots, int(e["episodes"]))]
        merged = None
        for rs, episodes in groups:
            if random_cfg is not None:
                fn = evaluate_zero if baseline == "zero" else evaluate_random
                res = fn(random_cfg, rs, episodes=episodes, seed=int(e["seed"]))
            else:
                res = evaluate(run_dir, rs, episodes=episodes, seed=int(e["seed"]))
            d = res.to_dict()
            d["episodes_per_robot"] = {r["robot"]: episodes for r in d["robots"]}
            if merged is None:
                merged = d
            else:
                merged["robots"] += d["robots"]
                merged["episodes_per_robot"].update(d["episodes_per_robot"])
        out[e["tag"]] = merged
        note(f"evaluated {e['tag']}: {len(robots)} robots")
    return out


def _train_eval(job: dict, out: Path, note: Note) -> dict:
    from casnet_warp.api import train
    p = job["params"]
    run_dir = out / "runs" / job["key"]
    cfg = TrainConfig.from_dict({**p["config"], "out": str(run_dir)})
    resumed_from = _checkpoint_step(run_dir)
    if resumed_from is not None:
        note(f"resuming from its checkpoint at step {resumed_from:,}")
    t0 = time.perf_counter()
    conv = p.get("convergence")
    converged = None
    if conv:
        converged = _train_to_convergence(cfg, conv, note)
    else:
        train(cfg.replace(eval_splits=()), resume=True, progress_fn=_progress(note, "train"))
    train_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    evals = _evaluate(run_dir, p.get("eval", []), note)
    eval_s = time.perf_counter() - t1
    extra: dict = {}
    if cfg.policy == "expert" and p.get("eval"):
        extra = _retry_failed_experts(job, out, cfg, evals, note)
    return {"run_dir": str(run_dir), "train_s": train_s, "eval_s": eval_s,
            "steps": _checkpoint_step(run_dir), "resumed_from": resumed_from, "evals": evals,
            "train_wall_total_s": _progress_elapsed(run_dir),
            **({"converged": converged} if conv else {}), **extra}


#: Retries of an Expert that ends below the zero-action baseline on its own robot (a failed
#: training job), each with a new seed; a job's ``params["expert_retries"]`` overrides it.
EXPERT_RETRIES = 2
#: The seed of retry k of a job with seed s: s + k * EXPERT_RETRY_SEED_STEP.
EXPERT_RETRY_SEED_STEP = 1000


def below_zero(evals: dict, zero: dict) -> list[tuple[str, str, float, float]]:
    """(tag, robot, mean return, zero-action mean return) of every robot of ``evals`` (tag ->
    EvalResults dict) whose mean return is below the zero-action policy's in ``zero`` (the same
    entries evaluated with every control 0)."""
    out = []
    for tag, ev in evals.items():
        z = {r["robot"]: float(np.mean(r["returns"])) for r in zero.get(tag, {}).get("robots", [])}
        for r in ev["robots"]:
            m = float(np.mean(r["returns"]))
            if r["robot"] in z and m < z[r["robot"]]:
                out.append((tag, r["robot"], m, z[r["robot"]]))
    return out


def _retry_failed_experts(job: dict, out: Path, cfg: TrainConfig, evals: dict,
                          note: Note) -> dict:
    """Evaluate the zero-action policy on the Expert job's evaluation entries; retrain every
    robot whose Expert ends below it, alone, with a new seed (at most ``EXPERT_RETRIES`` times,
    the job's own per-robot budget and convergence rule) and put the first retry that ends at
    or above it in ``evals`` in place of the failed one. Returns the record's fields:
    ``zero_check`` (tag -> robot -> zero-action mean return) and ``expert_retries`` (per failed
    robot: its return and the zero action's, its attempts (seed, run_dir, return, ok) and
    whether one ``replaced`` it)."""
    from casnet_warp.api import train

    p = job["params"]
    entries = [e for e in p["eval"] if not e.get("per_dof_episodes")]
    zero = _evaluate(Path(cfg.out), entries, note, random_cfg=cfg, baseline="zero")
    check = {tag: {r["robot"]: float(np.mean(r["returns"])) for r in ev["robots"]}
             for tag, ev in zero.items()}
    failed = below_zero(evals, zero)
    if not failed:
        return {"zero_check": check, "expert_retries": []}
    if cfg.algo != "ppo":
        # An off-policy Expert job sizes its replay batch and update ratio for all its robots
        # (experiments.studies.Setup), so one robot alone would not get the same training.
        note(f"{len(failed)} Expert(s) below zero action; retrying is implemented for PPO "
             "Experts only: reported as failed")
        return {"zero_check": check, "expert_retries": [
            {"robot": r, "tag": t, "attempts": [], "replaced": False,
             "note": f"not retried: retrying {cfg.algo} Experts is not supported yet"}
            for t, r, _, _ in failed]}
    n = len(cfg.robots or ()) or 1
    max_retries = int(p.get("expert_retries", EXPERT_RETRIES))
    conv = p.get("convergence")
    log = []
    for tag, robot, ret, z in failed:
        entry = next(e for e in entries if e["tag"] == tag)
        one = {**entry, "robots": [robot]}
        rec = {"robot": robot, "tag": tag, "return": ret, "zero": z, "attempts": [],
               "replaced": False}
        for k in range(1, max_retries + 1):
            seed = int(cfg.seed) + k * EXPERT_RETRY_SEED_STEP
            rdir = out / "runs" / f"{job['key']}-retry{k}-{robot}"
            rcfg = cfg.replace(robots=(robot,), seed=seed, out=str(rdir),
                               total_steps=max(1, int(cfg.total_steps) // n))
            note(f"Expert on {robot} ends at {ret:.1f}, below zero action {z:.1f}: retry {k} "
                 f"with seed {seed}")
            if conv:
                _train_to_convergence(rcfg, conv, note)
            else:
                train(rcfg.replace(eval_splits=()), resume=True,
                      progress_fn=_progress(note, "retry"))
            # a world's episodes depend on its robot's name, the seed and its replica only
            # (casnet_warp.envs.vector), so the robot alone gets the entry's episodes
            ev = _evaluate(rdir, [one], note)[tag]
            m = float(np.mean(ev["robots"][0]["returns"]))
            ok = m >= z
            rec["attempts"].append({"seed": seed, "run_dir": str(rdir), "return": m, "ok": ok})
            if ok:
                evals[tag]["robots"] = [ev["robots"][0] if r["robot"] == robot else r
                                        for r in evals[tag]["robots"]]
                rec["replaced"] = True
                break
        log.append(rec)
    return {"zero_check": check, "expert_retries": log}


def _train_to_convergence(cfg, conv: dict, note: Note) -> bool:
    """Train in rounds (``min_steps`` per robot, then x ``growth``, each resumed from the
    checkpoint) until :func:`return_converged` holds on the run's
    progress.csv or ``max_steps`` (per robot) is reached. Returns whether it converged."""
    from casnet_warp.api import train
    n = len(cfg.robots or ()) or 1
    run_dir = Path(cfg.out)
    steps = int(conv["min_steps"])
    while True:
        train(cfg.replace(eval_splits=(), total_steps=steps * n), resume=True,
              progress_fn=_progress(note, "train"))
        ok = return_converged(_return_history(run_dir), conv["window"], conv["tol"])
        if ok or steps >= int(conv["max_steps"]):
            note(f"{'converged' if ok else 'not converged, at its cap'} after "
                 f"{steps:,} steps per robot")
            return ok
        steps = min(int(conv["max_steps"]), max(steps + 1, int(steps * float(conv["growth"]))))


def _return_history(run_dir: Path) -> list[tuple[int, float]]:
    """(step, rollout/ep_return_mean) rows of a run's progress.csv (rows without a return
    left out); runs that log no episode return (DDPG+HER) give rollout/success_rate."""
    p = run_dir / "progress.csv"
    if not p.is_file():
        return []
    out = []
    with open(p, newline="") as f:
        for row in csv.DictReader(f):
            r = row.get("rollout/ep_return_mean") or row.get("rollout/success_rate")
            s = row.get("time/steps")
            if r not in (None, "") and s not in (None, ""):
                out.append((int(float(s)), float(r)))
    return out


def _checkpoint_step(run_dir: Path) -> int | None:
    from casnet_warp.algos.checkpoint import MANIFEST

    m = run_dir / CHECKPOINT_DIR / MANIFEST
    if not m.is_file():
        return None
    try:
        return int(json.loads(m.read_text())["counters"]["num_steps"])
    except (json.JSONDecodeError, KeyError, TypeError, ValueError):
        return None


def _progress_elapsed(run_dir: Path) -> float | None:
    """Training wall time summed over sessions (progress.csv's last time/elapsed_s)."""
    p = run_dir / "progress.csv"
    if not p.is_file():
        return None
    with open(p, newline="") as f:
        rows = list(csv.DictReader(f))
    try:
        return float(rows[-1]["time/elapsed_s"]) if rows else None
    except (KeyError, ValueError):
        return None


def _random(job: dict, out: Path, note: Note) -> dict:
    p = job["params"]
    cfg = TrainConfig.from_dict({**p["config"], "out": str(out / "runs" / job["key"])})
    t0 = time.perf_counter()
    evals = _evaluate(Path(cfg.out), p["eval"], note, random_cfg=cfg,
                      baseline=p.get("policy", "random"))
    return {"eval_s": time.perf_counter() - t0, "evals": evals}


def _dep_run_dir(out: Path, key: str) -> Path:
    doc = read_job(out, key)
    if doc is None or not doc.get("run_dir"):
        raise RuntimeError(f"job {key} has not finished (no run directory to use)")
    return Path(doc["run_dir"])


def _eval(job: dict, out: Path, note: Note) -> dict:
    p = job["params"]
    run_dir = _dep_run_dir(out, p["run_job"])
    t0 = time.perf_counter()
    evals = _evaluate(run_dir, p["eval"], note)
    return {"run_dir": str(run_dir), "eval_s": time.perf_counter() - t0, "evals": evals}


def _link(job: dict, out: Path, note: Note) -> dict:
    from casnet_warp.safeio import read_json
    from experiments.jobfiles import JobRecordError, check_job_record

    src = Path(job["params"]["source"])
    doc = read_json(src, "job record", error=JobRecordError)  # a regular file, strict JSON
    if not isinstance(doc, dict):
        raise JobRecordError(f"job record {src}: top level must be a JSON object")
    check_job_record(doc, src)
    if doc.get("status") != "done":
        raise RuntimeError(f"{src} is not a finished job")
    note(f"reusing {src} (same configuration, trained by another study)")
    keep = {k: v for k, v in doc.items() if k not in ("status", "key", "kind", "params", "wall_s")}
    # the commit and versions the run was trained with (None where the source predates
    # per-job records), not those of this link
    keep["commit"], keep["versions"] = doc.get("commit"), doc.get("versions")
    return {**keep, "linked_from": str(src)}


#: The authors' retraining (their reacher trainer's ``train_6`` mode, ``1. Reacher/CASNET_Policy``)
#: as separate settings, each a change to our retraining, so that each can be tried alone.
#: Their mode: 150 PPO iterations of 300 steps on Reacher-v60 alone (one env), minibatches of 4
#: steps, one epoch, ``optim.Adam(agent.parameters(), lr=3e-4)`` built anew every iteration
#: (default eps 1e-8), no gradient clipping, the value loss clipped at the policy's clip range
#: (0.2), entropy weight 0 (as ours), and no observation normaliser (ours has one, trained with
#: the base run: frozen is the nearest to theirs; ours keeps updating it on the one robot).
#: Keys: ``hparams`` (PPO overrides; ``minibatch_samples`` becomes ``n_minibatches``),
#: ``worlds`` (per robot), ``fresh_adam``, ``freeze_normalizer``.
AUTHORS_RETRAIN: dict[str, dict] = {
    "one_world": {"worlds": 1},  # the same steps as 150 iterations of 300 steps
    "minibatch_4_one_epoch": {"hparams": {"n_epochs": 1, "minibatch_samples": 4}},
    "lr_3e-4": {"hparams": {"lr": 3e-4}},
    "fresh_adam": {"fresh_adam": True},
    "frozen_normalizer": {"freeze_normalizer": True},
    "no_grad_clip_vf_clip": {"hparams": {"max_grad_norm": 1e6, "clip_range_vf": 0.2,
                                         "adam_eps": 1e-8}},
}
#: Named retraining recipes: ``"ours"`` (the study's: the base run's PPO settings, one Adam for
#: the whole retraining, the normaliser kept updating) and ``"authors"`` (every setting above).
RETRAIN_RECIPES: dict[str, tuple[str, ...]] = {"ours": (), "authors": tuple(AUTHORS_RETRAIN)}


def retrain_settings(recipe: str | list | tuple, worlds: int, n_steps: int) -> dict:
    """What a retraining ``recipe`` changes: a name of :data:`RETRAIN_RECIPES` or a list of
    :data:`AUTHORS_RETRAIN` setting names (applied to ours). ``worlds``: the study's worlds per
    robot; ``n_steps``: the base run's rollout length (4-sample minibatches are counted from
    both). Returns ``{"hparams", "worlds", "fresh_adam", "freeze_normalizer"}``."""
    names = RETRAIN_RECIPES.get(recipe) if isinstance(recipe, str) else recipe
    if names is None or not all(isinstance(n, str) and n in AUTHORS_RETRAIN for n in names):
        raise ValueError(f"retraining recipe {recipe!r}: choose one of "
                         f"{', '.join(RETRAIN_RECIPES)} or a list of settings from "
                         f"{', '.join(AUTHORS_RETRAIN)}")
    out = {"hparams": {}, "worlds": int(worlds), "fresh_adam": False,
           "freeze_normalizer": False}
    for n in names:
        s = AUTHORS_RETRAIN[n]
        out["hparams"].update(s.get("hparams", {}))
        out["worlds"] = int(s.get("worlds", out["worlds"]))
        out["fresh_adam"] = out["fresh_adam"] or bool(s.get("fresh_adam"))
        out["freeze_normalizer"] = out["freeze_normalizer"] or bool(s.get("freeze_normalizer"))
    per = out["hparams"].pop("minibatch_samples", None)
    if per is not None:
        out["hparams"]["n_minibatches"] = max(1, (int(n_steps) * out["worlds"]) // int(per))
    return out


def _retrain(job: dict, out: Path, note: Note) -> dict:
    """Continue the base run's CASNET on ``params["robots"]`` for ``params["steps"]`` steps,
    with ``params["recipe"]`` (:func:`retrain_settings`; absent: ``"ours"``)."""
    p = job["params"]
    base = _dep_run_dir(out, p["base_job"])
    run_dir = out / "runs" / job["key"]
    t0 = time.perf_counter()
    resumed_from = _checkpoint_step(run_dir)
    retrain_run(base, run_dir, list(p["robots"]), int(p["steps"]), int(p["worlds"]),
                p.get("recipe", "ours"), note)
    train_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    evals = _evaluate(run_dir, p["eval"], note)
    return {"run_dir": str(run_dir), "base_run": str(base), "train_s": train_s,
            "eval_s": time.perf_counter() - t1, "steps": _checkpoint_step(run_dir),
            "steps_asked": int(p["steps"]), "resumed_from": resumed_from, "evals": evals}


def retrain_run(base: Path, run_dir: Path, robots: list, steps: int, worlds: int,
                recipe: str | list | tuple = "ours", note: Note | None = None) -> Path:
    """Retrain the CASNET PPO run in ``base`` on ``robots`` for ``steps`` env steps into
    ``run_dir`` (a run directory: config.json, checkpoint), with the networks and observation
    normaliser of the base run and a fresh optimiser; resumes ``run_dir``'s checkpoint."""
    import torch

    from casnet_warp.algos.checkpoint import MANIFEST
    from casnet_warp.algos.utils import adam
    from casnet_warp.api import Progress, load_algorithm, load_run_config
    from casnet_warp.api import make_env as api_make_env

    note = note or (lambda _m: None)
    base_cfg = load_run_config(base)
    if base_cfg.policy != "casnet":
        raise ValueError(f"retraining needs a CASNET run; {base} holds {base_cfg.method}")
    if base_cfg.algo != "ppo":
        raise ValueError("retraining is implemented for PPO runs")
    rs = retrain_settings(recipe, worlds, base_cfg.algo_config().n_steps)
    cfg = base_cfg.replace(robots=tuple(robots), out=str(run_dir), total_steps=int(steps),
                           worlds_per_robot=rs["worlds"], eval_splits=(), time_limit_s=None,
                           hparams={**base_cfg.hparams, **rs["hparams"]})
    ckpt = run_dir / CHECKPOINT_DIR
    torch.set_num_threads(1)  # rollouts; updates: cfg.update_threads()
    env = api_make_env(cfg, cfg.robots, cfg.worlds_per_robot)
    try:
        if (ckpt / MANIFEST).is_file():
            note(f"resuming the retraining at step {_checkpoint_step(run_dir):,}")
            algo = load_algorithm(run_dir, env=env)
        else:
            from casnet_warp.algos.ppo import PPO

            old = load_algorithm(base)
            torch.manual_seed(cfg.seed)
            algo = PPO(env, "casnet", cfg.net, cfg.algo_config(), cfg.seed, None)
            algo.policy.load_state_dict(old.policy.state_dict())
            algo.value.load_state_dict(old.value.state_dict())
            algo.normalizer.load(old.normalizer.state())
            run_dir.mkdir(parents=True, exist_ok=True)
            cfg.resolved().save(run_dir / "config.json")
        algo.update_threads = cfg.update_threads()
        if rs["freeze_normalizer"]:
            # the base run's statistics, unchanged (the authors' network sees raw inputs)
            algo.normalizer.update = lambda _obs: None
        prog = _progress(note, "retrain")
        ac = algo.config

        def callback(s: int, m: dict) -> None:
            prog(Progress("train", s, int(steps), m))
            if rs["fresh_adam"]:  # the authors build their Adam anew before every update
                params = list(algo.policy.parameters()) + list(algo.value.parameters())
                algo.optimizer = adam(params, lr=ac.lr, eps=ac.adam_eps)

        algo.learn(int(steps), callback=callback, checkpoint_dir=ckpt,
                   checkpoint_every=cfg.checkpoint_every)
        algo.save(ckpt)
    finally:
        env.close()
    return run_dir


def _profile(job: dict, out: Path, note: Note) -> dict:
    p = job["params"]
    tmp = out / "runs" / job["key"]
    if tmp.exists():
        shutil.rmtree(tmp)
    res = profile_training(p["config"], iterations=int(p["iterations"]))
    note(f"profiled {res['iterations']} iterations: " + ", ".join(
        f"{k} {v:.0%}" for k, v in res["fractions"].items()))
    return {"breakdown": res}


KINDS: dict[str, Callable[[dict, Path, Note], dict]] = {
    "train_eval": _train_eval,
    "random": _random,
    "eval": _eval,
    "retrain": _retrain,
    "link": _link,
    "profile": _profile,
}


def job_cpus(job: dict) -> int:
    """CPUs a job needs: its training config's torch ``threads`` (1 unless the study sets
    more), the same number :func:`execute` gives torch."""
    cfg = job.get("params", {}).get("config") or {}
    threads = cfg.get("threads")  # None: the learner's default, one thread
    try:
        return max(1, int(threads)) if threads is not None else 1
    except (TypeError, ValueError):
        return 1


def return_converged(history: list[tuple[int, float]], window: float = 0.1,
                     tol: float = 0.01) -> bool:
    """The convergence rule of the Experts' budgets: with S the last step of ``history``
    (step, mean training return) rows, the mean return over the last ``window`` x S steps
    improved on the mean over the ``window`` x S steps before it by less than ``tol`` of the
    latter's magnitude (a drop counts as converged). False while either window is empty."""
    if not history:
        return False
    S = max(s for s, _ in history)
    w = window * S
    last = [r for s, r in history if s > S - w]
    prev = [r for s, r in history if S - 2 * w < s <= S - w]
    if not last or not prev:
        return False
    a, b = float(np.mean(last)), float(np.mean(prev))
    return (a - b) < tol * max(abs(b), 1e-9)


# ----------------------------------------------------------------------------------------------
# Running a job in a worker process


def worker_init(threads: int = 1) -> None:
    # One core per job unless its config asks for more threads (job_cpus,
    # also the CPUs a Ray task reserves): the networks are small and the simulators
    # single-threaded, so two jobs fill the two cores; more threads per job only contend
    # (casnet_warp.config, threads).
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(threads)
    # torch and Warp load here, in the worker, not when a study's parent imports this module
    import torch

    from casnet_warp.safeio import keep_mujoco_log_out
    from casnet_warp.warpinit import init_warp

    keep_mujoco_log_out()  # workers run in the user's current directory too
    torch.set_num_threads(threads)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:  # already set in this process
        pass
    init_warp()


def execute(job: dict, out: str, q: Any) -> dict:
    """Run one job in a worker process; returns its result document (also written to disk)."""
    worker_init(job_cpus(job))
    outp = Path(out)
    t0 = time.perf_counter()
    # The commit as the job starts: the code it imports is this commit's, whatever is
    # committed while it runs (a worker that ran an earlier job keeps the modules that job
    # imported; the pool starts one worker per job slot).
    commit = git_commit()

    def note(msg: str) -> None:
        if q is not None:
            try:
                q.put_nowait(f"  {job['key']}: {msg}")
            except Exception:  # noqa: BLE001 - a full or closed queue must not stop training
                pass

    result = KINDS[job["kind"]](job, outp, note)
    # Provenance of this job itself (a study's jobs can span commits); a linked job keeps its
    # source's (``result`` carries them, and they win over this process's).
    doc = {"status": "done", "key": job["key"], "kind": job["kind"], "params": job["params"],
           "wall_s": time.perf_counter() - t0, "commit": commit, "versions": versions(),
           "finished": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime()), **result}
    write_json(job_path(outp, job["key"]), doc)
    return doc
