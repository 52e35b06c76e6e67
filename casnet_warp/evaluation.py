"""Evaluating policies zero-shot: the robots to evaluate, the episode loop, the trained run's
policy and the random and zero-action baselines, each on the same episodes for the same seed.

Evaluation robots (``evaluate(run, robots)``): registered names, a split of the run's family
(``"train"``, ``"test"``, ``"ood"``), paths to a user's MJCF/URDF file, or :class:`Robot`
objects, mixed freely. Each robot runs ``episodes`` episodes (one world each, all robots in one
vector env, deterministic actions by default) from ``seed``: world ``k`` of a robot draws the
same goals for every policy evaluated with the same seed, so methods are compared on identical
episodes. Labels (``RobotResult.split``): ``"train"`` (a robot the run trained on),
``"test"`` (another robot of the family's paper table: zero-shot), ``"ood"`` (registered robots
outside the paper's DOV limits: the 6-DOF reachers), ``"custom"`` (read from a file).
``dov_distance`` is the DOV distance to the nearest training robot (``robots.dov.distance``;
for the default training split this is ``robots.registry.nearest_train_distance``), 0 for
training robots.

Baselines without a learned robot representation act on test robots as follows: Expert uses
the expert of the nearest training robot in DOV space, HCP-I the learned embedding of that
robot (the same as ``HcpImplicit.add_robots(like=nearest)``), HCP-E its explicit hardware
vector; Expert, HCP-E and HCP-I cannot act for more actuators than they were built for.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from casnet_warp.algos.utils import update_threads as torch_threads
from casnet_warp.config import (
    METHOD_NAMES,
    RANDOM_METHOD,
    SPLITS,
    ZERO_METHOD,
    TrainConfig,
)
from casnet_warp.envs.rollout import SuccessTracker
from casnet_warp.results import EvalResults, write_eval, write_eval_representations
from casnet_warp.rundir import RobotResult
from casnet_warp.runs import (
    Progress,
    ProgressFn,
    global_rng_preserved,
    load_algorithm,
    load_run_config,
    make_env,
)
from robots import registry
from robots.dov import distance, dov_vector
from robots.io import MJCF_SUFFIXES, URDF_SUFFIXES, load_robot
from robots.model import Robot

__all__ = [
    "REPRESENTATION_EVERY",
    "EpisodeStats",
    "run_episodes",
    "resolve_robots",
    "looks_like_path",
    "evaluate",
    "evaluate_random",
    "evaluate_zero",
]

#: Steps between representation samples of one evaluation episode (a 300-step reacher
#: episode gives 6 states per episode).
REPRESENTATION_EVERY = 50
#: Extra SeedSequence word that separates the random policy's stream from the env's goals.
RANDOM_POLICY_STREAM = 0x52414E44
#: At most this many representation rows are saved (t-SNE stays quick in the report).
MAX_REPRESENTATION_ROWS = 2000


# ----------------------------------------------------------------------------------------------
# Which robots


@dataclass(frozen=True)
class _Target:
    robot: Any  # robots.model.Robot
    split: str


def _dov_group(robot) -> str:
    g = robot.tags.get("dov_group") if isinstance(robot.tags, dict) else None
    return str(g) if g else f"{robot.dof}-DOF"


def looks_like_path(item: str) -> bool:
    """Whether an evaluation item names a robot file (an MJCF/URDF suffix or a folder in it)
    rather than a registered robot or a split."""
    return Path(item).suffix.lower() in MJCF_SUFFIXES + URDF_SUFFIXES or os.sep in item


def resolve_robots(
    robots: str | os.PathLike | Sequence, config: TrainConfig, *, ground: bool = False,
    heading: float = 0.0,
) -> list[tuple[Any, str]]:
    """(Robot, label) per evaluation robot (module docstring), duplicates removed.

    ``robots``: one item or a sequence of items, each a split name, a registered robot name,
    a path to an MJCF/URDF file or a Robot. ``heading`` (deg) turns every custom robot (one not
    of the run's family) about the torso's +z, ``ground`` puts it on a floor with its lowest
    point at z = 0 (:mod:`robots.placement`), each with a note on stderr; registered robots
    are never changed."""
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
        elif isinstance(item, os.PathLike) or (isinstance(item, str) and looks_like_path(item)):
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

    for k, t in enumerate(out):
        if t.split != "custom" or not (ground or heading % 360.0):
            continue
        from robots.placement import place_on_ground, turn_robot

        robot = t.robot
        if heading % 360.0:
            robot = turn_robot(robot, heading)
            print(f"note: robot {robot.name!r}: turned {heading:g} deg about the torso's +z "
                  "(limbs' attachments, torso inertia and box)", file=sys.stderr)
        if ground:
            robot, note = place_on_ground(robot)
            print(f"note: robot {robot.name!r}: {note}", file=sys.stderr)
        out[k] = _Target(robot, t.split)
    for k, t in enumerate(out):
        if t.split == "custom" and len(t.robot.limbs) > 1:
            # Vendors' leg order (FL, FR, RL, RR) -> the domain's (clockwise from the front
            # right), by the hips' azimuths about the torso; the note says the mapping.
            from kinematics.features import order_limbs_clockwise

            robot, note = order_limbs_clockwise(t.robot)
            if note is not None:
                print(f"note: robot {robot.name!r}: {note}", file=sys.stderr)
                out[k] = _Target(robot, t.split)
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



# ----------------------------------------------------------------------------------------------
# The episode loop


@dataclass(frozen=True)
class EpisodeStats:
    """What :func:`run_episodes` measured: one episode per world of the env, in world order.

    Attributes:
        returns: (B,) undiscounted episode returns.
        successes: (B,) goal tasks (``info["is_success"]``): success at any step of the
            episode (the goal reached after at least one step: the authors' rule, the paper's
            success ratios; ``casnet_warp.envs.rollout``), else None.
        final_distances: (B,) goal tasks with ``info["distance"]``: distance to the goal at the
            step that ended the episode (m), else None.
        final_successes: (B,) goal tasks: success at the step that ended the episode, else
            None.
        blown: (B,) bool: episodes whose simulation blew up.
        forward_distances: (B,) crawlers (rewards with a ``forward_speed`` term): the torso's
            travel along +y (m), else None.
        mean_speeds: (B,) crawlers: forward distance over the episode's duration (m/s), else
            None.
        representations: samples every ``REPRESENTATION_EVERY`` steps, ``[(world ids (n,),
            rows (n, D))]`` of the worlds still running; [] without a ``represent`` function.
    """

    returns: np.ndarray
    successes: np.ndarray | None
    final_distances: np.ndarray | None
    blown: np.ndarray
    forward_distances: np.ndarray | None = None
    mean_speeds: np.ndarray | None = None
    final_successes: np.ndarray | None = None
    representations: list[tuple[np.ndarray, np.ndarray]] = dataclasses.field(
        default_factory=list)


def run_episodes(
    env,
    act: Callable,
    seed: int,
    phase: str,
    progress_fn: ProgressFn | None,
    represent: Callable | None = None,
) -> EpisodeStats:
    """One episode per world of ``env`` (reset with ``seed``) under ``act(obs) -> (B,
    max_actuators)``; ``represent(obs) -> (B, D)`` sampled every ``REPRESENTATION_EVERY``
    steps if given. Reports ``Progress(phase, step, max_steps)`` after every step."""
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
    forward_distances = mean_speeds = None
    if has_forward:
        forward_distances = forward.numpy()
        mean_speeds = (forward / duration.clamp_min(1e-12)).numpy()
    return EpisodeStats(
        returns=ret.numpy(),
        successes=success.any_step.numpy() if success.seen else None,
        final_distances=success.final_distance.numpy() if success.seen else None,
        final_successes=success.last_step.numpy() if success.seen else None,
        blown=blown.numpy(),
        forward_distances=forward_distances,
        mean_speeds=mean_speeds,
        representations=reps,
    )


def _robot_results(
    stats: EpisodeStats,
    *,
    method: str,
    targets: Sequence[tuple[Any, str]],
    config: TrainConfig,
    episodes: int,
    seed: int,
) -> EvalResults:
    """EvalResults of ``stats`` from an env of ``episodes`` worlds per target, in order."""
    fam = registry.family(config.family)
    train = [fam.get(n) if n in fam else None for n in (config.robots or ())]
    train = [r for r in train if r is not None]

    def part(v: np.ndarray | None, sl: slice) -> np.ndarray | None:
        return None if v is None else v[sl].copy()

    out = []
    for i, (robot, split) in enumerate(targets):
        sl = slice(i * episodes, (i + 1) * episodes)
        d, near = _nearest_training(robot, train, config.family)
        out.append(
            RobotResult(
                robot=robot.name,
                returns=stats.returns[sl].copy(),
                successes=part(stats.successes, sl),
                split=split,
                group=_dov_group(robot),
                final_distances=part(stats.final_distances, sl),
                forward_distances=part(stats.forward_distances, sl),
                mean_speeds=part(stats.mean_speeds, sl),
                final_successes=part(stats.final_successes, sl),
                sim_errors=int(stats.blown[sl].sum()),
                dov_distance=d,
                nearest_train=near,
                dof=int(robot.dof),
            )
        )
    return EvalResults(method, out, episodes, seed)


# ----------------------------------------------------------------------------------------------
# Policies: a trained run's, random, zero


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
    ground: bool = False,
    heading: float = 0.0,
) -> EvalResults:
    """Evaluate a trained run on ``robots`` (module docstring), zero-shot.

    Args:
        run_dir: a run directory written by :func:`casnet_warp.training.train`.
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
        ground: put every custom robot (a file's, not of the run's family) on a floor, its
            lowest point at the start on z = 0 (:func:`robots.placement.place_on_ground`);
            default: as the file is (a vendor's robot alone has no floor: a free fall).
        heading: turn every custom robot by this many degrees about the torso's +z first
            (:func:`robots.placement.turn_robot`; 90 turns a file's +x forward into the
            crawler task's +y).

    Returns:
        EvalResults with one RobotResult per robot.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    run = Path(run_dir)
    cfg = load_run_config(run)
    algo = load_algorithm(run, device=device)
    targets = resolve_robots(robots, cfg, ground=ground, heading=heading)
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

            with global_rng_preserved():
                stats = run_episodes(env, act, seed, "eval", progress_fn, represent)
        finally:
            env.close()
    res = _robot_results(stats, method=cfg.method, targets=targets, config=cfg,
                         episodes=episodes, seed=seed)
    reps = stats.representations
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
            write_eval_representations(run, res)
    return res


def _evaluate_baseline(
    method: str,
    policy: Callable[[Any, list[tuple[Any, str]], int, int], Callable],
    config: TrainConfig | str | os.PathLike,
    robots: str | os.PathLike | Sequence,
    episodes: int,
    seed: int,
    progress_fn: ProgressFn | None,
    ground: bool = False,
    heading: float = 0.0,
) -> EvalResults:
    """Episodes of a policy without a run: ``policy(env, targets, episodes, seed)`` gives the
    ``act(obs) -> (B, max_actuators)`` function."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    cfg = config.resolved() if isinstance(config, TrainConfig) else load_run_config(config)
    targets = resolve_robots(robots, cfg, ground=ground, heading=heading)
    with torch_threads(1):  # evaluation: small batches beside the physics
        env = make_env(cfg, [r for r, _ in targets], episodes, device="cpu")
        try:
            act = policy(env, targets, episodes, seed)
            stats = run_episodes(env, act, seed, "baseline", progress_fn)
        finally:
            env.close()
    return _robot_results(stats, method=method, targets=targets, config=cfg,
                          episodes=episodes, seed=seed)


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
    ground: bool = False,
    heading: float = 0.0,
) -> EvalResults:
    """The random-policy baseline: actions uniform in each actuator's control range, on the
    same episodes (goals) as :func:`evaluate` with the same ``seed``.

    Args:
        config: a TrainConfig or a run directory (its family, backend, features, task and
            training robots, for labels and DOV distances).
        ground, heading: as for :func:`evaluate` (the same robots, placed the same way).
    """
    return _evaluate_baseline(RANDOM_METHOD, _random_policy, config, robots, episodes, seed,
                              progress_fn, ground, heading)


def evaluate_zero(
    config: TrainConfig | str | os.PathLike,
    robots: str | os.PathLike | Sequence = ("train", "test"),
    *,
    episodes: int = 10,
    seed: int = 12345,
    progress_fn: ProgressFn | None = None,
    ground: bool = False,
    heading: float = 0.0,
) -> EvalResults:
    """The zero-action baseline ("stand still"): every control 0 (the middle of a symmetric
    ``ctrlrange``), on the same episodes (start states, goals) as :func:`evaluate` with the
    same ``seed``. A crawler earns its survival bonus without moving; an arm stays where it
    starts. Method name ``config.ZERO_METHOD``. Arguments as :func:`evaluate_random`."""
    return _evaluate_baseline(ZERO_METHOD, _zero_policy, config, robots, episodes, seed,
                              progress_fn, ground, heading)

