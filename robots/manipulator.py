"""3-D manipulators: the paper's 270 arms, 90 per DOF (5, 6, 7), sampled inside the DOV limits.

Every arm is one limb ("arm") on a fixed base at the origin. Link 0 is a vertical column
turning about +z (yaw); every later link extends along its frame's +x (so at q = 0 the arm
stands up one link and then reaches out horizontally along +x), with hinge axes following
``AXIS_PATTERN``: yaw, pitch, pitch, roll, pitch, roll, pitch (the usual 6-axis industrial
layout, a 7th pitch for 7 DOF, the 5-DOF arm drops the last roll). No gravity, RK4, timestep
0.01, as in the authors' manipulator models.

Sampling: for each DOF ``d`` a ``numpy.random.Generator`` seeded with ``[MANIPULATOR_SEED, d]``
draws, robot by robot, ``d`` link lengths, ``d`` dampings, ``d`` friction losses and ``d``
gears, each uniform in its DOV interval (nominal +- 25 %), rounded to 4 decimals. Robots
``-80 .. -89`` of each DOF are the held-out test robots (the paper's Manipulator-v5x, -v6x,
-v7x groups); draws are i.i.d., so any fixed choice of 10 is a random choice.
"""

from __future__ import annotations

import math

import numpy as np

from robots.dov import PAPER_LIMITS, DOVLimits
from robots.model import Actuator, Base, Joint, Limb, Link, Robot, SimOptions

MANIPULATOR_SEED = 2021
PER_DOF = 90
TEST_PER_DOF = 10
DOFS = (5, 6, 7)
DECIMALS = 4

NOMINAL_LINK_LENGTH = 0.3  # m: the paper's "3 +- 25 %" read as decimetres
NOMINAL_DAMPING = 30.0
NOMINAL_FRICTIONLOSS = 10.0
NOMINAL_GEAR = 80.0

AXIS_PATTERN = ("z", "y", "y", "x", "y", "x", "y")
_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
JOINT_RANGE = (-math.pi / 2.0, math.pi / 2.0)
ARMATURE = 1.0  # the authors' manipulator joints
LINK_RADIUS = 0.04
DENSITY = 1000.0
TIP_OFFSET = LINK_RADIUS  # the fingertip sits on the surface of the last capsule's end cap
BASE_RADIUS = 0.06
CTRLRANGE = (-1.0, 1.0)

TIMESTEP = 0.01
FRAME_SKIP = 5

MANIPULATOR_OPTIONS = SimOptions(
    timestep=TIMESTEP, integrator="RK4", frame_skip=FRAME_SKIP, gravity=(0.0, 0.0, 0.0)
)


def make_manipulator(
    name: str,
    lengths,
    damping,
    frictionloss,
    gear,
    split: str | None = None,
    tags: dict | None = None,
) -> Robot:
    """A manipulator with per-joint DOVs.

    Args:
        name: registry name.
        lengths, damping, frictionloss, gear: (dof,) each; ``dof`` may exceed 7 (the axis
            pattern then repeats from its 4th entry: roll, pitch, roll, ...).
        split: ``"train"``, ``"test"`` or ``None``.
        tags: extra metadata.
    """
    lengths, damping, frictionloss, gear = (
        [float(x) for x in v] for v in (lengths, damping, frictionloss, gear)
    )
    dof = len(lengths)
    if dof == 0 or not (len(damping) == len(frictionloss) == len(gear) == dof):
        raise ValueError(
            f"manipulator {name!r}: lengths, damping, frictionloss and gear need one entry per "
            f"joint (>= 1), got {len(lengths)}, {len(damping)}, {len(frictionloss)}, {len(gear)}"
        )
    links = []
    for i in range(dof):
        axis_name = AXIS_PATTERN[i] if i < len(AXIS_PATTERN) else AXIS_PATTERN[3 + (i - 3) % 2]
        links.append(
            Link(
                name=f"link{i}",
                length=lengths[i],
                joint=Joint(
                    axis=_AXES[axis_name],
                    range=JOINT_RANGE,
                    damping=damping[i],
                    frictionloss=frictionloss[i],
                    armature=ARMATURE,
                ),
                actuator=Actuator(gear=gear[i], ctrlrange=CTRLRANGE),
                direction=(0.0, 0.0, 1.0) if i == 0 else (1.0, 0.0, 0.0),
                radius=LINK_RADIUS,
                density=DENSITY,
            )
        )
    all_tags = {"dof": dof, "axes": "".join(
        AXIS_PATTERN[i] if i < len(AXIS_PATTERN) else AXIS_PATTERN[3 + (i - 3) % 2]
        for i in range(dof))}
    all_tags.update(tags or {})
    return Robot(
        name=name,
        family="manipulator",
        limbs=(Limb(name="arm", links=tuple(links), tip_offset=TIP_OFFSET),),
        base=Base(floating=False, pos=(0.0, 0.0, 0.0), radius=BASE_RADIUS),
        options=MANIPULATOR_OPTIONS,
        split=split,
        tags=all_tags,
    )


def sample_dovs(
    rng: np.random.Generator, dof: int, limits: DOVLimits
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Draw one arm's (lengths, damping, frictionloss, gear), each (dof,), uniform in
    ``limits`` (in that order, rounded to ``DECIMALS``)."""
    out = []
    for iv in (limits.link_length, limits.damping, limits.frictionloss, limits.gear):
        x = np.round(rng.uniform(iv.lo, iv.hi, size=dof), DECIMALS)
        out.append(np.clip(x, iv.lo, iv.hi))
    return tuple(out)


def manipulator_name(dof: int, index: int) -> str:
    return f"Manipulator-v{dof}-{index:02d}"


def paper_manipulators(seed: int = MANIPULATOR_SEED) -> list[Robot]:
    """The 270 manipulators: for DOF 5, 6, 7 in turn, ``Manipulator-v<dof>-00 .. -89``."""
    limits = PAPER_LIMITS["manipulator"]
    robots = []
    for dof in DOFS:
        rng = np.random.default_rng([seed, dof])
        for i in range(PER_DOF):
            lengths, damping, friction, gear = sample_dovs(rng, dof, limits)
            split = "test" if i >= PER_DOF - TEST_PER_DOF else "train"
            robots.append(
                make_manipulator(
                    manipulator_name(dof, i),
                    lengths,
                    damping,
                    friction,
                    gear,
                    split=split,
                    tags={"dov_group": f"Manipulator-v{dof}x", "seed": seed},
                )
            )
    return robots
