"""The learners' scalar logger: namespaced keys (``train/approx_kl``) to CSV and TensorBoard.

The logger is the writer of its run directory: it holds the directory's writer lock
(:func:`casnet_warp.rundir.lock_run_dir`) from construction to :meth:`Logger.close`, so a
second training process on the same directory is refused with the first one's pid instead of
interleaving rows. ``progress.csv`` is written only as a regular file (a symbolic link,
FIFO or device there is refused, never written through: :mod:`casnet_warp.safeio`).
"""

from __future__ import annotations

import csv
import io
import math
import os
import struct
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from casnet_warp.rundir import RunDirError, lock_run_dir
from casnet_warp.safeio import (
    append_regular,
    atomic_write,
    check_output_target,
    read_regular,
)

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
    from the last kept row. TensorBoard event files already in the directory are cut the
    same way (events past the checkpoint's step removed), so both logs agree after a resume.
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
        self._lock = lock_run_dir(self.dir)
        self._lock.__enter__()
        self.formats = tuple(formats)
        self.pending: dict[str, float] = {}
        self.latest: dict[str, float] = {}
        self.csv_path = self.dir / "progress.csv"
        self.keys: list[str] = []
        self._tb = None
        self.t0 = time.perf_counter()
        self.elapsed_offset = 0.0
        try:
            if "csv" in self.formats:  # a link or FIFO there: refused now, not at the first row
                check_output_target(self.csv_path, "training log")
            if resume_step is not None and "csv" in self.formats and os.path.lexists(
                    self.csv_path):
                self._keep_rows_up_to(int(resume_step))
            if resume_step is not None:
                for events in sorted(self.dir.glob("events.out.tfevents.*")):
                    truncate_events(events, int(resume_step))
        except BaseException:
            self.close()
            raise

    def _read_rows(self) -> tuple[list[str], list[dict]]:
        raw = read_regular(self.csv_path, "training log", error=RunDirError)
        reader = csv.DictReader(io.StringIO(raw.decode("utf-8", "replace"), newline=""))
        return list(reader.fieldnames or []), list(reader)

    def _keep_rows_up_to(self, step: int) -> None:
        header, rows = self._read_rows()
        rows = [r for r in rows if _as_float(r.get("step"), math.inf) <= step]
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
        buf = io.StringIO()
        if new:
            # New columns: the whole file again, with the header grown (atomically).
            old_rows = []
            if self.keys and os.path.lexists(self.csv_path):
                old_rows = self._read_rows()[1]
            self.keys = (self.keys or ["step"]) + [k for k in new if k != "step"]
            w = csv.DictWriter(buf, fieldnames=self.keys)
            w.writeheader()
            w.writerows(old_rows)
            w.writerow(row)
            atomic_write(self.csv_path, buf.getvalue().encode(), "training log")
        else:
            csv.DictWriter(buf, fieldnames=self.keys).writerow(row)
            append_regular(self.csv_path, buf.getvalue().encode(), "training log")

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
            self._tb = None
        if self._lock is not None:
            lock, self._lock = self._lock, None
            lock.__exit__(None, None, None)


def _tf_records(data: bytes) -> list[bytes]:
    """The records of a TFRecord file (TensorBoard's event files): ``uint64 length, uint32
    crc, data, uint32 crc`` each; a record cut short (a killed writer) ends the list."""
    out, i = [], 0
    while i + 12 <= len(data):
        (n,) = struct.unpack_from("<Q", data, i)
        if i + 12 + n + 4 > len(data):
            break
        out.append(data[i + 12: i + 12 + n])
        i += 12 + n + 4
    return out


def truncate_events(path: Path, step: int) -> int:
    """Remove the events with a step past ``step`` from the TensorBoard event file ``path``
    (rewritten atomically); returns how many were removed. A file that is not a regular file
    is refused (RunDirError)."""
    from tensorboard.compat.proto import event_pb2
    from tensorboard.summary.writer.record_writer import RecordWriter

    raw = read_regular(path, "TensorBoard event file", error=RunDirError)
    records = _tf_records(raw)
    kept = []
    for rec in records:
        try:
            ev = event_pb2.Event.FromString(rec)
        except Exception:  # noqa: BLE001 - a damaged record: dropped with what follows
            break
        if ev.HasField("summary") and ev.step > step:
            continue
        kept.append(rec)
    if len(kept) == len(records) and sum(12 + len(r) + 4 for r in records) == len(raw):
        return 0

    class _Buf(io.BytesIO):
        def close(self):  # RecordWriter closes its file; keep the bytes
            pass

    buf = _Buf()
    writer = RecordWriter(buf)
    for rec in kept:
        writer.write(rec)
    atomic_write(path, buf.getvalue(), "TensorBoard event file")
    return len(records) - len(kept)


def _as_float(s: Any, default: float) -> float:
    try:
        return float(s)
    except (TypeError, ValueError):
        return default
