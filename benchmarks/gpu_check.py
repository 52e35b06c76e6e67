"""The GPU path in one short run (under 5 minutes on one GPU): physics, learners, agreement.

    python benchmarks/gpu_check.py                # needs a CUDA device
    python benchmarks/gpu_check.py --device cuda:1 --quick

Prints, each part on its own so that one failure does not hide the others:

1. physics world-steps/s per family on the GPU: the Warp simulators
   (``make_simulator(..., backend="warp", device=...)``: arrays, kernels and the captured
   step graph on the device) beside MuJoCo Warp (``backend="mjwarp"``) on the same GPU and
   the same robots, ``--worlds`` worlds per robot, after a warm-up (compilation, capture);
2. one SAC-CASNET gradient step (the crawlers' training robots, batch 256, networks and
   replay on the GPU) in ms, and one PPO-CASNET ``learn`` iteration on the 5 training
   reachers (networks on the GPU; the vector env's own bookkeeping stays on the CPU) in
   env-steps/s;
3. CPU-vs-GPU agreement: the same robots and the same random controls stepped on the CPU
   and on the GPU (float32): the largest |qpos| and |qvel| difference after ``--steps``.

Nothing here is asserted; the numbers go to docs/throughput.md with the command and the card.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import traceback
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

FAMILIES = ("reacher", "crawler", "manipulator")


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize(device)


def _robots(family: str):
    from robots import registry

    return [registry.get(n) for n in registry.names(family, split="train")]


def physics(device: str, worlds: int, steps: int) -> None:
    from casnet_warp.sim import make_simulator

    print("| family | backend | worlds | world-steps/s |")
    print("|---|---|---:|---:|")
    for fam in FAMILIES:
        robots = _robots(fam)
        for backend in ("warp", "mjwarp"):
            try:
                sim = make_simulator(robots, worlds, backend=backend, device=device)
                ctrl = torch.zeros_like(sim.ctrl)
                for _ in range(3):  # compile, capture
                    sim.step(ctrl)
                _sync(device)
                t0 = time.perf_counter()
                for _ in range(steps):
                    sim.step(ctrl)
                _sync(device)
                rate = steps * sim.nworld / (time.perf_counter() - t0)
                print(f"| {fam} | {backend} | {sim.nworld} | {rate:,.0f} |", flush=True)
            except Exception as exc:
                print(f"| {fam} | {backend} | | {type(exc).__name__}: {exc} |", flush=True)


def learners(device: str, quick: bool) -> None:
    from casnet_warp.algos.ppo import PPO, PPOConfig
    from casnet_warp.algos.sac import SAC, SACConfig
    from casnet_warp.envs import FamilyVecEnv
    from robots import registry

    try:
        env = FamilyVecEnv(registry.names("crawler", split="train"), 2, backend="mujoco",
                           task={"max_steps": 50})
        algo = SAC(env, arch="casnet", config=SACConfig(batch_size=256, learning_starts=512,
                                                        steps_per_iteration=25),
                   seed=0, device=device)
        algo.updates_due = lambda: 0
        while len(algo.buffer) < 512:
            algo._iteration()
        for _ in range(3):
            algo._update()
        _sync(device)
        times = []
        for _ in range(3 if quick else 10):
            t0 = time.perf_counter()
            for _ in range(5):
                algo._update()
            _sync(device)
            times.append((time.perf_counter() - t0) / 5)
        print(f"SAC-CASNET gradient step ({len(env.robots)} crawlers, batch 256): "
              f"{statistics.median(times) * 1e3:.1f} ms", flush=True)
        env.close()
    except Exception:
        print("SAC-CASNET step failed:\n" + traceback.format_exc(), flush=True)
    try:
        env = FamilyVecEnv(registry.names("reacher", split="train"), 8)
        algo = PPO(env, arch="casnet", config=PPOConfig(n_steps=50 if quick else 300),
                   seed=0, device=device)
        per = algo.config.n_steps * env.num_envs
        algo.learn(per)  # warm-up iteration
        _sync(device)
        t0 = time.perf_counter()
        algo.learn(algo.num_steps + per)
        _sync(device)
        print(f"PPO-CASNET learn iteration ({env.num_envs} worlds): "
              f"{per / (time.perf_counter() - t0):,.0f} env-steps/s", flush=True)
        env.close()
    except Exception:
        print("PPO-CASNET iteration failed:\n" + traceback.format_exc(), flush=True)


def agreement(device: str, steps: int) -> None:
    from casnet_warp.sim import make_simulator

    print("| family | steps | max abs qpos difference | max abs qvel difference |")
    print("|---|---:|---:|---:|")
    for fam in FAMILIES:
        try:
            robots = _robots(fam)
            sims = [make_simulator(robots, 2, backend="warp", device=d) for d in ("cpu", device)]
            g = torch.Generator().manual_seed(0)
            dq = dv = 0.0
            for _ in range(steps):
                ctrl = torch.rand(tuple(sims[0].ctrl.shape), generator=g) * 2 - 1
                for s in sims:
                    s.step(ctrl.to(s.qpos.device))
            dq = float((sims[0].qpos - sims[1].qpos.cpu()).abs().max())
            dv = float((sims[0].qvel - sims[1].qvel.cpu()).abs().max())
            print(f"| {fam} | {steps} | {dq:.3g} | {dv:.3g} |", flush=True)
        except Exception as exc:
            print(f"| {fam} | | {type(exc).__name__}: {exc} | |", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--worlds", type=int, default=256, help="worlds per robot (physics)")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    if not torch.cuda.is_available():
        print("gpu_check: no CUDA device here (torch.cuda.is_available() is False); nothing run")
        return 2
    if args.quick:
        args.worlds, args.steps = 32, 50
    from casnet_warp.sim import quiet_warp

    quiet_warp()
    print(f"# gpu_check: {torch.cuda.get_device_name(args.device)}, torch {torch.__version__}")
    t0 = time.perf_counter()
    physics(args.device, args.worlds, args.steps)
    learners(args.device, args.quick)
    agreement(args.device, args.steps)
    print(f"# total {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
