"""Batch operations on :class:`~kinematics.cascade.CascadeObs` that the learners and buffers
share: its tensors by field name (storage, checkpoints), concatenation, row-wise selection,
cloning and detaching."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from kinematics.cascade import CascadeObs

__all__ = ["OBS_FIELDS", "obs_astype", "obs_cat", "obs_clone", "obs_detach", "obs_flatten",
           "obs_from_tensors", "obs_stack", "obs_tensors", "obs_where"]

OBS_FIELDS = ("link", "n_links", "limb", "n_limbs", "external")


def obs_tensors(obs: CascadeObs) -> dict[str, torch.Tensor]:
    """The tensors of ``obs`` by field name (``OBS_FIELDS``)."""
    return {f: getattr(obs, f) for f in OBS_FIELDS}


def obs_from_tensors(d: dict[str, torch.Tensor], depth: int) -> CascadeObs:
    """The CascadeObs of ``obs_tensors``' fields."""
    return CascadeObs(d["link"], d["n_links"], d["limb"], d["n_limbs"], d["external"], depth)


def obs_cat(items: Sequence[CascadeObs]) -> CascadeObs:
    """Concatenate along the batch dimension."""
    return CascadeObs(
        *(torch.cat([getattr(o, f) for o in items]) for f in OBS_FIELDS), items[0].depth
    )


def obs_stack(items: Sequence[CascadeObs], dim: int = 0) -> CascadeObs:
    """T observations of B rows stacked along a new dimension ``dim`` of every field: (T, B, ...)
    for ``dim=0``, (B, T, ...) for ``dim=1``."""
    return obs_from_tensors(
        {f: torch.stack([getattr(o, f) for o in items], dim=dim) for f in OBS_FIELDS},
        items[0].depth,
    )


def obs_flatten(obs: CascadeObs) -> CascadeObs:
    """The first two dimensions of every field merged: (T, B, ...) -> (T*B, ...)."""
    return obs_from_tensors(
        {f: x.reshape((x.shape[0] * x.shape[1],) + tuple(x.shape[2:]))
         for f, x in obs_tensors(obs).items()},
        obs.depth,
    )


def obs_where(mask: torch.Tensor, a: CascadeObs, b: CascadeObs) -> CascadeObs:
    """Row-wise select: rows of ``a`` where ``mask`` (B,) is true, else rows of ``b``."""
    out = []
    for f in OBS_FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        m = mask.view((-1,) + (1,) * (x.dim() - 1))
        out.append(torch.where(m, x, y))
    return CascadeObs(*out, a.depth)


def obs_clone(obs: CascadeObs) -> CascadeObs:
    """A copy of ``obs`` sharing no storage with it."""
    return CascadeObs(*(getattr(obs, f).clone() for f in OBS_FIELDS), obs.depth)



def obs_detach(obs: CascadeObs) -> CascadeObs:
    """``obs`` cut from the autograd graph (same tensors, no history)."""
    return CascadeObs(*(getattr(obs, f).detach() for f in OBS_FIELDS), obs.depth)


def obs_astype(obs: CascadeObs, dtype: torch.dtype) -> CascadeObs:
    """``obs`` with its float features (link, limb, external) in ``dtype``; the counts keep
    theirs."""
    if obs.link.dtype == dtype:
        return obs
    return CascadeObs(obs.link.to(dtype), obs.n_links, obs.limb.to(dtype), obs.n_limbs,
                      obs.external.to(dtype), obs.depth)
