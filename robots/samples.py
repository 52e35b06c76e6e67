"""Small robots built from the model by hand, for tests, benchmarks and examples: each
exercises features the paper's families leave out (tilted frames, skewed link directions,
passive joints, friction loss, a floating base on the ground).

:data:`SAMPLES` (planar reacher, 3-D arm, quadruped) are the robots the MJCF and URDF writers
are checked on; :func:`limited_arm` keeps joint limits and friction loss active in most steps
(gradient and bit-identity checks of the Warp simulator).
"""

from __future__ import annotations

import math

from robots.model import (
    Actuator,
    Base,
    Joint,
    Limb,
    Link,
    Robot,
    SimOptions,
    axis_angle_quat,
    sphere_inertial,
)

__all__ = ["SAMPLES", "limited_arm", "planar_reacher", "quadruped", "spatial_arm"]


def planar_reacher(
    n: int = 3,
    *,
    integrator: str = "RK4",
    length_step: float = 0.01,
    name: str = "PlanarReacher-3",
) -> Robot:
    """``n`` links about z of 0.1, 0.1 + length_step, ... m; the first joint unlimited, the
    others limited to +-3 rad; a training-split robot whose tags need XML escaping."""
    links = tuple(
        Link(
            name=f"link{i}",
            length=0.1 + length_step * i,
            joint=Joint(
                axis=(0.0, 0.0, 1.0),
                range=None if i == 0 else (-3.0, 3.0),
                damping=1.0,
                armature=1.0,
            ),
            actuator=Actuator(gear=20.0),
            radius=0.01,
        )
        for i in range(n)
    )
    return Robot(
        name=name,
        family="reacher",
        limbs=(Limb("arm", links, tip_offset=0.01),),
        options=SimOptions(timestep=0.01, integrator=integrator, frame_skip=2),
        split="train",
        tags={"dov_group": 3, "note": 'quotes " and <tags>'},
    )


def spatial_arm() -> Robot:
    """Five links, alternating axes, tilted frames, skewed link directions, one passive joint."""
    axes = [(0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)]
    dirs = [(0.0, 0.0, 1.0), (0.6, 0.0, 0.8), (0.6, 0.8, 0.0), (1.0, 0.0, 0.0), (0.0, 0.6, 0.8)]
    links = tuple(
        Link(
            name=f"seg{i}",
            length=0.24 + 0.05 * i,
            joint=Joint(
                axis=axes[i],
                range=(-1.5 + 0.1 * i, 1.5),
                damping=22.0 + i,
                frictionloss=9.0 + 0.5 * i,
                armature=0.1 * i,
            ),
            actuator=None if i == 3 else Actuator(gear=70.0 + 3 * i, ctrlrange=(-1.0, 0.5 + i)),
            direction=dirs[i],
            quat=axis_angle_quat((1.0, 0.3, 0.0), 0.3 * i),
            radius=0.03,
            density=500.0 + 100 * i,
        )
        for i in range(5)
    )
    return Robot(
        name="Arm-5",
        family="manipulator",
        limbs=(Limb("arm", links, base_pos=(0.0, 0.0, 0.1), tip_offset=0.02),),
        base=Base(floating=False, pos=(0.1, -0.2, 0.3), radius=0.05),
        options=SimOptions(timestep=0.005, integrator="Euler", gravity=(0.0, 0.0, 0.0)),
        split="test",
    )


def quadruped() -> Robot:
    """A floating-base four-legged crawler on the ground: two links a leg (hip yaw, ankle
    pitch), legs mounted with rotations."""
    limbs = []
    for k in range(4):
        ang = math.pi / 4 + k * math.pi / 2
        hip = Link(
            f"leg{k}_hip",
            0.2828,
            Joint(axis=(0.0, 0.0, 1.0), range=(-0.52, 0.52), damping=1.0, armature=1.0),
            Actuator(gear=150.0),
            radius=0.06,
            density=5.0,
        )
        ankle = Link(
            f"leg{k}_ankle",
            0.5656,
            Joint(axis=(0.0, 1.0, 0.0), range=(0.17, 1.57), damping=1.0, armature=1.0),
            Actuator(gear=150.0),
            quat=axis_angle_quat((0.0, 1.0, 0.0), 0.7),
            radius=0.06,
            density=5.0,
        )
        limbs.append(
            Limb(
                f"leg{k}",
                (hip, ankle),
                base_pos=(0.2 * math.cos(ang), 0.2 * math.sin(ang), 0.0),
                base_quat=axis_angle_quat((0.0, 0.0, 1.0), ang),
            )
        )
    return Robot(
        name="Quadruped-test",
        family="crawler",
        limbs=tuple(limbs),
        base=Base(
            floating=True, pos=(0.0, 0.0, 0.75), radius=0.25, inertial=sphere_inertial(0.25, 5.0)
        ),
        options=SimOptions(timestep=0.01, integrator="RK4", frame_skip=5, ground=True),
    )


def limited_arm(integrator: str = "RK4") -> Robot:
    """A 4-link 3-D arm with gravity, tight joint limits and friction loss (constraints
    active in most steps)."""
    axes = [(0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)]
    links = tuple(
        Link(
            name=f"seg{i}",
            length=0.3 + 0.05 * i,
            joint=Joint(
                axis=axes[i],
                range=(-0.25, 0.3),
                damping=25.0 + i,
                frictionloss=6.0 + i,
                armature=1.0,
            ),
            actuator=Actuator(gear=80.0 - 3 * i),
            direction=(0.0, 0.0, 1.0) if i == 0 else (1.0, 0.0, 0.0),
            quat=axis_angle_quat((1.0, 0.2, 0.0), 0.2 * i),
            radius=0.05,
        )
        for i in range(4)
    )
    return Robot(
        name="Arm4",
        family="manipulator",
        limbs=(Limb("arm", links, tip_offset=0.02),),
        options=SimOptions(
            timestep=0.01, integrator=integrator, frame_skip=2, gravity=(0.0, 0.0, -9.81)
        ),
    )


#: The samples every robot-file writer is checked on.
SAMPLES = {"reacher": planar_reacher, "arm": spatial_arm, "quadruped": quadruped}
