"""A vendor-style quadruped file (the robot alone, no floor, facing +x, legs FL, FR, RL, RR)
put on the crawler family's ground for evaluation (``robots.placement``; ``eval --ground
--heading DEG``): MuJoCo C is the reference for the rest on the floor and for the turn."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from casnet_warp.envs.tasks import healthy_band
from robots.corpus import random_configurations
from robots.io import load_robot
from robots.mjcf import FLOOR_NAME, to_mjcf
from robots.placement import heading_rotation, lowest_point, place_on_ground, turn_robot


def _vendor_quadruped(torso: str = '<geom type="box" size="0.19 0.05 0.05"/>') -> str:
    legs = []
    for name, x, y in (("FL", 0.19, 0.05), ("FR", 0.19, -0.05), ("RL", -0.19, 0.05),
                       ("RR", -0.19, -0.05)):
        s = 1 if y > 0 else -1
        legs.append(
            f'<body name="{name}_hip" pos="{x} {y} 0">'
            '<inertial pos="0 0 0" mass="0.6" diaginertia="0.001 0.001 0.001"/>'
            f'<joint name="{name}_hip_joint" axis="1 0 0" range="-0.8 0.8"/>'
            f'<geom type="capsule" fromto="0 0 0 0 {s * 0.08} 0" size="0.03"/>'
            f'<body name="{name}_thigh" pos="0 {s * 0.08} 0">'
            '<inertial pos="0 0 -0.1" mass="1" diaginertia="0.005 0.005 0.001"/>'
            f'<joint name="{name}_thigh_joint" axis="0 1 0" range="-1.5 3.4"/>'
            '<geom type="capsule" fromto="0 0 0 0 0 -0.2" size="0.015"/>'
            f'<body name="{name}_calf" pos="0 0 -0.2">'
            '<inertial pos="0 0 -0.1" mass="0.2" diaginertia="0.001 0.001 0.0001"/>'
            f'<joint name="{name}_calf_joint" axis="0 1 0" range="-2.7 0"/>'
            '<geom type="capsule" fromto="0 0 0 0 0 -0.2" size="0.02"/>'
            f'<site name="{name}_foot" pos="0 0 -0.2"/></body></body></body>')
    acts = "".join(f'<motor joint="{n}_{p}_joint" ctrlrange="-20 20"/>'
                   for n in ("FL", "FR", "RL", "RR") for p in ("hip", "thigh", "calf"))
    # 0.002 s x 5 per control step, so 100 control steps are 1 s.
    return ('<mujoco model="dog"><option timestep="0.002"/>'
            '<custom><numeric name="casnet_frame_skip" data="5"/></custom>'
            '<default><joint damping="1" armature="0.01"/></default>'
            '<worldbody><body name="base_link" pos="0 0 0.6">'
            '<inertial pos="0.01 0.002 0" mass="8" diaginertia="0.03 0.1 0.11"/>'
            '<freejoint name="floating_base_joint"/>' + torso
            + "".join(legs) + f"</body></worldbody><actuator>{acts}</actuator></mujoco>")


@pytest.fixture
def dog(tmp_path):
    path = tmp_path / "dog.xml"
    path.write_text(_vendor_quadruped())
    return path


def _settle(robot, control_steps: int = 100):
    m = mujoco.MjModel.from_xml_string(to_mjcf(robot))
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    start = lowest_point(robot, d, m)
    d.ctrl[:] = 0.0
    for _ in range(control_steps * robot.options.frame_skip):
        mujoco.mj_step(m, d)
    mujoco.mj_kinematics(m, d)
    return m, d, start


def _feet_lowest(m, d) -> float:
    """Lowest point of the calves' capsules (the feet), from MuJoCo's geom frames."""
    low = np.inf
    for g in range(m.ngeom):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g]))
        if name.endswith("_calf"):
            r = d.geom_xmat[g].reshape(3, 3)
            low = min(low, d.geom_xpos[g][2] - abs(r[2, 2]) * m.geom_size[g][1]
                      - m.geom_size[g][0])
    return float(low)


@pytest.mark.parametrize("heading", [0.0, 90.0])
def test_ground_rests_a_vendor_quadruped_on_the_floor(dog, heading):
    robot = load_robot(dog)
    assert not robot.options.ground and robot.base.pos == (0.0, 0.0, 0.6)
    placed, note = place_on_ground(turn_robot(robot, heading))
    assert note.startswith("ground plane added at z = 0") and "0.6 -> 0.42 m" in note
    assert placed.options.ground and placed.options.timestep == robot.options.timestep
    # Rule: hinges at 0, lowest contact point (the calves' capsule ends, radius 0.02) at z = 0.
    assert placed.base.pos[:2] == (0.0, 0.0)
    assert abs(placed.base.pos[2] - (0.2 + 0.2 + 0.02)) < 1e-12
    m, d, start = _settle(placed)
    assert abs(start) < 1e-12
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, FLOOR_NAME) >= 0
    assert d.ncon >= 4  # the four feet touch the floor
    z_lo, _ = healthy_band(placed)
    assert d.qpos[2] > z_lo + 0.15  # standing, 0.418 m
    assert abs(_feet_lowest(m, d)) < 3e-3  # resting on the floor (1.1 mm in it)
    assert abs(lowest_point(placed, d, m) - _feet_lowest(m, d)) < 1e-12
    # Without the ground the same robot falls through where the floor would be.
    m0, d0, _ = _settle(robot)
    assert d0.ncon == 0 and d0.qpos[2] < z_lo


def test_ground_is_opt_in_and_refused_for_a_fixed_base(dog, tmp_path):
    from casnet_warp import TrainConfig
    from casnet_warp.evaluation import resolve_robots

    cfg = TrainConfig(family="crawler", robots=("Quadruped-v10",)).resolved()
    ((default, _),) = resolve_robots([str(dog)], cfg)
    assert not default.options.ground and default.base.pos == (0.0, 0.0, 0.6)
    assert default.limbs[0].base_pos == (0.19, 0.05, 0.0)  # not turned
    ((placed, _),) = resolve_robots([str(dog)], cfg, ground=True, heading=90)
    assert placed.options.ground and abs(placed.base.pos[2] - 0.42) < 1e-12
    # Turned by 90 deg, the front-right leg is the first clockwise from +y.
    assert [lb.links[0].name for lb in placed.limbs] == ["FR_hip", "RR_hip", "RL_hip", "FL_hip"]
    arm = load_robot(dog).replace(base=load_robot(dog).base.__class__(radius=0.05))
    with pytest.raises(ValueError, match="fixed base"):
        place_on_ground(arm)


@pytest.mark.parametrize("heading, torso", [
    (90.0, '<geom type="box" size="0.19 0.05 0.05"/>'),
    (-90.0, '<geom type="box" size="0.19 0.05 0.05"/>'),
    (37.0, '<geom type="sphere" size="0.1"/>'),
])
def test_turned_bodies_are_the_originals_rotated(tmp_path, heading, torso):
    path = tmp_path / "dog.xml"
    path.write_text(_vendor_quadruped(torso))
    robot = load_robot(path)
    turned = turn_robot(robot, heading)
    rot = heading_rotation(heading)
    assert np.abs(rot - np.array([[np.cos(np.radians(heading)), -np.sin(np.radians(heading)), 0],
                                  [np.sin(np.radians(heading)), np.cos(np.radians(heading)), 0],
                                  [0, 0, 1]])).max() < 1e-15
    a = mujoco.MjModel.from_xml_string(to_mjcf(robot))
    b = mujoco.MjModel.from_xml_string(to_mjcf(turned))
    da, db = mujoco.MjData(a), mujoco.MjData(b)
    base = np.asarray(robot.base.pos)
    for q in random_configurations(robot, 5, seed=3):
        for m, d in ((a, da), (b, db)):
            d.qpos[:7] = m.qpos0[:7]
            d.qpos[7:] = q
            mujoco.mj_kinematics(m, d)
        assert np.abs(db.xpos - ((da.xpos - base) @ rot.T + base)).max() < 1e-9
        assert np.abs(db.xipos - ((da.xipos - base) @ rot.T + base)).max() < 1e-9
        for k in range(1, a.nbody):
            if k == 1:  # the torso frame stays the world's
                assert np.abs(db.xmat[k] - np.eye(3).ravel()).max() < 1e-12
            else:
                assert np.abs(db.xmat[k].reshape(3, 3)
                              - rot @ da.xmat[k].reshape(3, 3)).max() < 1e-9
        # The geoms (the torso's box included) are the originals turned: the same lowest and
        # highest points, world inertia of the torso rotated.
        assert abs(lowest_point(turned, db, b) - lowest_point(robot, da, a)) < 1e-9
    ia = rot @ (da.ximat[1].reshape(3, 3) @ np.diag(a.body_inertia[1])
                @ da.ximat[1].reshape(3, 3).T) @ rot.T
    ib = db.ximat[1].reshape(3, 3) @ np.diag(b.body_inertia[1]) @ db.ximat[1].reshape(3, 3).T
    assert np.abs(ia - ib).max() < 1e-12
    assert turn_robot(robot, 360.0) is robot


def test_a_box_torso_turns_only_by_quarter_turns(dog):
    with pytest.raises(ValueError, match="multiple of 90 deg"):
        turn_robot(load_robot(dog), 30.0)
    turned = turn_robot(load_robot(dog), 90.0)
    assert turned.base.box == (0.05, 0.19, 0.05)


def test_eval_puts_a_custom_robot_on_the_ground(dog, tmp_path, capsys):
    from casnet_warp import TrainConfig, evaluate, train
    from casnet_warp.api import evaluate_zero

    # A policy of 20 training steps: only the path is checked, its return means nothing.
    run = train(TrainConfig(family="crawler", algo="ppo", out=str(tmp_path / "crawl"),
                            backend="mujoco", worlds_per_robot=1, robots=("Quadruped-v10",),
                            total_steps=20, eval_splits=(), log_formats=("csv",),
                            task={"max_steps": 10}, hparams={"n_steps": 10}))
    capsys.readouterr()
    ev = evaluate(run, [str(dog)], episodes=1, seed=1, save=False, ground=True, heading=90)
    err = capsys.readouterr().err
    assert "note: robot 'dog': turned 90 deg about the torso's +z" in err
    assert "note: robot 'dog': ground plane added at z = 0" in err
    assert "1. leg2 (FR_hip" in err
    (r,) = ev.robots
    assert np.isfinite(r.returns).all() and r.sim_errors == 0
    # Zero action on the floor keeps the survival bonus every step (10 steps, bonus 1 each,
    # the start noise's small motions aside); without the floor the robot falls.
    on = evaluate_zero(run, [str(dog)], episodes=1, seed=1, ground=True, heading=90)
    off = evaluate_zero(run, [str(dog)], episodes=1, seed=1)
    assert on.robots[0].returns[0] > 9.0
    assert off.robots[0].returns[0] != on.robots[0].returns[0]
    # The CLI: the same options on a robot file; refused without one.
    from support import cli_run

    rc, out, err = cli_run(capsys, "eval", str(run), "--robots", str(dog), "--ground",
                           "--heading", "90", "--episodes", "1", "--seed", "1", "--no-save",
                           "--no-progress")
    assert rc == 0, err
    assert "ground plane added at z = 0" in err and "turned 90 deg" in err
    row = next(ln.split() for ln in out.splitlines() if ln.startswith("dog "))
    assert float(row[3]) == pytest.approx(float(r.returns[0]), abs=0.051)  # same episode
    rc, _, err = cli_run(capsys, "eval", str(run), "Quadruped-v10", "--ground")
    assert rc == 2 and "--ground / --heading apply to robot files" in err
