"""Hostile and careless input to the command line (issue 11): every case asserts the exit code, the
message, and that no file was created, replaced or left behind. Files are generated here in
tmp_path; no real system file is touched. Most cases run ``main()`` in-process (fast); signals
and memory limits run a child process."""

from __future__ import annotations

import json
import os
import socket
import stat
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from hjbplan.cli import main

SAMPLES = Path(__file__).resolve().parents[1] / "hjbplan" / "data" / "maps"
ROOM = "#######\n#.....#\n#.....#\n#....G#\n#######\n"  # 7 x 5, goal at (5, 1)


def cli(capsys, *args) -> tuple[int, str]:
    try:
        code = main([str(a) for a in args])
    except SystemExit as e:  # argparse
        code = e.code
    return int(code), capsys.readouterr().err


def snapshot(folder: Path) -> dict[str, tuple]:
    """Every entry under folder (hidden ones included) with its kind, bytes and inode."""
    out = {}
    for p in sorted(folder.rglob("*")):
        st = os.lstat(p)
        data = p.read_bytes() if stat.S_ISREG(st.st_mode) else None
        out[str(p.relative_to(folder))] = (stat.S_IFMT(st.st_mode), data, st.st_ino)
    return out


@pytest.fixture
def room(tmp_path):
    m = tmp_path / "room.txt"
    m.write_text(ROOM)
    return m


@pytest.fixture
def no_solve(monkeypatch):
    """Fail loudly if a command reaches the solver: refusals must come before it."""
    from hjbplan.cli import _common

    def boom(*a, **k):
        raise AssertionError("the solver was called before the outputs were checked")

    monkeypatch.setattr(_common, "_solve", boom)
    for mod in ("plan", "field"):
        monkeypatch.setattr(f"hjbplan.cli.{mod}._solve", boom)


# ---------------------------------------------------------------------- item 5, 6, 7, 10: outputs
def test_outputs_naming_an_input_or_each_other_are_refused_before_the_solve(tmp_path, capsys, no_solve):
    nav = tmp_path / "office.yaml"
    nav.write_text((SAMPLES / "office.yaml").read_text())
    img = tmp_path / (SAMPLES / "office.yaml").read_text().split("image:")[1].split()[0]
    img.write_bytes((SAMPLES / img.name).read_bytes())
    link = tmp_path / "hard.csv"
    os.link(nav, link)
    (tmp_path / "ln.json").symlink_to(tmp_path / "a.csv")  # a dangling link onto the other output
    before = snapshot(tmp_path)
    base = ("plan", nav, "--start", "0.5,0.5", "--goal", "5.5,3.5")
    for extra, needle in (
        (("--out", nav), "is an input of this run"),
        (("--out", img), "is an input of this run"),  # the Nav2 image
        (("--out", link), "is an input of this run"),  # a hard link to the map
        (("--out", tmp_path / "a.csv", "--json", tmp_path / "a.csv"), "same file as --out"),
        (("--out", tmp_path / "a.csv", "--nav-path", f"{tmp_path}/./a.csv"), "same file"),
        (("--out", tmp_path / "a.csv", "--nav-path", tmp_path / "ln.json"), "same file"),
    ):
        code, err = cli(capsys, *base, *extra)
        assert code == 2 and needle in err, (extra, err)
    assert snapshot(tmp_path) == before


def test_solve_save_on_its_input_npz_is_refused(tmp_path, capsys, no_solve):
    m = tmp_path / "m.npz"
    ob = np.zeros((4, 5), bool)
    goal = np.zeros((4, 5), bool)
    goal[1, 3] = True
    np.savez(m, obstacle=ob, goal=goal)
    before = snapshot(tmp_path)
    code, err = cli(capsys, "solve", m, "--save", m)
    assert code == 2 and "is an input of this run" in err
    assert snapshot(tmp_path) == before


def test_bad_output_targets_exit_2_before_the_solve(tmp_path, capsys, room, no_solve):
    (tmp_path / "dir.csv").mkdir()
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    sock_path = tmp_path / "s.csv"
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(sock_path))
    try:
        before = snapshot(tmp_path)
        base = ("plan", room, "--start", "1,1")
        for out, needle in (
            (tmp_path / "missing" / "p.csv", "does not exist"),
            (tmp_path / "dir.csv", "it is a folder"),
            (fifo, "not a regular file"),  # never opened: a FIFO would block
            (sock_path, "not a regular file"),
            (tmp_path / "room.txt" / "p.csv", "is a file, not a folder"),
        ):
            code, err = cli(capsys, *base, "--out", out)
            assert code == 2 and needle in err, (out, err)
        for plot, needle in ((tmp_path / "d.v2" / "pf", "no suffix"), (tmp_path / "f.xyz", "'.xyz'")):
            code, err = cli(capsys, *base, "--out", tmp_path / "p.csv", "--plot", plot)
            assert code == 2 and needle in err and "figure format" in err, (plot, err)
        assert snapshot(tmp_path) == before
    finally:
        sock.close()


@pytest.mark.skipif(os.geteuid() != 0, reason="creating a device node needs root")
def test_a_device_node_output_is_refused_never_replaced(tmp_path, capsys, room, no_solve):
    dev = tmp_path / "null.csv"
    os.mknod(dev, 0o666 | stat.S_IFCHR, os.makedev(1, 3))  # a character device inside tmp_path
    code, err = cli(capsys, "plan", room, "--start", "1,1", "--out", dev)
    assert code == 2 and "not a regular file" in err
    assert stat.S_ISCHR(os.lstat(dev).st_mode)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes to read-only folders")
def test_read_only_folder_exits_2_before_the_solve(tmp_path, capsys, room, no_solve):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        code, err = cli(capsys, "plan", room, "--start", "1,1", "--out", ro / "p.csv")
        assert code == 2 and "cannot write" in err
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o755)


def test_a_symlinked_output_is_written_through(tmp_path, capsys, room):
    target = tmp_path / "real.csv"
    target.write_text("old\n")
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    code, err = cli(capsys, "plan", room, "--start", "1,1", "--out", link, "-q")
    assert code == 0, err
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert target.read_text().startswith("x,y\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.csv", "real.csv", "room.txt"]


def test_a_failed_run_keeps_the_old_set_and_leaves_nothing(tmp_path, capsys):
    olds = {n: f"old {n}\n" for n in ("p.csv", "s.json", "nav.json", "f.png")}
    for n, t in olds.items():
        (tmp_path / n).write_text(t)
    before = snapshot(tmp_path)
    code, err = cli(capsys, "plan", "paper-maze", "--start", "20,40", "--sigma", "1", "--iteration",
                    "jacobi", "--max-iter", "3", "--out", tmp_path / "p.csv", "--json",
                    tmp_path / "s.json", "--nav-path", tmp_path / "nav.json", "--plot", tmp_path / "f.png")
    assert code == 6 and "did not converge" in err
    assert snapshot(tmp_path) == before


def test_a_successful_run_replaces_the_whole_set(tmp_path, capsys, room):
    outs = [tmp_path / n for n in ("p.csv", "s.json", "nav.json", "f.png")]
    for p in outs:
        p.write_text("old")
    code, err = cli(capsys, "plan", room, "--start", "1,1", "--out", outs[0], "--json", outs[1],
                    "--nav-path", outs[2], "--plot", outs[3], "-q")
    assert code == 0, err
    assert all(p.read_bytes() != b"old" for p in outs)
    assert outs[3].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([p.name for p in outs] + ["room.txt"])


# ---------------------------------------------------------------------- item 10, 11: arguments
@pytest.mark.parametrize("args, needle", [
    (("--tol", "0"), "--tol: must be > 0"),
    (("--tol", "nan"), "--tol: must be a finite number"),
    (("--max-iter", "-1"), "--max-iter: must be an integer >= 1"),
    (("--max-iter", "0"), "--max-iter: must be an integer >= 1"),
    (("--planner", "harmonic", "--sigma", "-5"), "--sigma: must be >= 0"),
    (("--sigma", "inf"), "--sigma: must be a finite number"),
    (("--gamma", "0"), "--gamma: must be in (0, 1]"),
    (("--goal", "5,1,-0.5"), "radius must be a finite number >= 0"),
    (("--goal", "5,1,0,1e200"), "larger than 1e+100"),  # a huge goal cost: World refuses it
])
def test_bad_values_exit_2(tmp_path, capsys, room, no_solve, args, needle):
    code, err = cli(capsys, "plan", room, "--start", "1,1", "--out", tmp_path / "p.csv", *args)
    assert code == 2 and needle in err, err
    assert not (tmp_path / "p.csv").exists()


@pytest.mark.parametrize("cmd", ["figure2", "convergence"])
@pytest.mark.parametrize("args, needle", [
    (("--gamma", "0"), "in (0, 1]"), (("--gamma", "1.5"), "in (0, 1]"),
    (("--gamma", "nan"), "finite"), (("--gamma", "-1"), "in (0, 1]"),
])
def test_experiments_refuse_bad_gamma(tmp_path, capsys, cmd, args, needle):
    code, err = cli(capsys, cmd, "--out", tmp_path / "o", *args)
    assert code == 2 and needle in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("stride", ["0", "-1", "100000", "x"])
def test_figure2_refuses_bad_stride(tmp_path, capsys, stride):
    code, err = cli(capsys, "figure2", "--out", tmp_path / "o", "--stride", stride)
    assert code == 2 and "--stride: must be an integer" in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("cmd", ["figure2", "convergence"])
def test_experiments_refuse_an_existing_file_as_out_folder(tmp_path, capsys, cmd, monkeypatch):
    import hjbplan.experiments.convergence as conv
    import hjbplan.experiments.figure2 as f2

    monkeypatch.setattr(f2, "figure2", lambda **k: pytest.fail("ran before checking --out"))
    monkeypatch.setattr(conv, "sigma_sweep", lambda *a, **k: pytest.fail("ran before checking --out"))
    f = tmp_path / "out"
    f.write_text("keep")
    code, err = cli(capsys, cmd, "--out", f)
    assert code == 2 and "is a file, not a folder" in err
    assert f.read_text() == "keep"


def test_negative_coordinates_parse_without_equals(tmp_path, capsys):
    m = tmp_path / "neg.txt"
    m.write_text("# origin: -3 -2\n" + ROOM)  # node (col 5, row 1) at (2, -1)
    code, err = cli(capsys, "plan", m, "--start", "-2,-1", "--goal", "-1,-1", "--out",
                    tmp_path / "p.csv", "-q")
    assert code == 0, err
    pts = np.loadtxt(tmp_path / "p.csv", delimiter=",", skiprows=1, ndmin=2)
    np.testing.assert_allclose(pts[0], [-2, -1])
    assert np.linalg.norm(pts[-1] - [-1, -1]) <= 0.5 + 1e-12


def test_start_on_every_outer_face_is_accepted_like_a_goal(tmp_path, capsys):
    m = tmp_path / "open.txt"
    m.write_text("....\n....\n...G\n")  # 4 x 3 nodes at x 0..3, y 0..2; cells cover -0.5..3.5
    for start in ("-0.5,-0.5", "3.5,2.5", "3.5,0", "0,2.5"):
        code, err = cli(capsys, "plan", m, "--start", start, "--out", tmp_path / "p.csv", "-q")
        assert code == 0, (start, err)
    for start in ("3.5001,1", "1,-0.5001"):
        code, err = cli(capsys, "plan", m, "--start", start, "--out", tmp_path / "p.csv")
        assert code == 4 and "outside the map" in err, (start, err)


def test_start_half_way_between_nodes_uses_the_world_rule(tmp_path, capsys):
    from hjbplan.experiments.paper_maze import paper_maze

    w = paper_maze()
    idx, inside = w.locate([58.5, 5])
    assert inside and tuple(idx) == (5, 59)  # floor(58.5 + 0.5): the upper node
    code, err = cli(capsys, "plan", "paper-maze", "--start", "58.5,5", "--out", tmp_path / "p.csv", "-q")
    assert code == (4 if w.obstacle[tuple(idx)] else 0), err
    assert "internal error" not in err


# ---------------------------------------------------------------------- item 10: field files
def _field(tmp_path, capsys) -> Path:
    f = tmp_path / "f.npz"
    m = tmp_path / "room.txt"
    m.write_text(ROOM)
    code, err = cli(capsys, "solve", m, "--save", f, "-q")
    assert code == 0, err
    return f


def test_plot_refuses_broken_field_files(tmp_path, capsys):
    good = _field(tmp_path, capsys).read_bytes()
    cases = {"empty.npz": b"", "trunc.npz": good[: len(good) // 2], "junk.npz": b"PK\x03\x04" + b"x" * 50}
    with np.load(tmp_path / "f.npz") as z:
        arrays = {k: z[k] for k in z.files}
    for name, change in (("nometa.npz", {"meta": None}), ("badmeta.npz", {"meta": np.asarray("[1]")}),
                         ("shape.npz", {"value": np.zeros(3)}), ("obj.npz", {"meta": np.asarray(3)}),
                         ("nan.npz", {"value": np.full_like(arrays["value"], np.nan)})):
        a = {k: v for k, v in {**arrays, **change}.items() if v is not None}
        np.savez(tmp_path / name, **a)
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
    for name in [*cases, "nometa.npz", "badmeta.npz", "shape.npz", "obj.npz", "nan.npz"]:
        before = snapshot(tmp_path)
        code, err = cli(capsys, "plot", tmp_path / name, "--out", tmp_path / "x.png")
        assert code == 3 and name in err and "not a 'hjbplan solve --save' file" in err, (name, err)
        assert snapshot(tmp_path) == before


def test_plot_output_naming_its_field_is_refused(tmp_path, capsys):
    f = _field(tmp_path, capsys).rename(tmp_path / "field.png")  # a field file with a figure's name
    before = snapshot(tmp_path)
    code, err = cli(capsys, "plot", f, "--out", f)
    assert code == 2 and "is an input of this run" in err
    assert snapshot(tmp_path) == before


# ---------------------------------------------------------------------- child processes
CHILD = """
import json, os, resource, sys
limit = int(os.environ.get("TEST_RLIMIT_AS", "0"))
if limit:
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
from hjbplan.cli import main
code = main(sys.argv[1:])
try:  # this process's own peak: ru_maxrss can carry the parent's peak across a vfork + exec
    with open("/proc/self/status") as f:
        peak = next(int(line.split()[1]) for line in f if line.startswith("VmHWM:"))
except (OSError, StopIteration):
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"code": code, "maxrss_kb": peak}))
"""


def child(*args, env=None, timeout=60):
    e = dict(os.environ, PYTHONIOENCODING="utf-8", **(env or {}))
    r = subprocess.run([sys.executable, "-c", CHILD, *map(str, args)], capture_output=True, text=True,
                       env=e, timeout=timeout)
    out = json.loads(r.stdout.strip().splitlines()[-1]) if r.stdout.strip() else {"code": r.returncode}
    return out, r.stderr


def png_bomb(path: Path, width: int, height: int) -> None:
    """An 8-bit grey PNG of all-black rows written by hand (tiny file, huge image)."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    comp = zlib.compressobj(9)
    row = b"\x00" * (width + 1)
    body = b"".join(comp.compress(row) for _ in range(height)) + comp.flush()
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", body) + chunk(b"IEND", b""))


def npz_bomb(path: Path, side: int) -> None:
    """A .npz whose obstacle array is side² booleans of deflated zeros (a real bomb, not a lie)."""
    import io
    import zipfile

    hdr = io.BytesIO()
    np.lib.format.write_array_header_1_0(hdr, {"descr": "|b1", "fortran_order": False, "shape": (side, side)})
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        with zf.open("obstacle.npy", "w", force_zip64=True) as fh:
            fh.write(hdr.getvalue())
            zero = bytes(side * 1000)
            for _ in range(side // 1000):
                fh.write(zero)


def test_bombs_are_refused_before_decoding_within_a_memory_limit(tmp_path):
    png, npz = tmp_path / "bomb.png", tmp_path / "bomb.npz"
    png_bomb(png, 9000, 9000)  # 81 M pixels (under Pillow's own guard) from a ~80 KB file
    npz_bomb(npz, 20000)  # 400 M cells from a ~400 KB file
    assert png.stat().st_size < 200_000 and npz.stat().st_size < 2_000_000
    limit = 1536 * 2**20
    for bomb in (png, npz):
        before = snapshot(tmp_path)
        r, err = child("plan", bomb, "--start", "1,1", "--goal", "2,2", "--out", tmp_path / "p.csv",
                       env={"TEST_RLIMIT_AS": str(limit)})
        assert r["code"] == 3 and bomb.name in err and "budget" in err and "ulimit -v" in err, err
        assert r["maxrss_kb"] * 1024 < 400 * 2**20  # refused from the header: nothing decoded
        assert snapshot(tmp_path) == before


def test_the_user_cap_refuses_a_map_the_machine_could_hold(tmp_path):
    png = tmp_path / "big.png"
    png_bomb(png, 2000, 2000)  # 4 M pixels: ~256 MB to decode
    r, err = child("plan", png, "--start", "1,1", "--goal", "2,2", "--out", tmp_path / "p.csv",
                   env={"HJBPLAN_MAX_BYTES": "50000000"})
    assert r["code"] == 3 and "HJBPLAN_MAX_BYTES" in err and "47.7 MiB" in err, err


def test_yaml_alias_bomb_is_refused_quickly(tmp_path):
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for prev, name in zip("abcdefgh", "bcdefghi", strict=True):
        lines.append(f"{name}: &{name} [" + ",".join([f"*{prev}"] * 9) + "]")
    y = tmp_path / "bomb.yaml"
    y.write_text("\n".join(lines + ["image: m.pgm", "resolution: *i", "origin: [0, 0, 0]",
                                    "negate: 0", "occupied_thresh: 0.65", "free_thresh: 0.2"]) + "\n")
    assert y.stat().st_size < 1000
    r, err = child("plan", y, "--start", "1,1", "--goal", "2,2", "--out", tmp_path / "p.csv",
                   env={"TEST_RLIMIT_AS": str(1536 * 2**20)}, timeout=30)
    assert r["code"] == 3 and "aliases" in err and len(err) < 400, err
    assert r["maxrss_kb"] * 1024 < 400 * 2**20


def test_yaml_bad_values_are_quoted_truncated(tmp_path):
    from hjbplan.maps import MapError, read_nav2_yaml

    y = tmp_path / "m.yaml"
    y.write_text("image: m.pgm\nresolution: [" + ", ".join(["1"] * 5000) + "]\n")
    with pytest.raises(MapError) as e:
        read_nav2_yaml(y)
    assert "'resolution' must be a number" in str(e.value) and len(e.value.problem) < 140


@pytest.mark.parametrize("sig", ["TERM", "KILL"])
def test_signals_leave_no_temporary_and_no_mixed_set(tmp_path, sig):
    """Kill a plan at several moments: the outputs are always the old set or the new set, and no
    hidden temporary is left (SIGKILL included: temporaries are unnamed until the commit)."""
    import signal
    import time

    ob = np.zeros((300, 300), bool)  # a solve of several CPU seconds
    ob[75, 10:290] = ob[225, 10:290] = True
    goal = np.zeros_like(ob)
    goal[295, 295] = True
    work = tmp_path / "out"
    work.mkdir()
    np.savez(tmp_path / "m.npz", obstacle=ob, goal=goal)
    outs = [work / n for n in ("p.csv", "s.json", "f.png")]
    for p in outs:
        p.write_text("old")
    args = [sys.executable, "-m", "hjbplan", "plan", tmp_path / "m.npz", "--start", "5,5", "--sigma",
            "0.5", "--gamma", "0.999", "--out", outs[0], "--json", outs[1], "--plot", outs[2], "-q"]
    for delay in (1.0, 4.0):
        proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        proc.send_signal(getattr(signal, f"SIG{sig}"))
        _, err = proc.communicate(timeout=120)
        names = sorted(p.name for p in work.iterdir())
        assert names == sorted(p.name for p in outs), (names, err)  # no hidden temporary
        states = {p.read_bytes() == b"old" for p in outs}
        assert len(states) == 1, "a mixed set of old and new outputs"
        if sig == "TERM":
            # before the handler is installed (imports) the default action kills the process
            assert proc.returncode in (-signal.SIGTERM, 143, 0), (proc.returncode, err)
            if proc.returncode == 143:
                assert "terminated" in err and states == {True}
            if delay > 3:  # the handler is installed by then; the solve takes longer than this
                assert proc.returncode == 143 or (proc.returncode == 0 and states == {False}), err


def test_lying_png_header_and_a_nav2_image_that_is_a_secret_text(tmp_path, capsys, no_solve):
    """A PNG whose header claims 60000² pixels over a few bytes of data, and a Nav2 YAML whose image
    is some other (text) file: both exit 3 quickly, and the text's content never reaches stderr."""
    import struct as _s

    ihdr = _s.pack(">IIBBBBB", 60000, 60000, 8, 0, 0, 0, 0)
    chunk = _s.pack(">I", len(ihdr)) + b"IHDR" + ihdr + _s.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    liar = tmp_path / "liar.png"
    liar.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk)
    secret = tmp_path / "secret.txt"
    secret.write_text("root:x:0:0:TOP-SECRET-LINE\n")
    y = tmp_path / "m.yaml"
    y.write_text(f"image: {secret}\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\n"
                 "occupied_thresh: 0.65\nfree_thresh: 0.2\n")
    before = snapshot(tmp_path)
    for m in (liar, y):
        code, err = cli(capsys, "plan", m, "--start", "1,1", "--goal", "2,2", "--out", tmp_path / "p.csv")
        assert code == 3 and m.name in err and "TOP-SECRET" not in err, err
    assert snapshot(tmp_path) == before
