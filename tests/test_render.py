"""``casnet-warp render`` / ``casnet_warp.render_rollout``: MuJoCo's offscreen renderer on this
headless CPU machine (EGL, Mesa's software renderer; .ci/run installs it). The frames show the
robot where forward kinematics puts it, are not blank, and change over an episode; the GIF
and MP4 files decode to the frames asked for."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from casnet_warp import cli
from casnet_warp.api import CHECKPOINT_DIR, load_algorithm, train
from casnet_warp.config import TrainConfig
from casnet_warp.render import keyframe_strip, render_states, rollout_frames
from robots import registry


def _orange(frame: np.ndarray) -> np.ndarray:
    """Pixels of the links' colour (casnet_warp.render.LINK_RGBA, shaded)."""
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    return (r > 150) & (r - b > 80) & (g > 60) & (g < r - 30)


@pytest.fixture(scope="module")
def reacher_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("render") / "reacher"
    run = train(TrainConfig(family="reacher", algo="ppo", robots=("Reacher-v10", "Reacher-v20"),
                             out=str(out), backend="mujoco", worlds_per_robot=2, total_steps=40,
                             eval_splits=(), log_formats=("csv",), task={"max_steps": 20},
                             hparams={"n_steps": 20}))
    # 40 steps leave the initial action head (gain 0.01): the arm would hardly move. Give it a
    # unit-scale head so the episode shows motion.
    algo = load_algorithm(run)
    with torch.no_grad():
        w = algo.policy.action_head.weight
        w.copy_(w / w.norm() * 3.0)
    algo.save(run / CHECKPOINT_DIR)
    return run


def test_the_arm_is_drawn_where_forward_kinematics_puts_it():
    """Reacher seen from above, base at the image centre: the first joint at 0 and at +90 deg
    (counter-clockwise about +z) puts the arm's pixels right of the base, then above it (image
    rows grow downwards), at the link lengths' scale."""
    robot = registry.get("Reacher-v21")
    W, H = 96, 72
    frames = render_states(robot, np.array([[0.0, 0.0], [math.pi / 2, 0.0]]), None, W, H)
    assert frames.shape == (2, H, W, 3) and frames.dtype == np.uint8
    (y0, x0), (y1, x1) = (np.argwhere(_orange(f)).mean(axis=0) for f in frames)
    cx, cy = (W - 1) / 2, (H - 1) / 2
    assert x0 - cx > 8 and abs(y0 - cy) < 3          # pointing along +x: to the right
    assert cy - y1 > 8 and abs(x1 - cx) < 3          # pointing along +y: up
    # The same arm, turned: as many arm pixels and the same distance from the base.
    n0, n1 = (_orange(f).sum() for f in frames)
    assert n0 > 20 and abs(n0 - n1) / n0 < 0.25
    assert abs(math.hypot(x0 - cx, y0 - cy) - math.hypot(x1 - cx, y1 - cy)) < 2.0


def test_a_crawler_is_drawn_and_followed():
    robot = registry.get("Quadruped-v10")
    import mujoco

    from casnet_warp.render import _scene_xml

    m = mujoco.MjModel.from_xml_string(_scene_xml(robot))
    q = np.tile(m.qpos0, (3, 1))
    q[1, 0] += 0.3     # the torso moves: the camera follows it, the floor moves under it
    q[2, 7] += 0.8     # a coxa turns
    f = render_states(robot, q, None, 96, 72)
    assert all(_orange(x).sum() > 10 for x in f)
    assert np.abs(f[1].astype(int) - f[0]).mean() > 1.0
    assert np.abs(f[2].astype(int) - f[0]).mean() > 0.1


def test_rollout_frames_are_not_blank_and_change(reacher_run):
    ro = rollout_frames(reacher_run, "Reacher-v21", steps=12, width=96, height=72)
    assert ro.frames.shape == (13, 72, 96, 3) and ro.qpos.shape == (13, 2)
    assert ro.goal is not None and ro.goal.shape == (2,)
    for f in ro.frames:
        assert f.std() > 10 and len(np.unique(f.reshape(-1, 3), axis=0)) > 20  # not blank
        assert _orange(f).sum() > 10                                          # the arm
        green = (f[..., 1].astype(int) - f[..., 0] > 80) & (f[..., 1] > 150)
        assert green.sum() > 3                                                # the goal
    # The arm moves (its joints change), and so do the frames.
    moved = np.abs(np.diff(ro.qpos, axis=0)).max(axis=1) > 1e-3
    diff = np.abs(np.diff(ro.frames.astype(int), axis=0)).mean(axis=(1, 2, 3))
    assert moved.sum() >= 6 and (diff[moved] > 0).all()
    strip = keyframe_strip(ro.frames, n=4)
    assert strip.shape == (72, 4 * 96 + 3 * 4, 3)
    np.testing.assert_array_equal(strip[:, :96], ro.frames[0])
    np.testing.assert_array_equal(strip[:, -96:], ro.frames[-1])


def test_cli_render_gif_and_mp4(reacher_run, tmp_path, capsys):
    gif = tmp_path / "clip.gif"
    rc = cli.main(["render", str(reacher_run), "--robot", "Reacher-v21", "-o", str(gif),
                   "--steps", "8", "--size", "96x72"])
    assert rc == 0, capsys.readouterr().err
    im = Image.open(gif)
    assert im.format == "GIF" and im.size == (96, 72) and im.n_frames == 9
    im.seek(0)
    first = np.asarray(im.convert("RGB"), dtype=int)
    im.seek(8)
    last = np.asarray(im.convert("RGB"), dtype=int)
    assert first.std() > 10 and np.abs(last - first).mean() > 0
    mp4 = tmp_path / "clip.mp4"
    rc = cli.main(["render", str(reacher_run), "--robot", "Reacher-v21", "-o", str(mp4),
                   "--steps", "8", "--size", "96x72"])
    assert rc == 0, capsys.readouterr().err
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(mp4))
    meta = next(reader)
    frames = [np.frombuffer(b, np.uint8).reshape(72, 96, 3) for b in reader]
    assert tuple(meta["size"]) == (96, 72) and len(frames) == 9
    assert frames[0].std() > 10
    capsys.readouterr()
    assert cli.main(["render", str(reacher_run), "--robot", "Reacher-v21", "-o",
                     str(tmp_path / "clip.avi")]) == 2
    assert "must end in .gif or .mp4" in capsys.readouterr().err
    assert cli.main(["render", str(reacher_run), "--robot", "Hexapod-v26", "-o",
                     str(tmp_path / "h.gif")]) == 2
    assert "is a crawler" in capsys.readouterr().err
    assert not (tmp_path / "h.gif").exists()


def test_report_embeds_a_keyframe_strip_per_family(reacher_run, tmp_path):
    from analysis.report import (
        ROLLOUT_FRAMES,
        ROLLOUT_SIZE,
        FigureBlock,
        build_report_from_runs,
        render_html,
    )

    rep = build_report_from_runs([reacher_run], rollouts=True)
    (sec,) = [s for s in rep.sections if s.title == "Rollouts"]
    (fig,) = sec.blocks
    assert isinstance(fig, FigureBlock) and "Reacher-v" in fig.caption
    strip = np.asarray(Image.open(io.BytesIO(fig.png)).convert("RGB"))
    W, H = ROLLOUT_SIZE
    assert strip.shape == (H, ROLLOUT_FRAMES * W + (ROLLOUT_FRAMES - 1) * 4, 3)
    panels = [strip[:, i * (W + 4): i * (W + 4) + W] for i in range(ROLLOUT_FRAMES)]
    assert all(p.std() > 10 and _orange(p).sum() > 20 for p in panels)
    assert np.abs(panels[-1].astype(int) - panels[0]).mean() > 0.1
    page = render_html(rep)
    assert "<h2>Rollouts</h2>" in page and "http://" not in page and "https://" not in page
    assert not any(s.title == "Rollouts" for s in build_report_from_runs([reacher_run]).sections)
