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

from casnet_warp.envs.protocol import AUTORESET_MODE, check_env, check_step, robot_ids
from casnet_warp.envs.protocol import GoalVecEnvLike as GoalFamilyVecEnv
from casnet_warp.envs.protocol import VecEnvLike as FamilyVecEnv
from casnet_warp.safeio import atomic_write as atomic_write_bytes

from .base import MAX_SIM_ERROR_FRACTION, MIN_SIM_ERRORS, Algorithm, SimulationBlowUpError
from .buffers import ReplayBuffer
from .checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    MANIFEST,
    CheckpointError,
    config_from_json,
    config_to_json,
    load_checkpoint,
    load_module,
    load_optimizer,
    module_tensors,
    optimizer_tensors,
    restore_rng,
    rng_json,
    rng_tensors,
    save_checkpoint,
)
from .episodes import EpisodeTracker
from .logger import Logger
from .normalize import CascadeNormalizer, IdentityNormalizer, RunningMeanStd
from .obs import OBS_FIELDS, obs_cat, obs_clone, obs_from_tensors, obs_tensors, obs_where
from .updates import explained_variance, per_robot_mean, polyak_update
from .utils import resolve_device, seed_everything, to_device, update_threads

__all__ = [
    "AUTORESET_MODE", "CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "MANIFEST",
    "MAX_SIM_ERROR_FRACTION", "MIN_SIM_ERRORS", "OBS_FIELDS", "Algorithm", "CascadeNormalizer",
    "CheckpointError", "EpisodeTracker", "FamilyVecEnv", "GoalFamilyVecEnv",
    "IdentityNormalizer", "Logger", "ReplayBuffer", "RunningMeanStd", "SimulationBlowUpError",
    "atomic_write_bytes", "check_env", "check_step", "config_from_json", "config_to_json",
    "explained_variance", "load_checkpoint", "load_module", "load_optimizer", "module_tensors",
    "obs_cat", "obs_clone", "obs_from_tensors", "obs_tensors", "obs_where", "optimizer_tensors",
    "per_robot_mean", "polyak_update", "resolve_device", "restore_rng", "rng_json",
    "rng_tensors", "robot_ids", "save_checkpoint", "seed_everything", "to_device",
    "update_threads",
]
