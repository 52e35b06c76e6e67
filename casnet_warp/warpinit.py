"""Initialising Warp once, without its CUDA warning on a machine that has no CUDA driver.

``wp.init()`` always tries to load the NVIDIA driver library and, where there is none, prints
"Warp CUDA warning: Could not find or load the NVIDIA CUDA driver" from C straight to the
process's stderr: no Warp setting turns it off (``wp.config.log_level`` governs only the Python
side), and it tells a user of a CPU-only machine nothing they need to act on. :func:`init_warp`
initialises Warp with that one line filtered out of the stderr it writes; everything else Warp
prints there is passed on. Warp initialises once per process, so calling this before the
simulators do (the CLI does first, :func:`casnet_warp.runs.make_env` before it builds an env)
makes their own ``wp.init()`` a no-op.
"""

from __future__ import annotations

import ctypes
import os
import sys
import tempfile
import threading

__all__ = ["CUDA_DRIVER_WARNING", "has_cuda_driver", "init_warp"]

#: The start of the line Warp's native library prints when it cannot load the CUDA driver.
CUDA_DRIVER_WARNING = "Warp CUDA warning: Could not find or load the NVIDIA CUDA driver"
# The names Warp's native library tries (warp/native/cuda_util.cpp, init_cuda_driver).
_DRIVER_NAMES = ("libcuda.so", "libcuda.so.1") if sys.platform != "win32" else ("nvcuda.dll",)
_LOCK = threading.Lock()


def has_cuda_driver() -> bool:
    """Whether the NVIDIA driver library Warp loads can be loaded here."""
    for name in _DRIVER_NAMES:
        try:
            ctypes.CDLL(name)
        except OSError:
            continue
        return True
    return False


def init_warp() -> None:
    """``wp.init()`` with Warp's log at warnings and above, and without the missing-driver
    warning where there is no CUDA driver (module docstring). Safe to call more than once and
    from several threads."""
    import warp as wp

    with _LOCK:
        wp.config.log_level = max(int(wp.config.log_level), int(wp.LOG_WARNING))
        if _initialized():
            return
        if has_cuda_driver():
            wp.init()
            return
        _init_filtering_stderr(wp)


def _initialized() -> bool:
    """Whether this process has initialised Warp (its runtime object exists)."""
    from warp._src import context  # warp 1.19 exposes no public query

    return getattr(context, "runtime", None) is not None


def _init_filtering_stderr(wp) -> None:
    """Run ``wp.init()`` with file descriptor 2 pointed at a temporary file, then write what it
    received back to the real stderr, less the missing-driver line."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            wp.init()
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
        tmp.seek(0)
        text = tmp.read().decode("utf-8", "replace")
    kept = [ln for ln in text.splitlines(keepends=True) if not ln.startswith(CUDA_DRIVER_WARNING)]
    if kept:
        os.write(2, "".join(kept).encode())
