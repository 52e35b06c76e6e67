"""Robot morphologies: the model, the paper's families, DOV space, OOD generators, MJCF/URDF.

Public names: the model classes (:mod:`robots.model`), the registry API
(:func:`get`, :func:`names`, :func:`family`, :func:`families`, :class:`Family`), the DOV API
(:class:`DOVLimits`, :class:`Interval`, :func:`check_dov_limits`, :func:`limits_for`,
:func:`dov_vector`, :func:`distance`), :func:`nearest_train_distance` (over the registry's
training robots) and the OOD generators (:func:`ood_reachers`, :func:`widened`). Documentation
of every family choice: ``docs/robots.md``.
"""

from robots.dov import (
    PAPER_LIMITS,
    DOVLimits,
    Interval,
    check_dov_limits,
    distance,
    dov_vector,
    limits_for,
    pairwise_distances,
    paper_limits,
)
from robots.model import (
    Actuator,
    Base,
    Inertial,
    Joint,
    Limb,
    Link,
    Robot,
    SimOptions,
    ValidationError,
    axis_angle_quat,
    capsule_inertial,
    forward_kinematics,
    quat_to_mat,
    sphere_inertial,
)
from robots.ood import ood_reachers, outside_limits, widened
from robots.registry import (
    Family,
    all_robots,
    families,
    family,
    get,
    names,
    nearest_train_distance,
)

__all__ = [
    "Actuator",
    "Base",
    "Inertial",
    "Joint",
    "Limb",
    "Link",
    "Robot",
    "SimOptions",
    "ValidationError",
    "axis_angle_quat",
    "capsule_inertial",
    "forward_kinematics",
    "quat_to_mat",
    "sphere_inertial",
    "Family",
    "families",
    "family",
    "get",
    "names",
    "all_robots",
    "dov_vector",
    "distance",
    "pairwise_distances",
    "nearest_train_distance",
    "ood_reachers",
    "outside_limits",
    "widened",
    "PAPER_LIMITS",
    "DOVLimits",
    "Interval",
    "check_dov_limits",
    "limits_for",
    "paper_limits",
]
