"""``casnet-warp render``: watch a trained policy: one deterministic episode as a GIF or MP4.

    casnet-warp render RUN --robot NAME|FILE [-o clip.gif|clip.mp4] [--steps N] [--every K]
                       [--size WxH] [--seed S] [--backend B]

Runs the episode in the run's environment and draws every state with MuJoCo's offscreen
renderer (EGL on a headless machine; see :mod:`casnet_warp.render`).
"""

from __future__ import annotations

import argparse
import re


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "render",
        help="render one deterministic episode of a trained policy to a GIF or MP4",
        description="Run the run's deterministic policy for one episode of a robot and render "
        "it with MuJoCo's offscreen renderer (works headless, on the CPU, through EGL).",
    )
    p.add_argument("run", metavar="RUN", help="run directory written by `casnet-warp train`")
    p.add_argument("--robot", required=True, metavar="NAME|FILE",
                   help="a registered robot of the run's family or an MJCF/URDF file")
    p.add_argument("-o", "--output", default="clip.gif", help="clip.gif (default) or clip.mp4")
    p.add_argument("--steps", type=int, default=None,
                   help="control steps (default: the task's episode length, at most 300)")
    p.add_argument("--every", type=int, default=1, help="draw every K-th step (default 1)")
    p.add_argument("--size", default="320x240", help="frame size WxH (default 320x240)")
    p.add_argument("--seed", type=int, default=None, help="episode seed (default: eval_seed)")
    p.add_argument("--backend", default=None, help="physics backend (default: the run's)")
    p.set_defaults(func=run)
    return p


def parse_size(text: str) -> tuple[int, int]:
    from casnet_warp.render import MAX_FRAME_SIDE, MIN_FRAME_SIDE

    m = re.fullmatch(r"\s*(\d{1,9})\s*[xX]\s*(\d{1,9})\s*", text)
    if not m:
        raise ValueError(f"--size must look like 320x240, got {text!r}")
    w, h = int(m.group(1)), int(m.group(2))
    if not (MIN_FRAME_SIDE <= w <= MAX_FRAME_SIDE and MIN_FRAME_SIDE <= h <= MAX_FRAME_SIDE):
        raise ValueError(f"--size: each side must be {MIN_FRAME_SIDE}-{MAX_FRAME_SIDE} pixels, "
                         f"got {w}x{h}")
    return w, h


def run(args: argparse.Namespace) -> int:
    from casnet_warp.render import check_clip_options, render_rollout
    from casnet_warp.warpinit import init_warp

    w, h = parse_size(args.size)
    check_clip_options(args.steps, args.every, args.seed, w, h, prefix="--")
    init_warp()
    try:
        path = render_rollout(args.run, args.robot, args.output, steps=args.steps,
                              every=args.every, seed=args.seed, width=w, height=h,
                              backend=args.backend)
    except (ImportError, RuntimeError) as exc:  # missing extra or OpenGL: a message
        raise ValueError(str(exc)) from exc
    print(f"clip: {path}")
    return 0
