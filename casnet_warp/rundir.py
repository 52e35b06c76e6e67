"""Run directories: the on-disk contract between training, evaluation and analysis.

A run directory holds one trained policy (one method, one seed) and what the report needs to
describe it. :func:`casnet_warp.train` and :func:`casnet_warp.evaluate` write it through this
module; :func:`load_run` reads it; nothing else is assumed. Only JSON, CSV and safetensors (no
pickle), so a run can be shared safely; every file is written atomically
(:func:`casnet_warp.safeio.atomic_write`) and read only as a regular file
(:func:`casnet_warp.safeio.read_regular`).

::

    <run>/
      config.json                  required
      progress.csv                 optional, training log
      events.out.tfevents.*        optional, the same scalars for TensorBoard
      checkpoint/                  optional, latest checkpoint (safetensors + checkpoint.json)
      eval.json                    optional, per-robot evaluation episodes
      representations.safetensors  optional, robot-level representations for t-SNE/PCA
      baselines/<name>/            optional, run directories of baselines (config + eval only)
      .lock                        the pid of the process writing the run (while it runs)

config.json
    A JSON object: the resolved configuration of the run. Any keys; the report shows them (nested
    objects flattened to dotted keys). Keys with a meaning here, all optional:

    - ``"name"`` (str): run name; default: the directory name.
    - ``"method"`` (str): the column name in comparison tables, e.g. "CASNET", "HCP-I",
      "Expert"; default: ``"name"``.
    - ``"algo"`` (str, e.g. "ppo"), ``"family"`` (str, e.g. "reacher"), ``"seed"`` (int),
      ``"train_robots"`` / ``"test_robots"`` (lists of robot names).

progress.csv
    Comma-separated, first row = column names, namespaced as ``"<group>/<key>"``
    (``"time/steps"``, ``"rollout/ep_return_mean"``, ``"train/policy_loss"``, ...), one row per
    logging event, numbers only. An empty cell means "not logged at this event" and reads as NaN
    (a logger that adds keys later may leave earlier rows short). ``"time/steps"`` (environment
    steps so far, summed over all worlds) is the x axis of training curves; without it the row
    index is used. Columns with text in them are not numeric series and are left out.

eval.json
    ::

        {
          "format": "casnet-warp-eval", "version": 1,
          "method": "CASNET",                       # optional; default: config's method
          "robots": [
            {"robot": "Reacher-v12",                # required, unique
             "returns": [-33.1, -35.0, ...],        # required: undiscounted episode returns
             "successes": [1, 0, 1, ...],           # optional: per-episode success in [0, 1]
                                                    #   (goal tasks: at any step, the
                                                    #   authors' rule)
             "final_successes": [0, 0, 1, ...],     # optional: goal tasks, success at the
                                                    #   episode's last step
             "final_distances": [0.01, ...],        # optional: goal tasks, distance to the
                                                    #   goal at the episode's end (m)
             "forward_distances": [1.2, ...],       # optional: crawlers, travel along +y (m)
             "mean_speeds": [0.4, ...],             # optional: crawlers, forward distance
                                                    #   over the episode's duration (m/s)
             "split": "test",                       # optional: "train" | "test" | "ood"
                                                    #   | "custom" (ROBOT_SPLITS)
             "group": "v1x",                        # optional: DOV group label
             "dov_distance": 0.42,                  # optional: DOV distance to nearest
                                                    #   training robot
             "nearest_train": "Reacher-v11",        # optional: that training robot
             "dof": 2,                              # optional: actuated joints
             "sim_errors": 0}                       # optional: episodes whose simulation
          ]                                         #   blew up (kept in "returns")
        }

    ``dov_distance`` is the distance from ``robots.registry.nearest_train_distance(robot)`` (the
    first element of the (distance, name) pair it returns), 0 for training robots.

    Every per-episode list has as many entries as ``returns``. Values must be finite.
    Goal-task files written before ``final_successes`` existed have none, and their
    ``successes`` are at the last step (``casnet_warp.envs.rollout``: the two rules).

.lock
    One writer per run directory: ``train`` (the command and the library's training logger)
    and ``experiment`` hold an exclusive ``flock`` on this file while they write, with their
    pid in it; a second writer is refused with the holder's pid (:func:`lock_run_dir`). The
    lock goes with the process (a killed run leaves a file no one holds: the next writer takes
    it); the file stays.

representations.safetensors
    Tensor ``"representations"``: float (N, D), one robot-level CASNET representation per row
    (several rows per robot are fine, e.g. one per evaluation state). Metadata (string -> string,
    as safetensors stores it): ``"labels"``: JSON list of N DOV group labels; optional
    ``"robots"``: JSON list of N robot names.

:func:`write_eval_json`, :func:`write_representations` and :func:`write_config` produce these
files, so training code does not need to know the layout.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import stat
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from safetensors import safe_open
from safetensors.numpy import save as _safetensors_bytes

from casnet_warp.safeio import MAX_JSON_BYTES, atomic_write, read_regular

__all__ = [
    "BASELINE_DIR",
    "CHECKPOINT_DIR",
    "CONFIG",
    "EVAL",
    "EVAL_FORMAT",
    "EVAL_VERSION",
    "PROGRESS",
    "REPRESENTATIONS",
    "EPISODE_FIELDS",
    "LOCK",
    "RunDirLocked",
    "EvalData",
    "RepresentationData",
    "ROBOT_SPLITS",
    "RobotResult",
    "RunData",
    "RunDirError",
    "check_config_family",
    "load_run",
    "lock_run_dir",
    "read_config",
    "read_eval_json",
    "read_progress_csv",
    "read_representations",
    "write_config",
    "write_eval_json",
    "write_representations",
]

CONFIG = "config.json"
PROGRESS = "progress.csv"
EVAL = "eval.json"
REPRESENTATIONS = "representations.safetensors"
CHECKPOINT_DIR = "checkpoint"
LOCK = ".lock"
#: Where the quickstart puts its random-policy baseline run inside a run directory.
BASELINE_DIR = "baselines"
EVAL_FORMAT = "casnet-warp-eval"
EVAL_VERSION = 1
#: Optional per-episode lists of an eval.json entry besides ``returns`` and ``successes``.
EPISODE_FIELDS = ("final_distances", "forward_distances", "mean_speeds", "final_successes")
#: Of those, the fields whose values are shares in [0, 1].
_UNIT_FIELDS = ("final_successes",)


class RunDirError(ValueError):
    """A run directory or one of its files does not follow the contract."""


class RunDirLocked(RunDirError):
    """Another process is writing the run directory (``pid``: its process id, or None)."""

    def __init__(self, message: str, pid: int | None):
        super().__init__(message)
        self.pid = pid


# Locks this process holds: real path of the lock file -> [fd, depth]. flock conflicts between
# two descriptors of one process too, so a nested taker (the train command, then the training
# logger inside it) shares the first one's lock.
_HELD: dict[str, list[int]] = {}


def _lock_holder(fd: int) -> int | None:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, 64).decode("ascii", "replace").strip()
        return int(text) if text.isdigit() else None
    except OSError:
        return None


@contextlib.contextmanager
def lock_run_dir(run_dir: str | os.PathLike, what: str = "run directory") -> Iterator[Path]:
    """Hold the run directory's writer lock (``<run_dir>/.lock``, created with the directory)
    for the block; a block of this process inside another shares its lock.

    Raises:
        RunDirLocked: another process holds it; the message names its pid.
        RunDirError: ``.lock`` is a symbolic link, FIFO, device or directory.
    """
    import fcntl

    root = Path(run_dir)
    root.mkdir(parents=True, exist_ok=True)
    path = root / LOCK
    flags = (os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
             | getattr(os, "O_CLOEXEC", 0))
    try:
        fd = os.open(path, flags, 0o644)
    except OSError as exc:
        raise RunDirError(f"cannot take the writer lock {path}: "
                          f"{'it is a symbolic link' if os.path.islink(path) else exc.strerror}"
                          ) from None
    key = os.path.realpath(path)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise RunDirError(f"writer lock {path} is not a regular file: refused")
        held = _HELD.get(key)
        if held is not None:
            os.close(fd)
            fd = -1
            held[1] += 1
        else:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                pid = _lock_holder(fd)
                raise RunDirLocked(
                    f"{what} {root} is being written by another process (pid "
                    f"{pid if pid is not None else 'unknown'}, holding {path}); wait for it to "
                    "finish or stop it, or choose another directory", pid) from None
            os.ftruncate(fd, 0)
            os.lseek(fd, 0, os.SEEK_SET)
            os.write(fd, f"{os.getpid()}\n".encode())
            _HELD[key] = [fd, 1]
    except BaseException:
        if fd >= 0 and key not in _HELD:
            os.close(fd)
        raise
    try:
        yield path
    finally:
        held = _HELD[key]
        held[1] -= 1
        if held[1] == 0:
            del _HELD[key]
            os.close(held[0])  # releases the flock; the file stays (see the module docstring)


def _episode_array(robot: str, key: str, v, n: int | None) -> np.ndarray:
    arr = np.asarray(v, dtype=np.float64)
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{robot}: {key} must be a non-empty 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{robot}: {key} contain NaN or inf")
    if n is not None and arr.size != n:
        raise ValueError(f"{robot}: {arr.size} {key} for {n} returns")
    return arr


#: Labels of an evaluated robot (``RobotResult.split``): a robot the run trained on, another
#: robot of the family's paper table (zero-shot), a registered robot outside the paper's DOV
#: limits (the 6-DOF reachers), a robot read from a user's file.
ROBOT_SPLITS = ("train", "test", "ood", "custom")


@dataclass(frozen=True)
class RobotResult:
    """Evaluation episodes of one method on one robot: one entry of eval.json, and what
    :func:`casnet_warp.evaluate` returns per robot.

    Attributes:
        robot: robot name, e.g. "Reacher-v11".
        returns: (n_episodes,) undiscounted episode returns.
        successes: (n_episodes,) per-episode success in [0, 1] (bool or fraction) for tasks with
            a success criterion (manipulators reaching a goal), else None.
        split: one of ``ROBOT_SPLITS`` (``"train"``, ``"test"``, ``"ood"``, ``"custom"``), or
            None where unknown (a file written by other code).
        group: DOV group label (e.g. ``"Reacher-v2x"``: the 2-DOF reachers), or None.
        final_distances: (n_episodes,) goal tasks: distance of the fingertip to the goal at the
            episode's end (m), else None: how close a policy came when it failed.
        final_successes: (n_episodes,) goal tasks: success at the episode's last step in
            [0, 1] (``successes`` is at any step), else None.
        forward_distances: (n_episodes,) crawlers: the torso's travel along +y over the episode
            (m; the sum of the reward's forward speed times the step's duration, up to the step
            that ended it), else None.
        mean_speeds: (n_episodes,) crawlers: forward distance over the episode's duration (m/s;
            a fall ends the episode early, so a short episode's speed is over its own length),
            else None.
        sim_errors: episodes whose simulation blew up; they are kept in ``returns``, scored with
            the task's failure value (``FamilyVecEnv.failure_reward`` for every step left).
        dov_distance: DOV distance to the nearest training robot (0 for training robots), or
            None where undefined or not recorded.
        nearest_train: that training robot's name, or None.
        dof: the robot's number of actuated joints (0: not recorded).
    """

    robot: str
    returns: np.ndarray
    successes: np.ndarray | None = None
    split: str | None = None
    group: str | None = None
    final_distances: np.ndarray | None = None
    forward_distances: np.ndarray | None = None
    mean_speeds: np.ndarray | None = None
    sim_errors: int = 0
    final_successes: np.ndarray | None = None
    dov_distance: float | None = None
    nearest_train: str | None = None
    dof: int = 0

    def __post_init__(self) -> None:
        ret = _episode_array(self.robot, "returns", self.returns, None)
        object.__setattr__(self, "returns", ret)
        if self.successes is not None:
            suc = _episode_array(self.robot, "successes", self.successes, None)
            if np.any((suc < 0) | (suc > 1)):
                raise ValueError(f"{self.robot}: successes must lie in [0, 1]")
            object.__setattr__(self, "successes", suc)
        for key in EPISODE_FIELDS:
            v = getattr(self, key)
            if v is not None:
                arr = _episode_array(self.robot, key, v, ret.size)
                if key in _UNIT_FIELDS and np.any((arr < 0) | (arr > 1)):
                    raise ValueError(f"{self.robot}: {key} must lie in [0, 1]")
                object.__setattr__(self, key, arr)
        if self.split is not None and self.split not in ROBOT_SPLITS:
            raise ValueError(
                f"{self.robot}: split must be one of {', '.join(ROBOT_SPLITS)} or None, got "
                f"{self.split!r}"
            )
        n = self.sim_errors
        if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 0:
            raise ValueError(f"{self.robot}: sim_errors must be a non-negative integer, got {n!r}")
        object.__setattr__(self, "sim_errors", int(n))
        d = self.dov_distance
        if d is not None:
            if isinstance(d, bool) or not math.isfinite(float(d)) or float(d) < 0:
                raise ValueError(f"{self.robot}: dov_distance must be a finite number >= 0, "
                                 f"got {d!r}")
            object.__setattr__(self, "dov_distance", float(d))
        object.__setattr__(self, "dof", int(self.dof))

    @property
    def mean(self) -> float:
        """Mean episode return."""
        return float(np.mean(self.returns))

    @property
    def std(self) -> float:
        """Standard deviation of the episode returns (population, ddof 0)."""
        return float(np.std(self.returns))

    def to_dict(self) -> dict:
        """Every field as JSON-ready values (lists of floats for the per-episode arrays); the
        form the study job records (``jobs/*.json``) store."""

        def floats(v: np.ndarray | None) -> list[float] | None:
            return None if v is None else [float(x) for x in v]

        return {
            "robot": self.robot, "split": self.split, "group": self.group,
            "returns": floats(self.returns), "successes": floats(self.successes),
            "dov_distance": self.dov_distance, "nearest_train": self.nearest_train,
            "dof": self.dof, "final_distances": floats(self.final_distances),
            "sim_errors": self.sim_errors, "forward_distances": floats(self.forward_distances),
            "mean_speeds": floats(self.mean_speeds),
            "final_successes": floats(self.final_successes),
        }


@dataclass(frozen=True)
class EvalData:
    """Contents of eval.json.

    Attributes:
        method: method name (column in tables), or None if the file does not say.
        results: one RobotResult per robot, in file order.
    """

    method: str | None
    results: tuple[RobotResult, ...]

    @property
    def dov_distance(self) -> dict[str, float]:
        """Robot -> DOV distance to the nearest training robot, where given."""
        return {r.robot: r.dov_distance for r in self.results if r.dov_distance is not None}


@dataclass(frozen=True)
class RepresentationData:
    """Contents of representations.safetensors.

    Attributes:
        representations: (N, D) float64.
        labels: (N,) DOV group labels.
        robots: (N,) robot names, or None.
    """

    representations: np.ndarray
    labels: tuple[str, ...]
    robots: tuple[str, ...] | None


@dataclass(frozen=True)
class RunData:
    """Everything a run directory holds, parsed.

    Attributes:
        path: the directory.
        config: config.json as a dict.
        name: config "name" or the directory name.
        method: eval.json "method", else config "method", else ``name``.
        progress: column -> (n_rows,) float64 (NaN where not logged), or None without the file.
        eval: parsed eval.json, or None.
        representations: parsed representations file, or None.
    """

    path: Path
    config: dict
    name: str
    method: str
    progress: dict[str, np.ndarray] | None
    eval: EvalData | None
    representations: RepresentationData | None


def _json_bytes(doc: Any) -> bytes:
    return (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode()


def _read_json(p: Path, what: str) -> Any:
    """A run directory's JSON file, read only if it is a regular file (no symlink, device or
    FIFO) of at most MAX_JSON_BYTES."""
    raw = read_regular(p, what, error=RunDirError, max_bytes=MAX_JSON_BYTES)
    try:
        return json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise RunDirError(f"{p} is not UTF-8 text: {exc}") from None
    except json.JSONDecodeError as exc:
        raise RunDirError(f"{p} is not valid JSON: {exc}") from None
    except RecursionError:
        raise RunDirError(f"{p} is not valid JSON: nested too deeply") from None


# ----------------------------------------------------------------------------------------------
# config.json


def read_config(run_dir: str | os.PathLike) -> dict:
    """``<run>/config.json`` as a dict (any keys; see the module docstring)."""
    root = Path(run_dir)
    cfg_path = root / CONFIG
    if not os.path.lexists(cfg_path):
        raise RunDirError(f"{root} is not a run directory: {CONFIG} is missing")
    config = _read_json(cfg_path, "run config")
    if not isinstance(config, dict):
        raise RunDirError(f"{cfg_path}: top level must be a JSON object")
    for key in ("name", "method", "algo", "family"):
        if key in config and not isinstance(config[key], str):
            raise RunDirError(f"{cfg_path}: {key!r} must be a string")
    return config


def check_config_family(family: str, robots: Sequence[str] | None,
                        run_dir: str | os.PathLike) -> None:
    """Refuse a run whose config.json names another family than its registered training
    robots' (an edited or damaged file: the network's input sizes are the training family's,
    so acting would fail deep inside torch)."""
    from robots import registry

    for name in robots or ():
        try:
            fam = registry.get(name).family
        except (KeyError, ValueError):
            continue
        if fam != family:
            raise RunDirError(f"{Path(run_dir) / CONFIG}: family {family!r} does not match its "
                              f"training robot {name!r}, a {fam}; the file was edited or is "
                              "damaged")


def write_config(run_dir: str | os.PathLike, doc: Mapping[str, Any]) -> Path:
    """Write ``<run>/config.json`` atomically."""
    return atomic_write(Path(run_dir) / CONFIG, _json_bytes(dict(doc)), "run config")


# ----------------------------------------------------------------------------------------------
# progress.csv


def read_progress_csv(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a training log into numeric columns.

    Returns:
        column name -> (n_rows,) float64, NaN for empty cells, in header order. Columns holding
        any non-numeric text are left out.
    """
    p = Path(path)
    raw = read_regular(p, "training log", error=RunDirError)
    try:
        rows = list(csv.reader(io.StringIO(raw.decode("utf-8"), newline="")))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise RunDirError(f"cannot read training log {p}: {exc}") from None
    if not rows or not any(h.strip() for h in rows[0]):
        raise RunDirError(f"{p}: empty file or no header row")
    header = [h.strip() for h in rows[0]]
    dupes = sorted({h for h in header if header.count(h) > 1})
    if dupes:
        raise RunDirError(f"{p}: duplicate column names {dupes}")
    body = [r for r in rows[1:] if any(c.strip() for c in r)]
    out: dict[str, np.ndarray] = {}
    for j, name in enumerate(header):
        if not name:
            continue
        col = np.full(len(body), np.nan)
        numeric = True
        for i, r in enumerate(body):
            cell = r[j].strip() if j < len(r) else ""
            if cell == "":
                continue
            try:
                col[i] = float(cell)
            except ValueError:
                numeric = False
                break
        if numeric:
            out[name] = col
    return out


# ----------------------------------------------------------------------------------------------
# eval.json


def _finite_list(v, where: str) -> np.ndarray:
    if not isinstance(v, list) or not v:
        raise RunDirError(f"{where} must be a non-empty list of numbers")
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        # Booleans are accepted only for successes, by the caller converting first.
        raise RunDirError(f"{where} must contain numbers only")
    arr = np.asarray(v, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise RunDirError(f"{where} contains NaN or inf")
    return arr


def _entry(entry: Any, i: int, p: Path, seen: set[str]) -> RobotResult:
    where = f"{p}: robots[{i}]"
    if not isinstance(entry, dict):
        raise RunDirError(f"{where} must be an object")
    name = entry.get("robot")
    if not isinstance(name, str) or not name:
        raise RunDirError(f"{where}.robot must be a non-empty string")
    if name in seen:
        raise RunDirError(f"{where}: robot {name!r} appears twice")
    seen.add(name)
    where = f"{p}: robots[{i}] ({name})"
    returns = _finite_list(entry.get("returns"), f"{where}.returns")
    successes = None
    if entry.get("successes") is not None:
        raw = entry["successes"]
        if isinstance(raw, list):
            raw = [float(x) if isinstance(x, bool) else x for x in raw]
        successes = _finite_list(raw, f"{where}.successes")
        if successes.shape != returns.shape:
            raise RunDirError(f"{where}: {successes.size} successes for {returns.size} returns")
        if np.any((successes < 0) | (successes > 1)):
            raise RunDirError(f"{where}.successes must lie in [0, 1]")
    per_episode = {}
    for key in EPISODE_FIELDS:
        if entry.get(key) is not None:
            raw = entry[key]
            if key in _UNIT_FIELDS and isinstance(raw, list):
                raw = [float(x) if isinstance(x, bool) else x for x in raw]
            arr = _finite_list(raw, f"{where}.{key}")
            if arr.shape != returns.shape:
                raise RunDirError(f"{where}: {arr.size} {key} for {returns.size} returns")
            if key in _UNIT_FIELDS and np.any((arr < 0) | (arr > 1)):
                raise RunDirError(f"{where}.{key} must lie in [0, 1]")
            per_episode[key] = arr
    split = entry.get("split")
    if split is not None and split not in ROBOT_SPLITS:
        raise RunDirError(f"{where}.split must be one of {', '.join(ROBOT_SPLITS)}, got "
                          f"{split!r}")
    group = entry.get("group")
    if group is not None and not isinstance(group, str):
        raise RunDirError(f"{where}.group must be a string")
    sim_errors = entry.get("sim_errors", 0)
    if not isinstance(sim_errors, int) or isinstance(sim_errors, bool) or sim_errors < 0:
        raise RunDirError(f"{where}.sim_errors must be a non-negative integer, got "
                          f"{sim_errors!r}")
    dist = None
    if entry.get("dov_distance") is not None:
        d = entry["dov_distance"]
        if not isinstance(d, (int, float)) or isinstance(d, bool) or not math.isfinite(d):
            raise RunDirError(f"{where}.dov_distance must be a finite number")
        if d < 0:
            raise RunDirError(f"{where}.dov_distance must be >= 0, got {d}")
        dist = float(d)
    nearest = entry.get("nearest_train")
    if nearest is not None and not isinstance(nearest, str):
        raise RunDirError(f"{where}.nearest_train must be a string")
    dof = entry.get("dof", 0)
    if not isinstance(dof, int) or isinstance(dof, bool) or dof < 0:
        raise RunDirError(f"{where}.dof must be a non-negative integer, got {dof!r}")
    return RobotResult(name, returns, successes, split, group, sim_errors=sim_errors,
                       dov_distance=dist, nearest_train=nearest, dof=dof, **per_episode)


def read_eval_json(path: str | os.PathLike) -> EvalData:
    """Parse and validate eval.json (see the module docstring for the format)."""
    p = Path(path)
    doc = _read_json(p, "evaluation results")
    if not isinstance(doc, dict):
        raise RunDirError(f"{p}: top level must be a JSON object")
    fmt = doc.get("format", EVAL_FORMAT)
    if fmt != EVAL_FORMAT:
        raise RunDirError(f"{p}: format is {fmt!r}, expected {EVAL_FORMAT!r}")
    version = doc.get("version", EVAL_VERSION)
    if version != EVAL_VERSION:
        raise RunDirError(f"{p}: version {version!r} is not supported (expected {EVAL_VERSION})")
    method = doc.get("method")
    if method is not None and not isinstance(method, str):
        raise RunDirError(f"{p}: 'method' must be a string")
    robots = doc.get("robots")
    if not isinstance(robots, list) or not robots:
        raise RunDirError(f"{p}: 'robots' must be a non-empty list")
    seen: set[str] = set()
    results = tuple(_entry(raw, i, p, seen) for i, raw in enumerate(robots))
    return EvalData(method=method, results=results)


def _to_json_entry(r: RobotResult) -> dict:
    e: dict = {"robot": r.robot, "returns": [float(x) for x in r.returns]}
    if r.successes is not None:
        e["successes"] = [float(x) for x in r.successes]
    for key in EPISODE_FIELDS:
        v = getattr(r, key)
        if v is not None:
            e[key] = [float(x) for x in v]
    if r.split is not None:
        e["split"] = r.split
    if r.group is not None:
        e["group"] = r.group
    if r.dov_distance is not None:
        e["dov_distance"] = float(r.dov_distance)
    if r.nearest_train is not None:
        e["nearest_train"] = r.nearest_train
    if r.dof:
        e["dof"] = int(r.dof)
    e["sim_errors"] = int(r.sim_errors)
    return e


def write_eval_json(
    path: str | os.PathLike,
    results: Sequence[RobotResult],
    *,
    method: str | None = None,
    merge: bool = False,
) -> Path:
    """Write eval.json atomically; the inverse of :func:`read_eval_json`.

    Args:
        path: file path (usually ``<run>/eval.json``).
        results: one RobotResult per robot.
        method: method name for comparison tables.
        merge: keep the entries of other robots already in the file (those of the same robots
            are replaced, in place); a file there that does not follow the contract is
            replaced whole.
    """
    p = Path(path)
    new = {r.robot: _to_json_entry(r) for r in results}
    entries: list[dict] = []
    if merge and os.path.lexists(p):
        try:
            old = read_eval_json(p)
        except RunDirError:
            old = None
        if old is not None:
            entries = [_to_json_entry(r) for r in old.results]
    merged = [new.pop(e["robot"]) if e["robot"] in new else e for e in entries]
    merged += list(new.values())
    doc: dict = {"format": EVAL_FORMAT, "version": EVAL_VERSION}
    if method is not None:
        doc["method"] = method
    doc["robots"] = merged
    atomic_write(p, _json_bytes(doc), "evaluation results")
    # Validate what was written: the reader is the contract.
    read_eval_json(p)
    return p


# ----------------------------------------------------------------------------------------------
# representations.safetensors


def read_representations(path: str | os.PathLike) -> RepresentationData:
    """Parse representations.safetensors (see the module docstring)."""
    p = Path(path)
    if os.path.islink(p) or not os.path.isfile(p):
        read_regular(p, "representations", error=RunDirError)  # raises, saying why
    try:
        with safe_open(str(p), framework="numpy") as f:
            keys = list(f.keys())
            if "representations" not in keys:
                raise RunDirError(f"{p}: no tensor 'representations' (found {keys})")
            x = np.asarray(f.get_tensor("representations"), dtype=np.float64)
            meta = f.metadata() or {}
    except RunDirError:
        raise
    except Exception as exc:  # safetensors raises its own error types for corrupt files
        raise RunDirError(f"cannot read {p}: {exc}") from exc
    if x.ndim != 2:
        raise RunDirError(f"{p}: 'representations' must be (N, D), got shape {x.shape}")

    def names(key: str, required: bool) -> tuple[str, ...] | None:
        if key not in meta:
            if required:
                raise RunDirError(f"{p}: metadata has no {key!r} (JSON list of N strings)")
            return None
        try:
            v = json.loads(meta[key])
        except json.JSONDecodeError as exc:
            raise RunDirError(f"{p}: metadata {key!r} is not JSON: {exc}") from exc
        if not isinstance(v, list) or len(v) != x.shape[0]:
            raise RunDirError(f"{p}: metadata {key!r} must list {x.shape[0]} entries")
        return tuple(str(s) for s in v)

    return RepresentationData(x, names("labels", True), names("robots", False))


def write_representations(
    path: str | os.PathLike,
    representations: np.ndarray,
    labels: Sequence[str],
    robots: Sequence[str] | None = None,
) -> Path:
    """Write representations.safetensors atomically.

    Args:
        representations: (N, D), stored as float32.
        labels: (N,) DOV group labels.
        robots: (N,) robot names, optional.
    """
    x = np.asarray(representations, dtype=np.float32)
    if x.ndim != 2:
        raise RunDirError(f"representations must be (N, D), got shape {x.shape}")
    if len(labels) != x.shape[0] or (robots is not None and len(robots) != x.shape[0]):
        raise RunDirError(f"labels/robots must have {x.shape[0]} entries (one per row)")
    meta = {"labels": json.dumps([str(s) for s in labels])}
    if robots is not None:
        meta["robots"] = json.dumps([str(s) for s in robots])
    data = _safetensors_bytes({"representations": np.ascontiguousarray(x)}, metadata=meta)
    return atomic_write(path, data, "representations")


# ----------------------------------------------------------------------------------------------
# The whole directory


def load_run(path: str | os.PathLike) -> RunData:
    """Read a run directory (config.json required; the other files if present)."""
    root = Path(path)
    if not root.is_dir():
        raise RunDirError(f"run directory {root} does not exist or is not a directory")
    config = read_config(root)
    name = config.get("name") or root.resolve().name

    def there(name: str) -> bool:  # a symlink or FIFO there is refused by its reader
        return os.path.lexists(root / name)

    progress = read_progress_csv(root / PROGRESS) if there(PROGRESS) else None
    ev = read_eval_json(root / EVAL) if there(EVAL) else None
    reps = read_representations(root / REPRESENTATIONS) if there(REPRESENTATIONS) else None
    method = (ev.method if ev is not None and ev.method else None) or config.get("method") or name
    return RunData(
        path=root,
        config=config,
        name=name,
        method=method,
        progress=progress,
        eval=ev,
        representations=reps,
    )
