"""Kinematics and observations: pytorch-kinematics chains per robot, batched forward kinematics
over a family, and per-subsystem features in the cascade layout (links -> limbs -> robot).

* :mod:`kinematics.cascade`: :class:`CascadeObs`, the layout CASNET consumes.
* :mod:`kinematics.chains`: :func:`robot_chain` (cached chain from the robot's URDF) and
  :class:`FamilyKinematics` (link frames, link ends, fingertips/feet for every world at once).
* :mod:`kinematics.features`: :class:`FeatureSet`, :data:`FEATURE_SETS` (the paper's sets and
  richer named options) and :class:`ObsBuilder`. ``docs/observations.md`` documents them.
"""

from kinematics.cascade import CascadeObs
from kinematics.chains import FamilyKinematics, FKResult, chain_from_file, robot_chain, urdf_text
from kinematics.features import (
    EXTERNAL_FEATURES,
    FEATURE_SETS,
    LIMB_FEATURES,
    LINK_FEATURES,
    FeatureSet,
    ObsBuilder,
    check_limb_order,
    feature_set,
    goal_dim,
    order_limbs_clockwise,
)

__all__ = [
    "CascadeObs",
    "FamilyKinematics",
    "FKResult",
    "robot_chain",
    "chain_from_file",
    "urdf_text",
    "EXTERNAL_FEATURES",
    "FEATURE_SETS",
    "LIMB_FEATURES",
    "LINK_FEATURES",
    "FeatureSet",
    "ObsBuilder",
    "check_limb_order",
    "feature_set",
    "order_limbs_clockwise",
    "goal_dim",
]
