"""SHAC and APG against a strong PPO on the reacher family: every method trained until its
return stops improving, over several seeds; env steps and wall time to a common target, with
95 % intervals over the seeds.

    python benchmarks/shac_vs_ppo.py                       # 3 seeds, about 1.5 h on 2 cores
    python benchmarks/shac_vs_ppo.py --seeds 0 --quick     # smoke run, about a minute
    python benchmarks/shac_vs_ppo.py --report-only         # table again from results.json

Why this and not ``model_based.py --part rl``: that run's target is the final return of PPO
with the paper's settings (one epoch of 4 minibatches per rollout), which ends near standing
still, so its ratio says little. Here:

* PPO uses the tuned settings of the quickstart and the studies
  (``casnet_warp.config.TUNED_HPARAMS["reacher"]``: 4 epochs x 16 minibatches, lr 1e-3);
  SHAC and APG their defaults (``casnet_warp.algos.shac``).
* Each method trains until its evaluation return stops improving: evaluations on a linear grid
  (``--grid`` points over the cap) plus log-spaced early ones; after ``--min-frac`` of its cap,
  training stops at the first grid evaluation where, for the second grid evaluation running,
  the mean return over the last ``--window`` of the steps so far improved on the mean over the
  window before it by less than ``--tol`` of its magnitude (``experiments.jobs.
  return_converged``, the rule of the studies' Experts); else at the cap. The run records which.
  A method named in ``--until-plateau`` (default: PPO) is not stopped by its cap: past the cap
  it keeps training and evaluating every grid spacing until the same rule holds, up to a
  safety ceiling of ``--ceiling`` x its cap (default 4; a run that reaches it is recorded as
  stopped by the ``ceiling``, not by a plateau).
* A method's final return is the mean of its evaluations in the last ``--window`` of its
  training (one evaluation dips; the plateau does not).
* Target: standing still's return plus ``--fraction`` (default 0.95; 0.5, 0.8 and 0.9 are
  printed too) of the gap from standing still to the best method's final return, averaged over
  seeds.
  One target for every seed and method.
* Per seed, a method's steps (world-steps simulated, summed over worlds) and training wall time
  (evaluations excluded, kernels compiled before anything is timed) at its first evaluation at
  or above the target. The resolution is the evaluation spacing (cap / ``--grid`` after the
  early points: 100 k steps for PPO, 50 k for SHAC and 20 k for APG at the default caps;
  the callback runs once per iteration, PPO's ``300 x worlds`` steps, SHAC's
  ``32 x worlds``), so a ratio can be off by up to one spacing on either side.
* Ratios PPO / SHAC and PPO / APG per seed; over seeds the geometric mean with a 95 % interval
  (Student t on the log ratios; one seed: no interval). A method that never reaches the target
  in a seed makes that seed's ratio a bound (``>`` the cap over the other's steps), reported as
  such and left out of the interval.

Every evaluation runs the same fixed episodes (``--eval-worlds`` per robot, one seed,
deterministic actions). Output: ``table.md``, ``results.json`` (every curve) and
``curves.png`` in ``--out`` (default ``results/shac_vs_ppo``; with ``--quick``
``runs/benchmarks/shac_vs_ppo_quick``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

# the checkout this script lives in, ahead of whatever copy is installed
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from model_based import (  # noqa: E402
    DEFAULT_ROBOTS,
    evaluate,
    make_env,
    style_return_axes,
    warmup,
)

METHODS = ("ppo", "shac", "apg")
FRACTIONS = (0.5, 0.8, 0.9, 0.95)


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    p.add_argument("--robots", default=",".join(DEFAULT_ROBOTS))
    p.add_argument("--worlds", type=int, default=24, help="training worlds per robot")
    p.add_argument("--eval-worlds", type=int, default=8, help="evaluation worlds per robot")
    p.add_argument("--cap", nargs="*", default=[],
                   help="env-step caps (default ppo=3000000 shac=1500000 apg=600000)")
    p.add_argument("--grid", type=int, default=30, help="linear-grid evaluations over a cap")
    p.add_argument("--early", type=int, default=10, help="log-spaced early evaluations")
    p.add_argument("--min-frac", type=float, default=0.25,
                   help="no plateau stop before this fraction of the cap")
    p.add_argument("--window", type=float, default=0.25)
    p.add_argument("--tol", type=float, default=0.01)
    p.add_argument("--until-plateau", nargs="*", choices=METHODS, default=["ppo"],
                   help="methods trained past their cap until the plateau rule holds")
    p.add_argument("--ceiling", type=float, default=4.0,
                   help="--until-plateau methods: stop at this multiple of the cap regardless")
    p.add_argument("--fraction", type=float, default=0.95,
                   help="target: this fraction of the gap from standing still to the best")
    p.add_argument("--quick", action="store_true", help="smoke run (tiny caps, 2 robots)")
    p.add_argument("--out", default=None,
                   help="results/shac_vs_ppo (--quick: runs/benchmarks/shac_vs_ppo_quick, so a "
                   "smoke run never touches the committed results)")
    p.add_argument("--report-only", action="store_true")
    a = p.parse_args(argv)
    caps = {"ppo": 3_000_000, "shac": 1_500_000, "apg": 600_000}
    if a.quick:
        caps = {"ppo": 4 * 300 * 4 * 2, "shac": 12 * 32 * 4 * 2, "apg": 4 * 300 * 4 * 2}
        a.worlds, a.eval_worlds, a.grid, a.early = 4, 2, 4, 2
        a.robots = "Reacher-v10,Reacher-v20"
    for item in a.cap:
        k, _, v = item.partition("=")
        if k not in caps or not v.isdigit():
            p.error(f"--cap takes method=steps with method in {METHODS}, got {item!r}")
        caps[k] = int(v)
    a.caps = caps
    if a.out is None:
        a.out = "runs/benchmarks/shac_vs_ppo_quick" if a.quick else "results/shac_vs_ppo"
    return a


def make_algo(name: str, env, seed: int):
    from casnet_warp.algos.ppo import PPO, PPOConfig
    from casnet_warp.algos.shac import APG, SHAC
    from casnet_warp.config import TUNED_HPARAMS

    if name == "ppo":
        return PPO(env, config=PPOConfig(**TUNED_HPARAMS["reacher"]), seed=seed)
    return {"shac": SHAC, "apg": APG}[name](env, seed=seed)


def eval_points(cap: int, grid: int, early: int) -> list[int]:
    """Steps at which to evaluate: ``grid`` evenly spaced to the cap, ``early`` log-spaced
    below the first grid point."""
    g = [int(round(cap * (i + 1) / grid)) for i in range(grid)]
    e = np.geomspace(max(g[0] / 100, 1), g[0], early + 1)[:-1].astype(int) if early else []
    return sorted(set(int(x) for x in e) | set(g))


def train_to_plateau(name, algo, cap, ev_env, args, log) -> dict:
    """Train ``algo`` until its evaluation return stops improving (module docstring) or the
    cap; the curve [(steps, train_wall_s, return)] and why it stopped."""
    from experiments.jobs import return_converged

    points = eval_points(cap, args.grid, args.early)
    grid_step = cap / args.grid
    past_cap = name in getattr(args, "until_plateau", ())
    # the cap is a soft one for --until-plateau methods: grid evaluations go on past it
    ceiling = int(round(cap * float(getattr(args, "ceiling", 4.0)))) if past_cap else cap
    curve = [(0, 0.0, evaluate(ev_env, algo.predict))]
    st = {"train_s": 0.0, "t": time.perf_counter(), "streak": 0,
          "stop": "ceiling" if past_cap else "cap"}

    def cb(step, metrics):
        st["train_s"] += time.perf_counter() - st["t"]
        if points and step >= points[0] or step >= ceiling:
            on_grid = any(p >= grid_step * 0.999 for p in points if p <= step)
            while points and points[0] <= step:
                points.pop(0)
            if past_cap and not points and step < ceiling:
                points.append(min(ceiling, int(round(step + grid_step))))
            ret = evaluate(ev_env, algo.predict)
            curve.append((step, st["train_s"], ret))
            log(f"  {name:4s} {step:>9,d} steps {st['train_s']:7.1f} s  return {ret:8.2f}")
            if on_grid and step >= args.min_frac * cap:
                hist = [(s, r) for s, _, r in curve if s > 0]
                st["streak"] = st["streak"] + 1 if return_converged(
                    hist, args.window, args.tol) else 0
                if st["streak"] >= 2:
                    st["stop"] = "plateau"
                    return False
        st["t"] = time.perf_counter()
        return True

    algo.learn(ceiling, callback=cb)
    if curve[-1][0] != algo.num_steps:
        curve.append((algo.num_steps, st["train_s"], evaluate(ev_env, algo.predict)))
    S = curve[-1][0]
    final = float(np.mean([r for s, _, r in curve if s > (1 - args.window) * S]))
    return {"curve": curve, "stop": st["stop"], "cap": int(cap), "steps": S,
            "train_s": st["train_s"], "final": final,
            **({"ceiling": ceiling} if past_cap else {})}


def first_reaching(curve, target):
    for steps, wall, ret in curve:
        if ret >= target:
            return {"steps": int(steps), "wall_s": float(wall), "return": float(ret)}
    return None


def log_interval(ratios: list[float]) -> tuple[float, float, float] | None:
    """Geometric mean and 95 % Student-t interval of ratios (None for none; no interval for
    one)."""
    if not ratios:
        return None
    x = np.log(np.asarray(ratios, dtype=float))
    m = float(x.mean())
    if len(x) < 2:
        return math.exp(m), float("nan"), float("nan")
    from scipy import stats

    h = float(stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x)))
    return math.exp(m), math.exp(m - h), math.exp(m + h)


def summarise(res: dict, fraction: float) -> dict:
    """Target, per-seed hits and the ratios at ``fraction`` of the gap."""
    methods = [m for m in METHODS if m in res["runs"]]
    seeds = sorted({int(s) for m in methods for s in res["runs"][m]})
    finals = {m: float(np.mean([res["runs"][m][str(s)]["final"] for s in seeds
                                if str(s) in res["runs"][m]])) for m in methods}
    best = max(finals, key=finals.get)
    idle = res["idle_return"]
    target = idle + fraction * (finals[best] - idle)
    hits = {m: {s: first_reaching(res["runs"][m][str(s)]["curve"], target)
                for s in seeds if str(s) in res["runs"][m]} for m in methods}
    ratios = {}
    for m in methods:
        if m == "ppo" or "ppo" not in methods:
            continue
        per, bounds, upper = {}, {}, {}
        for s in seeds:
            p, h = hits["ppo"].get(s), hits[m].get(s)
            run_p = res["runs"]["ppo"].get(str(s))
            if run_p is None:
                continue
            if h is None:  # m never reached it: the ratio is at most PPO's steps over m's
                if p is not None:
                    run_m = res["runs"][m][str(s)]
                    upper[s] = {"env_steps": p["steps"] / max(run_m["steps"], 1),
                                "wall_time": p["wall_s"] / max(run_m["train_s"], 1e-9),
                                "stop": run_m["stop"]}
                continue
            if p is None:  # PPO never reached it: the ratio is at least its steps over m's
                bounds[s] = {"env_steps": run_p["steps"] / max(h["steps"], 1),
                             "wall_time": run_p["train_s"] / max(h["wall_s"], 1e-9)}
            elif h["steps"] > 0:
                per[s] = {"env_steps": p["steps"] / h["steps"],
                          "wall_time": p["wall_s"] / max(h["wall_s"], 1e-9)}
        ratios[m] = {"per_seed": per, "lower_bounds": bounds, "upper_bounds": upper,
                     "env_steps": log_interval([v["env_steps"] for v in per.values()]),
                     "wall_time": log_interval([v["wall_time"] for v in per.values()])}
    return {"fraction": fraction, "finals": finals, "best": best, "target": target,
            "hits": hits, "ratios": ratios}


def _fmt_ratio(iv) -> str:
    if iv is None:
        return "-"
    g, lo, hi = iv
    if math.isnan(lo):
        return f"{g:.1f}x"
    return f"{g:.1f}x [{lo:.1f}, {hi:.1f}]"


def _commits(res: dict) -> str:
    """Which commit ran which method (each run records its own)."""
    by = {}
    for m in METHODS:
        for run in res["runs"].get(m, {}).values():
            by.setdefault(run.get("commit", res.get("commit", "?")), set()).add(m.upper())
    if len(by) == 1:
        return f"Commit {next(iter(by))}."
    return "Runs span commits: " + "; ".join(
        f"{', '.join(sorted(ms))} at {c}" for c, ms in sorted(by.items())) + "."


def report(res: dict, fraction: float) -> str:
    methods = [m for m in METHODS if m in res["runs"]]
    seeds = sorted({int(s) for m in methods for s in res["runs"][m]})
    main = summarise(res, fraction)
    L = ["# SHAC and APG against a strong PPO (reachers)", "",
         "Written by `python benchmarks/shac_vs_ppo.py` (module docstring: settings, stopping "
         "rule, target, intervals). Robots " + ", ".join(res["robots"]) +
         f", {res['worlds']} training worlds each; {res['eval_worlds']} evaluation worlds per "
         f"robot; seeds {', '.join(map(str, seeds))}. Standing still (zero action) returns "
         f"{res['idle_return']:.2f}. " + _commits(res), "",
         "| method | settings | final return (mean ± std over seeds) | steps trained | stopped "
         "by | train wall s |", "|---|---|---:|---:|---|---:|"]
    settings = {"ppo": "tuned (4 epochs x 16 minibatches, lr 1e-3)",
                "shac": "defaults (horizon 32)", "apg": "defaults (whole episode)"}
    for m in methods:
        runs = [res["runs"][m][str(s)] for s in seeds if str(s) in res["runs"][m]]
        f = [r["final"] for r in runs]
        stops = ", ".join(r["stop"] + (f" ({r['cap']:,})" if r["stop"] == "cap" and "cap" in r
                                      else f" ({r['ceiling']:,})" if r["stop"] == "ceiling"
                                      else "") for r in runs)
        L.append(f"| {m.upper()} | {settings[m]} | {np.mean(f):.2f} ± {np.std(f):.2f} | "
                 f"{', '.join(format(r['steps'], ',') for r in runs)} | {stops} | "
                 f"{', '.join(format(r['train_s'], '.0f') for r in runs)} |")
    L += ["", f"Best method: {main['best'].upper()} ({main['finals'][main['best']]:.2f}). "
          "Targets = standing still + f x (best - standing still):", "",
          "| f | target | " + " | ".join(f"{m.upper()} steps to target (per seed)"
                                       for m in methods) + " | " +
          " | ".join(f"PPO / {m.upper()} env steps | PPO / {m.upper()} wall time"
                     for m in methods if m != "ppo") + " |",
          "|---:|---:|" + "---:|" * (len(methods) + 2 * (len(methods) - 1))]
    for fr in sorted(set(FRACTIONS) | {fraction}):
        s = summarise(res, fr)
        cells = []
        for m in methods:
            cells.append(", ".join(f"{h['steps']:,}" if h else "not reached"
                                   for h in s["hits"][m].values()))
        for m in methods:
            if m == "ppo":
                continue
            r = s["ratios"][m]
            b, u = r["lower_bounds"], r["upper_bounds"]
            extra, extraw = "", ""
            if b:
                extra += f"; >{min(v['env_steps'] for v in b.values()):.1f}x on {len(b)} seed(s)"
                extraw += f"; >{min(v['wall_time'] for v in b.values()):.1f}x on {len(b)} seed(s)"
            capped = {k: v for k, v in u.items() if v.get("stop") != "plateau"}
            if capped:
                n = len(capped)
                extra += f"; <{max(v['env_steps'] for v in capped.values()):.2f}x on {n} seed(s)"
                extraw += f"; <{max(v['wall_time'] for v in capped.values()):.2f}x on {n} seed(s)"
            if len(u) > len(capped):
                never = f"; {m.upper()} never (plateaued below) on {len(u) - len(capped)} seed(s)"
                extra += never
                extraw += never
            for iv, ext in ((r["env_steps"], extra), (r["wall_time"], extraw)):
                cell = _fmt_ratio(iv) + ext
                cells.append(cell[3:] if cell.startswith("-; ") else cell)
        L.append(f"| {fr:g} | {s['target']:.2f} | " + " | ".join(cells) + " |")
    L += ["", "Ratios: geometric mean over seeds with a 95 % Student-t interval on the log "
          "ratios over the seeds where both reached the target; `>` marks seeds where only "
          "the other method did (bound: PPO's steps trained over its steps to target), `<` "
          "seeds where only PPO did and the other stopped at its cap (bound: PPO's steps to "
          "target over the other's steps trained); \"never\": only PPO did and the other "
          "stopped on its plateau below the target. All three are left out of the interval.",
          "", "![](curves.png)", ""]
    return "\n".join(L)


def plot(res: dict, target: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    colors = {"ppo": "tab:blue", "shac": "tab:red", "apg": "tab:green"}
    for m, runs in res["runs"].items():
        for i, (_, run) in enumerate(sorted(runs.items())):
            s, w, r = zip(*run["curve"], strict=True)
            lab = m.upper() if i == 0 else None
            axes[0].plot(np.maximum(s, 1), r, "-", lw=1, color=colors[m], label=lab)
            axes[1].plot(w, r, "-", lw=1, color=colors[m], label=lab)
    style_return_axes(axes, target, "target", res["idle_return"], wall_log=True)
    fig.suptitle("CASNET on " + ", ".join(res["robots"]) + ": SHAC / APG vs tuned PPO, "
                 "one line per seed")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    args = parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "results.json"
    res = json.loads(path.read_text()) if path.exists() else None
    if not args.report_only:
        torch.set_num_threads(1)
        from experiments.provenance import git_commit, versions

        robots = [r.strip() for r in args.robots.split(",") if r.strip()]
        if res is None or res.get("robots") != robots or res.get("worlds") != args.worlds:
            res = {"robots": robots, "worlds": args.worlds, "eval_worlds": args.eval_worlds,
                   "caps": args.caps, "runs": {}}
        warmup(robots)
        ev = make_env(robots, args.eval_worlds)
        res["idle_return"] = evaluate(ev, lambda o: torch.zeros(o.batch_size, ev.max_actuators))
        res["rule"] = {"grid": args.grid, "early": args.early, "min_frac": args.min_frac,
                       "window": args.window, "tol": args.tol}
        res.update({"commit": git_commit(), "versions": versions()})

        def log(msg):
            print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)

        log(f"robots {robots}; standing still {res['idle_return']:.2f}")
        for seed in args.seeds:
            for m in args.methods:
                log(f"{m} seed {seed}: cap {args.caps[m]:,} env steps")
                algo = make_algo(m, make_env(robots, args.worlds), seed)
                run = train_to_plateau(m, algo, args.caps[m], ev, args, log)
                log(f"  {m} seed {seed}: final {run['final']:.2f} after {run['steps']:,} "
                    f"steps ({run['stop']})")
                run["commit"] = res["commit"]
                res["runs"].setdefault(m, {})[str(seed)] = run
                res["caps"][m] = args.caps[m]
                path.write_text(json.dumps(res, indent=1))
    if res is None:
        print(f"no {path}: run without --report-only first", file=sys.stderr)
        return 1
    res["summary"] = summarise(res, args.fraction)
    path.write_text(json.dumps(res, indent=1, default=lambda o: None))
    text = report(res, args.fraction)
    (out / "table.md").write_text(text)
    plot(res, res["summary"]["target"], out / "curves.png")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
