"""``casnet-warp export``: a trained CASNET policy as an ONNX file for one robot.

    casnet-warp export RUN --robot NAME|FILE [--format onnx] [-o policy.onnx]

Writes the ONNX graph (raw observations in, actions in [-1, 1] out; the normaliser is inside)
and ``<output>.json``, the sidecar a controller reads: input shapes and feature columns,
actuator order, ctrlrange and gear, the normaliser's statistics, the control period. See
:mod:`casnet_warp.export`.
"""

from __future__ import annotations

import argparse

FORMATS = ("onnx",)


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "export",
        help="export a trained policy for one robot to ONNX (with a JSON sidecar)",
        description="Export the run's deterministic CASNET policy, specialised to one robot, to "
        "ONNX for a controller outside Python; the JSON sidecar beside it gives the "
        "observation layout, normaliser and action scaling.",
    )
    p.add_argument("run", metavar="RUN", help="run directory written by `casnet-warp train`")
    p.add_argument("--robot", required=True, metavar="NAME|FILE",
                   help="a registered robot of the run's family or an MJCF/URDF file")
    p.add_argument("--format", default="onnx", choices=FORMATS, help="file format (onnx)")
    p.add_argument("-o", "--output", default="policy.onnx",
                   help="file to write (default policy.onnx; the sidecar is <file>.json)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from casnet_warp.warpinit import init_warp

    init_warp()
    try:
        from casnet_warp.export import export_onnx, sidecar_path
    except ImportError as exc:  # pragma: no cover - the module itself imports nothing heavy
        raise ValueError(str(exc)) from exc
    try:
        path = export_onnx(args.run, args.robot, args.output)
    except ImportError as exc:  # the [onnx] extra is missing: a message, not a traceback
        raise ValueError(str(exc)) from exc
    print(f"policy: {path}")
    print(f"sidecar: {sidecar_path(path)}")
    return 0
