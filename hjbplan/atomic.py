"""Atomic file writing: complete files or none, a set of outputs committed together, and special
files never replaced.

The one writer of the package. :class:`OutputSet` checks every destination when it is added
(before any work is done), stages each file's bytes in an unnamed temporary file in the
destination's folder, and :meth:`OutputSet.commit` puts them all in place at once;
:func:`atomic_write` is the one-file case.

Rules, checked by :meth:`OutputSet.add`:

* the folder must exist and be writable (a read-only file system is found here, by creating the
  temporary file);
* the destination must not be a folder, nor a FIFO, device or socket (they are refused, never
  replaced by a regular file);
* a **symlink is written through**: its target is replaced and the link stays;
* no two outputs may be the same file, and no output may be one of the ``inputs`` (compared by
  resolved path and by device/inode, so hard links count).

Staging uses ``O_TMPFILE`` where the file system has it (Linux): the temporary has no name until
the commit, so a process killed even with SIGKILL leaves nothing behind. Elsewhere it is a hidden
``.<name>.<random>.tmp`` beside the destination, removed on any exception and by
:func:`discard_all`. The commit blocks SIGINT/SIGTERM while it renames, so a set is never half committed
by them (the CLI's SIGTERM handler runs :func:`discard_all` and exits); SIGKILL during the
commit (a few system calls) is the only way to see a mixed set.
Readers see either the old file or the complete new one.
"""

from __future__ import annotations

import contextlib
import errno
import io
import os
import secrets
import signal
import stat
import weakref
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Literal

__all__ = ["atomic_write", "OutputSet", "OutputError", "discard_all"]

_LIVE: weakref.WeakSet = weakref.WeakSet()  # sets with staged outputs, for discard_all()

_FLAGS = (
    os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
)


_REFUSALS = {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, getattr(errno, "EDQUOT", -1)}


class OutputError(ValueError):
    """An output path that cannot be used: it names an input, repeats another output, or is a
    special file (FIFO, device, socket)."""


def _fsync_dir(folder: Path) -> None:
    """Make the rename durable (POSIX). Best effort: some file systems refuse directory fsync."""
    if os.name != "posix":
        return
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _identity(p: Path) -> tuple[int, int] | None:
    try:
        st = os.stat(p)
    except OSError:
        return None
    return st.st_dev, st.st_ino


def resolve_output(path: str | os.PathLike[str], what: str = "output") -> Path:
    """The file that writing ``path`` will replace (a symlink's target), after the checks of the
    module docstring; raises FileNotFoundError, IsADirectoryError, NotADirectoryError or
    OutputError with a message naming ``what``."""
    raw = Path(os.fspath(path))
    if str(raw) == "" or raw.name in ("", ".", ".."):
        raise IsADirectoryError(f"cannot write {what} {str(raw)!r}: it names a folder; give a file name")
    dest = Path(os.path.realpath(raw)) if raw.is_symlink() else raw
    try:
        st = os.stat(dest)
    except FileNotFoundError:
        st = None
    except NotADirectoryError:
        raise NotADirectoryError(
            f"cannot write {what} {str(raw)!r}: a part of its folder is a file, not a folder") from None
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError(f"cannot write {what} {str(raw)!r}: it is a folder; give a file name")
        if not stat.S_ISREG(st.st_mode):
            raise OutputError(
                f"cannot write {what} {str(raw)!r}: it is not a regular file (a pipe, device or "
                "socket), and it is never replaced; name a regular file")
    folder = dest.parent
    if not folder.is_dir():
        raise FileNotFoundError(
            f"cannot write {what} {str(raw)!r}: folder {str(folder)!r} does not exist; create it first")
    return dest


@dataclass
class _Staged:
    dest: Path
    what: str
    fd: int
    tmp: Path | None  # None: an O_TMPFILE without a name
    written: bool = False


def _open_temp(dest: Path, what: str) -> tuple[int, Path | None]:
    folder = dest.parent
    tmpfile = getattr(os, "O_TMPFILE", 0)
    if tmpfile and os.path.isdir("/proc/self/fd"):  # naming it at the commit goes through /proc
        try:
            return os.open(folder, tmpfile | os.O_WRONLY | getattr(os, "O_CLOEXEC", 0), 0o666), None
        except OSError as e:
            if e.errno in _REFUSALS:  # a real refusal, not a missing O_TMPFILE
                raise _cannot(dest, what, e) from None
            # EOPNOTSUPP / EISDIR: the file system has no O_TMPFILE; use a named temporary
    for _ in range(100):
        tmp = folder / f".{dest.name}.{secrets.token_hex(6)}.tmp"
        try:
            return os.open(tmp, _FLAGS, 0o666), tmp
        except FileExistsError:
            continue
        except OSError as e:
            raise _cannot(dest, what, e) from None
    raise FileExistsError(f"could not create a temporary file in {str(folder)!r}")  # pragma: no cover


def _linkat(fd: int, folder: Path, name: str) -> None:
    # a dir_fd makes os.link call linkat(..., AT_SYMLINK_FOLLOW), which names the unnamed file
    dfd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        os.link(f"/proc/self/fd/{fd}", name, dst_dir_fd=dfd, follow_symlinks=True)
    finally:
        os.close(dfd)


def _cannot(dest: Path, what: str, e: OSError) -> OSError:
    why = e.strerror or str(e)
    return type(e)(e.errno, f"cannot write {what} {str(dest)!r}: {why} (is the folder writable, on a "
                   "writable file system?)")


class OutputSet:
    """Outputs checked up front and committed together (all written, then all renamed).

    Parameters
    ----------
    inputs : iterable of path
        Files the run reads; an output naming one of them is refused.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> with OutputSet() as outs:
    ...     _ = outs.add(d / "a.txt"), outs.add(d / "b.txt")
    ...     outs.write(d / "a.txt", b"A"); outs.write(d / "b.txt", b"B")
    ...     outs.commit()
    >>> sorted(p.name for p in d.iterdir())
    ['a.txt', 'b.txt']
    """

    def __init__(self, inputs: Iterable[str | os.PathLike[str]] = ()) -> None:
        self._inputs = [(Path(os.fspath(p)), _identity(Path(os.fspath(p)))) for p in inputs]
        self._staged: dict[str, _Staged] = {}
        self._order: list[str] = []
        self._ids: dict[tuple[int, int] | str, str] = {}
        _LIVE.add(self)

    def add(self, path: str | os.PathLike[str], what: str = "output") -> Path:
        """Check one destination now and reserve its temporary file; returns the resolved path."""
        dest = resolve_output(path, what)
        real = os.path.realpath(dest)
        ident = _identity(dest)
        for p, pid in self._inputs:
            if os.path.realpath(p) == real or (ident is not None and ident == pid):
                raise OutputError(f"{what} {str(path)!r} is an input of this run ({str(p)!r}); "
                                  "writing it would destroy the input: choose another file name")
        for key in (real, ident):
            if key is not None and key in self._ids:
                raise OutputError(f"{what} {str(path)!r} is the same file as {self._ids[key]}; give "
                                  "each output its own file")
        fd, tmp = _open_temp(dest, what)
        self._staged[str(path)] = _Staged(dest, what, fd, tmp)
        self._order.append(str(path))
        self._ids[real] = f"{what} {str(path)!r}"
        if ident is not None:
            self._ids[ident] = f"{what} {str(path)!r}"
        return dest

    def write(self, path: str | os.PathLike[str], data: bytes) -> None:
        """Stage the complete contents of an added output (flushed and fsync-ed)."""
        s = self._staged[str(path)]
        view = memoryview(data)
        while view:
            n = os.write(s.fd, view)
            view = view[n:]
        os.fsync(s.fd)
        s.written = True

    def commit(self) -> None:
        """Put every written output in place (unwritten ones are dropped), then close the set."""
        mask = {signal.SIGINT, signal.SIGTERM} if hasattr(signal, "pthread_sigmask") else set()
        old = signal.pthread_sigmask(signal.SIG_BLOCK, mask) if mask else None
        try:
            for key in self._order:
                s = self._staged[key]
                if s.written:
                    self._place(s)
        finally:
            self.discard()
            if old is not None:
                signal.pthread_sigmask(signal.SIG_SETMASK, old)

    def _place(self, s: _Staged) -> None:
        try:
            os.fchmod(s.fd, stat.S_IMODE(os.stat(s.dest).st_mode))
        except (FileNotFoundError, AttributeError):  # a new file; no fchmod (Windows)
            pass
        if s.tmp is None:  # name the O_TMPFILE: straight onto a new file, via a hidden name else
            try:
                _linkat(s.fd, s.dest.parent, s.dest.name)
                _fsync_dir(s.dest.parent)
                return
            except FileExistsError:
                pass
            name = f".{s.dest.name}.{secrets.token_hex(6)}.tmp"
            _linkat(s.fd, s.dest.parent, name)
            s.tmp = s.dest.parent / name
        os.replace(s.tmp, s.dest)
        s.tmp = None
        _fsync_dir(s.dest.parent)

    def discard(self) -> None:
        """Drop every staged output that is not committed (closes and removes the temporaries)."""
        for s in self._staged.values():
            try:
                os.close(s.fd)
            except OSError:
                pass
            if s.tmp is not None:
                s.tmp.unlink(missing_ok=True)
        self._staged.clear()
        self._order.clear()

    def __enter__(self) -> OutputSet:
        return self

    def __exit__(self, *exc) -> None:
        self.discard()


def discard_all() -> None:
    """Drop every uncommitted output of the process (a signal handler's last act before exiting)."""
    for outs in list(_LIVE):
        outs.discard()


@contextlib.contextmanager
def atomic_write(
    path: str | os.PathLike[str],
    mode: Literal["w", "wb"] = "w",
    *,
    encoding: str | None = "utf-8",
    newline: str | None = "\n",
) -> Iterator[IO]:
    """Open ``path`` for writing so that it appears complete or not at all.

    Parameters
    ----------
    path : str or os.PathLike
        The destination file (rules of the module docstring: its folder must exist; a symlink is
        written through; a FIFO or device is refused).
    mode : {"w", "wb"}
        Text (``"w"``, default) or binary (``"wb"``).
    encoding, newline : str or None
        Text mode only: the encoding (default UTF-8) and the newline written for ``"\\n"``
        (default ``"\\n"`` on every platform, so output is byte-for-byte deterministic).

    Yields
    ------
    file object
        Write to it inside the ``with`` block. On a normal exit the data is committed; on an
        exception nothing is written and the exception propagates.

    Notes
    -----
    A new file gets the usual permissions (0666 less the umask); an overwritten file keeps its
    permission bits.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "out.txt"
    >>> with atomic_write(p) as f:
    ...     _ = f.write("hello\\n")
    >>> p.read_text()
    'hello\\n'
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb'; got {mode!r}")
    with OutputSet() as outs:
        outs.add(path)
        buf = io.BytesIO()
        if mode == "wb":
            yield buf
        else:
            text = io.TextIOWrapper(buf, encoding=encoding, newline=newline, write_through=True)
            yield text
            text.flush()
            text.detach()
        outs.write(path, buf.getvalue())
        outs.commit()
