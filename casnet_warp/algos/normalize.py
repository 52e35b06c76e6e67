"""Running normalisation of observations: :class:`RunningMeanStd` (parallel Welford, float64),
:class:`CascadeNormalizer` over the real links / limbs of a CascadeObs, and
:class:`IdentityNormalizer` when normalisation is off; :func:`make_normalizer` picks one.
Both normalisers save to and load from checkpoint tensors under ``norm/``."""

from __future__ import annotations

import torch

from casnet_warp.nn import ObsSpec
from kinematics.cascade import CascadeObs

__all__ = ["CascadeNormalizer", "IdentityNormalizer", "RunningMeanStd", "make_normalizer"]


class RunningMeanStd:
    """Running mean / variance over the leading dimension (parallel Welford, float64)."""

    def __init__(
        self, shape: tuple[int, ...], eps: float = 1e-4, device: str | torch.device = "cpu"
    ):
        self.device = torch.device(device)
        self.mean = torch.zeros(shape, dtype=torch.float64, device=self.device)
        self.var = torch.ones(shape, dtype=torch.float64, device=self.device)
        self.count = torch.tensor(eps, dtype=torch.float64, device=self.device)

    def update(self, x: torch.Tensor) -> None:
        """x: (N, *shape)."""
        if x.shape[0] == 0:
            return
        x = x.detach().to(device=self.device, dtype=torch.float64)
        b_mean = x.mean(0)
        b_var = x.var(0, unbiased=False)
        n = torch.tensor(float(x.shape[0]), dtype=torch.float64, device=self.device)
        delta = b_mean - self.mean
        tot = self.count + n
        self.mean = self.mean + delta * n / tot
        m2 = self.var * self.count + b_var * n + delta * delta * self.count * n / tot
        self.var = m2 / tot
        self.count = tot

    def state(self, prefix: str) -> dict[str, torch.Tensor]:
        return {f"{prefix}mean": self.mean, f"{prefix}var": self.var, f"{prefix}count": self.count}

    def load(self, tensors: dict[str, torch.Tensor], prefix: str) -> None:
        self.mean = tensors[f"{prefix}mean"].to(self.device, copy=True)
        self.var = tensors[f"{prefix}var"].to(self.device, copy=True)
        self.count = tensors[f"{prefix}count"].to(self.device, copy=True)


class CascadeNormalizer:
    """Per-feature running normalisation of a CascadeObs: link features over real links only,
    limb features over real limbs only, external over all rows; results clipped to ``clip``;
    padding is set to zero. Statistics are shared across robots (one feature means the same
    thing for every robot of a family)."""

    def __init__(
        self,
        spec: ObsSpec,
        clip: float = 10.0,
        eps: float = 1e-8,
        device: str | torch.device = "cpu",
    ):
        self.clip, self.eps = clip, eps
        self.link = RunningMeanStd((spec.link_dim,), device=device)
        self.limb = RunningMeanStd((spec.limb_dim,), device=device)
        self.external = RunningMeanStd((spec.ext_dim,), device=device)

    @staticmethod
    def _masks(obs: CascadeObs) -> tuple[torch.Tensor, torch.Tensor]:
        B, L, K, _ = obs.link.shape
        dev = obs.n_links.device
        link_real = torch.arange(K, device=dev)[None, None] < obs.n_links[..., None]
        limb_real = torch.arange(L, device=dev)[None] < obs.n_limbs[:, None]
        return link_real, limb_real

    def update(self, obs: CascadeObs) -> None:
        link_real, limb_real = self._masks(obs)
        self.link.update(obs.link[link_real])
        if obs.limb.shape[-1]:
            self.limb.update(obs.limb[limb_real])
        if obs.external.shape[-1]:
            self.external.update(obs.external)

    def _norm(self, x: torch.Tensor, rms: RunningMeanStd) -> torch.Tensor:
        mean = rms.mean.to(x.dtype)
        std = torch.sqrt(rms.var + self.eps).to(x.dtype)
        return ((x - mean) / std).clamp(-self.clip, self.clip)

    def normalize(self, obs: CascadeObs) -> CascadeObs:
        link_real, limb_real = self._masks(obs)
        zero = torch.zeros((), dtype=obs.link.dtype, device=obs.link.device)
        link = torch.where(link_real[..., None], self._norm(obs.link, self.link), zero)
        limb = torch.where(limb_real[..., None], self._norm(obs.limb, self.limb), zero)
        ext = self._norm(obs.external, self.external)
        return CascadeObs(link, obs.n_links, limb, obs.n_limbs, ext, obs.depth)

    def state(self, prefix: str = "norm/") -> dict[str, torch.Tensor]:
        out = {}
        for name in ("link", "limb", "external"):
            out.update(getattr(self, name).state(f"{prefix}{name}/"))
        return out

    def load(self, tensors: dict[str, torch.Tensor], prefix: str = "norm/") -> None:
        for name in ("link", "limb", "external"):
            getattr(self, name).load(tensors, f"{prefix}{name}/")


class IdentityNormalizer:
    """Stands in for CascadeNormalizer when normalisation is off."""

    def update(self, obs: CascadeObs) -> None:
        pass

    def normalize(self, obs: CascadeObs) -> CascadeObs:
        return obs

    def state(self, prefix: str = "norm/") -> dict[str, torch.Tensor]:
        return {}

    def load(self, tensors: dict[str, torch.Tensor], prefix: str = "norm/") -> None:
        pass



def make_normalizer(
    spec: ObsSpec, enabled: bool, clip: float, device: str | torch.device = "cpu"
) -> CascadeNormalizer | IdentityNormalizer:
    """A CascadeNormalizer clipping at ``clip`` when ``enabled`` (the configs'
    ``normalize_obs``), else an IdentityNormalizer."""
    return CascadeNormalizer(spec, clip, device=device) if enabled else IdentityNormalizer()
