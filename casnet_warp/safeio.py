"""Reading files of a run directory that may have come from someone else.

A run directory (``config.json``, ``eval.json``, ``checkpoint/checkpoint.json`` and the
safetensors files the manifest names) is data, and opening one must not make casnet-warp read
anything else: :func:`read_regular` opens a file without following a symbolic link and without
blocking (a FIFO would hang a plain ``open``), refuses anything but a regular file (devices such
as ``/dev/zero`` read forever) and, for the JSON files, anything larger than
:data:`MAX_JSON_BYTES`; :func:`check_plain_name` refuses file names with a folder part, so a
manifest can only name files beside it.

Writing: every file the toolkit writes (run directories, exports and their sidecars, clips,
reports, a study's tables and plots) goes through one policy: :func:`atomic_write` (bytes in
hand) or :func:`output_file` (a library that writes a path itself: the ONNX exporter, ffmpeg).
The data goes to a temporary file created beside the target under an unpredictable name
(``mkstemp``: ``O_EXCL``, so a symbolic link planted there is never followed), is fsynced and
renamed into place, and the temporary file is removed again if anything fails. A target that
is a symbolic link, a device, a FIFO or a directory is refused by name rather than replaced
(as root, replacing ``/dev/full`` would delete the device node; writing through a link would
overwrite its target). :func:`append_regular` appends to a log (``progress.csv``, ``log.txt``)
without following a link or blocking on a FIFO. :func:`check_outputs` refuses such entries at
the names a step is about to write in a folder, before it writes any.

Reading: :func:`read_regular` (bytes) and :func:`read_json` (a JSON document, with the file in
every message) for any file a user may hand over. :func:`keep_mujoco_log_out` stops MuJoCo
from writing ``MUJOCO_LOG.TXT`` into the current directory.
"""

from __future__ import annotations

import contextlib
import errno
import fnmatch
import json
import os
import re
import stat
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

__all__ = ["MAX_JSON_BYTES", "append_regular", "atomic_write", "check_output_target",
           "check_outputs", "check_plain_name", "keep_mujoco_log_out", "output_file",
           "read_json", "read_regular"]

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
    except NotADirectoryError:  # a folder part is a file: the write fails with that name
        return p
    except OSError as exc:
        raise ValueError(f"cannot write {what} {p}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"{what} {p} is {_kind(st.st_mode)}, not a regular file: refused "
                         "(it would be replaced); give the path of a file to write")
    return p


def check_outputs(folder: str | os.PathLike, patterns: Iterable[str], what: str = "output"
                  ) -> None:
    """Refuse (ValueError naming it) any entry of ``folder`` matching one of ``patterns``
    (``fnmatch``: ``"table.md"``, ``"*.png"``) that is not a regular file, or is a regular
    file with other hard links (a file written in place would change the other names too).
    For a step that writes several files there: nothing is written when one is refused."""
    root = Path(folder)
    try:
        names = sorted(os.listdir(root))
    except FileNotFoundError:
        return
    except OSError as exc:
        raise ValueError(f"cannot write {what} in {root}: {exc.strerror or exc}") from None
    pats = list(patterns)
    for name in names:
        if not any(fnmatch.fnmatchcase(name, pat) for pat in pats):
            continue
        p = check_output_target(root / name, what)
        if os.lstat(p).st_nlink > 1:
            raise ValueError(f"{what} {p} has other hard links: refused (writing it would "
                             "change the files it is linked to)")


def _new_mode(p: Path) -> int:
    """The permissions the written file gets: those of the file it replaces, else what a plain
    ``open`` would give (0666 less the umask; ``mkstemp`` alone would leave 0600)."""
    try:
        st = os.lstat(p)
        if stat.S_ISREG(st.st_mode):
            return stat.S_IMODE(st.st_mode)
    except OSError:
        pass
    umask = 0o022
    try:  # Linux: read the umask without changing it (os.umask would, for every thread)
        with open("/proc/self/status", "rb") as f:
            for line in f:
                if line.startswith(b"Umask:"):
                    umask = int(line.split()[1], 8)
                    break
    except (OSError, ValueError, IndexError):
        pass
    return 0o666 & ~umask


def _fsync_dir(folder: Path) -> None:
    try:  # the rename itself survives a crash only once the folder is synced
        dfd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:  # some filesystems cannot fsync a directory
        pass


@contextlib.contextmanager
def output_file(path: str | os.PathLike, what: str = "output") -> Iterator[Path]:
    """A temporary path beside ``path`` for a writer that opens a path itself (the ONNX
    exporter, ffmpeg); on leaving the block it is fsynced and renamed to ``path``.

    The temporary file exists (empty, made by ``mkstemp``, mode 0600) when the block starts,
    so its unpredictable name is taken; a failure inside the block, or a temporary file that
    is no longer a regular file, removes it and leaves ``path`` as it was.

    Raises:
        ValueError: ``path`` is a symbolic link, device, FIFO or directory (checked before the
            block and again before the rename).
        OSError: the folder cannot be made or written.
    """
    p = check_output_target(path, what)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, _new_mode(p))
    finally:
        os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
        fd = os.open(tmp, flags)
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise ValueError(f"{what}: the temporary file {tmp} was replaced by something "
                                 "else while it was written: refused")
            os.fsync(fd)
        finally:
            os.close(fd)
        check_output_target(p, what)
        os.replace(tmp, p)
    except BaseException:
        if os.path.lexists(tmp):
            os.unlink(tmp)
        raise
    _fsync_dir(p.parent)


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
        os.fchmod(fd, _new_mode(p))
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        check_output_target(p, what)  # nothing else appeared there meanwhile
        os.replace(tmp, p)
    except BaseException:
        if os.path.lexists(tmp):
            os.unlink(tmp)
        raise
    _fsync_dir(p.parent)
    return p


def append_regular(path: str | os.PathLike, data: bytes, what: str = "log") -> Path:
    """Append ``data`` to the regular file ``path`` (created if absent, folder too), without
    following a symbolic link or blocking on a FIFO; anything but a regular file there is
    refused (ValueError naming it)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    flags = (os.O_WRONLY | os.O_APPEND | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0)
             | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        fd = os.open(p, flags, 0o644)
    except OSError as exc:
        if exc.errno in (errno.ELOOP, errno.ENXIO, errno.EISDIR) or os.path.islink(p):
            check_output_target(p, what)  # raises, saying what is there
        raise
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{what} {p} is {_kind(st.st_mode)}, not a regular file: refused")
        os.set_blocking(fd, True)
        view = memoryview(data)
        while view:
            n = os.write(fd, view)
            view = view[n:]
    finally:
        os.close(fd)
    return p


def read_json(
    path: str | os.PathLike,
    what: str,
    *,
    error: type[Exception] = ValueError,
    max_bytes: int = MAX_JSON_BYTES,
) -> Any:
    """The JSON document in the regular file ``path`` (:func:`read_regular`), strict: ``NaN``
    and ``Infinity`` tokens are refused; every message names the file."""
    raw = read_regular(path, what, error=error, max_bytes=max_bytes)

    def no_constant(token: str):
        raise ValueError(f"{token} is not a JSON number")

    try:
        return json.loads(raw.decode("utf-8"), parse_constant=no_constant)
    except UnicodeDecodeError as exc:
        raise error(f"{what} {path} is not UTF-8 text: {exc}") from None
    except json.JSONDecodeError as exc:
        raise error(f"{what} {path} is not valid JSON (cut short or corrupt?): {exc}") from None
    except ValueError as exc:
        raise error(f"{what} {path} is not valid JSON: {exc}") from None
    except RecursionError:
        raise error(f"{what} {path} is not valid JSON: nested too deeply") from None


def keep_mujoco_log_out() -> None:
    """Stop MuJoCo from writing ``MUJOCO_LOG.TXT`` into the current directory.

    MuJoCo's default warning and error handlers append every message to that file (and print
    it to stdout); a command must write nothing but the files it was asked for. MuJoCo's own
    log configuration (``mujoco.MjLogConfig``, MuJoCo >= 3.4) switches the file off while
    keeping the console line; an older MuJoCo without it is left as it is. The setting is
    process-wide, so the command line and the study's worker processes call this, not the
    library's functions."""
    try:
        import mujoco
    except ImportError:  # pragma: no cover - mujoco is a dependency
        return
    cfg_cls = getattr(mujoco, "MjLogConfig", None)
    if cfg_cls is None:  # pragma: no cover - older MuJoCo
        return
    cfg = cfg_cls.get()
    if cfg.logto_file:
        cfg.logto_file = False
        cfg.set()
