"""Secure XML parsing for robot files (MJCF and URDF readers).

A robot file comes from a user and may come from anywhere, so reading it must never make the
parser open another file or the network:

* lxml with ``resolve_entities=False``, ``no_network=True``, ``load_dtd=False``,
  ``huge_tree=False`` (libxml2's limits against expansion bombs stay on);
* any ``<!ENTITY`` declaration is refused *before* parsing, with its line number, so neither
  internal (expansion bombs) nor external (file disclosure) entities reach libxml2, and a
  ``<!DOCTYPE>`` naming an external DTD (``SYSTEM`` / ``PUBLIC``) is refused as well;
* file references inside the document are checked with :func:`resolve_inside`, which refuses
  any path that leaves the robot file's folder (``..``, absolute paths, symlinks pointing out,
  URLs).

Errors are :class:`RobotFileError` (a ``ValueError``) whose message starts with the file and,
where known, the line (and column).
"""

from __future__ import annotations

import errno
import os
import re
import stat
from pathlib import Path

from lxml import etree

#: Robot files larger than this are refused (bytes).
MAX_FILE_BYTES = 64 * 1024 * 1024
#: Robot files with more XML elements than this are refused: the size cap alone does not
#: bound the time to read one (1 M ``<site>`` elements fit in 47 MB, and MuJoCo's compiler
#: took over 300 s and 2 GB on them). The paper's robots have under 200 elements.
MAX_ELEMENTS = 100_000
#: libxml2's nesting limit without ``huge_tree`` (which stays off: it also lifts the limits
#: that stop expansion bombs).
MAX_DEPTH = 256

_ENTITY_RE = re.compile(rb"<!ENTITY\s+(%\s*)?([^\s>]*)")
_DOCTYPE_EXTERNAL_RE = re.compile(rb"<!DOCTYPE\s+[^\s>\[]+\s+(SYSTEM|PUBLIC)\b")
_URL_RE = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")


class RobotFileError(ValueError):
    """A robot file is malformed, unsafe or holds content the morphology model cannot represent.

    Attributes:
        path: the file.
        line: 1-based line of the offending element, or ``None``.
    """

    def __init__(self, path: str | Path, message: str, line: int | None = None, col=None):
        self.path = str(path)
        self.line = line
        where = self.path
        if line is not None:
            where += f":{line}"
            if col is not None:
                where += f":{col}"
        super().__init__(f"{where}: {message}")


def _parser() -> etree.XMLParser:
    return etree.XMLParser(
        resolve_entities=False,
        no_network=True,
        load_dtd=False,
        dtd_validation=False,
        huge_tree=False,
        # Comments stay: removing them would shift the line numbers of what follows.
        remove_comments=False,
        remove_pis=False,
    )


def _line_of(data: bytes, offset: int) -> int:
    return data.count(b"\n", 0, offset) + 1


_BOMS = (
    (b"\x00\x00\xfe\xff", "utf-32-be"), (b"\xff\xfe\x00\x00", "utf-32-le"),
    (b"\xef\xbb\xbf", "utf-8-sig"), (b"\xfe\xff", "utf-16-be"), (b"\xff\xfe", "utf-16-le"),
)
# The XML spec's (appendix F) detection without a byte order mark: how "<?" or "<" looks.
_NO_BOM = (
    (b"\x00\x00\x00<", "utf-32-be"), (b"<\x00\x00\x00", "utf-32-le"),
    (b"\x00<\x00", "utf-16-be"), (b"<\x00", "utf-16-le"),
)


def _scan_text(data: bytes, path: str | Path) -> bytes:
    """``data`` as UTF-8 for the entity/DTD checks. A UTF-16 or UTF-32 file hides
    ``<!ENTITY`` from a byte pattern (every other byte is zero), so such files are decoded
    first (byte order mark, or the XML spec's detection of ``<`` without one)."""
    codec = next((c for mark, c in _BOMS + _NO_BOM if data.startswith(mark)), None)
    if codec is None or codec == "utf-8-sig":
        return data
    try:
        return data.decode(codec).encode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].decode(codec, "replace").count("\n") + 1
        raise RobotFileError(path, f"the file looks like {codec.upper()} but is not valid "
                                   f"{codec.upper()} text: {exc.reason} at byte {exc.start}",
                             line=line) from None


def parse_bytes(data: bytes, path: str | Path) -> etree._Element:
    """Parse XML ``data`` (the content of ``path``, used in messages) safely; returns the root.

    Raises:
        RobotFileError: entity declarations (in any encoding), an external DTD, or malformed
            XML (with line and column).
    """
    scan = _scan_text(data, path)
    m = _ENTITY_RE.search(scan)
    if m:
        name = m.group(2).decode("utf-8", "replace")
        raise RobotFileError(
            path,
            f"the document declares an XML entity (<!ENTITY {name} ...>): entity declarations "
            "are refused in robot files (they can read other files or expand without bound)",
            line=_line_of(scan, m.start()),
        )
    m = _DOCTYPE_EXTERNAL_RE.search(scan)
    if m:
        raise RobotFileError(
            path,
            "the <!DOCTYPE> refers to an external DTD: external DTDs are refused in robot files",
            line=_line_of(scan, m.start()),
        )
    try:
        root = etree.fromstring(data, parser=_parser())
    except etree.XMLSyntaxError as exc:
        line, col = exc.position if exc.position else (exc.lineno, None)
        msg = exc.msg or str(exc)
        # lxml appends ", line L, column C" to its messages; the prefix already says where.
        msg = re.sub(r",? line \d+, column \d+$", "", msg)
        if "Excessive depth" in msg:  # lxml suggests XML_PARSE_HUGE, which no user can set
            msg = (f"elements are nested deeper than {MAX_DEPTH} levels, the most a robot file "
                   "may nest (a chain of that many bodies is not supported)")
            raise RobotFileError(path, msg, line=line, col=col) from None
        raise RobotFileError(path, f"malformed XML: {msg}", line=line, col=col) from None
    if root is None:
        raise RobotFileError(path, "empty XML document")
    # Defence in depth for encodings the scan above cannot read (EBCDIC, ...): the parsed
    # document type may declare no entity either.
    dtd = root.getroottree().docinfo.internalDTD
    if dtd is not None and any(True for _ in dtd.iterentities()):
        name = next(iter(dtd.iterentities())).name
        raise RobotFileError(
            path,
            f"the document declares an XML entity (<!ENTITY {name} ...>): entity declarations "
            "are refused in robot files (they can read other files or expand without bound)",
        )
    # Defence in depth: nothing may survive as an unresolved entity reference.
    for n, el in enumerate(root.iter(), start=1):
        if n > MAX_ELEMENTS:
            raise RobotFileError(
                path, f"the file holds more than {MAX_ELEMENTS} XML elements, more than any "
                "robot needs (refused: reading it would take minutes)", line=el.sourceline)
        if isinstance(el, etree._Entity):
            raise RobotFileError(
                path, f"unresolved XML entity reference {el.text}", line=el.sourceline
            )
    return root


def read_xml(path: str | Path) -> etree._Element:
    """Read and securely parse the XML file ``path``; returns the root element.

    Raises:
        FileNotFoundError: no such file.
        RobotFileError: too large, unsafe or malformed (see :func:`parse_bytes`).
    """
    p = Path(path)
    return parse_bytes(read_file_bytes(p), p)


def check_regular(path: str | Path) -> None:
    """Refuse a robot file path that is not a regular file (a directory, FIFO, device or
    socket, also behind a symbolic link); FileNotFoundError if nothing is there."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise FileNotFoundError(f"robot file not found: {p}") from None
    except OSError as exc:
        raise RobotFileError(p, f"cannot read the file: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise RobotFileError(p, f"is {_kind(st.st_mode)}, not a regular file: refused")


def _kind(mode: int) -> str:
    return ("a directory" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode) else
            "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else
            "a socket" if stat.S_ISSOCK(mode) else "not a regular file")


def read_file_bytes(path: str | Path, max_bytes: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of the regular file ``path``, opened without blocking (a FIFO would hang a
    plain ``open``) and refused unless it is a regular file of at most ``max_bytes`` (a
    device such as ``/dev/zero`` reads forever). A symbolic link is followed: the user named
    it; what it points at must be a regular file.

    Raises:
        FileNotFoundError: no such file.
        RobotFileError: not a regular file, too large, unreadable.
    """
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise FileNotFoundError(f"robot file not found: {p}") from None
    except OSError as exc:
        if exc.errno == errno.EISDIR:
            raise RobotFileError(p, "is a directory, not a regular file: refused") from None
        raise RobotFileError(p, f"cannot read the file: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise RobotFileError(p, f"is {_kind(st.st_mode)}, not a regular file: refused")
        if st.st_size > max_bytes:
            raise RobotFileError(p, f"file is {st.st_size} bytes, more than the {max_bytes} "
                                 "allowed")
        os.set_blocking(fd, True)
        chunks, left = [], st.st_size
        while left > 0:  # at most the size fstat gave: a file growing meanwhile is cut there
            b = os.read(fd, min(left, 1 << 24))
            if not b:
                break
            chunks.append(b)
            left -= len(b)
        return b"".join(chunks)
    except OSError as exc:
        raise RobotFileError(p, f"cannot read the file: {exc.strerror or exc}") from None
    finally:
        os.close(fd)


def resolve_inside(folder: str | Path, ref: str, *, path: str | Path, line=None,
                   tree: str | Path | None = None) -> Path:
    """The file ``ref`` names, relative to ``folder``, provided it stays inside ``folder``
    (or inside ``tree``, when the user named a tree that may be read: ``--root``).

    ``folder`` is the robot file's folder; ``path`` and ``line`` locate the reference for the
    error message. Absolute paths are accepted only if they point inside the folder (tree);
    URLs (``file://``, ``http://``, ``package://``, ...) never.

    Raises:
        RobotFileError: the reference leaves the folder (tree) or is a URL.
    """
    if _URL_RE.match(ref):
        raise RobotFileError(
            path, f"file reference {ref!r} is a URL: only files beside the robot file are read",
            line=line,
        )
    base = Path(folder).resolve()
    bound = base if tree is None else Path(tree).resolve()
    target = (base / ref).resolve()
    if target != bound and bound not in target.parents:
        where = (f"the robot file's folder {str(base)!r}" if tree is None else
                 f"the tree root={str(bound)!r} names")
        hint = ("; root=DIR (--root DIR) names a larger tree that may be read"
                if tree is None else "")
        raise RobotFileError(path, f"file reference {ref!r} leaves {where}: refused{hint}",
                             line=line)
    return target


def check_root(path: str | Path, root: str | Path | None) -> Path | None:
    """The resolved ``root`` (a folder the user allows the reader to read from), checking that
    the robot file lies inside it; ``None`` for ``None``."""
    if root is None:
        return None
    tree = Path(root).resolve()
    if not tree.is_dir():
        raise RobotFileError(path, f"root {str(root)!r} is not a folder")
    if tree not in Path(path).resolve().parents:
        raise RobotFileError(path, f"the robot file is not inside root {str(tree)!r}")
    return tree


def describe(el: etree._Element) -> str:
    """Short description of an element for messages: ``<joint name='hip'>``."""
    name = el.get("name")
    tag = etree.QName(el).localname if isinstance(el.tag, str) else str(el.tag)
    return f"<{tag} name={name!r}>" if name else f"<{tag}>"


__all__ = ["MAX_DEPTH", "MAX_ELEMENTS", "MAX_FILE_BYTES", "RobotFileError", "check_regular",
           "check_root", "describe", "parse_bytes", "read_file_bytes", "read_xml", "resolve_inside"]
