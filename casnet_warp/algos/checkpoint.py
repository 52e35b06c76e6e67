"""Checkpoints: safetensors files plus a JSON manifest (``checkpoint.json``) that names them with
their SHA-256, written atomically and verified on load; and the pieces an algorithm saves in one:
network and optimizer state, RNG states, dataclass configs.

Format (``CHECKPOINT_FORMAT``, version ``CHECKPOINT_VERSION``): the manifest holds ``format``,
``version``, ``files`` (part -> file name beside it), ``sha256`` (part -> hex digest) and the
algorithm's JSON description (:meth:`casnet_warp.algos.base.Algorithm.save`); the ``model``
part holds weights (``net/<name>/...``), optimizer tensors (``optim/<name>/...``), RNG states
(``rng/...``), normaliser and episode statistics, env state (``env/...``) and the last
observation (``last_obs/...``); an optional ``buffer`` part holds the replay buffer.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import random
import re
import secrets
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn as nn
from safetensors import SafetensorError
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from casnet_warp.safeio import atomic_write

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "MANIFEST",
    "CheckpointError",
    "config_from_json",
    "config_to_json",
    "load_checkpoint",
    "load_module",
    "load_optimizer",
    "module_tensors",
    "optimizer_tensors",
    "restore_rng",
    "rng_json",
    "rng_tensors",
    "save_checkpoint",
]

CHECKPOINT_FORMAT = "casnet-warp-checkpoint"
CHECKPOINT_VERSION = 1
MANIFEST = "checkpoint.json"


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupted, or does not match what loads it."""



def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _to_saveable(tensors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v.detach().cpu().contiguous().clone() for k, v in tensors.items()}


def save_checkpoint(
    directory: str | os.PathLike,
    meta: dict,
    tensors: dict[str, torch.Tensor],
    extra: dict[str, dict[str, torch.Tensor]] | None = None,
) -> Path:
    """Write a checkpoint: ``<part>-<tag>.safetensors`` files, then ``checkpoint.json`` (the
    manifest, holding ``meta``, file names and SHA-256 sums) atomically replaced last, then stale
    part files removed. A crash at any point leaves the previous checkpoint loadable.

    Args:
        directory: created if missing.
        meta: JSON-able description (algorithm, configs, counters).
        tensors: the "model" part (weights, optimizer tensors, RNG, normaliser, ...).
        extra: further parts, e.g. {"buffer": {...}}.
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    tag = f"{int(meta.get('counters', {}).get('num_steps', 0)):012d}-{secrets.token_hex(4)}"
    parts = {"model": tensors, **(extra or {})}
    files, sums = {}, {}
    for name, t in parts.items():
        data = st_save(_to_saveable(t))
        fname = f"{name}-{tag}.safetensors"
        atomic_write(d / fname, data, "checkpoint file")
        files[name], sums[name] = fname, _sha256(data)
    manifest = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "files": files,
        "sha256": sums,
        **meta,
    }
    atomic_write(d / MANIFEST, json.dumps(manifest, indent=1, sort_keys=True).encode(),
                 "checkpoint manifest")
    keep = set(files.values())
    for p in d.glob("*.safetensors"):
        if p.name not in keep:
            p.unlink(missing_ok=True)
    return d


def load_checkpoint(
    directory: str | os.PathLike, parts: Sequence[str] = ("model",)
) -> tuple[dict, dict[str, dict[str, torch.Tensor]]]:
    """Read and verify a checkpoint. Returns (manifest, {part: tensors}); parts absent from
    the checkpoint are left out. Raises CheckpointError with the reason."""
    from casnet_warp.safeio import MAX_JSON_BYTES, read_regular

    d = Path(directory)
    mpath = d / MANIFEST
    if d.is_symlink():
        raise CheckpointError(f"checkpoint folder {d} is a symbolic link: refused")
    if not os.path.lexists(mpath):
        raise CheckpointError(f"{d} holds no checkpoint ({MANIFEST} not found)")
    raw = read_regular(mpath, "checkpoint manifest", error=CheckpointError,
                       max_bytes=MAX_JSON_BYTES)
    try:
        manifest = json.loads(raw.decode("utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise CheckpointError(f"{mpath} is corrupted (not valid JSON: {exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{mpath} is not a casnet-warp checkpoint manifest")
    if manifest.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"{mpath} has checkpoint format version {manifest.get('version')}; this casnet-warp "
            f"reads version {CHECKPOINT_VERSION}"
        )
    _check_manifest(manifest, mpath)
    out = {}
    for part in parts:
        fname = manifest["files"].get(part)
        if fname is None:
            continue
        p = d / fname
        if not os.path.lexists(p):
            raise CheckpointError(f"checkpoint {d} is incomplete: {fname} is missing")
        data = read_regular(p, "checkpoint file", error=CheckpointError)
        if _sha256(data) != manifest["sha256"].get(part):
            raise CheckpointError(
                f"checkpoint file {p} is corrupted (SHA-256 does not match the manifest)"
            )
        try:
            out[part] = st_load(data)
        except (SafetensorError, ValueError, RuntimeError) as exc:
            raise CheckpointError(f"checkpoint file {p} is corrupted: {exc}") from None
    if "model" in parts and "model" not in out:
        raise CheckpointError(f"checkpoint {d} lists no model file")
    return manifest, out


def _check_manifest(manifest: dict, mpath: Path) -> None:
    """The manifest's file table and counters are what ``save_checkpoint`` writes: plain file
    names beside the manifest (never a path to another file), hex digests, non-negative
    integer counters."""
    from casnet_warp.safeio import check_plain_name

    files, sums = manifest.get("files"), manifest.get("sha256")
    if not isinstance(files, dict) or not isinstance(sums, dict):
        raise CheckpointError(f"{mpath}: 'files' and 'sha256' must be objects")
    for part, fname in files.items():
        check_plain_name(fname, f"{mpath}: files.{part}", error=CheckpointError)
        if not str(fname).endswith(".safetensors"):
            raise CheckpointError(f"{mpath}: files.{part} {fname!r} is not a .safetensors file")
        if not isinstance(sums.get(part), str) or not re.fullmatch(r"[0-9a-f]{64}", sums[part]):
            raise CheckpointError(f"{mpath}: sha256.{part} is not a SHA-256 hex digest")
    counters = manifest.get("counters")
    if not isinstance(counters, dict):
        raise CheckpointError(
            f"{mpath}: 'counters' (the step and iteration counts) is missing or not an object"
        )
    for key in ("num_steps", "iteration"):
        v = counters.get(key)
        if not isinstance(v, int) or isinstance(v, bool) or v < 0:
            raise CheckpointError(
                f"{mpath}: counters.{key} must be a non-negative integer, got {v!r}"
            )


def module_tensors(module: nn.Module, prefix: str) -> dict[str, torch.Tensor]:
    return {prefix + k: v for k, v in module.state_dict().items()}


def load_module(
    module: nn.Module, tensors: dict[str, torch.Tensor], prefix: str, what: str
) -> None:
    """Load ``prefix``-ed tensors into ``module`` strictly, with a clear error on mismatch."""
    own = module.state_dict()
    got = {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}
    missing = sorted(set(own) - set(got))
    unexpected = sorted(set(got) - set(own))
    shape = sorted(k for k in set(own) & set(got) if own[k].shape != got[k].shape)
    if missing or unexpected or shape:
        msg = [f"checkpoint does not match the {what} network:"]
        if missing:
            msg.append(f"missing {missing[:8]}{' ...' if len(missing) > 8 else ''}")
        if unexpected:
            msg.append(f"unexpected {unexpected[:8]}{' ...' if len(unexpected) > 8 else ''}")
        for k in shape[:8]:
            msg.append(f"{k}: checkpoint {tuple(got[k].shape)} vs network {tuple(own[k].shape)}")
        raise CheckpointError(" ".join(msg))
    module.load_state_dict(got, strict=True)


def optimizer_tensors(opt: torch.optim.Optimizer, prefix: str) -> tuple[dict, dict]:
    """Optimizer state as (tensors, JSON meta)."""
    sd = opt.state_dict()
    tensors, scalars = {}, {}
    for pid, st in sd["state"].items():
        for k, v in st.items():
            if torch.is_tensor(v):
                tensors[f"{prefix}state/{pid}/{k}"] = v
            else:
                scalars[f"{pid}/{k}"] = v
    groups = [
        {k: (list(v) if isinstance(v, tuple) else v) for k, v in g.items()}
        for g in sd["param_groups"]
    ]
    return tensors, {"param_groups": groups, "scalars": scalars}


def load_optimizer(
    opt: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], meta: dict, prefix: str, what: str
) -> None:
    state: dict[int, dict] = {}
    for k, v in tensors.items():
        if k.startswith(prefix + "state/"):
            pid, key = k[len(prefix) + 6 :].split("/", 1)
            state.setdefault(int(pid), {})[key] = v.clone()
    for k, v in meta.get("scalars", {}).items():
        pid, key = k.split("/", 1)
        state.setdefault(int(pid), {})[key] = v
    groups = []
    for g in meta["param_groups"]:
        g = dict(g)
        if "betas" in g:
            g["betas"] = tuple(g["betas"])
        groups.append(g)
    n_own = sum(len(g["params"]) for g in opt.param_groups)
    n_got = sum(len(g["params"]) for g in groups)
    if n_own != n_got:
        raise CheckpointError(
            f"checkpoint {what} optimizer holds {n_got} parameters, this network has {n_own}"
        )
    try:
        opt.load_state_dict({"state": state, "param_groups": groups})
    except (ValueError, KeyError, RuntimeError) as exc:
        raise CheckpointError(f"checkpoint {what} optimizer state does not fit: {exc}") from None


def config_to_json(cfg: Any) -> dict:
    d = dataclasses.asdict(cfg)
    return json.loads(json.dumps(d, default=lambda o: list(o) if isinstance(o, tuple) else str(o)))


def config_from_json(cls: type, d: dict) -> Any:
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise CheckpointError(f"checkpoint {cls.__name__} has unknown fields {unknown}")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in d:
            v = d[f.name]
            if isinstance(v, list) and isinstance(f.default, tuple):
                v = tuple(v)
            kwargs[f.name] = v
    return cls(**kwargs)



def rng_tensors(generator: torch.Generator, prefix: str = "rng/") -> dict[str, torch.Tensor]:
    return {f"{prefix}algo": generator.get_state(), f"{prefix}torch": torch.get_rng_state()}


def rng_json() -> dict:
    py = random.getstate()
    name, keys, pos, has_gauss, cached = np.random.get_state()
    return {
        "python": [py[0], list(py[1]), py[2]],
        "numpy": [name, keys.tolist(), int(pos), int(has_gauss), float(cached)],
    }


def restore_rng(
    generator: torch.Generator, tensors: dict, meta: dict, prefix: str = "rng/"
) -> bool:
    """Restore the saved RNG states; returns False when the algorithm's generator was saved on
    another kind of device (its state does not transfer; the caller reseeds it)."""
    same = meta.get("generator_device", "cpu") == generator.device.type
    if same:
        generator.set_state(tensors[f"{prefix}algo"].cpu())
    torch.set_rng_state(tensors[f"{prefix}torch"])
    if "python" in meta:
        v, s, g = meta["python"]
        random.setstate((v, tuple(s), g))
    if "numpy" in meta:
        name, keys, pos, has_gauss, cached = meta["numpy"]
        np.random.set_state((name, np.array(keys, dtype=np.uint32), pos, has_gauss, cached))
    return same
