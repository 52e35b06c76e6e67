"""``casnet-warp identify``: recover link lengths, damping and gear from a recorded trajectory.

    casnet-warp identify TRAJ --topology NAME|FILE [-o OUT] [--params length,damping,gear]
                        [--steps N] [--method lm|lbfgs|adam] [--window S] [--seconds S]
                        [--true NAME|FILE]

TRAJ is a trajectory file (:func:`casnet_warp.identify.save_trajectory`: safetensors with the
JSON description in its header). The topology robot (a registered name or an MJCF/URDF file)
gives the structure and the starting values; ``--true`` names a robot whose values are known,
to print the errors of the identified ones. ``-o OUT`` writes the identified robot as MJCF or
URDF (by suffix) and the fit report beside it as ``<OUT without suffix>.fit.json``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np


def add_parser(sub) -> argparse.ArgumentParser:
    """Register ``identify`` on the ``casnet-warp`` subparsers."""
    p = sub.add_parser(
        "identify",
        help="identify link lengths, damping and gear from a recorded trajectory",
        description="Fit a robot's per-link lengths, damping and motor gear to a recorded "
        "trajectory by gradient-based optimisation through the differentiable Warp simulator.",
    )
    p.add_argument("trajectory", metavar="TRAJ", help="trajectory file (.safetensors)")
    p.add_argument("--topology", required=True, metavar="NAME|FILE",
                   help="robot with the same structure (registered name or MJCF/URDF file); "
                   "its values are the starting point")
    p.add_argument("-o", "--output", metavar="OUT",
                   help="write the identified robot here (.xml MJCF or .urdf) and the fit "
                   "report as OUT.fit.json")
    p.add_argument("--params", default="length,damping,gear",
                   help="comma-separated parameters to identify (default: all three)")
    p.add_argument("--steps", type=int, default=100, help="optimiser iterations at most")
    p.add_argument("--method", default="lm", help="lm (default), lbfgs or adam")
    p.add_argument("--window", type=float, default=0.2, metavar="S",
                   help="fitting-window length in seconds (default 0.2)")
    p.add_argument("--seconds", type=float, default=None,
                   help="use only the first S seconds of the recording")
    p.add_argument("--true", dest="true_robot", metavar="NAME|FILE",
                   help="a robot with the true values: print the identification errors")
    p.set_defaults(func=cmd_identify)
    return p


def _fmt(x: float) -> str:
    return "inf" if not math.isfinite(x) else f"{x:.5g}"


def cmd_identify(args: argparse.Namespace) -> int:
    from casnet_warp.commands.robots import resolve_robot
    from casnet_warp.identify import identify, load_trajectory

    traj = load_trajectory(args.trajectory)
    if args.seconds is not None:
        if not args.seconds > 0:
            raise ValueError(f"--seconds must be > 0, got {args.seconds}")
        traj = traj.head(args.seconds)
    topo = resolve_robot(args.topology)
    true = resolve_robot(args.true_robot) if args.true_robot else None
    params = tuple(p.strip() for p in args.params.split(",") if p.strip())
    res = identify(topo, traj, params=params, steps=args.steps, method=args.method,
                   window_s=args.window)
    print(f"identified {', '.join(params)} of {topo.name} from {traj.duration:.2f} s "
          f"({traj.n_steps} samples, {res.windows} windows of {res.window_steps}) with "
          f"{res.method}: {res.iterations} iterations, {res.wall_s:.1f} s"
          f"{'' if res.converged else ' (iteration limit)'}")
    print(f"loss {res.loss_initial:.3e} -> {res.loss_final:.3e}; free-run qpos RMS "
          f"{res.free_run_rmse_initial:.3e} -> {res.free_run_rmse_final:.3e} rad")
    errors = res.errors(true) if true is not None else None
    header = ["link", "parameter", "initial", "identified", "std err %"]
    if errors is not None:
        header.append("error %")
    rows = []
    names = [lk.name for lk in topo.links]
    for k in params:
        for i, n in enumerate(names):
            row = [n, k, _fmt(res.initial[k][i]), _fmt(res.params[k][i]),
                   _fmt(100 * res.std_error[k][i])]
            if errors is not None:
                row.append(f"{100 * errors[k][i]:.3g}")
            rows.append(row)
    widths = [max(len(h), *(len(r[c]) for r in rows)) for c, h in enumerate(header)]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)).rstrip())
    print("  ".join("-" * w for w in widths))
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())
    if errors is not None:
        print("max error: " + ", ".join(f"{k} {100 * float(np.max(v)):.3g} %"
                                        for k, v in errors.items()))
    if args.output:
        from robots.io import save_robot

        out = save_robot(res.robot, args.output)
        report = res.to_dict()
        report["trajectory"] = str(args.trajectory)
        if errors is not None:
            report["errors_vs"] = true.name
            report["errors_rel"] = {k: [float(x) for x in v] for k, v in errors.items()}
        rpath = Path(out).with_suffix(".fit.json")
        rpath.write_text(json.dumps(report, indent=1))
        print(f"wrote {out} and {rpath}")
    return 0
