"""Run directories: the minimal on-disk contract between training and analysis.

A run directory holds one trained policy (one method, one seed) and what the report needs to
describe it. Training code writes it; :func:`load_run` reads it; nothing else is assumed.
Only JSON, CSV and safetensors (no pickle), so a run can be shared safely.

::

    <run>/
      config.json                  required
      progress.csv                 optional, training log
      eval.json                    optional, per-robot evaluation episodes
      representations.safetensors  optional, robot-level representations for t-SNE/PCA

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
             "split": "test",                       # optional: "train" | "test"
             "group": "v1x",                        # optional: DOV group label
             "dov_distance": 0.42}                  # optional: DOV distance to nearest
          ]                                         #   training robot
        }

    ``dov_distance`` is the distance from ``robots.dov.nearest_train_distance(robot)`` (the
    first element of the (distance, name) pair it returns), 0 for training robots.

    ``successes``, if present, has as many entries as ``returns``. Values must be finite.

representations.safetensors
    Tensor ``"representations"``: float (N, D), one robot-level CASNET representation per row
    (several rows per robot are fine, e.g. one per evaluation state). Metadata (string -> string,
    as safetensors stores it): ``"labels"``: JSON list of N DOV group labels; optional
    ``"robots"``: JSON list of N robot names.

:func:`write_eval_json` and :func:`write_representations` produce these files (atomically), so
training code does not need to know the layout.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from safetensors import safe_open
from safetensors.numpy import save_file

from analysis.tables import RobotResult
from casnet_warp.safeio import MAX_JSON_BYTES, read_regular

__all__ = [
    "CONFIG",
    "EVAL",
    "EVAL_FORMAT",
    "PROGRESS",
    "REPRESENTATIONS",
    "EvalData",
    "RepresentationData",
    "RunData",
    "RunDirError",
    "load_run",
    "read_eval_json",
    "read_progress_csv",
    "read_representations",
    "write_eval_json",
    "write_representations",
]

CONFIG = "config.json"
PROGRESS = "progress.csv"
EVAL = "eval.json"
REPRESENTATIONS = "representations.safetensors"
EVAL_FORMAT = "casnet-warp-eval"
EVAL_VERSION = 1


class RunDirError(ValueError):
    """A run directory or one of its files does not follow the contract."""


@dataclass(frozen=True)
class EvalData:
    """Contents of eval.json.

    Attributes:
        method: method name (column in tables), or None if the file does not say.
        results: one RobotResult per robot, in file order.
        dov_distance: robot -> DOV distance to the nearest training robot, where given.
    """

    method: str | None
    results: tuple[RobotResult, ...]
    dov_distance: dict[str, float]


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


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _read_json(p: Path, what: str):
    """A run directory's JSON file, read only if it is a regular file (no symlink, device or
    FIFO) of at most MAX_JSON_BYTES."""
    raw = read_regular(p, what, error=RunDirError, max_bytes=MAX_JSON_BYTES)
    try:
        return json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise RunDirError(f"{p} is not UTF-8 text: {exc}") from None
    except RecursionError:
        raise RunDirError(f"{p} is not valid JSON: nested too deeply") from None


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


def _finite_list(v, where: str, *, nonempty: bool = True) -> np.ndarray:
    if not isinstance(v, list) or (nonempty and not v):
        raise RunDirError(f"{where} must be a non-empty list of numbers")
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        # Booleans are accepted only for successes, by the caller converting first.
        raise RunDirError(f"{where} must contain numbers only")
    arr = np.asarray(v, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise RunDirError(f"{where} contains NaN or inf")
    return arr


def read_eval_json(path: str | os.PathLike) -> EvalData:
    """Parse and validate eval.json (see the module docstring for the format)."""
    p = Path(path)
    try:
        doc = _read_json(p, "evaluation results")
    except json.JSONDecodeError as exc:
        raise RunDirError(f"{p} is not valid JSON: {exc}") from exc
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
    results, dist, seen = [], {}, set()
    for i, entry in enumerate(robots):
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
        split = entry.get("split")
        if split not in (None, "train", "test"):
            raise RunDirError(f"{where}.split must be 'train' or 'test', got {split!r}")
        group = entry.get("group")
        if group is not None and not isinstance(group, str):
            raise RunDirError(f"{where}.group must be a string")
        if entry.get("dov_distance") is not None:
            d = entry["dov_distance"]
            if not isinstance(d, (int, float)) or isinstance(d, bool) or not math.isfinite(d):
                raise RunDirError(f"{where}.dov_distance must be a finite number")
            if d < 0:
                raise RunDirError(f"{where}.dov_distance must be >= 0, got {d}")
            dist[name] = float(d)
        results.append(RobotResult(name, returns, successes, split, group))
    return EvalData(method=method, results=tuple(results), dov_distance=dist)


def write_eval_json(
    path: str | os.PathLike,
    results: Sequence[RobotResult],
    *,
    method: str | None = None,
    dov_distance: Mapping[str, float] | None = None,
) -> Path:
    """Write eval.json atomically; the inverse of :func:`read_eval_json`.

    Args:
        path: file path (usually ``<run>/eval.json``).
        results: one RobotResult per robot.
        method: method name for comparison tables.
        dov_distance: robot -> distance to the nearest training robot, optional.
    """
    dov_distance = dict(dov_distance or {})
    unknown = set(dov_distance) - {r.robot for r in results}
    if unknown:
        raise RunDirError(f"dov_distance names robots without results: {sorted(unknown)}")
    entries = []
    for r in results:
        e: dict = {"robot": r.robot, "returns": [float(x) for x in r.returns]}
        if r.successes is not None:
            e["successes"] = [float(x) for x in r.successes]
        if r.split is not None:
            e["split"] = r.split
        if r.group is not None:
            e["group"] = r.group
        if r.robot in dov_distance:
            e["dov_distance"] = float(dov_distance[r.robot])
        entries.append(e)
    doc: dict = {"format": EVAL_FORMAT, "version": EVAL_VERSION}
    if method is not None:
        doc["method"] = method
    doc["robots"] = entries
    p = Path(path)
    _atomic_write_bytes(p, (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode())
    # Validate what was written: the reader is the contract.
    read_eval_json(p)
    return p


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
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    os.close(fd)
    try:
        save_file({"representations": np.ascontiguousarray(x)}, tmp, metadata=meta)
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return p


def load_run(path: str | os.PathLike) -> RunData:
    """Read a run directory (config.json required; the other files if present)."""
    root = Path(path)
    if not root.is_dir():
        raise RunDirError(f"run directory {root} does not exist or is not a directory")
    cfg_path = root / CONFIG
    if not os.path.lexists(cfg_path):
        raise RunDirError(f"{root} is not a run directory: {CONFIG} is missing")
    try:
        config = _read_json(cfg_path, "run config")
    except json.JSONDecodeError as exc:
        raise RunDirError(f"{cfg_path} is not valid JSON: {exc}") from exc
    if not isinstance(config, dict):
        raise RunDirError(f"{cfg_path}: top level must be a JSON object")
    for key in ("name", "method", "algo", "family"):
        if key in config and not isinstance(config[key], str):
            raise RunDirError(f"{cfg_path}: {key!r} must be a string")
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
