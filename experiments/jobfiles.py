"""The file each finished job of a study leaves, ``<out>/jobs/<key>.json``: written by the
runner (:mod:`experiments.core`), read by the runner (to skip finished jobs), by the job kinds
(:mod:`experiments.jobs`: a job's dependencies) and by the studies' report steps."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from casnet_warp.safeio import atomic_write

__all__ = ["job_path", "read_job", "write_json"]


def write_json(path: Path, doc: Any) -> Path:
    """Write JSON atomically (a job killed mid-write leaves no half file behind)."""
    return atomic_write(path, (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode())


def job_path(out: Path, key: str) -> Path:
    return out / "jobs" / f"{key}.json"


def read_job(out: Path, key: str) -> dict | None:
    """The result of a finished job, or None if it has not finished."""
    p = job_path(out, key)
    if not p.is_file():
        return None
    try:
        doc = json.loads(p.read_text())
    except json.JSONDecodeError:
        return None
    return doc if doc.get("status") == "done" else None
