"""Training a policy for a robot family: the run directory, the algorithm, resume, and the
evaluation when training ends.

A run directory (``TrainConfig.out``) follows the run-directory contract of
:mod:`casnet_warp.rundir`, which writes and reads every file of it::

    <run>/config.json                  resolved TrainConfig + method, train_robots, test_robots
    <run>/progress.csv                 training log, SB3-style "<group>/<key>" columns,
                                       "time/steps" = env steps summed over worlds
    <run>/events.out.tfevents.*        the same scalars for TensorBoard
    <run>/checkpoint/                  latest checkpoint (safetensors + checkpoint.json)
    <run>/eval.json                    per-robot evaluation episodes (written at the end)
    <run>/representations.safetensors  robot-level representations over evaluation states

Resume: ``train(cfg, resume=True)`` continues from ``<run>/checkpoint`` (weights, optimiser,
RNG states, normaliser, counters and the environment's exact state through
``FamilyVecEnv.get_state``), so a run stopped at any checkpoint and resumed ends with the same
weights as one that never stopped (bit for bit on the contact-free reacher and manipulator
backends). Rows of progress.csv logged after the checkpoint are dropped on resume (those
iterations run again).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from casnet_warp import __version__
from casnet_warp.algos.checkpoint import MANIFEST, load_checkpoint
from casnet_warp.algos.logger import Logger
from casnet_warp.algos.utils import update_threads as torch_threads
from casnet_warp.config import RUN_EXTRA_KEYS, ConfigError, TrainConfig, algorithm_class
from casnet_warp.evaluation import evaluate
from casnet_warp.rundir import CHECKPOINT_DIR, CONFIG, EVAL, write_config
from casnet_warp.runs import (
    Progress,
    ProgressFn,
    check_config_matches_checkpoint,
    device_kwargs,
    load_run_config,
    make_env,
)
from robots import registry

__all__ = ["train"]


def _write_run_config(run_dir: Path, cfg: TrainConfig) -> None:
    doc = cfg.to_dict()
    doc.update(
        method=cfg.method,
        train_robots=list(cfg.robots),
        test_robots=[n for n in registry.names(cfg.family, "test") if n not in cfg.robots],
        casnet_warp_version=__version__,
    )
    assert set(doc) - set(cfg.to_dict()) <= set(RUN_EXTRA_KEYS)
    write_config(run_dir, doc)


def _identity_diff(saved: TrainConfig, new: TrainConfig) -> list[str]:
    a, b = saved.training_identity(), new.training_identity()
    return [f"{k}: run has {a[k]!r}, config says {b[k]!r}" for k in a if a[k] != b[k]]



def train(
    config: TrainConfig,
    *,
    resume: bool = False,
    progress_fn: ProgressFn | None = None,
) -> Path:
    """Train a policy as ``config`` says and write its run directory; returns its path.

    Builds the family vector env over the training robots (``worlds_per_robot`` worlds each)
    and the algorithm (``config.algo`` with ``config.policy`` networks), runs ``learn`` until
    ``total_steps`` (or ``time_limit_s``), logging every iteration to progress.csv and
    TensorBoard, checkpointing every ``checkpoint_every`` iterations and at the end, then
    evaluates on ``eval_splits`` (eval.json, representations.safetensors).

    Args:
        config: the run's configuration (validated and resolved here).
        resume: continue from the run directory's checkpoint if it has one (the config must
            agree with the saved one on everything that changes learning; the budget may grow);
            without a checkpoint, start a new run there.
        progress_fn: called with a :class:`Progress` after every iteration and evaluation step.

    Raises:
        ConfigError: invalid config, a device that does not exist, or a resume whose config
            disagrees with the run's.
        ValueError: the run directory already holds a run and ``resume`` is False.
        CheckpointError: the checkpoint to resume from is corrupted or does not fit.
    """
    cfg = config.resolved()
    algo_cls = algorithm_class(cfg.algo)
    device_kw = device_kwargs(algo_cls.__init__, cfg.device, algo_cls.__name__)
    load_kw = device_kwargs(algo_cls.load, cfg.device, f"{algo_cls.__name__}.load")
    run_dir = Path(cfg.out)
    ckpt = run_dir / CHECKPOINT_DIR
    has_ckpt = os.path.lexists(ckpt / MANIFEST)
    if not resume and (has_ckpt or os.path.lexists(run_dir / EVAL)):
        raise ValueError(
            f"{run_dir} already holds a run; resume it (resume=True, --resume) or choose "
            "another output directory"
        )
    manifest = None
    if resume and has_ckpt:
        saved = load_run_config(run_dir)
        diff = _identity_diff(saved, cfg)
        if diff:
            raise ConfigError(
                f"cannot resume {run_dir} with a different configuration: " + "; ".join(diff)
            )
        manifest, _ = load_checkpoint(ckpt, parts=())  # verifies the manifest
        check_config_matches_checkpoint(run_dir, saved, manifest)
        done = manifest["counters"]["num_steps"]
        if cfg.total_steps < done:
            raise ConfigError(
                f"total_steps: {run_dir} has already trained {done} env steps, so a budget of "
                f"{cfg.total_steps} would end before where it is; give more than {done} to "
                f"train on (or {done} to only finish it)"
            )
    elif not resume and os.path.lexists(run_dir / CONFIG):
        # A run that stopped before its first checkpoint (a crash, a bad hyperparameter):
        # nothing to keep, so it starts over instead of blocking the rerun.
        for stale in ("progress.csv",):
            if os.path.lexists(run_dir / stale):
                os.unlink(run_dir / stale)
    run_dir.mkdir(parents=True, exist_ok=True)
    _write_run_config(run_dir, cfg)

    # rollouts on one torch thread (the physics takes the other cores); the update phase on
    # cfg.update_threads() (TrainConfig.threads)
    with torch_threads(1):
        env = make_env(cfg, cfg.robots, cfg.worlds_per_robot)
        logger = None
        try:
            resume_step = None
            if manifest is not None:
                resume_step = int(manifest["counters"]["num_steps"])
            # progress.csv with time/steps and wall time; on resume, the rows logged up to
            # the checkpoint are kept and appended to
            logger = Logger(run_dir, cfg.log_formats, resume_step=resume_step)
            if resume and has_ckpt:
                algo = algo_cls.load(ckpt, env=env, logger=logger, **load_kw)
            else:
                algo = algo_cls(
                    env, cfg.policy, cfg.net, cfg.algo_config(), cfg.seed, logger, **device_kw
                )
            algo.update_threads = cfg.update_threads()
            t0 = time.perf_counter()
            total = int(cfg.total_steps)

            def callback(step: int, metrics: dict) -> bool:
                if progress_fn is not None:
                    progress_fn(Progress("train", int(step), total, dict(metrics),
                                         sim_errors=dict(algo.sim_errors)))
                limit = cfg.time_limit_s
                return not (limit is not None and time.perf_counter() - t0 >= limit)

            algo.learn(total, callback=callback, checkpoint_dir=ckpt,
                       checkpoint_every=cfg.checkpoint_every)
            algo.save(ckpt)
        finally:
            if logger is not None:
                logger.close()
            env.close()

        if cfg.eval_splits:
            targets = list(cfg.robots) + [s for s in cfg.eval_splits if s != "train"]
            evaluate(
                run_dir,
                targets,
                episodes=cfg.eval_episodes,
                seed=cfg.eval_seed,
                save=True,
                representations=cfg.save_representations,
                progress_fn=progress_fn,
            )
    return run_dir
