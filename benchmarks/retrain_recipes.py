"""Which setting of the authors' 6-DOF retraining keeps the earlier reachers' returns?

The new-DOF study retrains CASNET on Reacher-v60 alone with 1.5 % of the training steps and
measures the loss on the 15 earlier reachers. The authors' code (their reacher trainer's
``train_6`` mode) retrains differently in six ways (``experiments.jobs.AUTHORS_RETRAIN``);
this script trains one base CASNET (short: ``--base-steps``), then retrains copies of it with
our recipe, the authors' recipe and ours with each of their settings alone, all on the same
robot with the same steps, and prints each one's loss on the earlier reachers in the paper's
unit (mean over the robots of 100 (R_before - R_after) / |R_before|) and its change on
Reacher-v60.

    nice -n 10 python benchmarks/retrain_recipes.py --out /tmp/retrain  # ~20 min of one core
    python benchmarks/retrain_recipes.py --out /tmp/retrain --report-only

One base run and one retraining per recipe (``--seeds`` for more): a screen for the setting
that matters, not a measurement with an interval. Output: ``<out>/results.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from casnet_warp.config import TUNED_HPARAMS, TrainConfig
from experiments.jobs import AUTHORS_RETRAIN, retrain_run, worker_init
from robots import registry

RETRAIN_ROBOT = "Reacher-v60"


def _returns(run: Path, robots: list[str], episodes: int) -> dict[str, float]:
    from casnet_warp.api import evaluate

    res = evaluate(run, robots, episodes=episodes, seed=12345)
    return {r.robot: float(np.mean(r.returns)) for r in res.robots}


def _loss(before: dict, after: dict, names: list[str]) -> float:
    return float(np.mean([100.0 * (before[n] - after[n]) / abs(before[n]) for n in names]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--base-steps", type=int, default=300_000)
    ap.add_argument("--retrain-steps", type=int, default=45_000,
                    help="the study's and the authors' retraining data (150 x 300 steps)")
    ap.add_argument("--worlds", type=int, default=8)
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--recipes", nargs="+", default=None,
                    help="names: ours, authors, or +SETTING (ours with one of the authors' "
                         "settings); default: all")
    ap.add_argument("--report-only", action="store_true")
    args = ap.parse_args()
    fam = registry.family("reacher")
    earlier = [r.name for r in fam.train] + [r.name for r in fam.test]
    recipes = args.recipes or (["ours", "authors"] + [f"+{k}" for k in AUTHORS_RETRAIN])
    path = args.out / "results.json"
    doc = json.loads(path.read_text()) if path.is_file() else {"runs": {}}
    if not args.report_only:
        worker_init(1)
        from casnet_warp.api import train

        for seed in args.seeds:
            base = args.out / f"base-s{seed}"
            key = f"base-s{seed}"
            if key not in doc["runs"]:
                t0 = time.perf_counter()
                cfg = TrainConfig(family="reacher", algo="ppo", policy="casnet", seed=seed,
                                  total_steps=args.base_steps, worlds_per_robot=args.worlds,
                                  hparams=dict(TUNED_HPARAMS["reacher"]), out=str(base),
                                  eval_splits=())
                train(cfg, resume=True)
                doc["runs"][key] = {"returns": _returns(base, earlier + [RETRAIN_ROBOT],
                                                        args.episodes),
                                    "wall_s": time.perf_counter() - t0}
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(json.dumps(doc, indent=1))
            for rec in recipes:
                rkey = f"{rec}-s{seed}"
                if rkey in doc["runs"]:
                    continue
                recipe = [rec[1:]] if rec.startswith("+") else rec
                t0 = time.perf_counter()
                run = retrain_run(base, args.out / rkey, [RETRAIN_ROBOT], args.retrain_steps,
                                  args.worlds, recipe)
                train_s = time.perf_counter() - t0
                doc["runs"][rkey] = {"returns": _returns(run, earlier + [RETRAIN_ROBOT],
                                                         args.episodes),
                                     "train_s": train_s, "wall_s": time.perf_counter() - t0}
                path.write_text(json.dumps(doc, indent=1))
                print(f"{rkey}: done in {time.perf_counter() - t0:.0f} s", flush=True)
    doc["args"] = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1))
    print("| recipe | seed | loss on the 15 earlier reachers, % of return | "
          "Reacher-v60 return before -> after | retraining s |")
    print("|---|---:|---:|---|---:|")
    for seed in args.seeds:
        b = doc["runs"].get(f"base-s{seed}")
        if b is None:
            continue
        for rec in recipes:
            r = doc["runs"].get(f"{rec}-s{seed}")
            if r is None:
                continue
            print(f"| {rec} | {seed} | {_loss(b['returns'], r['returns'], earlier):+.1f} | "
                  f"{b['returns'][RETRAIN_ROBOT]:.1f} -> {r['returns'][RETRAIN_ROBOT]:.1f} | "
                  f"{r['train_s']:.0f} |")


if __name__ == "__main__":
    main()
