"""Set-up shared by several test modules (the test directory is on ``sys.path`` under pytest):
small network sizes, the two-robot chain family, the tiny training run, the CLI runner, a
robot file's trajectory against MuJoCo's compile of it.
Sample robots built from the model live in :mod:`robots.samples`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from casnet_warp import cli

#: CASNET policy, value and Q networks small enough for learning tests of seconds.
SMALL_NETS = {
    "policy": dict(encoder_hidden=16, meta_hidden=(32,), decoder_hidden=16),
    "value": dict(encoder_hidden=16, head_hidden=(32,)),
    "q": dict(encoder_hidden=16, head_hidden=(32,)),
}
#: Two chains of the toy reacher (link lengths): one link and two.
FAM2 = {"chain1": [0.9], "chain2": [0.5, 0.4]}

#: TrainConfig fields of a tiny PPO run on the five training reachers: 5 robots x 2 worlds x
#: 20 steps = 200 env steps per PPO iteration; episodes of 20 steps; two iterations.
TINY_TRAIN = dict(
    worlds_per_robot=2,
    task={"max_steps": 20},
    hparams={"n_steps": 20},
    backend="mujoco",
    total_steps=400,
    eval_episodes=2,
    log_formats=("csv",),
)


def cli_run(capsys, *argv: str) -> tuple[int, str, str]:
    """Run ``casnet-warp ARGV...`` in-process: exit code, stdout, stderr."""
    rc = cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def trajectory_error(path: Path, fixed=(), steps: int = 300) -> float:
    """Max |qpos| difference between MuJoCo on the original file and on to_mjcf(read(file))
    under the same random joint torques, contacts off (the model's fixed-base robots have
    none)."""
    import mujoco

    from robots.corpus import joint_ids, mujoco_reference, random_configurations
    from robots.io import load_robot
    from robots.mjcf import to_mjcf

    kw = {"fixed_joints": fixed} if path.suffix == ".urdf" else {}
    robot = load_robot(path, **kw)
    ref = mujoco_reference(path, balanceinertia=False, fixed_joints=fixed)
    # A plain URDF gets MuJoCo's default options, as from MuJoCo's URDF loader.
    integ = "RK4" if ref.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4 else "Euler"
    assert (robot.options.timestep, robot.options.integrator) == (ref.opt.timestep, integ)
    ref.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    ours = mujoco.MjModel.from_xml_string(to_mjcf(robot))
    jr = joint_ids(robot, ref)
    qa = [ref.jnt_qposadr[j] for j in jr]
    va = [ref.jnt_dofadr[j] for j in jr]
    if path.suffix == ".urdf":
        # URDF cannot say armature: ours is the documented default, MuJoCo's import has none.
        from robots.urdf_reader import DEFAULT_ARMATURE

        ref.dof_armature[va] = DEFAULT_ARMATURE
        mujoco.mj_setConst(ref, mujoco.MjData(ref))  # the compile-time constants that use it
    dr, do = mujoco.MjData(ref), mujoco.MjData(ours)
    rng = np.random.default_rng(0)
    q0 = random_configurations(robot, 1, seed=1)[0]
    dr.qpos[qa] = q0
    do.qpos[:] = q0
    err = 0.0
    for _ in range(steps):
        tau = rng.normal(0.0, 2.0, robot.dof)
        dr.qfrc_applied[va] = tau
        do.qfrc_applied[:] = tau
        mujoco.mj_step(ref, dr)
        mujoco.mj_step(ours, do)
        err = max(err, float(np.abs(dr.qpos[qa] - do.qpos).max()))
    assert np.abs(do.qpos - q0).max() > 0.05  # it moved
    return err
