"""A vendor quadruped (legs listed FL, FR, RL, RR, as Unitree's files do) evaluated zero-shot by
a crawler policy: the limbs are put in the domain's ordering rule (clockwise about +z from the
front right) by the hips' azimuths, with a note saying the mapping; nothing else changes
(MuJoCo's compile of the reordered robot puts every body where the original's does)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from test_reader_vendor import _quadruped_mjcf

from kinematics.features import ObsBuilder, check_limb_order, order_limbs_clockwise
from robots.corpus import random_configurations
from robots.mjcf import to_mjcf
from robots.mjcf_reader import from_mjcf


@pytest.fixture
def dog(tmp_path):
    path = tmp_path / "dog.xml"
    path.write_text(_quadruped_mjcf())
    return path


def test_vendor_leg_order_is_put_clockwise_by_geometry(dog):
    robot = from_mjcf(dog)
    assert [lb.links[0].name for lb in robot.limbs] == ["FL_hip", "FR_hip", "RL_hip", "RR_hip"]
    assert not check_limb_order(robot)
    with pytest.raises(ValueError, match="not in clockwise order"):
        ObsBuilder([robot], [0], family="crawler")
    ordered, note = order_limbs_clockwise(robot)
    # Clockwise from +y (the crawler family's forward; azimuths about the torso's centre of
    # mass at x = 0.01): FL (27.8 deg), FR (-27.8), RR (-154.5), RL (154.5).
    assert [lb.links[0].name for lb in ordered.limbs] == ["FL_hip", "FR_hip", "RR_hip", "RL_hip"]
    assert check_limb_order(ordered)
    assert note.startswith("limbs reordered clockwise about +z")
    assert "3. leg4 (RR_hip, -154.5 deg)" in note and "file order was leg1, leg2, leg3, leg4" \
        in note
    assert note in ordered.tags["import_notes"]
    assert order_limbs_clockwise(ordered) == (ordered, None)  # already in order: unchanged
    ObsBuilder([ordered], [0], family="crawler")  # accepted now
    # Only the order changed: links and actuators follow their limbs, every body of MuJoCo's
    # compile of the reordered robot sits where the original file's does (by name).
    assert sorted(lk.name for lk in ordered.links) == sorted(lk.name for lk in robot.links)
    ref = mujoco.MjModel.from_xml_string(dog.read_text())
    ours = mujoco.MjModel.from_xml_string(to_mjcf(ordered))
    dr, do = mujoco.MjData(ref), mujoco.MjData(ours)
    for q in random_configurations(robot, 5):
        by_name = dict(zip((lk.joint_name for lk in robot.links), q, strict=True))
        for m, d in ((ref, dr), (ours, do)):
            d.qpos[:] = m.qpos0
            for name, v in by_name.items():
                d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)]] = v
            mujoco.mj_kinematics(m, d)
        for lk in robot.links:
            a = mujoco.mj_name2id(ref, mujoco.mjtObj.mjOBJ_BODY, lk.name)
            b = mujoco.mj_name2id(ours, mujoco.mjtObj.mjOBJ_BODY, lk.name)
            assert np.abs(dr.xpos[a] - do.xpos[b]).max() < 1e-12
    # The actuators follow: MuJoCo's actuator k of the export drives the k-th link's joint.
    names = [mujoco.mj_id2name(ours, mujoco.mjtObj.mjOBJ_JOINT, int(ours.actuator_trnid[k, 0]))
             for k in range(ours.nu)]
    assert names == [lk.joint_name for lk in ordered.links]


def test_crawler_policy_evaluates_a_vendor_quadruped_zero_shot(dog, tmp_path, capsys):
    from casnet_warp import TrainConfig, evaluate, train

    # A policy of 20 training steps: only the path is checked, its return means nothing.
    run = train(TrainConfig(family="crawler", algo="ppo", out=str(tmp_path / "crawl"),
                            backend="mujoco", worlds_per_robot=1, robots=("Quadruped-v10",),
                            total_steps=20, eval_splits=(), log_formats=("csv",),
                            task={"max_steps": 10}, hparams={"n_steps": 10}))
    ev = evaluate(run, [str(dog)], episodes=1, seed=1, save=False)
    err = capsys.readouterr().err
    assert "note: robot 'dog': limbs reordered clockwise" in err
    (r,) = ev.robots
    assert (r.robot, r.split, r.dof) == ("dog", "custom", 8)
    assert np.isfinite(r.returns).all() and r.sim_errors == 0
    assert r.dov_distance is not None and r.dov_distance > 0
