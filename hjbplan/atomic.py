"""Atomic file writing: a failed write leaves no partial file and never clobbers a good one.

:func:`atomic_write` writes to a temporary file in the destination's folder, flushes and
``fsync``-s it, then renames it over the destination with :func:`os.replace` (atomic on POSIX and
on Windows within one volume). Readers therefore see either the old file or the complete new one.
If the ``with`` block raises, the temporary file is deleted and an existing file is untouched.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Literal

__all__ = ["atomic_write"]

_FLAGS = (
    os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
)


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
        The destination file. Its folder must exist.
    mode : {"w", "wb"}
        Text (``"w"``, default) or binary (``"wb"``).
    encoding, newline : str or None
        Text mode only: the encoding (default UTF-8) and the newline written for ``"\\n"``
        (default ``"\\n"`` on every platform, so output is byte-for-byte deterministic).

    Yields
    ------
    file object
        Write to it inside the ``with`` block. On a normal exit the data is flushed, fsync-ed and
        renamed over ``path``; on an exception the temporary file is removed and the exception
        propagates.

    Notes
    -----
    The temporary file ``.<name>.<random>.tmp`` lives next to ``path`` so that the final rename
    stays on one file system. A new file gets the usual permissions (0666 less the umask); an
    overwritten file keeps its permission bits.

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
    dest = Path(os.fspath(path))
    folder = dest.parent
    if not folder.is_dir():
        raise FileNotFoundError(
            f"cannot write {str(dest)!r}: folder {str(folder)!r} does not exist"
        )
    if dest.is_dir():
        raise IsADirectoryError(f"cannot write {str(dest)!r}: it is a folder")
    for _ in range(100):
        tmp = folder / f".{dest.name}.{secrets.token_hex(6)}.tmp"
        try:
            fd = os.open(tmp, _FLAGS, 0o666)
            break
        except FileExistsError:
            continue
    else:  # pragma: no cover - 100 collisions of 48 random bits
        raise FileExistsError(f"could not create a temporary file in {str(folder)!r}")
    try:
        if mode == "wb":
            f = os.fdopen(fd, "wb")
        else:
            f = os.fdopen(fd, "w", encoding=encoding, newline=newline)
    except BaseException:
        os.close(fd)
        tmp.unlink(missing_ok=True)
        raise
    try:
        with f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        try:
            os.chmod(tmp, stat.S_IMODE(dest.stat().st_mode))
        except (FileNotFoundError, NotADirectoryError):
            pass
        os.replace(tmp, dest)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(folder)
