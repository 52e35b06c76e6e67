"""Per-subsystem observation features in the cascade layout (links -> limbs -> robot).

A :class:`FeatureSet` names the features at each level; :data:`FEATURE_SETS` holds the paper's
sets (``"paper"``, the default) and richer named options per family; :class:`ObsBuilder`
compiles a family once (static features, index tensors) and then turns padded simulator state
into a :class:`~kinematics.cascade.CascadeObs` with a few batched torch ops, no Python loop over
worlds. ``docs/observations.md`` documents every feature, unit and frame.

Link features (one row per actuator-link pair; dimension in brackets):

* ``qpos`` [1] hinge angle, rad (raw, not wrapped); ``qvel`` [1] hinge velocity, rad/s;
  ``sincos`` [2] (sin q, cos q).
* ``length`` [1] ``Link.length``, m.
* ``range`` [2] joint (lower, upper), rad; an unlimited joint reports (-pi, pi).
* ``axis`` [3] hinge axis in the base (torso) frame at the zero configuration: static
  morphology that tells a coxa (vertical axis) from a femur/tibia and, through the leg's
  heading, a radial leg from a bilateral one. ``axis_local`` [3] the axis in the link frame.
* ``damping``, ``frictionloss``, ``armature``, ``gear`` [1 each] raw values (N m s/rad, N m,
  kg m^2, N m); ``damping_norm``, ``frictionloss_norm``, ``gear_norm`` [1 each] divided by the
  DOV nominal (centre of the manipulator DOV interval: 30, 10, 80), so they are ~1 +- 0.25.
* ``link_end`` [3] the link's end (next joint / foot) from forward kinematics, in the base
  frame (position relative to the base, rotated into the base's orientation), m.

Limb features: ``base_loc`` [2] (x, y) of the limb's attachment in the base frame relative to
the base's centre of mass (the paper's "coxa's base location with respect to the COM");
``base_loc3`` [3] the same with z; ``tip`` [3] the limb's end-effector site in the base frame
(forward kinematics).

External features: ``goal`` [G] the desired goal (G = 2, (x, y), for reachers; 3 for
manipulators), always first when present so that goal relabelling (HER) knows where it is;
``fingertip`` [G] the first limb's tip site, world frame (the achieved goal); ``goal_delta``
[G] goal - fingertip; ``torso_height`` [1] base z; ``torso_quat`` [4] base orientation
(w, x, y, z); ``torso_linvel`` [3] free-joint linear velocity (world frame); ``torso_angvel``
[3] free-joint angular velocity (base frame).

Ordering rule for parallel subsystems (the paper's "sequence of observations"): limbs appear
in ``Robot.limbs`` order, which every family defines clockwise about +z seen from above
(:mod:`robots.crawler`: starting at the front-right leg). :func:`check_limb_order` verifies it
and :class:`ObsBuilder` refuses a multi-limb robot that breaks it, since the action layout
(``Robot.links`` order) must match the observation order and cannot be silently permuted;
:func:`order_limbs_clockwise` reorders a robot's limbs (and so its links and actuators) by
geometry, returning a note with the mapping (the evaluation of a user's robot file does so).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from kinematics.cascade import CascadeObs
from kinematics.chains import FamilyKinematics, FKResult, quat_to_rotmat
from robots.model import Robot

__all__ = [
    "LINK_FEATURES",
    "LIMB_FEATURES",
    "EXTERNAL_FEATURES",
    "FeatureSet",
    "FEATURE_SETS",
    "feature_set",
    "goal_dim",
    "check_limb_order",
    "order_limbs_clockwise",
    "ObsBuilder",
]

# Nominal values of the manipulator DOVs (centres of the paper's "x +- 25 %" intervals).
NOMINAL_DAMPING = 30.0
NOMINAL_FRICTIONLOSS = 10.0
NOMINAL_GEAR = 80.0
UNLIMITED_RANGE = (-math.pi, math.pi)

LINK_FEATURES: dict[str, int] = {
    "qpos": 1,
    "qvel": 1,
    "sincos": 2,
    "length": 1,
    "range": 2,
    "axis": 3,
    "axis_local": 3,
    "damping": 1,
    "frictionloss": 1,
    "armature": 1,
    "gear": 1,
    "damping_norm": 1,
    "frictionloss_norm": 1,
    "gear_norm": 1,
    "link_end": 3,
}
LIMB_FEATURES: dict[str, int] = {"base_loc": 2, "base_loc3": 3, "tip": 3}
# -1: the family's goal dimension G.
EXTERNAL_FEATURES: dict[str, int] = {
    "goal": -1,
    "fingertip": -1,
    "goal_delta": -1,
    "torso_height": 1,
    "torso_quat": 4,
    "torso_linvel": 3,
    "torso_angvel": 3,
}
_STATIC_LINK = {"length", "range", "axis", "axis_local", "damping", "frictionloss", "armature",
                "gear", "damping_norm", "frictionloss_norm", "gear_norm"}
_FK_LINK = {"link_end"}
_FK_LIMB = {"tip"}
_FK_EXT = {"fingertip", "goal_delta"}
_GOAL_EXT = {"goal", "goal_delta"}


@dataclass(frozen=True)
class FeatureSet:
    """Names of the features at each cascade level, in the order they are concatenated.

    Attributes:
        link: per actuator-link pair (keys of :data:`LINK_FEATURES`).
        limb: per limb, the encoder-specific input of the second encoder (keys of
            :data:`LIMB_FEATURES`); empty for chains.
        external: joined with the robot representation before the meta-policy (keys of
            :data:`EXTERNAL_FEATURES`).
        depth: cascade depth, 1 (links -> robot) or 2 (links -> limbs -> robot).
    """

    link: tuple[str, ...]
    limb: tuple[str, ...] = ()
    external: tuple[str, ...] = ()
    depth: int = 1

    def __post_init__(self):
        for level, names, known in (
            ("link", self.link, LINK_FEATURES),
            ("limb", self.limb, LIMB_FEATURES),
            ("external", self.external, EXTERNAL_FEATURES),
        ):
            for n in names:
                if n not in known:
                    raise ValueError(
                        f"unknown {level} feature {n!r}; known: {', '.join(known)}"
                    )
            if len(set(names)) != len(names):
                raise ValueError(f"{level} features repeat a name: {names}")
        if not self.link:
            raise ValueError("a feature set needs at least one link feature")
        if self.depth not in (1, 2):
            raise ValueError(f"depth must be 1 or 2, got {self.depth}")
        if "goal" in self.external and self.external[0] != "goal":
            raise ValueError("'goal' must be the first external feature (HER relabels it)")

    @property
    def needs_fk(self) -> bool:
        return bool(set(self.link) & _FK_LINK or set(self.limb) & _FK_LIMB
                    or set(self.external) & _FK_EXT)

    @property
    def needs_goal(self) -> bool:
        return bool(set(self.external) & _GOAL_EXT)

    def link_dim(self) -> int:
        return sum(LINK_FEATURES[n] for n in self.link)

    def limb_dim(self) -> int:
        return sum(LIMB_FEATURES[n] for n in self.limb)

    def ext_dim(self, goal_dim: int) -> int:
        return sum(goal_dim if EXTERNAL_FEATURES[n] < 0 else EXTERNAL_FEATURES[n]
                   for n in self.external)


FEATURE_SETS: dict[str, dict[str, FeatureSet]] = {
    "reacher": {
        # The paper: "joint position, joint angular velocity and link-length for each
        # actuator-link pair"; the goal is the external observation.
        "paper": FeatureSet(link=("qpos", "qvel", "length"), external=("goal",)),
        "rich": FeatureSet(
            link=("qpos", "sincos", "qvel", "length", "link_end"),
            external=("goal", "fingertip", "goal_delta"),
        ),
    },
    "crawler": {
        # The paper: "link-length, joint-range, actuator's axis of rotation and joint-position"
        # per pair; "coxa's base location with respect to the COM" per leg.
        "paper": FeatureSet(
            link=("length", "range", "axis", "qpos"), limb=("base_loc",), depth=2
        ),
        "rich": FeatureSet(
            link=("length", "range", "axis", "qpos", "qvel", "link_end"),
            limb=("base_loc", "tip"),
            external=("torso_height", "torso_quat", "torso_linvel", "torso_angvel"),
            depth=2,
        ),
    },
    "manipulator": {
        # The paper lists no state for manipulators; the authors' code uses length, axis,
        # qpos, qvel, damping, friction and gear per joint. Ours normalises the three
        # dynamics DOVs by their nominal value so every feature is O(1).
        # The fingertip (achieved goal) is external too, so hindsight relabelling can read
        # the achieved goal of any stored observation.
        "paper": FeatureSet(
            link=("qpos", "qvel", "length", "axis", "damping_norm", "frictionloss_norm",
                  "gear_norm"),
            external=("goal", "fingertip"),
        ),
        "rich": FeatureSet(
            link=("qpos", "sincos", "qvel", "length", "axis", "damping_norm",
                  "frictionloss_norm", "gear_norm", "link_end"),
            external=("goal", "fingertip", "goal_delta"),
        ),
    },
}

GOAL_DIM = {"reacher": 2, "manipulator": 3, "crawler": 0}


def goal_dim(family: str) -> int:
    """Dimension of the goal of a family's task (0: no goal)."""
    return GOAL_DIM.get(family, 0)


def feature_set(family: str, name: str | FeatureSet = "paper") -> FeatureSet:
    """A named feature set of a family (or ``name`` itself when it is a :class:`FeatureSet`)."""
    if isinstance(name, FeatureSet):
        return name
    if family not in FEATURE_SETS:
        raise KeyError(
            f"no feature sets for family {family!r} (known: {', '.join(FEATURE_SETS)}); "
            "pass a FeatureSet explicitly"
        )
    sets = FEATURE_SETS[family]
    if name not in sets:
        raise KeyError(
            f"no feature set {name!r} for family {family!r}; known: {', '.join(sets)}"
        )
    return sets[name]


def limb_azimuths(robot: Robot) -> list[float]:
    """Azimuth (rad, atan2(y, x)) of each limb's attachment about the base's centre of mass."""
    com = robot.base.inertial.com if robot.base.inertial is not None else (0.0, 0.0, 0.0)
    return [math.atan2(lb.base_pos[1] - com[1], lb.base_pos[0] - com[0]) for lb in robot.limbs]


def check_limb_order(robot: Robot) -> bool:
    """True when the limbs go round the base clockwise about +z exactly once (the domain's
    ordering rule); always true for a single limb. Limbs attached on the vertical axis
    through the centre of mass have no azimuth and are not checked."""
    com = robot.base.inertial.com if robot.base.inertial is not None else (0.0, 0.0, 0.0)
    az = [
        a for a, lb in zip(limb_azimuths(robot), robot.limbs, strict=True)
        if math.hypot(lb.base_pos[0] - com[0], lb.base_pos[1] - com[1]) > 1e-9
    ]
    if len(az) < 2:
        return True
    two_pi = 2.0 * math.pi
    # Clockwise steps a_i -> a_{i+1} decrease the azimuth; once round is 2 pi in total.
    total = sum((az[i] - az[(i + 1) % len(az)]) % two_pi for i in range(len(az)))
    return abs(total - two_pi) < 1e-6


def order_limbs_clockwise(robot: Robot, forward_deg: float = 90.0) -> tuple[Robot, str | None]:
    """The robot with its limbs in the domain's ordering rule, by geometry: sorted clockwise
    about +z by the azimuth of their attachment about the base's centre of mass
    (:func:`limb_azimuths`), starting with the first limb clockwise from ``forward_deg`` (the
    crawler family's forward, +y: its front-right leg first). Vendors list legs FL, FR, RL, RR
    (Unitree) or LF, RF, LH, RH (ANYmal), which the rule refuses. Only the order of
    ``Robot.limbs`` (and so of the links, actuators and observations) changes: every body,
    joint and name stays as it was. Returns ``(robot, note)``; ``note`` names the mapping,
    ``None`` when the order already holds (or the robot has one limb)."""
    if len(robot.limbs) < 2 or check_limb_order(robot):
        return robot, None
    az = limb_azimuths(robot)
    fwd = math.radians(forward_deg)
    order = sorted(range(len(az)), key=lambda i: ((fwd - az[i]) % (2 * math.pi), i))
    limbs = tuple(robot.limbs[i] for i in order)
    out = robot.replace(limbs=limbs)
    if not check_limb_order(out):  # two limbs at one azimuth: no clockwise order exists
        raise ValueError(f"robot {robot.name!r}: its limbs cannot be put in clockwise order "
                         f"(azimuths {[round(math.degrees(a), 1) for a in az]} deg)")

    def label(lb) -> str:
        return f"{lb.name} ({lb.links[0].name}, {math.degrees(az[robot.limbs.index(lb)]):.1f} deg)"

    note = ("limbs reordered clockwise about +z (the domain's ordering rule, first the limb "
            f"clockwise from {forward_deg:g} deg): " + ", ".join(
                f"{k + 1}. {label(lb)}" for k, lb in enumerate(limbs))
            + f"; file order was {', '.join(lb.name for lb in robot.limbs)}")
    tags = dict(out.tags)
    tags["import_notes"] = [*tags.get("import_notes", []), note]
    return out.replace(tags=tags), note


class ObsBuilder:
    """Builds :class:`CascadeObs` for every world of a family; compiled once.

    Args:
        robots: the family's robots (all of one family unless ``features`` is a FeatureSet).
        world_robot: (nworld,) robot index per world (``Simulator.world_robot``).
        features: a feature-set name of the family (``"paper"``, ``"rich"``) or a FeatureSet.
        family: the family whose sets and goal dimension apply (default: the robots').
        kinematics: a :class:`FamilyKinematics` of the same robots and worlds to reuse.
        dtype, device: of the observations.

    Attributes:
        features: the resolved FeatureSet; ``link_dim``, ``limb_dim``, ``ext_dim``: F_link,
        F_limb, F_ext; ``goal_dim``: G; ``max_limbs``, ``max_links``: L, K; ``n_links`` (nworld,
        L) and ``n_limbs`` (nworld,) lengths; ``flat_dim`` (nworld,) length of each world's flat
        observation (:meth:`flatten`).
    """

    def __init__(
        self,
        robots: Sequence[Robot],
        world_robot: Sequence[int] | torch.Tensor,
        features: str | FeatureSet = "paper",
        family: str | None = None,
        kinematics: FamilyKinematics | None = None,
        dtype: torch.dtype = torch.float32,
        device: str | torch.device = "cpu",
    ):
        self.robots = list(robots)
        if not self.robots:
            raise ValueError("ObsBuilder needs at least one robot")
        fams = sorted({r.family for r in self.robots})
        if family is None:
            if len(fams) != 1:
                raise ValueError(f"robots of several families {fams}: pass family=...")
            family = fams[0]
        self.family = family
        self.features = feature_set(family, features)
        self.goal_dim = goal_dim(family)
        if self.features.needs_goal and self.goal_dim == 0:
            raise ValueError(f"family {family!r} has no goal; feature set asks for one")
        if ("fingertip" in self.features.external) and self.goal_dim == 0:
            raise ValueError(f"family {family!r} has no goal space for 'fingertip'")
        for r in self.robots:
            if any(lk.actuator is None for lk in r.links):
                raise ValueError(
                    f"robot {r.name!r} has a passive joint: the cascade layout needs one "
                    "actuator per link"
                )
            if not check_limb_order(r):
                raise ValueError(
                    f"robot {r.name!r}: limbs are not in clockwise order about +z (azimuths "
                    f"{[round(math.degrees(a), 1) for a in limb_azimuths(r)]} deg); the domain's "
                    "ordering rule needs Robot.limbs sorted clockwise"
                )
        if self.features.depth == 1 and any(r.n_legs != 1 for r in self.robots):
            raise ValueError("a depth-1 feature set needs single-limb robots")
        self.dtype = dtype
        self.device = torch.device(device)
        self.world_robot = torch.as_tensor(world_robot, dtype=torch.long).to(self.device)
        self.nworld = int(self.world_robot.numel())
        if kinematics is None and (self.features.needs_fk or "axis" in self.features.link):
            kinematics = FamilyKinematics(self.robots, self.world_robot, dtype, self.device)
        self.kinematics = kinematics
        self.max_limbs = max(r.n_legs for r in self.robots)
        self.max_links = max(lb.dof for r in self.robots for lb in r.limbs)
        self.link_dim = self.features.link_dim()
        self.limb_dim = self.features.limb_dim()
        self.ext_dim = self.features.ext_dim(self.goal_dim)
        self._compile()

    # --- compilation -------------------------------------------------------------------------
    def _static_link(self, robot: Robot, ri: int, axis_base: torch.Tensor) -> torch.Tensor:
        n_l, n_k = self.max_limbs, self.max_links
        cols = [n for n in self.features.link if n in _STATIC_LINK]
        width = sum(LINK_FEATURES[n] for n in cols)
        out = torch.zeros(n_l, n_k, width, dtype=torch.float64)
        for li, limb in enumerate(robot.limbs):
            for ki, lk in enumerate(limb.links):
                row: list[float] = []
                for n in cols:
                    j, a = lk.joint, lk.actuator
                    if n == "length":
                        row.append(lk.length)
                    elif n == "range":
                        row.extend(j.range if j.range is not None else UNLIMITED_RANGE)
                    elif n == "axis":
                        row.extend(axis_base[li, ki].tolist())
                    elif n == "axis_local":
                        row.extend(j.axis)
                    elif n == "damping":
                        row.append(j.damping)
                    elif n == "frictionloss":
                        row.append(j.frictionloss)
                    elif n == "armature":
                        row.append(j.armature)
                    elif n == "gear":
                        row.append(a.gear)
                    elif n == "damping_norm":
                        row.append(j.damping / NOMINAL_DAMPING)
                    elif n == "frictionloss_norm":
                        row.append(j.frictionloss / NOMINAL_FRICTIONLOSS)
                    elif n == "gear_norm":
                        row.append(a.gear / NOMINAL_GEAR)
                out[li, ki] = torch.tensor(row, dtype=torch.float64)
        return out

    def _compile(self) -> None:
        rs = self.robots
        n_r, n_l, n_k = len(rs), self.max_limbs, self.max_links
        axis_base = torch.zeros(n_r, n_l, n_k, 3, dtype=torch.float64)
        if "axis" in self.features.link:
            # Static: the hinge axes at q = 0 with the base at the identity pose.
            kin0 = FamilyKinematics(rs, list(range(n_r)), dtype=torch.float64)
            nq = max(r.dof + (7 if r.base.floating else 0) for r in rs)
            q0 = torch.zeros(n_r, nq, dtype=torch.float64)  # base pose passed explicitly
            res = kin0.forward(q0, base_pos=torch.zeros(n_r, 3, dtype=torch.float64),
                               base_quat=torch.tensor([[1.0, 0, 0, 0]] * n_r,
                                                      dtype=torch.float64))
            local = kin0.axis.new_zeros(n_r, n_l, n_k, 3)
            for ri, r in enumerate(rs):
                for li, limb in enumerate(r.limbs):
                    for ki, lk in enumerate(limb.links):
                        local[ri, li, ki] = torch.tensor(lk.joint.axis, dtype=torch.float64)
            axis_base = (res.link_rot @ local[..., None])[..., 0]

        static = torch.stack([self._static_link(r, ri, axis_base[ri]) for ri, r in enumerate(rs)])
        n_links = torch.zeros(n_r, n_l, dtype=torch.long)
        n_limbs = torch.tensor([r.n_legs for r in rs], dtype=torch.long)
        qcol = torch.full((n_r, n_l, n_k), -1, dtype=torch.long)
        vcol = torch.full((n_r, n_l, n_k), -1, dtype=torch.long)
        limb_static = torch.zeros(n_r, n_l, 3, dtype=torch.float64)
        for ri, r in enumerate(rs):
            qoff, voff = (7, 6) if r.base.floating else (0, 0)
            com = r.base.inertial.com if r.base.inertial is not None else (0.0, 0.0, 0.0)
            j = 0
            for li, limb in enumerate(r.limbs):
                n_links[ri, li] = limb.dof
                limb_static[ri, li] = torch.tensor(
                    [limb.base_pos[i] - com[i] for i in range(3)], dtype=torch.float64
                )
                for ki in range(limb.dof):
                    qcol[ri, li, ki] = qoff + j
                    vcol[ri, li, ki] = voff + j
                    j += 1
        wr = self.world_robot
        dt, dev = self.dtype, self.device
        self._static_link_w = static.to(dt).to(dev)[wr]  # (B, L, K, Fs)
        self.n_links = n_links.to(dev)[wr]
        self.n_limbs = n_limbs.to(dev)[wr]
        self._qcol = qcol.to(dev)[wr].reshape(self.nworld, -1)
        self._vcol = vcol.to(dev)[wr].reshape(self.nworld, -1)
        self._link_mask = (qcol >= 0).to(dev)[wr]
        self._limb_mask = (torch.arange(n_l)[None, :] < n_limbs[:, None]).to(dev)[wr]
        self._limb_static_w = limb_static.to(dt).to(dev)[wr]
        self.floating = torch.tensor([r.base.floating for r in rs], device=dev)[wr]
        self._fixed_base_pos_w = torch.tensor(
            [r.base.pos if not r.base.floating else (0.0, 0.0, 0.0) for r in rs], dtype=dt,
            device=dev)[wr]
        self._flat_compile()

    def _flat_compile(self) -> None:
        e, fl, f = self.ext_dim, self.limb_dim, self.link_dim
        n_l, n_k = self.max_limbs, self.max_links
        total = e + n_l * fl + n_l * n_k * f
        rows = []
        for w in range(self.nworld):
            idx = list(range(e))
            for li in range(int(self.n_limbs[w])):
                idx.extend(e + li * fl + i for i in range(fl))
                for ki in range(int(self.n_links[w, li])):
                    base = e + n_l * fl + (li * n_k + ki) * f
                    idx.extend(range(base, base + f))
            rows.append(idx)
        self.flat_dim = torch.tensor([len(r) for r in rows], dtype=torch.long, device=self.device)
        width = int(self.flat_dim.max()) if rows else 0
        index = torch.full((self.nworld, width), total, dtype=torch.long)  # total: zero column
        for w, r in enumerate(rows):
            index[w, : len(r)] = torch.tensor(r, dtype=torch.long)
        self._flat_index = index.to(self.device)
        self._flat_cols: dict[tuple[int, int], torch.Tensor] = {}

    # --- building ----------------------------------------------------------------------------
    def _to_base_frame(self, points: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor:
        """World points (B, ..., 3) in each world's base frame: the free joint's pose for a
        floating base, the fixed base's position (no rotation) otherwise."""
        qp = qpos.to(device=self.device, dtype=self.dtype)
        pos = self._fixed_base_pos_w
        shape = points.shape
        flat = points.reshape(shape[0], -1, 3)
        if bool(self.floating.any()):
            fl = self.floating[:, None]
            pos = torch.where(fl, qp[:, :3], pos)
            eye = torch.eye(3, dtype=self.dtype, device=self.device).expand(shape[0], 3, 3)
            rot = torch.where(fl[..., None], quat_to_rotmat(qp[:, 3:7]), eye)
            return ((flat - pos[:, None, :]) @ rot).reshape(shape)  # R^T (p - p0), row form
        return (flat - pos[:, None, :]).reshape(shape)

    def _gather(self, x: torch.Tensor, cols: torch.Tensor) -> torch.Tensor:
        """Columns ``cols`` (B, L*K) of x (B, W), 0 where cols < 0, as (B, L, K)."""
        x = x.to(device=self.device, dtype=self.dtype)
        width = x.shape[1] + 1
        key = (id(cols), width)
        flat = self._flat_cols.get(key)
        if flat is None:
            # one index_select on the flattened rows: several times faster than gather on CPU
            c = torch.where(cols < 0, width - 1, cols)
            flat = (torch.arange(self.nworld, device=self.device)[:, None] * width + c).reshape(-1)
            self._flat_cols[key] = flat
        x_ext = torch.nn.functional.pad(x, (0, 1))
        return x_ext.reshape(-1).index_select(0, flat).reshape(
            self.nworld, self.max_limbs, self.max_links
        )

    def build(
        self,
        qpos: torch.Tensor,
        qvel: torch.Tensor,
        goal: torch.Tensor | None = None,
        fk: FKResult | None = None,
        site_xpos: torch.Tensor | None = None,
    ) -> CascadeObs:
        """Observations of every world.

        Args:
            qpos: (nworld, nq_max) padded positions (``Simulator.qpos``).
            qvel: (nworld, nv_max) padded velocities (``Simulator.qvel``).
            goal: (nworld, G) desired goals, when the feature set uses one.
            fk: forward kinematics of these states (computed here when needed and not given).
            site_xpos: (nworld, L, 3) world positions of the limb tip sites of these states
                (``Simulator.site_xpos``); when given, tip features (``tip``, ``fingertip``,
                ``goal_delta``) use them and forward kinematics runs only for ``link_end``.

        Returns:
            CascadeObs with link (nworld, L, K, F_link), n_links (nworld, L), limb (nworld, L,
            F_limb), n_limbs (nworld,), external (nworld, F_ext); fresh tensors every call.
        """
        b = self.nworld
        if qpos.shape[0] != b or qvel.shape[0] != b:
            raise ValueError(
                f"qpos/qvel must have {b} rows, got {tuple(qpos.shape)} and {tuple(qvel.shape)}"
            )
        fs = self.features
        if fs.needs_goal:
            if goal is None or tuple(goal.shape) != (b, self.goal_dim):
                got = None if goal is None else tuple(goal.shape)
                raise ValueError(f"goal must have shape ({b}, {self.goal_dim}), got {got}")
            goal = goal.to(device=self.device, dtype=self.dtype)
        if site_xpos is not None:
            tips = site_xpos.to(device=self.device, dtype=self.dtype)
            if tips.shape[:2] != (b, self.max_limbs):
                raise ValueError(
                    f"site_xpos must have shape ({b}, {self.max_limbs}, 3), got "
                    f"{tuple(tips.shape)}"
                )
            need_fk = "link_end" in fs.link
        else:
            tips = None
            need_fk = fs.needs_fk
        if need_fk and fk is None:
            fk = self.kinematics.forward(qpos)
        if tips is None and fk is not None:
            tips = fk.tip_pos.to(self.dtype)

        q = v = None
        pieces = []
        s = 0
        for n in fs.link:
            d = LINK_FEATURES[n]
            if n in _STATIC_LINK:
                pieces.append(self._static_link_w[..., s: s + d])
                s += d
            elif n in ("qpos", "sincos"):
                if q is None:
                    q = self._gather(qpos, self._qcol)
                pieces.append(q[..., None] if n == "qpos" else
                              torch.stack([torch.sin(q), torch.cos(q)], -1))
            elif n == "qvel":
                if v is None:
                    v = self._gather(qvel, self._vcol)
                pieces.append(v[..., None])
            elif n == "link_end":
                pieces.append(self._to_base_frame(fk.link_end.to(self.dtype), qpos))
        link = torch.cat(pieces, -1) * self._link_mask[..., None].to(self.dtype)

        limb_pieces = []
        for n in fs.limb:
            if n == "base_loc":
                limb_pieces.append(self._limb_static_w[..., :2])
            elif n == "base_loc3":
                limb_pieces.append(self._limb_static_w)
            elif n == "tip":
                limb_pieces.append(self._to_base_frame(tips, qpos))
        if limb_pieces:
            limb = torch.cat(limb_pieces, -1) * self._limb_mask[..., None].to(self.dtype)
        else:
            limb = torch.zeros(b, self.max_limbs, 0, dtype=self.dtype, device=self.device)

        ext_pieces = []
        qp = qpos.to(device=self.device, dtype=self.dtype)
        qv = qvel.to(device=self.device, dtype=self.dtype)
        fl = self.floating[:, None].to(self.dtype)
        for n in fs.external:
            if n == "goal":
                ext_pieces.append(goal)
            elif n == "fingertip":
                ext_pieces.append(tips[:, 0, : self.goal_dim].clone())
            elif n == "goal_delta":
                ext_pieces.append(goal - tips[:, 0, : self.goal_dim])
            elif n == "torso_height":
                ext_pieces.append(qp[:, 2:3] * fl)
            elif n == "torso_quat":
                ext_pieces.append(qp[:, 3:7] * fl)
            elif n == "torso_linvel":
                ext_pieces.append(qv[:, 0:3] * fl)
            elif n == "torso_angvel":
                ext_pieces.append(qv[:, 3:6] * fl)
        if ext_pieces:
            external = torch.cat(ext_pieces, -1)
        else:
            external = torch.zeros(b, 0, dtype=self.dtype, device=self.device)
        return CascadeObs(
            link=link,
            n_links=self.n_links.clone(),
            limb=limb,
            n_limbs=self.n_limbs.clone(),
            external=external,
            depth=fs.depth,
        )

    def relabel(self, obs: CascadeObs, goal: torch.Tensor) -> CascadeObs:
        """``obs`` with the desired goal replaced by ``goal`` (B, G) (hindsight relabelling):
        rewrites the ``goal`` and ``goal_delta`` external columns, keeps everything else."""
        fs = self.features
        if "goal" not in fs.external:
            raise ValueError("this feature set has no goal to relabel")
        ext = obs.external.clone()
        g = goal.to(ext)
        gd = self.goal_dim
        off = 0
        tip = None
        if "goal_delta" in fs.external:
            if "fingertip" not in fs.external:
                raise ValueError("relabelling 'goal_delta' needs 'fingertip' in the feature set")
            o = 0
            for n in fs.external:
                if n == "fingertip":
                    tip = ext[:, o: o + gd]
                o += gd if EXTERNAL_FEATURES[n] < 0 else EXTERNAL_FEATURES[n]
        for n in fs.external:
            d = gd if EXTERNAL_FEATURES[n] < 0 else EXTERNAL_FEATURES[n]
            if n == "goal":
                ext[:, off: off + d] = g
            elif n == "goal_delta":
                ext[:, off: off + d] = g - tip
            off += d
        return CascadeObs(obs.link, obs.n_links, obs.limb, obs.n_limbs, ext, obs.depth)

    def flatten(self, obs: CascadeObs, worlds: torch.Tensor | None = None) -> torch.Tensor:
        """Flat observations (B, max flat_dim), zero-padded: per world ``[external, then per
        real limb: its limb features followed by its real links' features, base to tip]``;
        world ``w`` uses its first ``flat_dim[w]`` entries. ``worlds`` selects rows of a
        full-batch index when ``obs`` holds only those worlds."""
        b = obs.batch_size
        cat = torch.cat(
            [obs.external, obs.limb.reshape(b, -1), obs.link.reshape(b, -1),
             obs.external.new_zeros(b, 1)], 1
        )
        index = self._flat_index if worlds is None else self._flat_index[worlds]
        width = cat.shape[1]
        rows = torch.arange(b, device=cat.device)[:, None] * width
        return cat.reshape(-1).index_select(0, (rows + index).reshape(-1)).reshape(index.shape)

    def flat_layout(self, world: int = 0) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
        """Where the state-dependent link features of world ``world`` sit in its flat
        observation (:meth:`flatten`), for code that fills flat vectors without building a
        CascadeObs (the single-robot env).

        Returns:
            ``{name: (flat positions (n,), source columns (n,))}`` for each of the link
            features ``qpos``, ``qvel``, ``sin``, ``cos`` (``sincos``'s two halves) the set
            uses, over the world's real links: ``flat[positions] = f(state[columns])`` with
            state ``qpos`` (``qvel`` for ``qvel``). External features occupy the first
            ``ext_dim`` positions in :meth:`external_slices` order; everything else is static
            or (``link_end``, limb ``tip``) needs forward kinematics and is not listed.
        """
        if not 0 <= world < self.nworld:
            raise ValueError(f"world must be in [0, {self.nworld}), got {world}")
        e, fl, f = self.ext_dim, self.limb_dim, self.link_dim
        n_l, n_k = self.max_limbs, self.max_links
        index = self._flat_index[world, : int(self.flat_dim[world])].cpu()
        where = {int(c): i for i, c in enumerate(index.tolist())}
        offsets, s = {}, 0
        for n in self.features.link:
            offsets[n] = s
            s += LINK_FEATURES[n]
        qcol = self._qcol[world].cpu()
        vcol = self._vcol[world].cpu()
        wanted = {"qpos": ("qpos", 0, qcol), "qvel": ("qvel", 0, vcol),
                  "sin": ("sincos", 0, qcol), "cos": ("sincos", 1, qcol)}
        out = {}
        for key, (n, sub, cols) in wanted.items():
            if n not in offsets:
                continue
            pos, src = [], []
            for j in range(n_l * n_k):
                if int(cols[j]) < 0:
                    continue
                pos.append(where[e + n_l * fl + j * f + offsets[n] + sub])
                src.append(int(cols[j]))
            out[key] = (torch.tensor(pos, dtype=torch.long), torch.tensor(src, dtype=torch.long))
        return out

    def external_slices(self) -> dict[str, slice]:
        """Where each external feature sits in ``CascadeObs.external``."""
        out, off = {}, 0
        for n in self.features.external:
            d = self.goal_dim if EXTERNAL_FEATURES[n] < 0 else EXTERNAL_FEATURES[n]
            out[n] = slice(off, off + d)
            off += d
        return out
