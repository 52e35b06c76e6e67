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

__all__ = ["KINDS", "execute", "job_cpus", "resolve_robot_list", "return_converged"]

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
    return {"run_dir": str(run_dir), "train_s": train_s, "eval_s": time.perf_counter() - t1,
            "steps": _checkpoint_step(run_dir), "resumed_from": resumed_from, "evals": evals,
            "train_wall_total_s": _progress_elapsed(run_dir),
            **({"converged": converged} if conv else {})}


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
    src = Path(job["params"]["source"])
    doc = json.loads(src.read_text())
    if doc.get("status") != "done":
        raise RuntimeError(f"{src} is not a finished job")
    note(f"reusing {src} (same configuration, trained by another study)")
    keep = {k: v for k, v in doc.items() if k not in ("status", "key", "kind", "params", "wall_s")}
    # the commit and versions the run was trained with (None where the source predates
    # per-job records), not those of this link
    keep["commit"], keep["versions"] = doc.get("commit"), doc.get("versions")
    return {**keep, "linked_from": str(src)}


def _retrain(job: dict, out: Path, note: Note) -> dict:
    """Continue the base run's CASNET on ``params["robots"]`` for ``params["steps"]`` steps."""
    import torch

    from casnet_warp.algos.checkpoint import MANIFEST
    from casnet_warp.api import Progress, load_algorithm, load_run_config
    from casnet_warp.api import make_env as api_make_env

    p = job["params"]
    base = _dep_run_dir(out, p["base_job"])
    run_dir = out / "runs" / job["key"]
    base_cfg = load_run_config(base)
    if base_cfg.policy != "casnet":
        raise ValueError(f"retraining needs a CASNET run; {base} holds {base_cfg.method}")
    robots = tuple(p["robots"])
    cfg = base_cfg.replace(robots=robots, out=str(run_dir), total_steps=int(p["steps"]),
                           worlds_per_robot=int(p["worlds"]), eval_splits=(), time_limit_s=None)
    ckpt = run_dir / CHECKPOINT_DIR
    t0 = time.perf_counter()
    resumed_from = _checkpoint_step(run_dir)
    torch.set_num_threads(1)  # rollouts; updates: cfg.update_threads()
    env = api_make_env(cfg, robots, cfg.worlds_per_robot)
    try:
        if (ckpt / MANIFEST).is_file():
            note(f"resuming the retraining at step {resumed_from:,}")
            algo = load_algorithm(run_dir, env=env)
        else:
            from casnet_warp.algos.ppo import PPO

            if base_cfg.algo != "ppo":
                raise ValueError("retraining is implemented for PPO runs")
            old = load_algorithm(base)
            torch.manual_seed(cfg.seed)
            algo = PPO(env, "casnet", cfg.net, cfg.algo_config(), cfg.seed, None)
            algo.policy.load_state_dict(old.policy.state_dict())
            algo.value.load_state_dict(old.value.state_dict())
            algo.normalizer.load(old.normalizer.state())
            run_dir.mkdir(parents=True, exist_ok=True)
            cfg.resolved().save(run_dir / "config.json")
        algo.update_threads = cfg.update_threads()
        prog = _progress(note, "retrain")
        algo.learn(int(p["steps"]),
                   callback=lambda s, m: prog(Progress("train", s, int(p["steps"]), m)),
                   checkpoint_dir=ckpt, checkpoint_every=cfg.checkpoint_every)
        algo.save(ckpt)
    finally:
        env.close()
    train_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    evals = _evaluate(run_dir, p["eval"], note)
    return {"run_dir": str(run_dir), "base_run": str(base), "train_s": train_s,
            "eval_s": time.perf_counter() - t1, "steps": _checkpoint_step(run_dir),
            "steps_asked": int(p["steps"]), "resumed_from": resumed_from, "evals": evals}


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

    from casnet_warp.warpinit import init_warp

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
