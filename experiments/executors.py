"""Where a study's jobs run: the embedded process pool (default) or Ray tasks.

Both give :func:`experiments.core.run_jobs` the same three things: ``submit(job, out)`` returning
a ``concurrent.futures.Future`` of the job's result document, a progress ``queue`` the jobs'
notes travel through, and ``kill()`` for Ctrl-C. The scheduler (dependencies, longest job
first, at most ``--jobs`` at a time, skip/resume) is the same code for both, and a job runs the
same function (:func:`experiments.jobs.execute`) with the same parameters, so a study gives
the same results.csv whichever executor ran it.

``local``: a ``ProcessPoolExecutor`` of ``spawn``-ed workers on this machine.

``ray``: every job is a Ray task (``num_cpus`` = the job's torch threads, see
:func:`job_cpus`) on a local Ray that this module starts for the study and stops after it
(``address=None``), or on an existing cluster (``address="ray://host:10001"`` or ``"auto"``;
left running). Run directories are not copied: every task reads and writes the study's
output directory itself, so on a cluster of several machines ``--out`` must be on storage that
every node mounts at the same path (NFS and the like). A task that cannot see it fails with
that message. casnet-warp must be installed on every node (the same version as the driver).
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
from pathlib import Path
from typing import Any

from experiments.jobs import execute, job_cpus

__all__ = ["EXECUTORS", "make_executor", "job_cpus", "short_message", "LocalExecutor",
           "RayExecutor"]

EXECUTORS = ("local", "ray")


def _python_signal_handlers() -> dict:
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return {}
    return {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT)}


def _restore_signal_handlers(saved: dict) -> None:
    import signal

    for sig, handler in saved.items():
        if handler is not None:
            signal.signal(sig, handler)


def short_message(exc: BaseException) -> str:
    """``"Type: message"`` of a job's exception; for a Ray task error, of the original exception
    (Ray appends the remote traceback to its own message; the log gets the traceback anyway)."""
    cause = getattr(exc, "cause", None)
    if isinstance(cause, BaseException) and type(exc).__module__.startswith("ray"):
        exc = cause
    return f"{type(exc).__name__}: {exc}"


class LocalExecutor:
    """The embedded pool: ``workers`` spawned processes on this machine."""

    name = "local"

    def __init__(self, workers: int):
        self.workers = workers
        self._mpctx = mp.get_context("spawn")
        self._manager = self._mpctx.Manager()
        self.queue = self._manager.Queue()
        self._pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=self._mpctx)

    def describe(self) -> str:
        return f"{self.workers} local worker processes"

    def submit(self, job: dict, out: str) -> cf.Future:
        return self._pool.submit(execute, job, out, self.queue)

    def kill(self) -> None:
        # ProcessPoolExecutor has no public way to kill its workers.
        for proc in list(getattr(self._pool, "_processes", {}).values()):
            proc.terminate()
        self._pool.shutdown(wait=False, cancel_futures=True)

    def close(self) -> None:
        self._pool.shutdown(wait=True)
        self._manager.shutdown()

    def __enter__(self) -> LocalExecutor:
        return self

    def __exit__(self, *exc) -> None:
        if exc[0] is None:
            self.close()
        else:
            self._manager.shutdown()


def _ray_execute(job: dict, out: str, q: Any) -> dict:
    """The body of a Ray task: check the study directory is visible here, then run the job."""
    import socket

    if not Path(out).is_dir():
        raise FileNotFoundError(
            f"the study directory {out} does not exist on node {socket.gethostname()}: on a "
            "cluster of several machines put --out on storage every node mounts at the same "
            "path")
    return execute(job, out, q)


class RayExecutor:
    """Jobs as Ray tasks (module docstring). ``address=None`` starts a local Ray with
    ``workers`` CPUs (stopped on close); an address connects to a running cluster. A Ray that
    the caller already initialised in this process is used as it is and left running."""

    name = "ray"

    def __init__(self, workers: int, address: str | None = None):
        try:
            import ray
        except ImportError as exc:
            raise ValueError('the ray executor needs Ray: pip install -e ".[ray]"') from exc
        from ray.util.queue import Queue

        self._ray = ray
        self.workers = workers
        self.address = address
        self._owns = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = dict(include_dashboard=False, log_to_driver=False,
                                          configure_logging=False)
            if address is None:
                # A local Ray for this study: as many CPUs as --jobs, a small object store
                # (jobs exchange only small JSON documents), the driver's import path.
                env = {k: os.environ[k] for k in ("PYTHONPATH",) if k in os.environ}
                kwargs.update(num_cpus=workers, object_store_memory=80 * 1024**2,
                              runtime_env={"env_vars": env} if env else None)
            else:
                kwargs.update(address=address)
            # Ray's core worker installs its own SIGTERM/SIGINT handlers (they abort the
            # process); keep the caller's, so `kill PID` and Ctrl-C stop the study as with the
            # pool: running tasks cancelled, exit code 130, a rerun resumes.
            saved = _python_signal_handlers()
            ray.init(**kwargs)
            _restore_signal_handlers(saved)
            self._owns = True
        self._task = ray.remote(max_retries=0)(_ray_execute)
        self.queue = Queue(actor_options={"num_cpus": 0})
        self._refs: list = []

    def describe(self) -> str:
        where = "a local Ray" if self.address is None else f"the Ray cluster at {self.address}"
        cpus = int(self._ray.cluster_resources().get("CPU", 0))
        return f"Ray tasks on {where} ({cpus} CPUs)"

    def submit(self, job: dict, out: str) -> cf.Future:
        ref = self._task.options(num_cpus=job_cpus(job), name=f"casnet-job-{job['key']}").remote(
            job, out, self.queue)
        self._refs.append(ref)
        return ref.future()

    def kill(self) -> None:
        for ref in self._refs:
            try:
                self._ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - finished or already cancelled
                pass

    def close(self) -> None:
        try:
            self.queue.shutdown()
        except Exception:  # noqa: BLE001 - the actor is gone with the cluster
            pass
        if self._owns:
            self._ray.shutdown()

    def __enter__(self) -> RayExecutor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def make_executor(name: str, workers: int, address: str | None = None):
    """The executor called ``name`` (:data:`EXECUTORS`) with ``workers`` jobs at a time."""
    if name == "local":
        if address is not None:
            raise ValueError("--address is for the ray executor (give --executor ray)")
        return LocalExecutor(workers)
    if name == "ray":
        return RayExecutor(workers, address)
    raise ValueError(f"unknown executor {name!r}; choose from {', '.join(EXECUTORS)}")
