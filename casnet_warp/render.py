"""Rollouts a person can watch: the deterministic policy's episode, rendered by MuJoCo offscreen.

    >>> import casnet_warp
    >>> casnet_warp.render_rollout("runs/casnet", "Reacher-v21", "clip.gif")
    PosixPath('clip.gif')

The episode runs in the run's environment (its backend, features and task; one world, seeded
like an evaluation episode); every simulator state (``qpos``) is then drawn with MuJoCo's
renderer on the robot's own MJCF, with a visual-only floor, a light and, for goal tasks, the
goal as a green sphere. A crawler is followed by the camera; arms are seen from a fixed
viewpoint (reachers from above).

Headless machines: MuJoCo needs an OpenGL context without a display. This module makes one
with EGL (Mesa's software renderer works on a CPU-only machine: Debian packages ``libegl1
libegl-mesa0 libgl1-mesa-dri``), or OSMesa, or GLFW when a display is there; ``MUJOCO_GL``
(``egl``, ``osmesa``, ``glfw``) picks one. Output: ``.gif`` (Pillow) or ``.mp4`` (H.264 through
``imageio-ffmpeg``, the ``[render]`` extra).
"""

from __future__ import annotations

import io
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from lxml import etree

from casnet_warp.api import load_algorithm, load_run_config, resolve_robots
from casnet_warp.config import MAX_SEED
from casnet_warp.envs import FamilyVecEnv
from casnet_warp.rundir import check_config_family
from casnet_warp.safeio import atomic_write, check_output_target, output_file
from robots import registry
from robots.mjcf import to_mjcf

# MuJoCo's GL context is picked at run time (EGL, OSMesa or GLFW, whichever loads), and
# imageio-ffmpeg is optional: both are imported where a frame is drawn or a video written.

__all__ = ["render_rollout", "rollout_frames", "Rollout", "render_states", "keyframe_strip",
           "encode_gif", "GL_BACKENDS"]

#: OpenGL context providers tried in this order when ``MUJOCO_GL`` is not set.
GL_BACKENDS = ("egl", "osmesa", "glfw")
SUFFIXES = (".gif", ".mp4")
GOAL_RGBA = (0.1, 0.85, 0.2, 0.9)
LINK_RGBA = "0.9 0.55 0.2 1"
BASE_RGBA = "0.25 0.45 0.8 1"
#: Largest frame side in pixels (MuJoCo's offscreen buffer; 4096 is within every GL driver's
#: renderbuffer limit) and the smallest.
MAX_FRAME_SIDE = 4096
MIN_FRAME_SIDE = 16
#: Largest ``steps`` and ``every`` of a clip (a task's episode is at most a few thousand
#: steps; a clip is drawn into memory, 230 kB per 320 x 240 frame).
MAX_STEPS = 100_000
#: A GIF frame's delay is a 16-bit count of 10 ms units.
GIF_MAX_DELAY_MS = 655_350


def check_clip_options(steps: int | None, every: int, seed: int | None, width: int,
                       height: int, keyframes: int | None = None, *, prefix: str = "") -> None:
    """Refuse counts and sizes out of range (ValueError naming the option, ``prefix`` before
    its name: ``"--"`` for the command line), before any work."""
    def whole(name: str, v, lo: int, hi: int) -> None:
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= v <= hi:
            raise ValueError(f"{prefix}{name} must be an integer in [{lo}, {hi}], got {v!r}")

    whole("every", every, 1, MAX_STEPS)
    if steps is not None:
        whole("steps", steps, 1, MAX_STEPS)
    if seed is not None:
        whole("seed", seed, 0, MAX_SEED)
    if keyframes is not None:
        whole("keyframes", keyframes, 1, MAX_STEPS)
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not (
                MIN_FRAME_SIDE <= v <= MAX_FRAME_SIDE):
            raise ValueError(f"frame {name} must be {MIN_FRAME_SIDE}-{MAX_FRAME_SIDE} pixels, "
                             f"got {v!r}")


@dataclass
class Rollout:
    """One rendered episode.

    Attributes:
        frames: (T, H, W, 3) uint8 RGB.
        qpos: (T, nq) the simulator states drawn.
        goal: (G,) the episode's goal (world frame) or None.
        dt: simulated seconds between frames.
        robot: the robot's name.
        episode_return: the return of the steps rendered.
    """

    frames: np.ndarray
    qpos: np.ndarray
    goal: np.ndarray | None
    dt: float
    robot: str
    episode_return: float


# ----------------------------------------------------------------------------------------------
# OpenGL context


def _gl_context(width: int, height: int):
    """An OpenGL context for offscreen rendering, made current (module docstring)."""
    wanted = os.environ.get("MUJOCO_GL", "").lower().strip()
    order = (wanted,) if wanted in GL_BACKENDS else GL_BACKENDS
    errors = []
    for name in order:
        if name == "glfw" and not os.environ.get("DISPLAY") and wanted != "glfw":
            errors.append("glfw: no DISPLAY")
            continue
        try:
            if name == "egl":
                # PyOpenGL must load its EGL platform; mujoco.egl sets this only when unset.
                os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
                from mujoco.egl import GLContext
            elif name == "osmesa":
                os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
                from mujoco.osmesa import GLContext
            else:
                from mujoco.glfw import GLContext
            ctx = GLContext(width, height)
            ctx.make_current()
            return ctx
        except Exception as exc:  # noqa: BLE001 - try the next provider, report them all
            errors.append(f"{name}: {type(exc).__name__}: {exc}")
    raise RuntimeError(
        "no OpenGL context for MuJoCo's offscreen renderer (" + "; ".join(errors) + "). On a "
        "headless Debian machine: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri "
        "(then MUJOCO_GL=egl)")


# ----------------------------------------------------------------------------------------------
# Scene


def _scene_xml(robot) -> str:
    """The robot's MJCF with what a viewer needs: a light, a checker floor (visual only for
    fixed-base arms; the crawler's own floor gets the material), colours, offscreen size."""
    parser = etree.XMLParser(resolve_entities=False, no_network=True)
    root = etree.fromstring(to_mjcf(robot).encode(), parser)
    asset = root.find("asset")
    if asset is None:
        asset = etree.SubElement(root, "asset")
    etree.SubElement(asset, "texture", name="viz_grid", type="2d", builtin="checker",
                     rgb1="0.32 0.36 0.42", rgb2="0.22 0.25 0.3", width="256", height="256",
                     mark="edge", markrgb="0.45 0.5 0.55")
    etree.SubElement(asset, "material", name="viz_grid", texture="viz_grid", texrepeat="8 8",
                     texuniform="true", reflectance="0")
    etree.SubElement(asset, "texture", name="viz_sky", type="skybox", builtin="gradient",
                     rgb1="0.55 0.65 0.8", rgb2="0.1 0.12 0.16", width="64", height="64")
    world = root.find("worldbody")
    etree.SubElement(world, "light", name="viz_light", pos="0 0 4", dir="0 0 -1",
                     directional="true", diffuse="0.7 0.7 0.7")
    reach = _reach(robot)
    floor = next((g for g in world.iter("geom") if g.get("type") == "plane"), None)
    if floor is None:
        # Below everything the arm and its goals can reach (a manipulator's goals may lie
        # below its base), so nothing is hidden under the floor.
        z = -0.02 if robot.family == "reacher" else -1.05 * reach
        etree.SubElement(world, "geom", name="viz_floor", type="plane",
                         pos=f"0 0 {z:.4f}", size=f"{2 * reach:.3f} {2 * reach:.3f} 0.1",
                         material="viz_grid", contype="0", conaffinity="0")
    else:
        # The drawing only: a floor the size of an episode's walk, not the simulated 80 m one,
        # keeps the shadow map sharp (a huge plane spreads it thin: dark blotches far away).
        half = max(20.0 * reach, 2.0)
        floor.set("size", f"{half:.2f} {half:.2f} 0.1")
        floor.set("material", "viz_grid")
    visual = root.find("visual")
    if visual is None:
        visual = etree.SubElement(root, "visual")
    etree.SubElement(visual, "quality", shadowsize="4096")
    for g in root.iter("geom"):
        name = g.get("name", "")
        if name in ("torso_geom", "base_geom"):
            g.set("rgba", BASE_RGBA)
        elif name.endswith("_geom") and g.get("type") != "plane":
            g.set("rgba", LINK_RGBA)
    return etree.tostring(root, encoding="unicode")


def _reach(robot) -> float:
    """The robot's size: longest limb (base offset plus link lengths), m."""
    return max(math.hypot(*lb.base_pos[:2]) + sum(lk.length for lk in lb.links)
               for lb in robot.limbs)


def render_states(
    robot,
    qpos: np.ndarray,
    goal: np.ndarray | None = None,
    width: int = 320,
    height: int = 240,
) -> np.ndarray:
    """Draw each row of ``qpos`` (T, nq) of ``robot``; returns (T, height, width, 3) uint8.

    Raises RuntimeError when no OpenGL context can be made (message says what to install)."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(_scene_xml(robot))
    qpos = np.asarray(qpos, dtype=np.float64)
    if qpos.ndim != 2 or qpos.shape[1] < model.nq:
        raise ValueError(f"qpos must be (T, >= {model.nq}) for {robot.name}, got {qpos.shape}")
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
    data = mujoco.MjData(model)
    ctx = _gl_context(width, height)
    try:
        con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, con)
        scn = mujoco.MjvScene(model, maxgeom=2000)
        opt = mujoco.MjvOption()
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        reach = _reach(robot)
        if robot.family == "reacher":  # planar: from straight above
            cam.azimuth, cam.elevation, cam.distance = 90.0, -89.9, 2.6 * reach
            cam.lookat[:] = (0.0, 0.0, 0.0)
        elif robot.base.floating:  # crawlers: follow the torso
            cam.azimuth, cam.elevation, cam.distance = 135.0, -25.0, 3.5 * reach
        else:  # a 3D arm: from the side, above, its whole workspace in view
            cam.azimuth, cam.elevation, cam.distance = 135.0, -30.0, 2.4 * reach
            cam.lookat[:] = (0.0, 0.0, 0.0)
        viewport = mujoco.MjrRect(0, 0, width, height)
        frames = np.empty((len(qpos), height, width, 3), dtype=np.uint8)
        for t, q in enumerate(qpos):
            data.qpos[:] = q[: model.nq]
            mujoco.mj_forward(model, data)
            if robot.base.floating:
                cam.lookat[:] = (data.qpos[0], data.qpos[1], max(0.5 * data.qpos[2], 0.05))
            mujoco.mjv_updateScene(model, data, opt, None, cam, mujoco.mjtCatBit.mjCAT_ALL, scn)
            if goal is not None and scn.ngeom < scn.maxgeom:
                pos = np.zeros(3)
                g = np.asarray(goal, dtype=np.float64).ravel()
                pos[: min(3, g.size)] = g[:3]
                mujoco.mjv_initGeom(scn.geoms[scn.ngeom], int(mujoco.mjtGeom.mjGEOM_SPHERE),
                                    np.array([0.04 * reach + 0.005, 0.0, 0.0]), pos,
                                    np.eye(3).ravel(), np.array(GOAL_RGBA, dtype=np.float32))
                scn.ngeom += 1
            mujoco.mjr_render(viewport, scn, con)
            mujoco.mjr_readPixels(frames[t], None, viewport, con)
        return frames[:, ::-1].copy()  # OpenGL's rows run bottom-up
    finally:
        ctx.free()


# ----------------------------------------------------------------------------------------------
# Episode


def rollout_frames(
    run_dir: str | os.PathLike,
    robot: Any,
    *,
    steps: int | None = None,
    every: int = 1,
    seed: int | None = None,
    width: int = 320,
    height: int = 240,
    backend: str | None = None,
    keyframes: int | None = None,
) -> Rollout:
    """Run the deterministic policy of ``run_dir`` for one episode of ``robot`` and render it.

    Args:
        run_dir: a run directory (its checkpoint acts).
        robot: a registered name, an MJCF/URDF path or a Robot of the run's family.
        steps: control steps to run (default: the task's episode length, at most 300).
        every: render every ``every``-th state (a shorter clip of a long episode).
        seed: episode seed (default: the run's eval_seed).
        width, height: frame size in pixels (even numbers suit MP4).
        backend: physics backend of the episode (default: the run's).
        keyframes: render only this many states, evenly spread from the first to the last
            (a key-frame strip; ``every`` is then ignored and ``dt`` is the mean spacing).
    """
    check_clip_options(steps, every, seed, width, height, keyframes)
    cfg = load_run_config(run_dir)
    check_config_family(cfg.family, cfg.robots, run_dir)
    if isinstance(robot, str) and robot in registry.SPLITS:
        raise ValueError(f"give one robot to render, not the split {robot!r}")
    ((rob, _),) = resolve_robots([robot], cfg)
    if rob.family not in (cfg.family, "custom"):
        raise ValueError(f"robot {rob.name!r} is a {rob.family}; this run was trained on the "
                         f"{cfg.family} family")
    algo = load_algorithm(run_dir)
    env = FamilyVecEnv([rob], 1, backend=backend or cfg.backend, features=cfg.features,
                       task=dict(cfg.task) or None, family=cfg.family, autoreset=False)
    try:
        T = int(env.task.max_steps) if steps is None else int(steps)
        if steps is None:
            T = min(T, 300)
        if T < 1:
            raise ValueError(f"steps must be >= 1, got {T}")
        obs = env.reset(seed=cfg.eval_seed if seed is None else int(seed))
        goal = env.goal[0].detach().cpu().double().numpy().copy() if env.goal_dim else None
        states = [env.sim.qpos[0].detach().cpu().double().numpy().copy()]
        ret = 0.0
        with torch.no_grad():
            for _ in range(T):
                a = algo.predict(obs, deterministic=True, num_actions=env.max_actuators)
                obs, r, term, trunc, _ = env.step(a)
                ret += float(r[0])
                states.append(env.sim.qpos[0].detach().cpu().double().numpy().copy())
                if bool(term[0]) or bool(trunc[0]):
                    break
        dt = float(env.dt[0])
    finally:
        env.close()
    allq = np.stack(states)
    if keyframes is not None:
        if keyframes < 1:
            raise ValueError(f"keyframes must be >= 1, got {keyframes}")
        idx = np.unique(np.linspace(0, len(allq) - 1, num=keyframes).round().astype(int))
        every = max(1, (len(allq) - 1) // max(1, len(idx) - 1))
    else:
        idx = np.arange(0, len(allq), every)
    qpos = allq[idx]
    frames = render_states(rob, qpos, goal, width, height)
    return Rollout(frames=frames, qpos=qpos, goal=goal, dt=dt * every, robot=rob.name,
                   episode_return=ret)


# ----------------------------------------------------------------------------------------------
# Files


def encode_gif(frames: np.ndarray, dt: float) -> bytes:
    """An animated GIF (looping) of (T, H, W, 3) uint8 frames shown ``dt`` seconds each (GIF
    timing has 10 ms steps; at least 20 ms, as browsers slow faster frames down)."""
    from PIL import Image

    # Pillow merges identical consecutive frames, adding their delays: the whole clip's delay
    # must fit the 16-bit field (only clips of very sparse frames, --every in the thousands,
    # are shortened by this).
    cap = max(20, GIF_MAX_DELAY_MS // max(1, len(frames)) // 10 * 10)
    ms = min(cap, max(20, int(round(min(dt, 1e4) * 100)) * 10))
    images = [Image.fromarray(f) for f in frames]
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=ms,
                   loop=0, optimize=False)
    return buf.getvalue()


def _write_mp4(path: Path, frames: np.ndarray, fps: float) -> None:
    try:
        import imageio_ffmpeg
    except ImportError as exc:
        raise ImportError('MP4 output needs imageio-ffmpeg: pip install -e ".[render]" (or write '
                          'a .gif)') from exc
    T, H, W, _ = frames.shape
    if H % 2 or W % 2:
        raise ValueError(f"MP4 (H.264, yuv420p) needs even frame sizes, got {W} x {H}")
    writer = imageio_ffmpeg.write_frames(str(path), (W, H), fps=fps, codec="libx264",
                                         pix_fmt_out="yuv420p", macro_block_size=1,
                                         ffmpeg_log_level="error",
                                         # the temporary name has no .mp4 suffix to go by
                                         output_params=["-f", "mp4"])
    writer.send(None)
    try:
        for f in frames:
            writer.send(np.ascontiguousarray(f).tobytes())
    finally:
        writer.close()


def keyframe_strip(frames: np.ndarray, n: int = 6, gap: int = 4) -> np.ndarray:
    """``n`` frames evenly spread over the clip, side by side with a white gap; (H, W', 3)."""
    T = len(frames)
    idx = np.unique(np.linspace(0, T - 1, num=min(n, T)).round().astype(int))
    H, W = frames.shape[1:3]
    out = np.full((H, len(idx) * W + (len(idx) - 1) * gap, 3), 255, dtype=np.uint8)
    for i, t in enumerate(idx):
        out[:, i * (W + gap): i * (W + gap) + W] = frames[t]
    return out


def render_rollout(
    run_dir: str | os.PathLike,
    robot: Any,
    path: str | os.PathLike = "clip.gif",
    *,
    steps: int | None = None,
    every: int = 1,
    seed: int | None = None,
    width: int = 320,
    height: int = 240,
    backend: str | None = None,
) -> Path:
    """Render the run's deterministic episode of ``robot`` to ``path`` (``.gif`` or ``.mp4``).

    Arguments as :func:`rollout_frames`. Returns the path written.

    Raises:
        ValueError: unknown suffix, a robot outside the run's family, bad sizes.
        RuntimeError: no OpenGL context (the message says which packages to install).
        ImportError: ``.mp4`` without imageio-ffmpeg.
    """
    out = Path(path)
    if out.suffix.lower() not in SUFFIXES:
        raise ValueError(f"the clip must end in {' or '.join(SUFFIXES)}, got {out}")
    # Before the episode: a link, FIFO, device or folder there is refused, never written into.
    check_output_target(out, "clip")
    check_clip_options(steps, every, seed, width, height)
    if out.suffix.lower() == ".mp4" and (width % 2 or height % 2):
        raise ValueError(f"MP4 (H.264, yuv420p) needs even frame sizes, got {width} x {height}")
    ro = rollout_frames(run_dir, robot, steps=steps, every=every, seed=seed, width=width,
                        height=height, backend=backend)
    if out.suffix.lower() == ".gif":
        atomic_write(out, encode_gif(ro.frames, ro.dt), "clip")
    else:
        with output_file(out, "clip") as tmp:
            _write_mp4(tmp, ro.frames, fps=1.0 / ro.dt)
    return out
