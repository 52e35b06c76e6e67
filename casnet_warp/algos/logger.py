"""The learners' scalar logger: namespaced keys (``train/approx_kl``) to CSV and TensorBoard."""

from __future__ import annotations

import csv
import io
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from casnet_warp.safeio import atomic_write

__all__ = ["Logger"]


class Logger:
    """Namespaced scalar logger (``logger.record("train/approx_kl", x)``) writing one CSV row
    per ``dump(step)`` to ``<log_dir>/progress.csv`` and, if asked, TensorBoard events. It never
    prints; ``latest`` holds the last dumped values for the CLI to show.

    Every dumped row also carries ``time/steps`` (the step given to ``dump``) and
    ``time/elapsed_s`` (wall time of the run). A new logger (``resume_step=None``) starts a new
    progress.csv. With ``resume_step`` (the step count of the checkpoint a run resumes from), an
    existing progress.csv is kept up to that step and appended to: rows logged after the
    checkpoint are dropped (the resumed run logs them again), and the elapsed time continues
    from the last kept row.
    """

    def __init__(
        self,
        log_dir: str | os.PathLike,
        formats: Sequence[str] = ("csv", "tensorboard"),
        resume_step: int | None = None,
    ):
        unknown = set(formats) - {"csv", "tensorboard"}
        if unknown:
            raise ValueError(f"unknown logger formats {sorted(unknown)}; use 'csv', 'tensorboard'")
        self.dir = Path(log_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.formats = tuple(formats)
        self.pending: dict[str, float] = {}
        self.latest: dict[str, float] = {}
        self.csv_path = self.dir / "progress.csv"
        self.keys: list[str] = []
        self._tb = None
        self.t0 = time.perf_counter()
        self.elapsed_offset = 0.0
        if resume_step is not None and "csv" in self.formats and self.csv_path.exists():
            self._keep_rows_up_to(int(resume_step))

    def _keep_rows_up_to(self, step: int) -> None:
        with open(self.csv_path, newline="") as f:
            reader = csv.DictReader(f)
            header = list(reader.fieldnames or [])
            rows = [r for r in reader if _as_float(r.get("step"), math.inf) <= step]
        if not header:
            return
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=header)
        w.writeheader()
        w.writerows(rows)
        atomic_write(self.csv_path, buf.getvalue().encode(), "training log")
        self.keys = header
        if rows and "time/elapsed_s" in header:
            self.elapsed_offset = _as_float(rows[-1].get("time/elapsed_s"), 0.0)

    def record(self, key: str, value: float) -> None:
        self.pending[key] = float(value)

    def record_dict(self, values: dict[str, float], prefix: str = "") -> None:
        for k, v in values.items():
            self.record(prefix + k, v)

    def dump(self, step: int) -> None:
        if not self.pending:
            return
        self.pending["time/steps"] = float(step)
        self.pending["time/elapsed_s"] = self.elapsed_offset + time.perf_counter() - self.t0
        row = {"step": step, **self.pending}
        if "csv" in self.formats:
            self._write_csv(row)
        if "tensorboard" in self.formats:
            if self._tb is None:
                from torch.utils.tensorboard import SummaryWriter

                self._tb = SummaryWriter(str(self.dir))
            for k, v in self.pending.items():
                self._tb.add_scalar(k, v, step)
            self._tb.flush()
        self.latest = dict(self.pending)
        self.pending = {}

    def _write_csv(self, row: dict) -> None:
        new = [k for k in row if k not in self.keys]
        if new:
            old_rows = []
            if self.csv_path.exists() and self.keys:
                with open(self.csv_path, newline="") as f:
                    old_rows = list(csv.DictReader(f))
            self.keys = (self.keys or ["step"]) + [k for k in new if k != "step"]
            with open(self.csv_path, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=self.keys)
                w.writeheader()
                w.writerows(old_rows)
                w.writerow(row)
        else:
            with open(self.csv_path, "a", newline="") as f:
                csv.DictWriter(f, fieldnames=self.keys).writerow(row)

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
            self._tb = None


def _as_float(s: Any, default: float) -> float:
    try:
        return float(s)
    except (TypeError, ValueError):
        return default
