"""Small robots built from the model by hand, for tests, benchmarks and examples: each
exercises features the paper's families leave out (tilted frames, skewed link directions,
passive joints, friction loss, a floating base on the ground).

:data:`SAMPLES` (planar reacher, 3-D arm, quadruped) are the robots the MJCF and URDF writers
are checked on; :func:`limited_arm` keeps joint limits and friction loss active in most steps
(gradient and bit-identity checks of the Warp simulator); :func:`inertial_arm` (one link with
explicit, non-capsule inertia) and :func:`two_limb_tree` (a fixed base carrying two chains)
are checked against MuJoCo C in the Warp simulator's tests; :func:`servo_arm` and
:func:`servo_quadruped` carry joint springs, joint actuator-force limits and every actuator
kind (position and velocity servos, general gain/bias actuators, force ranges).
"""

from __future__ import annotations

import dataclasses
import math

from robots import model as rm

__all__ = [
    "SAMPLES",
    "inertial_arm",
    "limited_arm",
    "planar_reacher",
    "quadruped",
    "servo_arm",
    "servo_quadruped",
    "spatial_arm",
    "two_limb_tree",
]


def planar_reacher(
    n: int = 3,
    *,
    integrator: str = "RK4",
    length_step: float = 0.01,
    name: str = "PlanarReacher-3",
) -> rm.Robot:
    """``n`` links about z of 0.1, 0.1 + length_step, ... m; the first joint unlimited, the
    others limited to +-3 rad; a training-split robot whose tags need XML escaping."""
    links = tuple(
        rm.Link(
            name=f"link{i}",
            length=0.1 + length_step * i,
            joint=rm.Joint(
                axis=(0.0, 0.0, 1.0),
                range=None if i == 0 else (-3.0, 3.0),
                damping=1.0,
                armature=1.0,
            ),
            actuator=rm.Actuator(gear=20.0),
            radius=0.01,
        )
        for i in range(n)
    )
    return rm.Robot(
        name=name,
        family="reacher",
        limbs=(rm.Limb("arm", links, tip_offset=0.01),),
        options=rm.SimOptions(timestep=0.01, integrator=integrator, frame_skip=2),
        split="train",
        tags={"dov_group": 3, "note": 'quotes " and <tags>'},
    )


def spatial_arm() -> rm.Robot:
    """Five links, alternating axes, tilted frames, skewed link directions, one passive joint."""
    axes = [(0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)]
    dirs = [(0.0, 0.0, 1.0), (0.6, 0.0, 0.8), (0.6, 0.8, 0.0), (1.0, 0.0, 0.0), (0.0, 0.6, 0.8)]
    links = tuple(
        rm.Link(
            name=f"seg{i}",
            length=0.24 + 0.05 * i,
            joint=rm.Joint(
                axis=axes[i],
                range=(-1.5 + 0.1 * i, 1.5),
                damping=22.0 + i,
                frictionloss=9.0 + 0.5 * i,
                armature=0.1 * i,
            ),
            actuator=None if i == 3 else rm.Actuator(gear=70.0 + 3 * i, ctrlrange=(-1.0, 0.5 + i)),
            direction=dirs[i],
            quat=rm.axis_angle_quat((1.0, 0.3, 0.0), 0.3 * i),
            radius=0.03,
            density=500.0 + 100 * i,
        )
        for i in range(5)
    )
    return rm.Robot(
        name="Arm-5",
        family="manipulator",
        limbs=(rm.Limb("arm", links, base_pos=(0.0, 0.0, 0.1), tip_offset=0.02),),
        base=rm.Base(floating=False, pos=(0.1, -0.2, 0.3), radius=0.05),
        options=rm.SimOptions(timestep=0.005, integrator="Euler", gravity=(0.0, 0.0, 0.0)),
        split="test",
    )


def quadruped() -> rm.Robot:
    """A floating-base four-legged crawler on the ground: two links a leg (hip yaw, ankle
    pitch), legs mounted with rotations."""
    limbs = []
    for k in range(4):
        ang = math.pi / 4 + k * math.pi / 2
        hip = rm.Link(
            f"leg{k}_hip",
            0.2828,
            rm.Joint(axis=(0.0, 0.0, 1.0), range=(-0.52, 0.52), damping=1.0, armature=1.0),
            rm.Actuator(gear=150.0),
            radius=0.06,
            density=5.0,
        )
        ankle = rm.Link(
            f"leg{k}_ankle",
            0.5656,
            rm.Joint(axis=(0.0, 1.0, 0.0), range=(0.17, 1.57), damping=1.0, armature=1.0),
            rm.Actuator(gear=150.0),
            quat=rm.axis_angle_quat((0.0, 1.0, 0.0), 0.7),
            radius=0.06,
            density=5.0,
        )
        limbs.append(
            rm.Limb(
                f"leg{k}",
                (hip, ankle),
                base_pos=(0.2 * math.cos(ang), 0.2 * math.sin(ang), 0.0),
                base_quat=rm.axis_angle_quat((0.0, 0.0, 1.0), ang),
            )
        )
    return rm.Robot(
        name="Quadruped-test",
        family="crawler",
        limbs=tuple(limbs),
        base=rm.Base(
            floating=True, pos=(0.0, 0.0, 0.75), radius=0.25, inertial=rm.sphere_inertial(0.25, 5.0)
        ),
        options=rm.SimOptions(timestep=0.01, integrator="RK4", frame_skip=5, ground=True),
    )


def limited_arm(integrator: str = "RK4") -> rm.Robot:
    """A 4-link 3-D arm with gravity, tight joint limits and friction loss (constraints
    active in most steps)."""
    axes = [(0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)]
    links = tuple(
        rm.Link(
            name=f"seg{i}",
            length=0.3 + 0.05 * i,
            joint=rm.Joint(
                axis=axes[i],
                range=(-0.25, 0.3),
                damping=25.0 + i,
                frictionloss=6.0 + i,
                armature=1.0,
            ),
            actuator=rm.Actuator(gear=80.0 - 3 * i),
            direction=(0.0, 0.0, 1.0) if i == 0 else (1.0, 0.0, 0.0),
            quat=rm.axis_angle_quat((1.0, 0.2, 0.0), 0.2 * i),
            radius=0.05,
        )
        for i in range(4)
    )
    return rm.Robot(
        name="Arm4",
        family="manipulator",
        limbs=(rm.Limb("arm", links, tip_offset=0.02),),
        options=rm.SimOptions(
            timestep=0.01, integrator=integrator, frame_skip=2, gravity=(0.0, 0.0, -9.81)
        ),
    )


def inertial_arm(
    name: str = "Arm3D", integrator: str = "RK4", gravity=(0.0, 0.0, -9.81)
) -> rm.Robot:
    """Six links: alternating and skewed axes, tilted frames, one passive joint, one link
    with explicit (non-capsule) inertia, limits, friction loss, armature."""
    axes = [(0, 0, 1.0), (0, 1.0, 0), (1.0, 0, 0), (0, 0.6, 0.8), (0, 1.0, 0), (1.0, 0, 0)]
    dirs = [(0, 0, 1.0), (0.6, 0, 0.8), (1.0, 0, 0), (0.6, 0.8, 0), (1.0, 0, 0), (0, 0.6, 0.8)]
    links = []
    for i in range(6):
        inertial = None
        if i == 2:
            inertial = rm.Inertial(
                mass=2.5, com=(0.12, 0.01, -0.02), inertia=(0.02, 0.05, 0.04, 0.003, -0.002, 0.001)
            )
        links.append(
            rm.Link(
                name=f"seg{i}",
                length=0.25 + 0.04 * i,
                joint=rm.Joint(
                    axis=axes[i],
                    range=(-1.4 + 0.1 * i, 1.3),
                    damping=20.0 + 2 * i,
                    frictionloss=8.0 + 0.5 * i,
                    armature=0.5 + 0.1 * i,
                ),
                actuator=None if i == 3 else rm.Actuator(gear=70.0 + 3 * i, ctrlrange=(-1.0, 0.8)),
                direction=dirs[i],
                quat=rm.axis_angle_quat((1.0, 0.3, 0.2), 0.25 * i),
                radius=0.05,
                density=900.0 + 50 * i,
                inertial=inertial,
            )
        )
    return rm.Robot(
        name=name,
        family="custom",
        limbs=(rm.Limb("arm", tuple(links), base_pos=(0.0, 0.0, 0.1), tip_offset=0.02),),
        base=rm.Base(pos=(0.1, -0.2, 0.3)),
        options=rm.SimOptions(timestep=0.005, integrator=integrator, frame_skip=2, gravity=gravity),
    )


def two_limb_tree(integrator: str = "RK4") -> rm.Robot:
    """A fixed base carrying two 3-D chains (a tree), one mounted with a rotation."""

    def limb(k: int, quat) -> rm.Limb:
        links = tuple(
            rm.Link(
                name=f"l{k}_{i}",
                length=0.2 + 0.05 * i,
                joint=rm.Joint(
                    axis=[(0, 0, 1.0), (0, 1.0, 0), (1.0, 0, 0)][i],
                    range=(-1.0, 1.0) if i else None,
                    damping=3.0,
                    frictionloss=0.5 * k,
                    armature=0.2,
                ),
                actuator=rm.Actuator(gear=10.0 + k),
                direction=(1.0, 0.0, 0.0),
                radius=0.03,
            )
            for i in range(3)
        )
        return rm.Limb(
            f"leg{k}",
            links,
            base_pos=(0.1 * (2 * k - 1), 0.05, 0.0),
            base_quat=quat,
            tip_offset=0.01,
        )

    return rm.Robot(
        name="Tree2x3",
        family="custom",
        limbs=(limb(0, (1.0, 0.0, 0.0, 0.0)), limb(1, rm.axis_angle_quat((0.2, 1.0, 0.3), 0.9))),
        options=rm.SimOptions(
            timestep=0.01, integrator=integrator, frame_skip=2, gravity=(0.0, -3.0, -9.81)
        ),
    )


def _servo_parts(i: int) -> tuple[rm.Joint, rm.Actuator | None]:
    """Joint spring / actuator-force limit and actuator of link ``i`` (cycling through the
    kinds): position servo, velocity servo with a force range, general affine actuator,
    passive, motor."""
    k = i % 5
    joint = rm.Joint(
        stiffness=(40.0, 0.0, 25.0, 60.0, 10.0)[k],
        springref=(0.3, 0.0, -0.4, 0.2, 0.0)[k],
        actuatorfrcrange=((-30.0, 25.0), None, None, None, (-12.0, 15.0))[k],
    )
    act = [
        rm.Actuator(gear=2.0, ctrlrange=(-1.5, 1.5), kind="position", kp=40.0, kv=3.0),
        rm.Actuator(gear=1.5, ctrlrange=(-4.0, 4.0), kind="velocity", kv=6.0,
                    forcerange=(-9.0, 8.0)),
        rm.Actuator(gear=3.0, ctrlrange=(-1.0, 1.0), kind="general", gain=20.0,
                    bias=(1.5, -12.0, -2.0)),
        None,
        rm.Actuator(gear=30.0, ctrlrange=(-1.0, 1.0)),
    ][k]
    return joint, act


def servo_arm(integrator: str = "RK4", planar: bool = False, n: int = 5) -> rm.Robot:
    """``n`` (<= 5) links with joint springs, joint actuator-force limits and the actuator
    kinds of :func:`_servo_parts` (all of them for 5 links, all but the motor for 4); 3-D
    (tilted frames, alternating axes, limits, friction loss) or planar (all axes z, no
    limits)."""
    links = []
    for i in range(n):
        sj, act = _servo_parts(i)
        if planar:
            joint = dataclasses.replace(sj, axis=(0.0, 0.0, 1.0), damping=0.5, armature=0.05)
            quat, direction = (1.0, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0)
        else:
            joint = dataclasses.replace(
                sj, axis=[(0, 0, 1.0), (0, 1.0, 0), (1.0, 0, 0), (0, 0.6, 0.8), (0, 1.0, 0)][i],
                range=(-1.2 + 0.1 * i, 1.1), damping=2.0 + i, frictionloss=0.5 * (i % 2),
                armature=0.1)
            quat = rm.axis_angle_quat((1.0, 0.3, 0.2), 0.25 * i)
            direction = [(0, 0, 1.0), (0.6, 0, 0.8), (1.0, 0, 0), (0.6, 0.8, 0), (1.0, 0, 0)][i]
        links.append(rm.Link(name=f"s{i}", length=0.2 + 0.03 * i, joint=joint, actuator=act,
                             direction=direction, quat=quat, radius=0.04, density=800.0))
    return rm.Robot(
        name=f"ServoArm{n}" + ("-planar" if planar else ""),
        family="custom",
        limbs=(rm.Limb("arm", tuple(links), tip_offset=0.02),),
        base=rm.Base(pos=(0.0, 0.0, 0.2)),
        options=rm.SimOptions(timestep=0.005, integrator=integrator, frame_skip=2,
                              gravity=(0.0, 0.0, 0.0) if planar else (0.0, 0.0, -9.81)),
    )


def servo_quadruped() -> rm.Robot:
    """:func:`quadruped` with joint springs, joint actuator-force limits and servos on the
    legs (every kind of :func:`_servo_parts`, the passive one excepted)."""
    r = quadruped()
    kinds = [0, 1, 2, 4, 0, 2, 1, 4]

    def edit(i: int, link: rm.Link) -> rm.Link:
        sj, act = _servo_parts(kinds[i])
        act = dataclasses.replace(act, gear=act.gear * (5.0 if act.kind == "motor" else 2.5))
        frc = sj.actuatorfrcrange
        joint = dataclasses.replace(
            link.joint, stiffness=sj.stiffness * 5.0, springref=sj.springref,
            actuatorfrcrange=None if frc is None else tuple(4.0 * x for x in frc))
        return dataclasses.replace(link, joint=joint, actuator=act)

    return r.map_links(edit).replace(name="ServoQuadruped")


#: The samples every robot-file writer is checked on.
SAMPLES = {"reacher": planar_reacher, "arm": spatial_arm, "quadruped": quadruped}
