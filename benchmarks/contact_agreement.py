"""Does a policy trained on one crawler physics keep its return on the other?

    python benchmarks/contact_agreement.py --out runs/agreement            # both directions
    python benchmarks/contact_agreement.py --train-backend mujoco --steps 100000 --minutes 30

For each training backend (``mujoco``: MuJoCo C's constraint solver, the crawlers' default;
``warp``: the legged Warp simulator's smooth penalty contact), a SAC Expert (one MLP, the
paper's crawler algorithm and hyperparameters) is trained on one crawler, then evaluated
deterministically on the same episodes (same seed) on both backends. The criterion of issue
#17: the return on the other backend is >= 90 % of the return on the training backend.

Because the crawler reward holds a survival bonus of +1 per step (up to 512 per episode) that
a policy earns by standing still, the table also gives the forward part of the return
(``2 * distance travelled / (timestep * frame_skip)`` summed: the return without the survival
bonus and the control cost) and the random policy's return on each backend, so that a policy
that merely survives is not mistaken for one whose gait transfers.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

BACKENDS = ("mujoco", "warp")


def _episodes(run: Path, backend: str, robot: str, episodes: int, seed: int) -> dict:
    """Deterministic episodes of the run's policy on ``backend``: returns, forward parts,
    lengths (and the random policy's returns)."""
    import torch

    from casnet_warp.api import load_algorithm, load_run_config
    from casnet_warp.envs import FamilyVecEnv

    cfg = load_run_config(run)
    algo = load_algorithm(run)
    env = FamilyVecEnv([robot], episodes, backend=backend, features=cfg.features,
                       task=dict(cfg.task) or None, family=cfg.family, autoreset=False)
    names = list(algo.spec.robot_names)
    robot_ids = torch.full((episodes,), names.index(robot), dtype=torch.long)
    out = {}
    for policy in ("trained", "random"):
        obs = env.reset(seed=seed)
        g = torch.Generator().manual_seed(seed)
        ret = torch.zeros(episodes, dtype=torch.float64)
        fwd = torch.zeros(episodes, dtype=torch.float64)
        length = torch.zeros(episodes, dtype=torch.long)
        alive = torch.ones(episodes, dtype=torch.bool)
        while bool(alive.any()):
            if policy == "trained":
                with torch.no_grad():
                    act = algo.predict(obs, deterministic=True, robot=robot_ids,
                                       num_actions=env.max_actuators)
                act = torch.as_tensor(act)
            else:
                act = torch.rand(episodes, env.max_actuators, generator=g) * 2 - 1
            obs, r, term, trunc, info = env.step(act)
            r = r.to(torch.float64)
            ret += torch.where(alive, r, torch.zeros_like(r))
            fwd += torch.where(alive, cfg_forward(info), torch.zeros_like(r))
            length += alive.long()
            alive &= ~(term | trunc)
        out[policy] = {"returns": ret.tolist(), "forward": fwd.tolist(),
                       "lengths": length.tolist()}
    env.close()
    return out


def cfg_forward(info: dict):
    import torch

    return 2.0 * info["forward_speed"].to(torch.float64)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="runs/agreement", help="directory of the runs")
    ap.add_argument("--robot", default="Quadruped-v10")
    ap.add_argument("--train-backend", nargs="+", default=list(BACKENDS), choices=BACKENDS)
    ap.add_argument("--steps", type=int, default=100_000, help="training env steps")
    ap.add_argument("--worlds", type=int, default=2, help="worlds per robot (the study's 2)")
    ap.add_argument("--minutes", type=float, default=None, help="wall-time cap per training")
    ap.add_argument("--episodes", type=int, default=10, help="evaluation episodes")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--eval-seed", type=int, default=12345)
    ap.add_argument("--eval-only", action="store_true", help="evaluate existing runs")
    args = ap.parse_args(argv)

    from casnet_warp.api import train
    from casnet_warp.config import TrainConfig
    from casnet_warp.sim import quiet_warp

    quiet_warp()
    out = Path(args.out)
    results = {}
    for tb in args.train_backend:
        run = out / f"sac_expert_{args.robot}_{tb}"
        if not args.eval_only:
            if run.exists():
                shutil.rmtree(run)
            cfg = TrainConfig(family="crawler", robots=(args.robot,), algo="sac", policy="expert",
                              seed=args.seed, total_steps=args.steps,
                              worlds_per_robot=args.worlds, backend=tb, out=str(run),
                              log_formats=("csv",), eval_splits=(),
                              time_limit_s=None if args.minutes is None else args.minutes * 60)
            t0 = time.perf_counter()
            train(cfg)
            print(f"trained on {tb}: {time.perf_counter() - t0:.0f} s", file=sys.stderr,
                  flush=True)
        results[tb] = {eb: _episodes(run, eb, args.robot, args.episodes, args.eval_seed)
                       for eb in BACKENDS}
        # the steps trained (less than --steps when --minutes stopped the run)
        rows = (run / "progress.csv").read_text().strip().splitlines()
        results[tb]["trained_steps"] = int(float(rows[-1].split(",")[0])) if len(rows) > 1 else 0
        (run / "agreement.json").write_text(json.dumps(results[tb], indent=1) + "\n")

    print(f"# Contact agreement: SAC Expert on {args.robot}, budget {args.steps} training steps "
          f"({args.worlds} worlds), {args.episodes} deterministic episodes (seed "
          f"{args.eval_seed})\n")
    print("| trained on (steps reached) | evaluated on | return (mean +- sd) | forward part | "
          "episode length | random policy return | kept (other / own) |")
    print("|---|---|---|---|---|---|---|")
    for tb, res in results.items():
        own = float(np.mean(res[tb]["trained"]["returns"]))
        for eb in BACKENDS:
            t = res[eb]["trained"]
            r = np.asarray(t["returns"])
            kept = f"{np.mean(r) / own * 100:.0f} %" if eb != tb else "-"
            print(f"| {tb} ({res['trained_steps']}) | {eb} | {np.mean(r):.1f} +- {np.std(r):.1f} | "
                  f"{np.mean(t['forward']):.1f} | {np.mean(t['lengths']):.0f} | "
                  f"{np.mean(res[eb]['random']['returns']):.1f} | {kept} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
