"""Train a policy for a robot family and evaluate it zero-shot: the library behind the CLI.

    >>> import casnet_warp
    >>> cfg = casnet_warp.TrainConfig(family="reacher", algo="ppo", policy="casnet", seed=1,
    ...                               out="runs/casnet-s1")
    >>> run = casnet_warp.train(cfg)                           # -> Path("runs/casnet-s1")
    >>> res = casnet_warp.evaluate(run, "test", episodes=10)   # the 10 test reachers
    >>> res["Reacher-v21"].mean, res["Reacher-v21"].dov_distance

A run directory (``TrainConfig.out``) follows the run-directory contract of
:mod:`casnet_warp.rundir`, which writes and reads every file of it::

    <run>/config.json                  resolved TrainConfig + method, train_robots, test_robots
    <run>/progress.csv                 training log, SB3-style "<group>/<key>" columns,
                                       "time/steps" = env steps summed over worlds
    <run>/events.out.tfevents.*        the same scalars for TensorBoard
    <run>/checkpoint/                  latest checkpoint (safetensors + checkpoint.json)
    <run>/eval.json                    per-robot evaluation episodes (written at the end)
    <run>/representations.safetensors  robot-level representations over evaluation states

Library code never prints: long work reports through ``progress_fn(Progress)``, which the CLI
turns into tqdm bars.

Resume: ``train(cfg, resume=True)`` continues from ``<run>/checkpoint`` (weights, optimiser,
RNG states, normaliser, counters and the environment's exact state through
``FamilyVecEnv.get_state``), so a run stopped at any checkpoint and resumed ends with the same
weights as one that never stopped (bit for bit on the contact-free reacher and manipulator
backends). Rows of progress.csv logged after the checkpoint are dropped on resume (those
iterations run again).

Evaluation robots (``evaluate(run, robots)``): registered names, a split of the run's family
(``"train"``, ``"test"``, ``"ood"``), paths to a user's MJCF/URDF file, or :class:`Robot`
objects, mixed freely. Each robot runs ``episodes`` episodes (one world each, all robots in one
vector env, deterministic actions by default) from ``seed``: world ``k`` of a robot draws the
same goals for every policy evaluated with the same seed, so methods are compared on identical
episodes. Labels: ``"train"`` (a robot the run trained on), ``"test"`` (another robot of the
family's paper table: zero-shot), ``"ood"`` (registered robots outside the paper's DOV limits:
the 6-DOF reachers), ``"custom"`` (read from a file). ``dov_distance`` is the DOV distance to the
nearest training robot (``robots.dov.distance``; for the default training split this is
``robots.registry.nearest_train_distance``), 0 for training robots.

Baselines without a learned robot representation act on test robots as follows: Expert uses
the expert of the nearest training robot in DOV space, HCP-I the learned embedding of that
robot (the same as ``HcpImplicit.add_robots(like=nearest)``), HCP-E its explicit hardware
vector; Expert, HCP-E and HCP-I cannot act for more actuators than they were built for.
"""

from __future__ import annotations

import contextlib
import dataclasses
import inspect
import json
import math
import os
import random
import time
import zlib
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from casnet_warp import __version__
from casnet_warp.algos.checkpoint import MANIFEST, CheckpointError, load_checkpoint
from casnet_warp.algos.logger import Logger
from casnet_warp.algos.utils import update_threads as torch_threads
from casnet_warp.config import (
    METHOD_NAMES,
    RUN_EXTRA_KEYS,
    SPLITS,
    ConfigError,
    TrainConfig,
    algorithm_class,
    check_device,
)
from casnet_warp.envs import FamilyVecEnv
from casnet_warp.envs.rollout import SuccessTracker
from casnet_warp.envs.tasks import make_task
from casnet_warp.rundir import (
    BASELINE_DIR,
    CHECKPOINT_DIR,
    CONFIG,
    EVAL,
    REPRESENTATIONS,
    RobotResult,
    read_eval_json,
    write_config,
    write_eval_json,
    write_representations,
)
from casnet_warp.safeio import MAX_JSON_BYTES, read_regular
from robots import registry
from robots.dov import distance, dov_vector
from robots.io import MJCF_SUFFIXES, URDF_SUFFIXES, load_robot
from robots.model import Robot

__all__ = [
    "CHECKPOINT_DIR",
    "BASELINE_DIR",
    "Progress",
    "RobotEval",
    "EvalResults",
    "ComparisonRow",
    "train",
    "evaluate",
    "evaluate_random",
    "evaluate_zero",
    "ZERO_METHOD",
    "compare_with_random",
    "load_algorithm",
    "load_run_config",
    "make_env",
    "resolve_robots",
    "write_eval",
    "read_eval",
    "write_baseline_run",
    "reward_upper_bound",
]

#: Steps between representation samples of one evaluation episode (a 300-step reacher
#: episode gives 6 states per episode).
REPRESENTATION_EVERY = 50
#: Extra SeedSequence word that separates the random policy's stream from the env's goals.
RANDOM_POLICY_STREAM = 0x52414E44
#: Method name of the zero-action baseline (:func:`evaluate_zero`) in results and tables.
ZERO_METHOD = "Zero action"
#: At most this many representation rows are saved (t-SNE stays quick in the report).
MAX_REPRESENTATION_ROWS = 2000


# ----------------------------------------------------------------------------------------------
# Progress reporting


@dataclass(frozen=True)
class Progress:
    """One progress event.

    Attributes:
        phase: ``"train"`` (``done``/``total`` in env steps), ``"eval"`` or ``"baseline"``
            (env steps of the evaluation episodes).
        done: work done so far.
        total: work planned.
        metrics: the last logged metrics (train) or {} (eval).
        sim_errors: robot name -> episodes whose simulation blew up so far (a blown-up episode
            ends with the task's failure value, see ``FamilyVecEnv.failure_reward``).
    """

    phase: str
    done: int
    total: int
    metrics: dict = field(default_factory=dict)
    sim_errors: dict = field(default_factory=dict)


ProgressFn = Callable[[Progress], None]


# ----------------------------------------------------------------------------------------------
# Environments


def make_env(
    config: TrainConfig,
    robots: Sequence,
    worlds_per_robot: int,
    *,
    device: str | None = None,
):
    """The family vector env of a run's settings (backend, features, task) over ``robots``
    (names or Robot objects) with ``worlds_per_robot`` worlds each."""
    return FamilyVecEnv(
        list(robots),
        worlds_per_robot,
        backend=config.backend,
        features=config.features,
        task=dict(config.task) or None,
        family=config.family,
        device=device or config.device,
    )


# ----------------------------------------------------------------------------------------------
# Logging


def _logger(run_dir: Path, formats, resume_step: int | None):
    """The algorithms' Logger: progress.csv with ``time/steps`` and wall time; on resume, the
    rows logged up to the checkpoint are kept and appended to."""
    return Logger(run_dir, formats, resume_step=resume_step)


# ----------------------------------------------------------------------------------------------
# Algorithms and checkpoints


def _device_kwargs(fn: Callable, device: str, what: str) -> dict:
    """``{"device": device}`` where ``fn`` (an algorithm's constructor or ``load``) takes a
    device; a clear error where it does not and the device is not the CPU."""
    check_device(device)
    if "device" in inspect.signature(fn).parameters:
        return {"device": device}
    if device != "cpu":
        raise ConfigError(
            f"device: {device!r} exists here, but {what} (casnet_warp.algos) keeps its networks, "
            "buffers and random generators on the CPU (it takes no device argument yet); use "
            "--device cpu"
        )
    return {}


@contextlib.contextmanager
def _global_rng_preserved() -> Iterator[None]:
    """Loading a checkpoint restores the RNG states saved in it (python, numpy, torch); put
    the caller's back afterwards, so evaluating does not reseed the user's process."""
    py, npst, th = random.getstate(), np.random.get_state(), torch.get_rng_state()
    try:
        yield
    finally:
        random.setstate(py)
        np.random.set_state(npst)
        torch.set_rng_state(th)


def load_run_config(run_dir: str | os.PathLike) -> TrainConfig:
    """The resolved TrainConfig saved in ``<run>/config.json``."""
    run = Path(run_dir)
    if not run.is_dir():
        raise FileNotFoundError(f"run directory {run} does not exist")
    path = run / CONFIG
    if not os.path.lexists(path):
        raise FileNotFoundError(f"{run} is not a run directory: config.json is missing")
    raw = read_regular(path, "run config", error=ConfigError, max_bytes=MAX_JSON_BYTES)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path} is not UTF-8 text: {exc}") from None
    try:
        return TrainConfig.from_json(text, ignore=RUN_EXTRA_KEYS)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def load_algorithm(run_dir: str | os.PathLike, env=None, device: str = "cpu"):
    """The trained algorithm of a run (from ``<run>/checkpoint``) on ``device``, for
    ``predict`` (no env) or to continue training on ``env``. Raises CheckpointError (a
    ValueError) with the reason if the checkpoint is missing, corrupted or does not fit."""
    run = Path(run_dir)
    cfg = load_run_config(run)
    ckpt = run / CHECKPOINT_DIR
    if not os.path.lexists(ckpt / MANIFEST):
        raise CheckpointError(
            f"{run} has no checkpoint ({CHECKPOINT_DIR}/{MANIFEST} is missing): the run did not "
            "reach its first checkpoint"
        )

    manifest, _ = load_checkpoint(ckpt, parts=())
    _check_config_matches_checkpoint(run, cfg, manifest)
    with _global_rng_preserved():
        cls = algorithm_class(cfg.algo)
        return cls.load(ckpt, env=env, **_device_kwargs(cls.load, device, f"{cls.__name__}.load"))


def _check_config_matches_checkpoint(run: Path, cfg: TrainConfig, manifest: dict) -> None:
    """config.json describes the checkpoint beside it: the same algorithm, architecture, seed,
    training robots and worlds, algorithm hyperparameters. An edited (or swapped) config.json
    would otherwise relabel the weights (CASNET shown as "Expert") or change the training
    robots that DOV distances are measured from."""
    problems = []  # (a key the manifest lacks is reported by the loader)
    if "algo" in manifest and manifest["algo"] != cfg.algo:
        problems.append(f"algo: config.json says {cfg.algo!r}, the checkpoint was written by "
                        f"{manifest.get('algo')!r}")
    if "arch" in manifest and manifest["arch"] != cfg.policy:
        problems.append(f"policy: config.json says {cfg.policy!r}, the checkpoint holds "
                        f"{manifest.get('arch')!r} networks")
    if "seed" in manifest and manifest["seed"] != cfg.seed:
        problems.append(f"seed: config.json says {cfg.seed!r}, the checkpoint "
                        f"{manifest.get('seed')!r}")
    names = manifest.get("env_robot_names")
    if isinstance(names, list) and names and cfg.robots is not None:
        counts = Counter(str(n) for n in names)
        want = {r: cfg.worlds_per_robot for r in cfg.robots}
        if dict(counts) != want:
            problems.append(
                f"robots: config.json says {list(cfg.robots)} x {cfg.worlds_per_robot} worlds, "
                f"the checkpoint was trained on {dict(counts)} (robot: worlds)")
    saved = manifest.get("config")
    if isinstance(saved, dict) and cfg.hparams:
        diff = sorted(k for k in saved if k in cfg.hparams and
                      _json_same(saved[k]) != _json_same(cfg.hparams[k]))
        if diff:
            problems.append("hparams: config.json and the checkpoint differ in " + ", ".join(
                f"{k} ({cfg.hparams[k]!r} vs {saved[k]!r})" for k in diff))
    if problems:
        raise CheckpointError(
            f"{run}/config.json does not describe the checkpoint beside it (edited, or from "
            "another run): " + "; ".join(problems)
        )


def _json_same(v: Any) -> Any:
    return json.loads(json.dumps(v, default=str))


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


# ----------------------------------------------------------------------------------------------
# Training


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
    device_kw = _device_kwargs(algo_cls.__init__, cfg.device, algo_cls.__name__)
    load_kw = _device_kwargs(algo_cls.load, cfg.device, f"{algo_cls.__name__}.load")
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
        _check_config_matches_checkpoint(run_dir, saved, manifest)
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
            logger = _logger(run_dir, cfg.log_formats, resume_step)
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


# ----------------------------------------------------------------------------------------------
# Evaluation


@dataclass
class RobotEval:
    """Evaluation episodes of one policy on one robot.

    Attributes:
        robot: robot name.
        split: ``"train"``, ``"test"``, ``"ood"`` or ``"custom"`` (module docstring).
        group: DOV group label (e.g. ``"Reacher-v2x"``: the 2-DOF reachers).
        returns: (episodes,) undiscounted episode returns.
        successes: (episodes,) goal tasks: success at any step of the episode (the goal
            reached after at least one step: the authors' rule, the paper's success ratios),
            else None (``casnet_warp.envs.rollout``).
        dov_distance: DOV distance to the nearest training robot (None if undefined).
        nearest_train: that training robot's name.
        dof: the robot's number of actuated joints.
        final_distances: (episodes,) distance of the fingertip to the goal (m) at the
            episode's end (goal tasks), else None: how close a policy came when it failed.
        final_successes: (episodes,) goal tasks: success at the episode's last step, else
            None (results written before it existed: None, their ``successes`` being this).
        sim_errors: episodes whose simulation blew up; they are kept in ``returns``, scored
            with the task's failure value (``FamilyVecEnv.failure_reward`` for every step left:
            the reward's lower bound for reachers, 0 for manipulators, a fall for crawlers).
        forward_distances: (episodes,) crawlers: the torso's travel along +y over the episode
            (m; the sum of the reward's forward speed times the step's duration, up to the
            step that ended it), else None: what a person checks of a walker.
        mean_speeds: (episodes,) crawlers: forward distance over the episode's duration
            (m/s; a fall ends the episode early, so a short episode's speed is over its own
            length), else None.
    """

    robot: str
    split: str
    group: str | None
    returns: np.ndarray
    successes: np.ndarray | None = None
    dov_distance: float | None = None
    nearest_train: str | None = None
    dof: int = 0
    final_distances: np.ndarray | None = None
    sim_errors: int = 0
    forward_distances: np.ndarray | None = None
    mean_speeds: np.ndarray | None = None
    final_successes: np.ndarray | None = None

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns))

    @property
    def std(self) -> float:
        return float(np.std(self.returns))

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["returns"] = [float(x) for x in self.returns]
        d["successes"] = None if self.successes is None else [float(x) for x in self.successes]
        for k in ("final_distances", "forward_distances", "mean_speeds", "final_successes"):
            v = getattr(self, k)
            d[k] = None if v is None else [float(x) for x in v]
        return d


@dataclass
class EvalResults:
    """Results of one policy on a set of robots.

    Attributes:
        method: e.g. ``"CASNET"`` or ``"Random"``.
        robots: one :class:`RobotEval` per robot, in evaluation order.
        episodes: episodes per robot.
        seed: evaluation seed.
        representations: (N, D) robot-level representations over evaluation states, or None.
        rep_robots: (N,) robot name of each representation row.
        rep_labels: (N,) DOV group of each row.
    """

    method: str
    robots: list[RobotEval]
    episodes: int
    seed: int
    representations: np.ndarray | None = None
    rep_robots: list[str] | None = None
    rep_labels: list[str] | None = None

    def __getitem__(self, name: str) -> RobotEval:
        for r in self.robots:
            if r.robot == name:
                return r
        raise KeyError(f"no result for robot {name!r}; evaluated: {self.names()}")

    def names(self) -> list[str]:
        return [r.robot for r in self.robots]

    def split(self, split: str) -> list[RobotEval]:
        return [r for r in self.robots if r.split == split]

    def to_dict(self) -> dict:
        return {
            "method": self.method,
            "episodes": self.episodes,
            "seed": self.seed,
            "robots": [r.to_dict() for r in self.robots],
        }


@dataclass(frozen=True)
class _Target:
    robot: Any  # robots.model.Robot
    split: str


def _dov_group(robot) -> str:
    g = robot.tags.get("dov_group") if isinstance(robot.tags, dict) else None
    return str(g) if g else f"{robot.dof}-DOF"


def _looks_like_path(item: str) -> bool:
    return Path(item).suffix.lower() in MJCF_SUFFIXES + URDF_SUFFIXES or os.sep in item


def resolve_robots(
    robots: str | os.PathLike | Sequence, config: TrainConfig
) -> list[tuple[Any, str]]:
    """(Robot, label) per evaluation robot (module docstring), duplicates removed.

    ``robots``: one item or a sequence of items, each a split name, a registered robot name,
    a path to an MJCF/URDF file or a Robot."""
    items = [robots] if isinstance(robots, (str, os.PathLike, Robot)) else list(robots)
    if not items:
        raise ValueError("no robots to evaluate")
    fam = registry.family(config.family)
    train = set(config.robots or ())
    out: list[_Target] = []

    def label(r: Robot) -> str:
        if r.name in train:
            return "train"
        if r.tags.get("ood"):
            return "ood"
        return "test"

    for item in items:
        if isinstance(item, Robot):
            out.append(_Target(item, label(item) if item.name in fam else "custom"))
        elif isinstance(item, str) and item in SPLITS:
            picked = fam.split(item)
            if not picked:
                raise ValueError(f"family {config.family!r} has no robots in split {item!r}")
            out += [_Target(r, label(r)) for r in picked]
        elif isinstance(item, os.PathLike) or (isinstance(item, str) and _looks_like_path(item)):
            robot = load_robot(item)
            if robot.name in fam:
                raise ValueError(
                    f"robot file {item} names its robot {robot.name!r}, the name of a registered "
                    f"{config.family}; rename it (e.g. <mujoco model=...>) to tell them apart"
                )
            out.append(_Target(robot, "custom"))
        elif isinstance(item, str):
            robot = registry.get(item)
            if robot.family != config.family:
                raise ValueError(
                    f"robot {item!r} is a {robot.family}; this run was trained on the "
                    f"{config.family} family"
                )
            out.append(_Target(robot, label(robot)))
        else:
            raise ValueError(f"cannot evaluate {item!r}: give a robot name, split, file or Robot")

    for t in out:
        if t.split != "custom":
            continue
        try:  # a user's robot must fit the family's layout (one arm for reacher/manipulator)
            dov_vector(t.robot, family=config.family)
        except ValueError as exc:
            raise ValueError(
                f"robot {t.robot.name!r} cannot be placed in the {config.family} family, so a "
                f"{config.family} policy cannot act for it: {exc}") from None
    seen: dict[str, _Target] = {}
    for t in out:
        prev = seen.get(t.robot.name)
        if prev is not None and prev.robot is not t.robot and prev.robot != t.robot:
            raise ValueError(f"two different robots are named {t.robot.name!r}")
        seen.setdefault(t.robot.name, t)
    return [(t.robot, t.split) for t in seen.values()]


def _nearest_training(
    robot, train_robots: Sequence, family: str
) -> tuple[float | None, str | None]:
    best: tuple[float | None, str | None] = (None, None)
    for tr in train_robots:
        if tr.name == robot.name:
            return 0.0, tr.name
        try:
            d = float(distance(robot, tr, family))
        except (ValueError, KeyError, TypeError):
            continue
        if math.isfinite(d) and (best[0] is None or d < best[0]):
            best = (d, tr.name)
    return best


def _check_can_act(cfg: TrainConfig, spec, targets: Sequence[tuple[Any, str]]) -> None:
    if cfg.policy == "casnet":
        return
    too_big = [r.name for r, _ in targets
               if r.nu > spec.max_actuators or len(r.limbs) > spec.max_limbs]
    if too_big:
        raise ValueError(
            f"the {METHOD_NAMES.get(cfg.policy, cfg.policy)} policy of this run was built for at "
            f"most {spec.max_actuators} actuators and {spec.max_limbs} limbs and cannot act for "
            f"{too_big} (a zero-padded MLP cannot grow; CASNET can)"
        )


def _run_episodes(
    env,
    act: Callable,
    seed: int,
    phase: str,
    progress_fn: ProgressFn | None,
    represent: Callable | None = None,
) -> tuple[np.ndarray, np.ndarray | None, list[tuple[np.ndarray, np.ndarray]],
           np.ndarray | None, np.ndarray, dict[str, np.ndarray]]:
    """One episode per world. Returns returns (B,), successes at any step (B,) or None, the
    representation samples [(world ids (n,), rows (n, D))], for goal tasks the final
    distances to the goal (B,) (else None), which episodes blew up (B,) bool and per-episode
    extras: for crawlers (rewards with a ``forward_speed`` term) ``"forward_distances"``,
    ``"mean_speeds"``, for goal tasks ``"final_successes"`` (success at the last step), each
    (B,)."""
    obs = env.reset(seed=seed)
    B = env.num_envs
    T = int(env.task.max_steps)
    ret = torch.zeros(B, dtype=torch.float64)
    done = torch.zeros(B, dtype=torch.bool)
    success = SuccessTracker(B)
    forward = torch.zeros(B, dtype=torch.float64)
    duration = torch.zeros(B, dtype=torch.float64)
    has_forward = False
    dt = getattr(env, "dt", None)
    blown = torch.zeros(B, dtype=torch.bool)
    sim_errors: dict[str, int] = {}
    reps: list[tuple[np.ndarray, np.ndarray]] = []
    t = 0
    # inference_mode: no autograd bookkeeping at all (the env is this evaluation's own)
    with torch.inference_mode():
        while not bool(done.all()):
            if t > T:
                raise RuntimeError(f"evaluation episodes ran past the task's {T} steps")
            if represent is not None and t % REPRESENTATION_EVERY == 0:
                live = (~done).nonzero().flatten()
                if live.numel():
                    rows = represent(obs)
                    reps.append((live.numpy(), rows[live].detach().cpu().double().numpy()))
            obs, r, term, trunc, info = env.step(act(obs))
            r = r.detach().cpu().double()
            ret += torch.where(done, torch.zeros((), dtype=torch.float64), r)
            ended = (term.cpu() | trunc.cpu()) & ~done
            if "sim_error" in info:
                new_bad = info["sim_error"].cpu().bool() & ended
                for w in new_bad.nonzero().flatten().tolist():
                    name = env.robot_names[w]
                    sim_errors[name] = sim_errors.get(name, 0) + 1
                blown |= new_bad
            if "forward_speed" in info and dt is not None:
                has_forward = True
                live_dt = torch.where(done, torch.zeros((), dtype=torch.float64),
                                      torch.as_tensor(dt, dtype=torch.float64).cpu())
                forward += info["forward_speed"].detach().cpu().double() * live_dt
                duration += live_dt
            success.update(info, ~done, ended)
            done |= ended
            t += 1
            if progress_fn is not None:
                progress_fn(Progress(phase, t, T, sim_errors=dict(sim_errors)))
    walk = {}
    if has_forward:
        walk = {"forward_distances": forward.numpy(),
                "mean_speeds": (forward / duration.clamp_min(1e-12)).numpy()}
    if success.seen:
        walk["final_successes"] = success.last_step.numpy()
    return (ret.numpy(), (success.any_step.numpy() if success.seen else None), reps,
            (success.final_distance.numpy() if success.seen else None), blown.numpy(), walk)


def _results(
    method: str,
    targets: Sequence[tuple[Any, str]],
    cfg: TrainConfig,
    episodes: int,
    seed: int,
    returns: np.ndarray,
    successes: np.ndarray | None,
    distances: np.ndarray | None = None,
    blown: np.ndarray | None = None,
    walk: dict[str, np.ndarray] | None = None,
) -> EvalResults:
    fam = registry.family(cfg.family)
    train = [fam.get(n) if n in fam else None for n in (cfg.robots or ())]
    train = [r for r in train if r is not None]
    out = []
    for i, (robot, split) in enumerate(targets):
        sl = slice(i * episodes, (i + 1) * episodes)
        d, near = _nearest_training(robot, train, cfg.family)
        out.append(
            RobotEval(
                robot=robot.name,
                split=split,
                group=_dov_group(robot),
                returns=returns[sl].copy(),
                successes=None if successes is None else successes[sl].copy(),
                dov_distance=d,
                nearest_train=near,
                dof=int(robot.dof),
                final_distances=None if distances is None else distances[sl].copy(),
                sim_errors=0 if blown is None else int(blown[sl].sum()),
                **{k: v[sl].copy() for k, v in (walk or {}).items()},
            )
        )
    return EvalResults(method, out, episodes, seed)


def evaluate(
    run_dir: str | os.PathLike,
    robots: str | os.PathLike | Sequence = ("train", "test"),
    *,
    episodes: int = 10,
    seed: int = 12345,
    deterministic: bool = True,
    device: str = "cpu",
    save: bool = False,
    representations: bool = False,
    progress_fn: ProgressFn | None = None,
) -> EvalResults:
    """Evaluate a trained run on ``robots`` (module docstring), zero-shot.

    Args:
        run_dir: a run directory written by :func:`train`.
        robots: split names, registered names, MJCF/URDF paths or Robot objects.
        episodes: episodes per robot.
        seed: seed of the episodes (goals); same seed, same episodes for every method.
        deterministic: act with the policy's mean action (else sample).
        device: torch device of the evaluation.
        save: merge the results into ``<run>/eval.json`` (entries of the same robots replaced).
        representations: also collect the policy's robot-level representations every
            ``REPRESENTATION_EVERY`` steps (CASNET: the top encoder's final hidden state) and,
            with ``save``, write ``<run>/representations.safetensors``.
        progress_fn: called with ``Progress("eval", step, episode_steps)``.

    Returns:
        EvalResults with one RobotEval per robot.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    run = Path(run_dir)
    cfg = load_run_config(run)
    algo = load_algorithm(run, device=device)
    targets = resolve_robots(robots, cfg)
    spec = algo.spec
    _check_can_act(cfg, spec, targets)
    names = list(spec.robot_names)

    ids = []
    for robot, _ in targets:
        if robot.name in names:
            rid = names.index(robot.name)
        else:
            fam = registry.family(cfg.family)
            train = [fam.get(n) for n in names if n in fam]
            _, near = _nearest_training(robot, train, cfg.family)
            rid = names.index(near) if near in names else 0
        ids += [rid] * episodes
    robot_ids = torch.tensor(ids, dtype=torch.long, device=device)

    with torch_threads(1):  # evaluation: small batches beside the physics
        env = make_env(cfg, [r for r, _ in targets], episodes, device=device)
        try:
            width = env.max_actuators

            def act(obs):
                return algo.predict(
                    obs, deterministic=deterministic, robot=robot_ids, num_actions=width
                )

            represent = None
            if representations and cfg.policy in ("casnet", "hcp_i"):

                def represent(obs):
                    return algo.represent(obs, robot_ids)["robot"]

            with _global_rng_preserved():
                rets, succ, reps, dist, blown, walk = _run_episodes(
                    env, act, seed, "eval", progress_fn, represent)
        finally:
            env.close()
    res = _results(cfg.method, targets, cfg, episodes, seed, rets, succ, dist, blown, walk)
    if reps:
        world_robot = [r.name for r, _ in targets for _ in range(episodes)]
        group = {r.name: _dov_group(r) for r, _ in targets}
        rows = np.concatenate([x for _, x in reps])
        who = [world_robot[w] for ws, _ in reps for w in ws]
        if len(rows) > MAX_REPRESENTATION_ROWS:
            keep = np.random.default_rng(seed).choice(len(rows), MAX_REPRESENTATION_ROWS,
                                                      replace=False)
            keep.sort()
            rows, who = rows[keep], [who[i] for i in keep]
        res.representations = rows
        res.rep_robots = who
        res.rep_labels = [group[n] for n in who]
    if save:
        write_eval(run, res)
        if res.representations is not None:
            _write_representations(run, res)
    return res


def _evaluate_baseline(
    method: str,
    policy: Callable[[Any, list[tuple[Any, str]], int, int], Callable],
    config: TrainConfig | str | os.PathLike,
    robots: str | os.PathLike | Sequence,
    episodes: int,
    seed: int,
    progress_fn: ProgressFn | None,
) -> EvalResults:
    """Episodes of a policy without a run: ``policy(env, targets, episodes, seed)`` gives the
    ``act(obs) -> (B, max_actuators)`` function."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    cfg = config.resolved() if isinstance(config, TrainConfig) else load_run_config(config)
    targets = resolve_robots(robots, cfg)
    with torch_threads(1):  # evaluation: small batches beside the physics
        env = make_env(cfg, [r for r, _ in targets], episodes, device="cpu")
        try:
            act = policy(env, targets, episodes, seed)
            rets, succ, _, dist, blown, walk = _run_episodes(env, act, seed, "baseline",
                                                             progress_fn)
        finally:
            env.close()
    return _results(method, targets, cfg, episodes, seed, rets, succ, dist, blown, walk)


def _random_policy(env, targets, episodes: int, seed: int) -> Callable:
    lo = env.ctrl_low.numpy()
    hi = env.ctrl_high.numpy()
    nu = [int(n) for n in env.nu]
    # One generator per world, keyed like the env's (seed, robot, replica), so a robot's
    # random episodes do not depend on which robots share the batch.
    rngs = [
        np.random.Generator(np.random.PCG64(np.random.SeedSequence(
            [int(seed), zlib.crc32(robot.name.encode()), k, RANDOM_POLICY_STREAM])))
        for robot, _ in targets
        for k in range(episodes)
    ]

    def act(obs):
        a = np.zeros(lo.shape)
        for w, g in enumerate(rngs):
            n = nu[w]
            a[w, :n] = lo[w, :n] + (hi[w, :n] - lo[w, :n]) * g.random(n)
        return torch.from_numpy(a).to(torch.float32)

    return act


def _zero_policy(env, targets, episodes: int, seed: int) -> Callable:
    width = env.max_actuators

    def act(obs):
        return torch.zeros(obs.batch_size, width)

    return act


def evaluate_random(
    config: TrainConfig | str | os.PathLike,
    robots: str | os.PathLike | Sequence = ("train", "test"),
    *,
    episodes: int = 10,
    seed: int = 12345,
    progress_fn: ProgressFn | None = None,
) -> EvalResults:
    """The random-policy baseline: actions uniform in each actuator's control range, on the
    same episodes (goals) as :func:`evaluate` with the same ``seed``.

    Args:
        config: a TrainConfig or a run directory (its family, backend, features, task and
            training robots, for labels and DOV distances).
    """
    return _evaluate_baseline("Random", _random_policy, config, robots, episodes, seed,
                              progress_fn)


def evaluate_zero(
    config: TrainConfig | str | os.PathLike,
    robots: str | os.PathLike | Sequence = ("train", "test"),
    *,
    episodes: int = 10,
    seed: int = 12345,
    progress_fn: ProgressFn | None = None,
) -> EvalResults:
    """The zero-action baseline ("stand still"): every control 0 (the middle of a symmetric
    ``ctrlrange``), on the same episodes (start states, goals) as :func:`evaluate` with the
    same ``seed``. A crawler earns its survival bonus without moving; an arm stays where it
    starts. Method name ``"Zero action"``. Arguments as :func:`evaluate_random`."""
    return _evaluate_baseline(ZERO_METHOD, _zero_policy, config, robots, episodes, seed,
                              progress_fn)


# ----------------------------------------------------------------------------------------------
# Writing results (the run-directory contract of casnet_warp.rundir)


def _as_result(r: RobotEval) -> RobotResult:
    """The eval.json entry of ``r``: its ``split`` is ``"train"`` or ``"test"`` (zero-shot
    within the paper's table); ``"ood"`` and ``"custom"`` robots carry none (the contract
    knows only those two)."""
    return RobotResult(
        r.robot, r.returns, r.successes, r.split if r.split in ("train", "test") else None,
        r.group, final_distances=r.final_distances, forward_distances=r.forward_distances,
        mean_speeds=r.mean_speeds, sim_errors=r.sim_errors, final_successes=r.final_successes,
    )


def write_eval(run_dir: str | os.PathLike, results: EvalResults, *, merge: bool = True) -> Path:
    """Write ``<run>/eval.json`` (atomically). With ``merge``, entries already there for other
    robots are kept and those for the same robots replaced."""
    dist = {r.robot: r.dov_distance for r in results.robots if r.dov_distance is not None}
    return write_eval_json(Path(run_dir) / EVAL, [_as_result(r) for r in results.robots],
                           method=results.method, dov_distance=dist, merge=merge)


def read_eval(run_dir: str | os.PathLike) -> EvalResults:
    """``<run>/eval.json`` back as EvalResults, with labels and DOV groups re-derived from the
    run's config (registered robots of its family; other names are ``"custom"``)."""
    run = Path(run_dir)
    cfg = load_run_config(run)
    path = run / EVAL
    if not os.path.lexists(path):
        raise FileNotFoundError(f"{run} has no eval.json: evaluate the run first")
    doc = read_eval_json(path)
    fam = registry.family(cfg.family)
    train = set(cfg.robots or ())
    out, episodes = [], 0
    for e in doc.results:
        name = e.robot
        if name in train:
            split = "train"
        elif name in fam:
            split = "ood" if fam.get(name).tags.get("ood") else "test"
        else:
            split = "custom"
        episodes = max(episodes, len(e.returns))
        out.append(
            RobotEval(
                robot=name,
                split=split,
                group=e.group,
                returns=e.returns,
                successes=e.successes,
                dov_distance=doc.dov_distance.get(name),
                dof=int(fam.get(name).dof) if name in fam else 0,
                final_distances=e.final_distances,
                sim_errors=e.sim_errors,
                forward_distances=e.forward_distances,
                mean_speeds=e.mean_speeds,
                final_successes=e.final_successes,
            )
        )
    return EvalResults(doc.method or cfg.method, out, episodes, cfg.eval_seed)


def _write_representations(run_dir: str | os.PathLike, results: EvalResults) -> Path:
    return write_representations(Path(run_dir) / REPRESENTATIONS, results.representations,
                                 results.rep_labels, results.rep_robots)


def write_baseline_run(
    out_dir: str | os.PathLike, results: EvalResults, config: TrainConfig
) -> Path:
    """A run directory holding only a baseline's evaluation (config.json + eval.json), so the
    report compares it like any other run (e.g. ``<run>/baselines/random``).

    The entries carry no ``dov_distance``: a policy that learned nothing does not transfer,
    so the report's transfer-vs-distance analysis (which would only show that robots with more
    links earn less) leaves it out."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = results.method.lower()
    doc = {
        "name": name,
        "method": results.method,
        "family": config.family,
        "policy": name,
        "train_robots": list(config.robots or ()),
        "eval_episodes": results.episodes,
        "eval_seed": results.seed,
    }
    write_config(out, doc)
    plain = [dataclasses.replace(r, dov_distance=None) for r in results.robots]
    write_eval(out, dataclasses.replace(results, robots=plain), merge=False)
    return out


# ----------------------------------------------------------------------------------------------
# Comparison with the random policy


def reward_upper_bound(config: TrainConfig) -> float | None:
    """The largest episode return the family's reward allows, if it has one: 0 for reachers
    (reward = -distance - control cost <= 0), ``max_steps`` for manipulators (+1 per step at
    most), None for crawlers (unbounded speed reward)."""
    if config.family == "reacher":
        return 0.0
    if config.family == "manipulator":
        return float(make_task("manipulator", **config.task).max_steps)
    return None


@dataclass(frozen=True)
class ComparisonRow:
    """One robot: the policy's return against the random policy's.

    ``score`` = 100 (R - R_random) / (R_best - R_random): 0 % is random actions, 100 % the
    reference ``R_best`` (by default the reward's upper bound, see
    :func:`reward_upper_bound`; the paper uses expert policies there). None without one."""

    robot: str
    split: str
    mean: float
    std: float
    random_mean: float
    random_std: float
    score: float | None
    dov_distance: float | None


def compare_with_random(
    results: EvalResults,
    random_results: EvalResults,
    best: float | dict[str, float] | None = None,
) -> list[ComparisonRow]:
    """Per-robot rows comparing ``results`` with ``random_results`` (same robots)."""
    rows = []
    for r in results.robots:
        rnd = random_results[r.robot]
        ref = best.get(r.robot) if isinstance(best, dict) else best
        score = None
        if ref is not None and ref != rnd.mean:
            score = 100.0 * (r.mean - rnd.mean) / (ref - rnd.mean)
        rows.append(ComparisonRow(r.robot, r.split, r.mean, r.std, rnd.mean, rnd.std, score,
                                  r.dov_distance))
    return rows
