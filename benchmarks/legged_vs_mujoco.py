"""Measured gaps between the legged warp simulator and MuJoCo C (docs/sim.md, "Floating base
and ground contact"): the scenarios of tests/test_sim_warp_legged.py, 2 s each.

    python benchmarks/legged_vs_mujoco.py                  # the four test robots
    python benchmarks/legged_vs_mujoco.py --robots Quadruped-v10 Hexapod-v26

Prints one markdown table per scenario (float64 unless ``--dtype float32``, one world per
robot, all robots in one mixed batch): torso height, tilt (angle between the torso up axes),
heading and position differences, and the free-fall error of the drop before MuJoCo's first contact.
"""

from __future__ import annotations

import argparse
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", nargs="+",
                    default=["Quadruped-v10", "Hexapod-v10", "Hexapod-v53", "Quadruped-v20"])
    ap.add_argument("--amplitude", type=float, default=0.05,
                    help="the gait's control amplitude (the tests' 0.05)")
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--dtype", default="float64", choices=["float64", "float32"])
    ap.add_argument("--no-friction", action="store_true",
                    help="zero the ground friction of the warp model (a deliberate bug)")
    args = ap.parse_args(argv)

    from casnet_warp.sim import quiet_warp
    from casnet_warp.sim.legged_check import SCENARIOS, compare
    from casnet_warp.sim.warp_legged import LeggedWarpSimulator
    from robots import registry

    quiet_warp()
    sim = LeggedWarpSimulator([registry.get(n) for n in args.robots], 1, dtype=args.dtype,
                              nleg_max=6)
    if args.no_friction:
        sim._wp["c_mu"].zero_()
    cols = ["dz_max", "dz_final", "z_final", "z_final_mj", "tilt_final", "dyaw_final", "yaw",
            "yaw_mj", "dxy_final", "travel", "travel_mj", "freefall_err"]
    for sc in SCENARIOS:
        t0 = time.perf_counter()
        res = compare(sim, sc, args.seconds, amplitude=args.amplitude)
        print(f"\n### {sc} ({args.seconds:g} s, {time.perf_counter() - t0:.1f} s to run)\n")
        print("| robot | " + " | ".join(cols) + " |")
        print("|---" * (len(cols) + 1) + "|")
        for name, r in zip(args.robots, res, strict=True):
            print(f"| {name} | " + " | ".join(f"{r[c]:.3g}" for c in cols) + " |")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
