"""The cascade layout of observations: links -> limbs (legs) -> robot.

Produced by the observation builders in this package, consumed by CASNET. Every robot is a
set of limbs and every limb a chain of links; a reacher or a manipulator is one limb, so the
same layout serves cascade depth 1 (links -> robot) and depth 2 (links -> legs -> robot).
Padding is explicit and the lengths say what is real: no padded element may reach an RNN.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class CascadeObs:
    """A batch of cascade observations.

    Attributes:
        link: (B, L, K, F_link) per-link features; limb ``l`` of sample ``b`` has
            ``n_links[b, l]`` valid links, the rest are zero padding.
        n_links: (B, L) long, number of links per limb (0 for padded limbs).
        limb: (B, L, F_limb) limb-level encoder-specific features (e.g. a leg's base
            location); F_limb may be 0 for chains.
        n_limbs: (B,) long, number of limbs per sample.
        external: (B, F_ext) external observation (goal, torso state); F_ext may be 0.
        depth: 1 (links -> robot, one limb per robot) or 2 (links -> limbs -> robot).
    """

    link: torch.Tensor
    n_links: torch.Tensor
    limb: torch.Tensor
    n_limbs: torch.Tensor
    external: torch.Tensor
    depth: int = 1

    @property
    def batch_size(self) -> int:
        return self.link.shape[0]

    def to(self, device) -> CascadeObs:
        return CascadeObs(
            self.link.to(device),
            self.n_links.to(device),
            self.limb.to(device),
            self.n_limbs.to(device),
            self.external.to(device),
            self.depth,
        )

    def index(self, idx) -> CascadeObs:
        """Select samples along the batch dimension."""
        return CascadeObs(
            self.link[idx],
            self.n_links[idx],
            self.limb[idx],
            self.n_limbs[idx],
            self.external[idx],
            self.depth,
        )

    def n_actuators(self) -> torch.Tensor:
        """(B,) total number of links (= actuators) per sample."""
        return self.n_links.sum(dim=1)
