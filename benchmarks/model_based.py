"""Model-based learning on the reacher family: SHAC, APG and PPO to the same return, in one
run; then morphology identification of held-out robots and a CASNET policy conditioned on the
identified morphology. Prints tables and ratios, writes a plot and a JSON of every number.

    python benchmarks/model_based.py                 # default run: about 4-5 min on 2 cores
    python benchmarks/model_based.py --quick         # smoke run: well under a minute
    python benchmarks/model_based.py --part identify --identify all   # identification table
    python benchmarks/model_based.py --part ablation  # joint data only; L-BFGS / Adam vs LM

Part 1 (``rl``). One CASNET policy for the training reachers ``--robots`` (default Reacher-v10,
-v20, -v30, ``--worlds`` worlds each, the paper's task: 300 steps, reward -distance -
mean(ctrl^2)), trained by

* PPO (casnet_warp.algos.ppo, the paper's hyperparameters) for ``--ppo-steps`` env steps;
* SHAC (casnet_warp.algos.shac, windows of 32 steps through the differentiable Warp
  simulator, TD(lambda) critic) for ``--shac-steps``;
* APG (whole-episode backpropagation, no critic) for ``--apg-steps``.

Every algorithm is evaluated on the same fixed episodes (``--eval-worlds`` per robot, one seed,
deterministic actions) at ~``--evals`` log-spaced points of its budget. Kernels are compiled
before anything is timed. The target is PPO's final
return (mean of its last two evaluations); for each algorithm the benchmark reports the env
steps (world-steps simulated, summed over worlds) and the training wall time (evaluations
excluded) at its first evaluation at or above the target, and the ratios PPO / SHAC and
PPO / APG. Wall times on a shared machine are noisy; env steps are exact.

Part 2 (``identify``). For held-out robots (test split): 1 s of MuJoCo C data under a random
multisine excitation, identification of link lengths, damping and gear through the Warp
simulator from a start 25 % off (random sign per value); the largest relative error of each
parameter over the robot's links, on the clean recording and on the same recording with
Gaussian sensor noise (``--noise``). Then the SHAC policy of part 1 runs on held-out 2-DOF
reachers with observations describing the true, the identified and the initial (25 % off)
morphology.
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

DEFAULT_ROBOTS = ["Reacher-v10", "Reacher-v20", "Reacher-v30"]
DEFAULT_IDENTIFY = ["Reacher-v11", "Reacher-v21", "Reacher-v31", "Manipulator-v5-80"]


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="smoke run (tiny budgets)")
    p.add_argument("--part", choices=("all", "rl", "identify", "ablation"), default="all",
                   help="all = rl + identify; ablation: what joint data alone and gradient "
                   "descent give (about 4 min)")
    p.add_argument("--robots", default=",".join(DEFAULT_ROBOTS))
    p.add_argument("--worlds", type=int, default=24, help="training worlds per robot")
    p.add_argument("--eval-worlds", type=int, default=8, help="evaluation worlds per robot")
    p.add_argument("--ppo-steps", type=int, default=1_200_000)
    p.add_argument("--shac-steps", type=int, default=120_000)
    p.add_argument("--apg-steps", type=int, default=150_000)
    p.add_argument("--evals", type=int, default=16, help="evaluations per algorithm (about)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--identify", default=",".join(DEFAULT_IDENTIFY),
                   help="held-out robots to identify, comma-separated, or 'all' (every test "
                   "reacher and 5 test manipulators of each DOF)")
    p.add_argument("--identify-steps", type=int, default=100, help="LM iterations at most")
    p.add_argument("--noise", type=float, nargs=3, default=(1e-3, 1e-2, 1e-3),
                   metavar=("QPOS", "QVEL", "SITE"),
                   help="sensor-noise std of the noisy identification rows (rad, rad/s, m)")
    p.add_argument("--clean-only", action="store_true", help="no noisy identification rows")
    p.add_argument("--out", default="runs/benchmarks/model_based",
                   help="folder for the plot and the JSON")
    a = p.parse_args(argv)
    if a.quick:
        a.ppo_steps, a.shac_steps, a.apg_steps = 2 * 300 * 8 * 3, 8 * 32 * 8, 2 * 300 * 8
        a.worlds, a.eval_worlds, a.evals = 8, 2, 3
        a.robots = "Reacher-v10,Reacher-v20"
        a.identify = "Reacher-v21"
        a.identify_steps = 12
    return a


# ----------------------------------------------------------------------------------------------
# Part 1


def make_env(robots, worlds, seed=None):
    from casnet_warp.envs import FamilyVecEnv

    return FamilyVecEnv(robots, worlds, backend="warp", seed=seed)


def evaluate(env, act, seed=12345) -> float:
    """Mean return of one episode per world, deterministic actions."""
    from casnet_warp.envs.rollout import first_episode_totals

    return float(first_episode_totals(env, act, seed=seed).returns.mean())


def run_algo(name, algo, budget, ev_env, n_evals, log):
    """Train to ``budget`` env steps, evaluating at ~``n_evals`` log-spaced points (dense
    early, where SHAC crosses the target); returns the curve [(steps, train_wall_s, return)]
    (training wall time excludes the evaluations)."""
    curve = [(0, 0.0, evaluate(ev_env, algo.predict))]
    points = list(np.unique(np.geomspace(max(budget / 200, 1), budget, n_evals).astype(int)))
    state = {"train_s": 0.0, "t": time.perf_counter()}

    def cb(step, metrics):
        state["train_s"] += time.perf_counter() - state["t"]
        if points and step >= points[0] or step >= budget:
            while points and points[0] <= step:
                points.pop(0)
            ret = evaluate(ev_env, algo.predict)
            curve.append((step, state["train_s"], ret))
            log(f"  {name:5s} {step:>9d} steps {state['train_s']:7.1f} s  return {ret:8.2f}")
        state["t"] = time.perf_counter()
        return True

    algo.learn(budget, callback=cb)
    if curve[-1][0] != algo.num_steps:
        curve.append((algo.num_steps, state["train_s"], evaluate(ev_env, algo.predict)))
    return curve


def warmup(robots):
    """Compile (or load) the Warp kernels of these robots, forward and backward, before
    anything is timed."""
    from casnet_warp.sim.autograd import rollout

    env = make_env(robots, 1)
    env.reset(seed=0)
    sim = env.sim
    c = torch.zeros(2, sim.nworld, sim.nu_max, requires_grad=True)
    q, v, s = rollout(sim, c, sites=True)
    (q.sum() + v.sum() + s.sum()).backward()
    env.step(torch.zeros(env.num_envs, env.max_actuators))


def first_reaching(curve, target):
    for steps, wall, ret in curve:
        if ret >= target:
            return steps, wall, ret
    return None


def part_rl(args, log):
    from casnet_warp.algos.ppo import PPO
    from casnet_warp.algos.shac import APG, SHAC

    robots = [r.strip() for r in args.robots.split(",") if r.strip()]
    warmup(robots)
    ev = make_env(robots, args.eval_worlds)
    idle = evaluate(ev, lambda o: torch.zeros(o.batch_size, ev.max_actuators))
    log(f"robots {robots}, {args.worlds} training worlds each; standing still returns "
        f"{idle:.2f}")
    curves, algos = {}, {}
    for name, cls, budget in (("ppo", PPO, args.ppo_steps), ("shac", SHAC, args.shac_steps),
                              ("apg", APG, args.apg_steps)):
        t0 = time.perf_counter()
        algo = cls(make_env(robots, args.worlds), seed=args.seed)
        log(f"{name}: {budget} env steps")
        curves[name] = run_algo(name, algo, budget, ev, args.evals, log)
        algos[name] = algo
        log(f"  {name} done in {time.perf_counter() - t0:.1f} s (with evaluations)")
    final = [r for _, _, r in curves["ppo"][-2:]]
    target = float(np.mean(final))
    res = {"robots": robots, "worlds": args.worlds, "idle_return": idle, "target": target,
           "curves": curves, "reached": {}}
    for name, curve in curves.items():
        hit = first_reaching(curve, target)
        res["reached"][name] = None if hit is None else {"steps": hit[0], "wall_s": hit[1],
                                                         "return": hit[2]}
    res["final"] = {k: c[-1][2] for k, c in curves.items()}
    return res, algos


def report_rl(res, log):
    log("")
    log(f"target: PPO's final return {res['target']:.2f} (standing still: "
        f"{res['idle_return']:.2f})")
    log(f"{'algo':6s} {'final return':>12s} {'steps to target':>16s} {'wall s to target':>17s}")
    for k in ("ppo", "shac", "apg"):
        hit = res["reached"][k]
        steps = f"{hit['steps']:d}" if hit else "not reached"
        wall = f"{hit['wall_s']:.1f}" if hit else "-"
        log(f"{k:6s} {res['final'][k]:12.2f} {steps:>16s} {wall:>17s}")
    p = res["reached"]["ppo"]
    res["ratios"] = {}
    for k in ("shac", "apg"):
        h = res["reached"][k]
        if p and h and h["steps"] > 0:
            rs, rw = p["steps"] / h["steps"], p["wall_s"] / max(h["wall_s"], 1e-9)
            res["ratios"][k] = {"env_steps": rs, "wall_time": rw}
            log(f"PPO / {k.upper()}: {rs:.1f}x the env steps, {rw:.1f}x the wall time")
        elif h is None:
            log(f"PPO / {k.upper()}: {k.upper()} did not reach the target")
        else:
            log(f"PPO / {k.upper()}: undefined (the initial policy already met the target: "
                "PPO did not improve on it)")


def style_return_axes(axes, target, target_label, idle, wall_log=False):
    """The two panels of a return-vs-steps / return-vs-wall-time plot: target and standing
    still lines, labels, grid, log step axis (log wall axis too with ``wall_log``)."""
    for ax in axes:
        ax.axhline(target, color="gray", ls="--", lw=1, label=target_label)
        ax.axhline(idle, color="gray", ls=":", lw=1, label="standing still")
        ax.set_ylabel("evaluation return")
        ax.grid(alpha=0.3)
    axes[0].set_xscale("log")
    axes[0].set_xlabel("env steps (world-steps)")
    if wall_log:
        axes[1].set_xscale("log")
    axes[1].set_xlabel("training wall time (s)")
    axes[0].legend(loc="lower right", fontsize=8)


def plot(res, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    colors = {"ppo": "tab:blue", "shac": "tab:red", "apg": "tab:green"}
    for k, curve in res["curves"].items():
        s, w, r = zip(*curve, strict=True)
        axes[0].plot(np.maximum(s, 1), r, "o-", ms=3, color=colors[k], label=k.upper())
        axes[1].plot(w, r, "o-", ms=3, color=colors[k], label=k.upper())
    style_return_axes(axes, res["target"], "PPO final", res["idle_return"])
    fig.suptitle(f"CASNET on {', '.join(res['robots'])}: SHAC / APG through the Warp "
                 "simulator vs PPO")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ----------------------------------------------------------------------------------------------
# Part 2


def identify_names(spec: str) -> list[str]:
    from robots import registry

    if spec != "all":
        return [s.strip() for s in spec.split(",") if s.strip()]
    names = registry.names(family="reacher", split="test")
    for dof in (5, 6, 7):
        names += [f"Manipulator-v{dof}-{i}" for i in range(80, 85)]
    return names


def part_identify(args, log, shac=None):
    from casnet_warp.identify import (
        add_noise,
        evaluate_with_morphology,
        identify,
        perturb_robot,
        record_trajectory,
    )
    from robots import registry

    rows = []
    idents = {}
    noise = dict(qpos_std=args.noise[0], qvel_std=args.noise[1], site_std=args.noise[2])
    log("")
    log("identification from 1 s of MuJoCo C data, start 25 % off: max relative error over "
        "links (%), clean data and with sensor noise "
        f"({noise['qpos_std']:g} rad, {noise['qvel_std']:g} rad/s, {noise['site_std']:g} m)")
    log(f"{'robot':18s} {'dof':>3s} {'data':5s} {'length %':>9s} {'damping %':>9s} "
        f"{'gear %':>9s} {'iters':>5s} {'s':>6s}")
    for i, name in enumerate(identify_names(args.identify)):
        true = registry.get(name)
        clean = record_trajectory(true, seconds=1.0, seed=100 + i)
        start = perturb_robot(true, 0.25, seed=200 + i)
        datasets = [("clean", clean)]
        if not args.clean_only:
            datasets.append(("noisy", add_noise(clean, seed=300 + i, **noise)))
        for label, traj in datasets:
            res = identify(start, traj, steps=args.identify_steps)
            err = {k: float(v.max()) for k, v in res.errors(true).items()}
            rows.append({"robot": name, "dof": true.dof, "data": label,
                         **{f"{k}_err": v for k, v in err.items()},
                         "std_error_rel": {k: float(v.max()) for k, v in res.std_error.items()},
                         "iterations": res.iterations, "wall_s": res.wall_s,
                         "loss_initial": res.loss_initial, "loss_final": res.loss_final})
            if label == "clean":
                idents[name] = (true, res.robot, start)
            log(f"{name:18s} {true.dof:3d} {label:5s} {100 * err['length']:9.2g} "
                f"{100 * err['damping']:9.2g} {100 * err['gear']:9.2g} {res.iterations:5d} "
                f"{res.wall_s:6.1f}")
    out = {"identification": rows}
    if shac is not None:
        # the policy's training robots have 1-3 links: condition it on held-out 2-3 DOF ones
        trained_dof = max(r.dof for r in shac.env.env.robots)
        cands = [n for n, (t, _, _) in idents.items()
                 if t.family == "reacher" and t.dof <= trained_dof]
        out["conditioned"] = {}
        if cands:
            log("")
            log("SHAC policy on held-out reachers, observations from the true / identified / "
                "initial (25 % off) morphology")
            log(f"{'robot':14s} {'true':>9s} {'identified':>11s} {'initial':>9s}")
        for name in cands:
            true, ident, start = idents[name]
            ev = evaluate_with_morphology(
                shac, true, {"true": true, "identified": ident, "initial": start},
                worlds=max(args.eval_worlds, 4), seed=12345)
            out["conditioned"][name] = ev
            log(f"{name:14s} {ev['true']['return']:9.2f} {ev['identified']['return']:11.2f} "
                f"{ev['initial']['return']:9.2f}")
    return out


def part_ablation(args, log):
    """Identification without tip sites (joint data only), with sensor noise, and with
    L-BFGS / Adam instead of LM."""
    from casnet_warp.identify import add_noise, identify, perturb_robot, record_trajectory
    from robots import registry

    rows = []
    log("")
    log("ablations (1 s of MuJoCo C data, start 25 % off; max relative error over links)")
    log(f"{'robot':18s} {'fit':24s} {'length %':>9s} {'damping %':>9s} {'gear %':>9s} "
        f"{'loss':>9s} {'evals':>6s} {'s':>6s}")
    joint_only = dict(method="lm", steps=100, sites=False, check_identifiable=False)
    cases = [
        ("Reacher-v21", "LM, joint data only", joint_only),
        ("Reacher-v21", "LM, with tip sites", dict(method="lm", steps=100)),
        ("Reacher-v21", "LM, joint only, noisy", {**joint_only, "noisy": True}),
        ("Reacher-v21", "LM, with sites, noisy", dict(method="lm", steps=100, noisy=True)),
        ("Manipulator-v6-85", "LM, joint data only", dict(method="lm", steps=100, sites=False,
                                                          check_identifiable=False)),
        ("Manipulator-v6-85", "LM, with tip sites", dict(method="lm", steps=100)),
        ("Manipulator-v6-85", "L-BFGS, with tip sites", dict(method="lbfgs", steps=60)),
        ("Manipulator-v6-85", "Adam, with tip sites", dict(method="adam", steps=1500, lr=0.01)),
    ]
    for name, label, kw in cases:
        true = registry.get(name)
        kw = dict(kw)
        traj = record_trajectory(true, seconds=1.0, seed=100)
        if kw.pop("noisy", False):
            traj = add_noise(traj, *args.noise, seed=300)
        res = identify(perturb_robot(true, 0.25, seed=200), traj, **kw)
        err = {k: float(v.max()) for k, v in res.errors(true).items()}
        rows.append({"robot": name, "fit": label, **{f"{k}_err": v for k, v in err.items()},
                     "loss_final": res.loss_final, "evaluations": res.evaluations,
                     "wall_s": res.wall_s})
        log(f"{name:18s} {label:24s} {100 * err['length']:9.2g} {100 * err['damping']:9.2g} "
            f"{100 * err['gear']:9.2g} {res.loss_final:9.1e} {res.evaluations:6d} "
            f"{res.wall_s:6.1f}")
    return rows


def main(argv=None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(1)

    def log(msg):
        print(msg, flush=True)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results: dict = {"args": vars(args)}
    shac = None
    if args.part in ("all", "rl"):
        res, algos = part_rl(args, log)
        report_rl(res, log)
        png = out / "learning_curves.png"
        plot(res, png)
        log(f"plot: {png}")
        results["rl"] = res
        shac = algos["shac"]
    if args.part in ("all", "identify"):
        results["identify"] = part_identify(args, log, shac)
    if args.part == "ablation":
        results["ablation"] = part_ablation(args, log)
    results["total_s"] = time.perf_counter() - t0
    (out / "results.json").write_text(json.dumps(
        results, indent=1, default=lambda o: None if isinstance(o, float) and
        not math.isfinite(o) else str(o)))
    log(f"total {results['total_s']:.0f} s; numbers in {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
