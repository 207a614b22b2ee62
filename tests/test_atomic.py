"""atomic_write: complete files or none, never a clobbered good file."""

from __future__ import annotations

import os
import stat

import pytest

from hjbplan.atomic import atomic_write


def test_writes_text_and_binary(tmp_path):
    p = tmp_path / "a.txt"
    with atomic_write(p) as f:
        f.write("one\ntwo\n")
    assert p.read_bytes() == b"one\ntwo\n"  # "\n" on every platform
    with atomic_write(tmp_path / "b.bin", "wb") as f:
        f.write(b"\x00\xff")
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\xff"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.txt", "b.bin"]


def test_failure_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text("good")
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_write(p) as f:
            f.write("partial")
            f.flush()
            raise RuntimeError("boom")
    assert p.read_text() == "good"
    assert [x.name for x in tmp_path.iterdir()] == ["a.txt"]


def test_failure_on_a_new_file_leaves_nothing(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with atomic_write(tmp_path / "new.txt") as f:
            f.write("x")
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_replaces_and_keeps_permissions(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text("old")
    os.chmod(p, 0o640)
    with atomic_write(p) as f:
        f.write("new")
    assert p.read_text() == "new"
    if os.name == "posix":
        assert stat.S_IMODE(p.stat().st_mode) == 0o640


@pytest.mark.skipif(os.name != "posix", reason="umask semantics")
def test_new_file_honours_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        with atomic_write(tmp_path / "a.txt") as f:
            f.write("x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o640


def test_bad_destination(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        with atomic_write(tmp_path / "no" / "a.txt"):
            pass
    with pytest.raises(IsADirectoryError):
        with atomic_write(tmp_path):
            pass
    with pytest.raises(ValueError, match="mode"):
        with atomic_write(tmp_path / "a", "a"):  # type: ignore[arg-type]
            pass


@pytest.mark.parametrize("tmpfile", [True, False])
def test_both_staging_paths_commit_or_leave_nothing(tmp_path, monkeypatch, tmpfile):
    """O_TMPFILE (Linux) and the named hidden temporary (elsewhere) behave the same."""
    from hjbplan.atomic import OutputSet

    if not tmpfile:
        monkeypatch.delattr(os, "O_TMPFILE", raising=False)
    p = tmp_path / "a.txt"
    p.write_text("old")
    with OutputSet() as outs:
        outs.add(p)
        outs.write(p, b"half")
    assert p.read_text() == "old" and os.listdir(tmp_path) == ["a.txt"]
    with atomic_write(p) as f:
        f.write("new")
    assert p.read_text() == "new" and os.listdir(tmp_path) == ["a.txt"]


def test_symlink_written_through_and_special_files_refused(tmp_path):
    from hjbplan.atomic import OutputError

    target = tmp_path / "t.txt"
    link = tmp_path / "l.txt"
    link.symlink_to(target)  # dangling: writing creates the target
    with atomic_write(link) as f:
        f.write("x")
    assert link.is_symlink() and target.read_text() == "x"
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(OutputError, match="not a regular file"):
        with atomic_write(fifo):
            pass
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
