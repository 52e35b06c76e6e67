"""Kinematic chains: one pytorch-kinematics chain per robot, and batched forward kinematics over
every world of a family.

Chains come from the URDF that :func:`robots.urdf.to_urdf` writes, loaded with
``pk.build_chain_from_urdf`` (pytorch-kinematics' MJCF loader is broken with MuJoCo 4 for hinge
joints, so every robot, a user's MJCF robot included, goes model -> URDF -> chain: read the
user's file with :func:`robots.mjcf_reader.from_mjcf` or :func:`robots.urdf_reader.from_urdf`
first). Chains are cached per robot (robots are frozen, hashable dataclasses).

:class:`FamilyKinematics` compiles the chains of a family once into padded index tensors (frame
parents, joint -> ``qpos`` column, static offsets, frames grouped by depth) and then computes
every frame of every world in one pass per tree depth: a handful of batched torch ops whatever
the number of worlds or robots, no Python loop over worlds or robots. URDF has no free joint, so
a chain is rooted at the base (``"base"`` or ``"torso"``); the base's world pose is the free
joint's ``qpos[:, :7]`` for a floating robot and ``Robot.base.pos`` (no rotation) for a fixed one.

Frame names follow the writers: link frame = ``link.name`` (its origin is the hinge, its
rotation includes the hinge angle, like MuJoCo's body frame), limb tip = ``Limb.tip_site``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any

import torch

from robots.io import load_robot
from robots.model import Robot

# pytorch_kinematics (it pulls in matplotlib, ~1 s) and the URDF writer (yourdfpy, trimesh)
# are imported where a chain is first built.

__all__ = [
    "urdf_text",
    "robot_chain",
    "chain_from_file",
    "FKResult",
    "FamilyKinematics",
    "quat_to_rotmat",
    "rotmat_to_quat",
    "hinge_offset",
]


def hinge_offset(robot: Robot) -> int:
    """Index of the first hinge in ``qpos`` (7 after a free joint, else 0)."""
    return 7 if robot.base.floating else 0


def urdf_text(robot: Robot) -> str:
    """The URDF the robots layer writes for ``robot`` (plain, without the casnet extension)."""
    from robots.urdf import to_urdf

    return to_urdf(robot, extension=False)


@cache
def _chain(robot: Robot, dtype: torch.dtype, device: str):
    import pytorch_kinematics as pk

    chain = pk.build_chain_from_urdf(urdf_text(robot))
    return chain.to(dtype=dtype, device=device)


def robot_chain(
    robot: Robot, dtype: torch.dtype = torch.float64, device: str | torch.device = "cpu"
) -> Any:
    """The pytorch-kinematics chain (``pk.Chain``) of ``robot``, cached per robot, dtype, device.

    The chain's joint order is checked against ``Robot.links`` (the order of ``qpos``), so a
    chain whose joints came out in another order fails loudly here rather than silently later.
    Treat the returned chain as read-only: it is shared.
    """
    chain = _chain(robot, dtype, str(device))
    expected = [lk.joint_name for lk in robot.links]
    got = chain.get_joint_parameter_names()
    if got != expected:
        raise ValueError(
            f"robot {robot.name!r}: chain joints {got} differ from the model's hinge order "
            f"{expected}"
        )
    return chain


def chain_from_file(path) -> tuple[Robot, Any]:
    """A user's robot file (MJCF ``.xml``/``.mjcf`` or ``.urdf``) -> (Robot, chain): the file
    is read into the model by :func:`robots.io.load_robot`, and the chain built from the URDF
    the model writes (never from pytorch-kinematics' MJCF loader)."""
    robot = load_robot(path)
    return robot, robot_chain(robot)


# ----------------------------------------------------------------------------------------------
# Rotations (w, x, y, z quaternions, as MuJoCo and robots.model)


def quat_to_rotmat(q: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) (w, x, y, z); normalises first,
    as MuJoCo does for a free joint's quaternion."""
    q = q / torch.linalg.vector_norm(q, dim=-1, keepdim=True).clamp_min(1e-12)
    w, x, y, z = q.unbind(-1)
    row0 = torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1)
    row1 = torch.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1)
    row2 = torch.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)
    return torch.stack([row0, row1, row2], -2)


def rotmat_to_quat(m: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (..., 4) (w, x, y, z, w >= 0) of rotation matrices (..., 3, 3)."""
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # Shepperd's method: pick the largest of the four squared components for stability.
    t = torch.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1
    )
    k = t.argmax(-1, keepdim=True)
    s = torch.sqrt(t.gather(-1, k).clamp_min(1e-12)).squeeze(-1) * 2  # s = 4 * |component|
    w0 = torch.stack(
        [s / 4, (m[..., 2, 1] - m[..., 1, 2]) / s, (m[..., 0, 2] - m[..., 2, 0]) / s,
         (m[..., 1, 0] - m[..., 0, 1]) / s], -1)
    w1 = torch.stack(
        [(m[..., 2, 1] - m[..., 1, 2]) / s, s / 4, (m[..., 0, 1] + m[..., 1, 0]) / s,
         (m[..., 0, 2] + m[..., 2, 0]) / s], -1)
    w2 = torch.stack(
        [(m[..., 0, 2] - m[..., 2, 0]) / s, (m[..., 0, 1] + m[..., 1, 0]) / s, s / 4,
         (m[..., 1, 2] + m[..., 2, 1]) / s], -1)
    w3 = torch.stack(
        [(m[..., 1, 0] - m[..., 0, 1]) / s, (m[..., 0, 2] + m[..., 2, 0]) / s,
         (m[..., 1, 2] + m[..., 2, 1]) / s, s / 4], -1)
    cand = torch.stack([w0, w1, w2, w3], -2)  # (..., 4, 4)
    q = cand.gather(-2, k.unsqueeze(-1).expand(*k.shape[:-1], 1, 4)).squeeze(-2)
    q = torch.where(q[..., :1] < 0, -q, q)
    return q / torch.linalg.vector_norm(q, dim=-1, keepdim=True)


def _skew(v: torch.Tensor) -> torch.Tensor:
    """Cross-product matrices (..., 3, 3) of vectors (..., 3)."""
    x, y, z = v.unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack(
        [torch.stack([zero, -z, y], -1), torch.stack([z, zero, -x], -1),
         torch.stack([-y, x, zero], -1)], -2)


# ----------------------------------------------------------------------------------------------
# Batched forward kinematics over a family


@dataclass
class FKResult:
    """Forward kinematics of a batch of worlds, world frame, padded like :class:`CascadeObs`.

    Attributes:
        link_pos: (B, L, K, 3) origin of each link frame (its hinge), zeros for padding.
        link_rot: (B, L, K, 3, 3) orientation of each link frame (after its hinge rotation).
        link_end: (B, L, K, 3) end of each link (``Link.end`` mapped to the world).
        tip_pos: (B, L, 3) each limb's end-effector site (fingertip / foot).
        base_pos: (B, 3) base (torso) position.
        base_rot: (B, 3, 3) base (torso) orientation.
        link_mask: (B, L, K) bool, real links.
    """

    link_pos: torch.Tensor
    link_rot: torch.Tensor
    link_end: torch.Tensor
    tip_pos: torch.Tensor
    base_pos: torch.Tensor
    base_rot: torch.Tensor
    link_mask: torch.Tensor

    def to_base_frame(self, points: torch.Tensor) -> torch.Tensor:
        """World points (B, ..., 3) expressed in each world's base frame."""
        shape = points.shape
        flat = points.reshape(shape[0], -1, 3) - self.base_pos[:, None, :]
        return (flat @ self.base_rot).reshape(shape)  # R^T p, row-vector form


class FamilyKinematics:
    """Forward kinematics for every world of a mixed family, compiled once.

    Args:
        robots: the family's robots.
        world_robot: (nworld,) index into ``robots`` per world (as ``Simulator.world_robot``).
        dtype, device: of the compiled tensors and the results.

    Compiled layout (R robots, F frames max, one extra scratch frame at index F that padding
    points at): ``static_rot`` (R, F+1, 3, 3) and ``static_pos`` (R, F+1, 3) (the chain's
    link @ joint offsets), ``axis`` (R, F+1, 3) (zeros for fixed frames), ``qcol`` (R, F+1)
    (column of ``qpos`` driving the frame, -1 for none), ``parent`` (R, F+1), and per depth
    ``d >= 1`` ``levels[d]`` (R, W_d) the frames at that depth. Limb/link selection:
    ``link_frame`` (R, L, K), ``tip_frame`` (R, L).
    """

    def __init__(
        self,
        robots: Sequence[Robot],
        world_robot: Sequence[int] | torch.Tensor,
        dtype: torch.dtype = torch.float32,
        device: str | torch.device = "cpu",
    ):
        self.robots = list(robots)
        if not self.robots:
            raise ValueError("FamilyKinematics needs at least one robot")
        self.dtype = dtype
        self.device = torch.device(device)
        wr = torch.as_tensor(world_robot, dtype=torch.long)
        if wr.ndim != 1 or (wr.numel() and (wr.min() < 0 or wr.max() >= len(self.robots))):
            raise ValueError(
                f"world_robot must be a 1-D sequence of indices in [0, {len(self.robots)}), "
                f"got shape {tuple(wr.shape)}"
            )
        self.world_robot = wr.to(self.device)
        self.nworld = int(wr.numel())
        self.n_limbs_max = max(r.n_legs for r in self.robots)
        self.n_links_max = max(limb.dof for r in self.robots for limb in r.limbs)
        self._compile()

    # --- compilation -------------------------------------------------------------------------
    def _compile(self) -> None:
        rs = self.robots
        chains = [robot_chain(r, dtype=torch.float64) for r in rs]
        nframes = [c._num_frames for c in chains]
        fmax = max(nframes)
        scratch = fmax
        n_r, n_l, n_k = len(rs), self.n_limbs_max, self.n_links_max
        static = torch.zeros(n_r, fmax + 1, 4, 4, dtype=torch.float64)
        static[:, :] = torch.eye(4, dtype=torch.float64)
        axis = torch.zeros(n_r, fmax + 1, 3, dtype=torch.float64)
        qcol = torch.full((n_r, fmax + 1), -1, dtype=torch.long)
        parent = torch.full((n_r, fmax + 1), scratch, dtype=torch.long)
        depth_frames: list[list[list[int]]] = []  # [depth][robot] -> frames
        link_frame = torch.full((n_r, n_l, n_k), scratch, dtype=torch.long)
        tip_frame = torch.full((n_r, n_l), scratch, dtype=torch.long)
        link_end = torch.zeros(n_r, n_l, n_k, 3, dtype=torch.float64)
        link_mask = torch.zeros(n_r, n_l, n_k, dtype=torch.bool)
        floating = torch.zeros(n_r, dtype=torch.bool)
        base_pos = torch.zeros(n_r, 3, dtype=torch.float64)
        for ri, (robot, chain) in enumerate(zip(rs, chains, strict=True)):
            f = chain._num_frames
            static[ri, :f] = chain._static_offsets
            parents = chain._direct_parent_idx.tolist()
            jidx = chain.joint_indices.tolist()
            off = hinge_offset(robot)
            depth = [0] * f
            for fi in range(f):
                # pytorch-kinematics numbers frames breadth-first: a parent precedes its child.
                p = parents[fi]
                if p >= 0:
                    if p >= fi:
                        raise ValueError(f"robot {robot.name!r}: chain frames not in tree order")
                    parent[ri, fi] = p
                    depth[fi] = depth[p] + 1
                if jidx[fi] >= 0:
                    qcol[ri, fi] = off + jidx[fi]
                    axis[ri, fi] = chain.axes[jidx[fi]]
            for fi in range(f):
                while len(depth_frames) <= depth[fi]:
                    depth_frames.append([[] for _ in rs])
                depth_frames[depth[fi]][ri].append(fi)
            if depth_frames[0][ri] != [0]:
                raise ValueError(f"robot {robot.name!r}: chain has more than one root frame")
            names = chain.frame_to_idx
            for li, limb in enumerate(robot.limbs):
                for ki, link in enumerate(limb.links):
                    if link.name not in names:
                        raise ValueError(f"robot {robot.name!r}: no frame {link.name!r} in chain")
                    link_frame[ri, li, ki] = names[link.name]
                    link_end[ri, li, ki] = torch.as_tensor(link.end, dtype=torch.float64)
                    link_mask[ri, li, ki] = True
                if limb.tip_site not in names:
                    raise ValueError(f"robot {robot.name!r}: no frame {limb.tip_site!r} in chain")
                tip_frame[ri, li] = names[limb.tip_site]
            floating[ri] = robot.base.floating
            if not robot.base.floating:
                base_pos[ri] = torch.as_tensor(robot.base.pos, dtype=torch.float64)
        levels = []
        for d in range(1, len(depth_frames)):
            width = max(len(fr) for fr in depth_frames[d])
            lv = torch.full((n_r, width), scratch, dtype=torch.long)
            for ri, fr in enumerate(depth_frames[d]):
                lv[ri, : len(fr)] = torch.as_tensor(fr, dtype=torch.long)
            levels.append(lv)

        dt, dev = self.dtype, self.device
        self.n_frames_max = fmax
        self.static_rot = static[:, :, :3, :3].to(dt).to(dev)
        self.static_pos = static[:, :, :3, 3].to(dt).to(dev)
        self.axis = axis.to(dt).to(dev)
        self.qcol = qcol.to(dev)
        self.parent = parent.to(dev)
        self.levels = [lv.to(dev) for lv in levels]
        self.link_frame = link_frame.to(dev)
        self.tip_frame = tip_frame.to(dev)
        self.link_end_local = link_end.to(dt).to(dev)
        self.link_mask = link_mask.to(dev)
        self.floating = floating.to(dev)
        self.fixed_base_pos = base_pos.to(dt).to(dev)
        self.any_floating = bool(floating.any())
        self._full_plan = None

    # --- evaluation ----------------------------------------------------------------------------
    def _robots_of(self, worlds: torch.Tensor | None) -> torch.Tensor:
        return self.world_robot if worlds is None else self.world_robot[worlds]

    def _plan(self, wr: torch.Tensor) -> dict:
        """Per-world gathers and flat indices for worlds of robots ``wr`` (cached for the
        full batch): frames are rows of a (B * (F+1), ...) array, and every depth level lists
        only the real frames of every world, so the level loop touches no padding."""
        b = int(wr.numel())
        nf = self.n_frames_max + 1
        base = torch.arange(b, device=self.device)[:, None] * nf
        levels = []
        for lv in self.levels:
            idx = lv[wr]
            keep = idx != self.n_frames_max
            par = self.parent[wr].gather(1, idx)
            levels.append(((base + idx)[keep], (base + par)[keep]))
        # Rodrigues with a static axis: S R(q) = S + sin q (S K) + (1 - cos q) (S K^2), so the
        # per-step local rotations need no matrix product.
        srot = self.static_rot[wr].reshape(b * nf, 3, 3)
        k = _skew(self.axis[wr].reshape(b * nf, 3))  # zero for fixed frames
        kk = k @ k
        return {
            "srot_k": srot @ k,
            "srot_kk": srot @ kk,
            "static_rot": srot,
            "static_pos": self.static_pos[wr].reshape(b * nf, 3, 1),
            "qcol": self.qcol[wr],
            "levels": levels,
            "link": (base + self.link_frame[wr].reshape(b, -1)).reshape(-1),
            "tip": (base + self.tip_frame[wr]).reshape(-1),
            "mask": self.link_mask[wr],
            "end": self.link_end_local[wr][..., None],
            "floating": self.floating[wr],
            "fixed_pos": self.fixed_base_pos[wr],
        }

    def forward(
        self,
        qpos: torch.Tensor,
        worlds: torch.Tensor | None = None,
        base_pos: torch.Tensor | None = None,
        base_quat: torch.Tensor | None = None,
    ) -> FKResult:
        """Frames of every (selected) world.

        Args:
            qpos: (B, nq) padded ``qpos`` rows of the worlds, laid out as
                :mod:`casnet_warp.sim.base` says (free joint first for floating robots).
            worlds: (B,) long indices of the worlds these rows belong to (default: all worlds,
                then ``B == nworld``).
            base_pos: (B, 3) base position overriding the free joint's / the fixed base's.
            base_quat: (B, 4) base orientation (w, x, y, z) overriding the free joint's /
                identity.

        Returns:
            :class:`FKResult` in the world frame, dtype of this object.
        """
        if worlds is not None and int(worlds.numel()) == self.nworld and bool(
            (torch.as_tensor(worlds).cpu() == torch.arange(self.nworld)).all()
        ):
            worlds = None  # all worlds in order: the cached full-batch plan is the same plan
        wr = self._robots_of(worlds)
        b = int(wr.numel())
        if qpos.ndim != 2 or qpos.shape[0] != b:
            raise ValueError(f"qpos must have shape ({b}, nq), got {tuple(qpos.shape)}")
        need = int(self.qcol.max()) + 1
        if qpos.shape[1] < need:
            raise ValueError(f"qpos has {qpos.shape[1]} columns, the family needs {need}")
        if worlds is None:
            if getattr(self, "_full_plan", None) is None:
                self._full_plan = self._plan(wr)
            plan = self._full_plan
        else:
            plan = self._plan(wr)
        nf = self.n_frames_max + 1
        qpos = qpos.to(device=self.device, dtype=self.dtype)
        q_ext = torch.nn.functional.pad(qpos, (0, 1))  # last column: zero for fixed frames
        width = q_ext.shape[1]
        flat = plan.get(("qflat", width))
        if flat is None:
            col = torch.where(plan["qcol"] < 0, width - 1, plan["qcol"])
            flat = (torch.arange(b, device=self.device)[:, None] * width + col).reshape(-1)
            plan[("qflat", width)] = flat
        theta = q_ext.reshape(-1).index_select(0, flat)  # (B * (F+1),)
        lrot = (plan["static_rot"] + torch.sin(theta)[:, None, None] * plan["srot_k"]
                + (1 - torch.cos(theta))[:, None, None] * plan["srot_kk"])
        lpos = plan["static_pos"]

        floating = plan["floating"]
        if base_pos is None:
            bpos = plan["fixed_pos"]
            if self.any_floating:
                bpos = torch.where(floating[:, None], qpos[:, :3], bpos)
        else:
            bpos = base_pos.to(device=self.device, dtype=self.dtype)
        if base_quat is None:
            brot = torch.eye(3, dtype=self.dtype, device=self.device).expand(b, 3, 3)
            if self.any_floating:
                brot = torch.where(floating[:, None, None], quat_to_rotmat(qpos[:, 3:7]), brot)
        else:
            brot = quat_to_rotmat(base_quat.to(device=self.device, dtype=self.dtype))

        root = torch.arange(b, device=self.device) * nf
        wrot = torch.zeros(b * nf, 3, 3, dtype=self.dtype, device=self.device)
        wpos = torch.zeros(b * nf, 3, 1, dtype=self.dtype, device=self.device)
        wrot[root] = brot @ lrot[root]
        wpos[root] = bpos[..., None] + brot @ lpos[root]
        for idx, par in plan["levels"]:
            prot = wrot.index_select(0, par)
            wpos.index_copy_(0, idx, wpos.index_select(0, par) + prot @ lpos.index_select(0, idx))
            wrot.index_copy_(0, idx, prot @ lrot.index_select(0, idx))

        mask = plan["mask"]
        shape = mask.shape
        m3 = mask[..., None].to(self.dtype)
        link_pos = wpos.index_select(0, plan["link"]).reshape(*shape, 3) * m3
        link_rot = wrot.index_select(0, plan["link"]).reshape(*shape, 3, 3) * m3[..., None]
        link_end = (link_pos + (link_rot @ plan["end"])[..., 0]) * m3
        tip_pos = wpos.index_select(0, plan["tip"]).reshape(b, -1, 3)
        tip_pos = tip_pos * mask.any(-1)[..., None].to(self.dtype)
        return FKResult(link_pos, link_rot, link_end, tip_pos, bpos, brot, mask)

    def forward_pk(self, qpos: torch.Tensor, worlds: torch.Tensor | None = None) -> FKResult:
        """The same result through pytorch-kinematics' own ``Chain.forward_kinematics``, one
        call per robot (a second implementation, for tests and for checking the compiled
        path; slower)."""
        if worlds is not None and int(worlds.numel()) == self.nworld and bool(
            (torch.as_tensor(worlds).cpu() == torch.arange(self.nworld)).all()
        ):
            worlds = None  # all worlds in order: the cached full-batch plan is the same plan
        wr = self._robots_of(worlds)
        b = int(wr.numel())
        qpos = qpos.to(device=self.device, dtype=self.dtype)
        n_l, n_k = self.n_limbs_max, self.n_links_max
        z = dict(dtype=self.dtype, device=self.device)
        link_pos = torch.zeros(b, n_l, n_k, 3, **z)
        link_rot = torch.zeros(b, n_l, n_k, 3, 3, **z)
        tip_pos = torch.zeros(b, n_l, 3, **z)
        bpos = torch.zeros(b, 3, **z)
        brot = torch.zeros(b, 3, 3, **z)
        for ri, robot in enumerate(self.robots):
            rows = torch.nonzero(wr == ri).flatten()
            if rows.numel() == 0:
                continue
            chain = robot_chain(robot, dtype=self.dtype, device=self.device)
            off = hinge_offset(robot)
            th = qpos[rows, off: off + robot.dof]
            frames = chain.forward_kinematics(th)
            if robot.base.floating:
                p0 = qpos[rows, :3]
                r0 = quat_to_rotmat(qpos[rows, 3:7])
            else:
                p0 = torch.as_tensor(robot.base.pos, **z).expand(rows.numel(), 3)
                r0 = torch.eye(3, **z).expand(rows.numel(), 3, 3)
            bpos[rows] = p0
            brot[rows] = r0

            def world(name, p0=p0, r0=r0, frames=frames):
                m = frames[name].get_matrix()
                return p0 + (r0 @ m[:, :3, 3:])[..., 0], r0 @ m[:, :3, :3]

            for li, limb in enumerate(robot.limbs):
                for ki, link in enumerate(limb.links):
                    p, r = world(link.name)
                    link_pos[rows, li, ki] = p
                    link_rot[rows, li, ki] = r
                tip_pos[rows, li] = world(limb.tip_site)[0]
        mask = self.link_mask[wr]
        m3 = mask[..., None].to(self.dtype)
        link_end = (link_pos + (link_rot @ self.link_end_local[wr][..., None])[..., 0]) * m3
        return FKResult(link_pos, link_rot, link_end, tip_pos, bpos, brot, mask)
