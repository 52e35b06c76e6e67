"""Planar reachers: the paper's 18 reacher environments (appendix table "Reacher environments").

Every reacher is one limb ("arm") of hinge joints about +z, links along +x, in the xy plane,
on a fixed base at the origin. Physical values follow the authors' gymnasium-style reacher
(see docs/robots.md): timestep 0.01, RK4, frame skip 2, armature 1, damping 1, frictionloss 0,
first joint unlimited, the others limited to (-3, 3) rad, capsule radius 0.01 at density 1000
(inertia from geometry), motor gear 20 with ctrlrange (-1, 1), fingertip 0.01 beyond the last
link. Gravity keeps MuJoCo's default; it has no effect on hinges about +z.
"""

from __future__ import annotations

from collections.abc import Sequence

from robots.model import Actuator, Base, Joint, Limb, Link, Robot, SimOptions

# Name suffix -> (link lengths in cm as printed in the paper, starred in the paper).
# Rows with 1-5 DOF form the paper's split (starred = train, the rest = test); the three
# 6-DOF rows are the new-DOF-count study (the DOV table limits DOF to [1, 5]).
REACHER_TABLE: dict[str, tuple[tuple[int, ...], bool]] = {
    "10": ((10,), True),
    "11": ((15,), False),
    "12": ((9,), False),
    "20": ((12, 12), True),
    "21": ((9, 14), False),
    "22": ((13, 15), False),
    "30": ((15, 17, 9), True),
    "31": ((8, 11, 12), False),
    "32": ((10, 10, 15), False),
    "40": ((10, 16, 13, 9), True),
    "41": ((13, 14, 7, 7), False),
    "42": ((8, 15, 9, 11), False),
    "50": ((10, 10, 10, 10, 10), True),
    "51": ((15, 8, 9, 11, 13), False),
    "52": ((10, 9, 12, 10, 14), False),
    "60": ((10, 8, 15, 15, 10, 9), True),
    "61": ((8, 9, 7, 13, 14, 7), False),
    "62": ((10, 12, 8, 13, 7, 14), False),
}

# Values from the authors' reacher model files (docs/robots.md, "Reachers").
TIMESTEP = 0.01
FRAME_SKIP = 2
ARMATURE = 1.0
DAMPING = 1.0
FRICTIONLOSS = 0.0
JOINT_RANGE = (-3.0, 3.0)  # every joint but the first, which is unlimited
LINK_RADIUS = 0.01
DENSITY = 1000.0
GEAR = 20.0
CTRLRANGE = (-1.0, 1.0)
TIP_OFFSET = 0.01
BASE_RADIUS = 0.02
PAPER_MAX_DOF = 5  # the DOV table's DOF limit [1, 5]

REACHER_OPTIONS = SimOptions(timestep=TIMESTEP, integrator="RK4", frame_skip=FRAME_SKIP)


def make_reacher(
    name: str,
    lengths: Sequence[float],
    split: str | None = None,
    tags: dict | None = None,
) -> Robot:
    """A planar reacher with the given link lengths (m), root first.

    Args:
        name: registry name.
        lengths: (n_links,) link lengths in metres.
        split: ``"train"``, ``"test"`` or ``None``.
        tags: extra metadata (merged over the defaults ``family``/``dof``).
    """
    if len(lengths) == 0:
        raise ValueError(f"reacher {name!r}: needs at least one link length, got none")
    links = []
    for i, length in enumerate(lengths):
        joint = Joint(
            axis=(0.0, 0.0, 1.0),
            range=None if i == 0 else JOINT_RANGE,
            damping=DAMPING,
            frictionloss=FRICTIONLOSS,
            armature=ARMATURE,
        )
        links.append(
            Link(
                name=f"link{i}",
                length=float(length),
                joint=joint,
                actuator=Actuator(gear=GEAR, ctrlrange=CTRLRANGE),
                direction=(1.0, 0.0, 0.0),
                radius=LINK_RADIUS,
                density=DENSITY,
            )
        )
    limb = Limb(name="arm", links=tuple(links), tip_offset=TIP_OFFSET)
    all_tags = {"dof": len(lengths)}
    all_tags.update(tags or {})
    return Robot(
        name=name,
        family="reacher",
        limbs=(limb,),
        base=Base(floating=False, pos=(0.0, 0.0, 0.0), radius=BASE_RADIUS),
        options=REACHER_OPTIONS,
        split=split,
        tags=all_tags,
    )


def paper_reachers() -> list[Robot]:
    """The 18 reachers of the paper's table, in table order.

    Split: starred 1-5 DOF rows -> ``"train"``, other 1-5 DOF rows -> ``"test"``, 6-DOF rows ->
    ``None`` with ``tags["group"] == "ood-dof"`` (``tags["retrain"]`` marks the starred
    Reacher-v60 that the paper retrains on).
    """
    robots = []
    for suffix, (cm, starred) in REACHER_TABLE.items():
        dof = len(cm)
        lengths = [c / 100.0 for c in cm]
        tags: dict = {"paper_starred": starred, "dov_group": f"Reacher-v{dof}x"}
        if dof > PAPER_MAX_DOF:
            split = None
            tags.update(group="ood-dof", ood=True, retrain=starred)
        else:
            split = "train" if starred else "test"
            tags.update(group="paper")
        robots.append(make_reacher(f"Reacher-v{suffix}", lengths, split=split, tags=tags))
    return robots
