"""Reading files of a run directory that may have come from someone else.

A run directory (``config.json``, ``eval.json``, ``checkpoint/checkpoint.json`` and the
safetensors files the manifest names) is data, and opening one must not make casnet-warp read
anything else: :func:`read_regular` opens a file without following a symbolic link and without
blocking (a FIFO would hang a plain ``open``), refuses anything but a regular file (devices such
as ``/dev/zero`` read forever) and, for the JSON files, anything larger than
:data:`MAX_JSON_BYTES`; :func:`check_plain_name` refuses file names with a folder part, so a
manifest can only name files beside it.

Writing: :func:`atomic_write` replaces a regular file (or creates one) through a temporary file
beside it, removed again if anything fails; it refuses a target that is a symbolic link, a
device, a FIFO or a directory rather than replace it (as root, replacing ``/dev/full`` would
delete the device node).
"""

from __future__ import annotations

import errno
import os
import re
import stat
import tempfile
from pathlib import Path

__all__ = ["MAX_JSON_BYTES", "atomic_write", "check_output_target", "check_plain_name",
           "read_regular"]

#: JSON files of a run directory (config, eval results, checkpoint manifest) larger than this
#: are refused: ours are a few kB to a few MB.
MAX_JSON_BYTES = 64 * 1024 * 1024

_PLAIN_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,200}")


def read_regular(
    path: str | os.PathLike,
    what: str,
    *,
    error: type[Exception] = ValueError,
    max_bytes: int | None = None,
) -> bytes:
    """The bytes of the regular file ``path`` (``what`` names it in messages).

    Raises:
        FileNotFoundError: no such file.
        ``error``: ``path`` is a symbolic link, a directory, a device, a FIFO or a socket, is
            larger than ``max_bytes``, or cannot be read (permissions, I/O error).
    """
    p = Path(path)
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
    try:
        fd = os.open(p, flags)
    except FileNotFoundError:
        raise FileNotFoundError(f"{what} {p} does not exist") from None
    except OSError as exc:
        if exc.errno == errno.ELOOP or p.is_symlink():
            raise error(f"{what} {p} is a symbolic link: run-directory files are read only "
                        "as regular files inside the run directory") from None
        raise error(f"cannot read {what} {p}: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = ("a directory" if stat.S_ISDIR(st.st_mode) else
                    "a FIFO" if stat.S_ISFIFO(st.st_mode) else
                    "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else
                    "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
            raise error(f"{what} {p} is {kind}, not a regular file: refused")
        if max_bytes is not None and st.st_size > max_bytes:
            raise error(f"{what} {p} is {st.st_size} bytes, more than the {max_bytes} allowed")
        os.set_blocking(fd, True)
        chunks, left = [], st.st_size
        while left > 0:
            b = os.read(fd, min(left, 1 << 24))
            if not b:
                break
            chunks.append(b)
            left -= len(b)
        return b"".join(chunks)
    except OSError as exc:
        raise error(f"cannot read {what} {p}: {exc.strerror or exc}") from None
    finally:
        os.close(fd)


def check_plain_name(name: object, what: str, *, error: type[Exception] = ValueError) -> str:
    """``name`` if it is a plain file name (letters, digits, ``_ . -``, no folder part, not
    hidden); else ``error`` naming it."""
    if not isinstance(name, str) or not _PLAIN_NAME.fullmatch(name) or name in (".", ".."):
        raise error(f"{what} {name!r} is not a plain file name beside it: refused")
    return name


def _kind(mode: int) -> str:
    if stat.S_ISLNK(mode):
        return "a symbolic link"
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def check_output_target(path: str | os.PathLike, what: str = "output") -> Path:
    """``path`` if it is absent or a regular file; else ValueError saying what it is."""
    p = Path(path)
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        return p
    except OSError as exc:
        raise ValueError(f"cannot write {what} {p}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"{what} {p} is {_kind(st.st_mode)}, not a regular file: refused "
                         "(it would be replaced); give the path of a file to write")
    return p


def atomic_write(path: str | os.PathLike, data: bytes, what: str = "output") -> Path:
    """Write ``data`` to ``path`` atomically (readers see the old or the new file, also after a
    crash: the file and its folder are synced), creating its folder; refuses a target that is
    not a regular file (:func:`check_output_target`).

    Raises:
        ValueError: the target is a symlink, device, FIFO or directory.
        OSError: the folder cannot be made or written (read-only, full, a file in the way);
            no temporary file is left behind.
    """
    p = check_output_target(path, what)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        if os.path.lexists(tmp):
            os.unlink(tmp)
        raise
    try:  # the rename itself survives a crash only once the folder is synced
        dfd = os.open(p.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:  # some filesystems cannot fsync a directory
        pass
    return p
