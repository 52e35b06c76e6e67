"""Provenance of a study's results: the package versions and the repository commit a job or a
study ran with (recorded in ``jobs/<key>.json`` and ``meta.json``)."""

from __future__ import annotations

import platform
import subprocess
from importlib import metadata
from pathlib import Path

__all__ = ["versions", "git_commit"]


def versions() -> dict[str, str]:
    """Versions of the packages the results depend on."""
    out = {"python": platform.python_version()}
    for pkg in ("casnet-warp", "torch", "warp-lang", "mujoco", "mujoco-warp", "numpy",
                "pytorch-kinematics", "gymnasium"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def git_commit(repo: Path | None = None) -> str | None:
    """The repository's HEAD commit (with ``+dirty`` when tracked files outside ``results/``
    differ: the studies rewrite their own committed results, which says nothing about the code
    that ran), or None."""
    root = repo or Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], check=True,
                              capture_output=True, text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain",
                                "--untracked-files=no", "--", ".", ":(exclude)results"],
                               check=True, capture_output=True,
                               text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+dirty" if dirty else "")
