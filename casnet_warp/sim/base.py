"""The simulator interface every backend implements.

Layout (all backends): a batch of ``nworld`` worlds, each simulating one robot from a mixed list;
``world_robot[w]`` says which. Per-world state is stored *padded* to the largest robot of the
batch: ``qpos`` is ``(nworld, nq_max)``, with world ``w`` using its first ``nq[w]`` entries, the
rest held at zero. (The design notes propose a flat layout with offsets; padded rows cost at most
a few floats per world for these families, and give zero-copy ``torch`` views whose rows index
naturally, simple masks and simple autograd, so we chose them.)

qpos of a fixed-base robot: its hinge angles, limb by limb (``Robot.links`` order).
qpos of a floating-base robot: ``[x, y, z, qw, qx, qy, qz, hinges...]`` (MuJoCo's free joint).
qvel likewise, with the free joint's 6 velocities (linear world, angular local) first.
ctrl: ``(nworld, nu_max)``, one control per actuator in ``Robot.links`` order.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import torch

from robots.model import Robot


class SimulationError(RuntimeError):
    """Raised when worlds become non-finite or explode; names each bad world's robot."""

    def __init__(self, bad: list[tuple[int, str]], what: str = "non-finite state"):
        self.bad = bad
        desc = ", ".join(f"world {w} ({name})" for w, name in bad[:10])
        more = f" and {len(bad) - 10} more" if len(bad) > 10 else ""
        super().__init__(f"{what} in {desc}{more}")


class Simulator(ABC):
    """A batched simulator over a mixed list of robots x worlds per robot.

    Attributes (torch tensors, sharing memory with the backend where it can):
        qpos: (nworld, nq_max)
        qvel: (nworld, nv_max)
        ctrl: (nworld, nu_max), last control applied (clamped to each actuator's ctrlrange)
        site_xpos: (nworld, nsite_max, 3), world positions of each robot's limb tip sites in
            ``Robot.limbs`` order, valid after ``step``/``reset`` (forward kinematics).
        world_robot: (nworld,) long, index into ``robots``.
        nq, nv, nu, nsite: (nworld,) long, valid lengths per world.
    """

    robots: list[Robot]
    nworld: int

    @abstractmethod
    def reset(self, mask: torch.Tensor | None = None, qpos=None, qvel=None) -> None:
        """Reset all worlds (``mask is None``) or those where ``mask`` (nworld,) bool is true,
        to the given padded ``qpos``/``qvel`` (rows for the masked worlds, or full batch)
        or to each robot's initial state (zero hinges, base at ``Robot.base.pos``)."""

    @abstractmethod
    def step(self, ctrl: torch.Tensor) -> None:
        """Advance every world by ``frame_skip`` physics steps holding ``ctrl`` (nworld, nu_max).
        Padded entries are ignored. Worlds that become non-finite are frozen and reported by
        ``bad_worlds``; the others are unaffected."""

    def bad_worlds(self) -> list[tuple[int, str]]:
        """Worlds whose state is non-finite or exploded: list of (world index, robot name)."""
        return []


def expand_worlds(robots: Sequence[Robot], worlds_per_robot: int | Sequence[int]) -> list[int]:
    """world -> robot index for ``worlds_per_robot`` worlds of each robot, robot-major."""
    if isinstance(worlds_per_robot, int):
        worlds_per_robot = [worlds_per_robot] * len(robots)
    if len(worlds_per_robot) != len(robots):
        raise ValueError(
            f"worlds_per_robot has {len(worlds_per_robot)} entries for {len(robots)} robots"
        )
    out: list[int] = []
    for i, n in enumerate(worlds_per_robot):
        if n < 1:
            raise ValueError(f"worlds_per_robot[{i}] = {n}: need at least 1 world per robot")
        out.extend([i] * n)
    return out


def quiet_warp() -> None:
    """Keep Warp's informational log (initialisation banner, one line per kernel module
    loaded) off the output from now on; warnings still show. Warp reads
    ``wp.config.log_level`` (its older ``quiet`` flag no longer exists)."""
    import warp as wp  # here, not at the top: importing casnet_warp.sim does not load Warp

    wp.config.log_level = max(int(wp.config.log_level), int(wp.LOG_WARNING))
