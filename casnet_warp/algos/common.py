"""Compatibility names for code written against the former ``casnet_warp.algos.common``.

Every name here is defined in the module that owns its concept, and new code imports it from
there:

- :mod:`casnet_warp.envs.protocol`: the env protocol (``VecEnvLike``, formerly this module's
  ``FamilyVecEnv``, not to be confused with the concrete :class:`casnet_warp.envs.FamilyVecEnv`),
  ``check_env``, ``check_step``, ``robot_ids``;
- :mod:`.base`: ``Algorithm``, ``SimulationBlowUpError``;
- :mod:`.buffers`: ``ReplayBuffer``; :mod:`.normalize`: the normalisers;
  :mod:`.episodes`: ``EpisodeTracker``; :mod:`.logger`: ``Logger``;
- :mod:`.checkpoint`: the checkpoint format and the state it saves;
- :mod:`.obs`: CascadeObs batch helpers; :mod:`.updates`: ``per_robot_mean``,
  ``polyak_update``, ``explained_variance``; :mod:`.utils`: devices, seeding, threads.

This module holds no code of its own.
"""

from __future__ import annotations

import importlib
from typing import Any

#: old name -> (owning module, name there).
_HOMES: dict[str, tuple[str, str]] = {
    "AUTORESET_MODE": ("casnet_warp.envs.protocol", "AUTORESET_MODE"),
    "check_env": ("casnet_warp.envs.protocol", "check_env"),
    "check_step": ("casnet_warp.envs.protocol", "check_step"),
    "robot_ids": ("casnet_warp.envs.protocol", "robot_ids"),
    "FamilyVecEnv": ("casnet_warp.envs.protocol", "VecEnvLike"),
    "GoalFamilyVecEnv": ("casnet_warp.envs.protocol", "GoalVecEnvLike"),
    "atomic_write_bytes": ("casnet_warp.safeio", "atomic_write"),
    **{n: ("casnet_warp.algos.base", n) for n in (
        "MAX_SIM_ERROR_FRACTION", "MIN_SIM_ERRORS", "Algorithm", "SimulationBlowUpError")},
    "ReplayBuffer": ("casnet_warp.algos.buffers", "ReplayBuffer"),
    **{n: ("casnet_warp.algos.checkpoint", n) for n in (
        "CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "MANIFEST", "CheckpointError",
        "config_from_json", "config_to_json", "load_checkpoint", "load_module",
        "load_optimizer", "module_tensors", "optimizer_tensors", "restore_rng", "rng_json",
        "rng_tensors", "save_checkpoint")},
    "EpisodeTracker": ("casnet_warp.algos.episodes", "EpisodeTracker"),
    "Logger": ("casnet_warp.algos.logger", "Logger"),
    **{n: ("casnet_warp.algos.normalize", n) for n in (
        "CascadeNormalizer", "IdentityNormalizer", "RunningMeanStd")},
    **{n: ("casnet_warp.algos.obs", n) for n in (
        "OBS_FIELDS", "obs_cat", "obs_clone", "obs_from_tensors", "obs_tensors", "obs_where")},
    **{n: ("casnet_warp.algos.updates", n) for n in (
        "explained_variance", "per_robot_mean", "polyak_update")},
    **{n: ("casnet_warp.algos.utils", n) for n in (
        "resolve_device", "seed_everything", "to_device", "update_threads")},
}

__all__ = sorted(_HOMES)


def __getattr__(name: str) -> Any:
    try:
        module, attr = _HOMES[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value  # later look-ups skip this hook
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_HOMES))
