"""Garbage, truncated and hostile files fed to every reader: only MapError comes out.

Hypothesis runs with a deterministic profile (derandomize=True, no example database), so the
examples are the same on every run and on CI.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hjbplan.maps import MapData, MapError, read_map, write_map, write_scen

PROFILE = settings(
    derandomize=True,
    database=None,
    deadline=None,
    max_examples=60,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

SUFFIXES = [".yaml", ".map", ".scen", ".png", ".pgm", ".bmp", ".npy", ".npz", ".txt"]


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    """A valid small map in every format; returns {suffix: bytes} and the folder."""
    d = tmp_path_factory.mktemp("seeds")
    ob = np.zeros((9, 12), bool)
    ob[0, :] = ob[:, 0] = True
    ob[4, 3:8] = True
    unk = np.zeros_like(ob)
    unk[8, 10:] = True
    labels = np.zeros((9, 12), np.int32)
    labels[6, 9] = 1
    m = MapData(
        ob | unk,
        resolution=0.1,
        origin=(0.05, 0.05),
        unknown=unk,
        goal_labels=labels,
        starts=((0.25, 0.25),),
    )
    for suffix in SUFFIXES:
        if suffix == ".scen":
            write_scen(d / "m.scen", m, [((2, 2), (9, 2))], map_name="m.map", optimal_lengths=[7.0])
        else:
            write_map(d / f"m{suffix}", m)
    return {s: (d / f"m{s}").read_bytes() for s in SUFFIXES}


def check(path, **options):
    """read_map returns a MapData or raises a MapError that names an existing file of the folder."""
    try:
        m = read_map(path, **options)
    except MapError as e:
        assert str(e).startswith(f"map file {e.path!r}")
        assert os.path.dirname(e.path) == os.path.dirname(str(path))
        assert e.problem
        return None
    assert isinstance(m, MapData)
    return m


def setup_folder(folder, seeds, suffix, data):
    """Write ``data`` as the file under test, next to valid companions (the PGM, the .map)."""
    folder.mkdir(exist_ok=True)
    for s in (".pgm", ".map"):
        (folder / f"m{s}").write_bytes(seeds[s])
    target = folder / f"m{suffix}"
    target.write_bytes(data)
    return target


@pytest.mark.parametrize("suffix", SUFFIXES)
@PROFILE
@given(data=st.binary(max_size=600))
def test_binary_junk(tmp_path, seeds, suffix, data):
    check(setup_folder(tmp_path / "junk", seeds, suffix, data))


mutation = st.tuples(
    st.floats(0.0, 1.0),  # truncate at this fraction of the file
    st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)), max_size=6),  # byte edits
    st.binary(max_size=16),  # appended junk
)


def mutate(data: bytes, m) -> bytes:
    cut, edits, tail = m
    b = bytearray(data[: int(len(data) * cut) if cut < 0.999 else len(data)])
    for where, value in edits:
        if b:
            b[min(int(where * len(b)), len(b) - 1)] = value
    return bytes(b) + tail


@pytest.mark.parametrize("suffix", SUFFIXES)
@PROFILE
@given(m=mutation)
def test_truncated_and_corrupted_files(tmp_path, seeds, suffix, m):
    check(setup_folder(tmp_path / "mut", seeds, suffix, mutate(seeds[suffix], m)))


@PROFILE
@given(m=mutation, which=st.sampled_from([".pgm", ".png"]))
def test_corrupted_nav2_image(tmp_path, seeds, m, which):
    d = tmp_path / "img"
    y = setup_folder(d, seeds, ".yaml", seeds[".yaml"].replace(b"m.pgm", f"m{which}".encode()))
    (d / f"m{which}").write_bytes(mutate(seeds[which], m))
    check(y)


HOSTILE_NUMBERS = [
    "-1",
    "0",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e400",
    "1.5",
    "0x10",
    "",
    " ",
    "99999999999999999999999",
    "9" * 5000,
    "1_000",
    "\x00",
    "\u00b2",
    "+3",
    "3e5",
]


@PROFILE
@given(
    h=st.sampled_from(HOSTILE_NUMBERS), w=st.sampled_from(HOSTILE_NUMBERS), rows=st.integers(0, 4)
)
def test_hostile_moving_ai_headers(tmp_path, h, w, rows):
    text = f"type octile\nheight {h}\nwidth {w}\nmap\n" + "...\n" * rows
    p = tmp_path / "h.map"
    p.write_bytes(text.encode("utf-8"))
    m = check(p)
    if m is not None:  # only a consistent header can succeed
        assert m.shape == (rows, 3)


YAML_VALUES = [
    ".nan",
    "-1",
    "0",
    "1e400",
    "-.inf",
    "[1, 2]",
    "[.nan, 0, 0]",
    "[1, 2, 3, 4]",
    "'0.05'",
    "{a: 1}",
    "!!binary AAAA",
    "&a [*a, *a]",
    "!!python/object:os.system",
    "2001-01-01",
    "9" * 5000,
    "null",
    "true",
    "[]",
    "'/dev/zero'",
    "'.'",
    "m.yaml",
    '"\\0"',
    "[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]",
]
YAML_KEYS = ["image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode"]


@PROFILE
@given(key=st.sampled_from(YAML_KEYS), value=st.sampled_from(YAML_VALUES))
def test_hostile_nav2_yaml_values(tmp_path, seeds, key, value):
    lines = seeds[".yaml"].decode().splitlines()
    lines = [f"{key}: {value}" if ln.startswith(key + ":") else ln for ln in lines]
    if not any(ln.startswith(key + ":") for ln in seeds[".yaml"].decode().splitlines()):
        lines.append(f"{key}: {value}")
    y = setup_folder(tmp_path / "y", seeds, ".yaml", ("\n".join(lines) + "\n").encode())
    check(y)


def test_deeply_nested_yaml_is_refused_not_crashed(tmp_path, seeds):
    y = setup_folder(tmp_path / "deep", seeds, ".yaml", b"image: " + b"[" * 3000 + b"]" * 3000)
    with pytest.raises(MapError, match="m.yaml"):
        read_map(y)


@PROFILE
@given(
    shape=st.lists(st.one_of(st.integers(-3, 20), st.integers(10**9, 10**13)), max_size=4),
    descr=st.sampled_from(["|b1", "<f8", ">i8", "<i4", "|O", "<U3", "|V8", "<c16"]),
    payload=st.binary(max_size=64),
    zipped=st.booleans(),
)
def test_hostile_npy_headers(tmp_path, shape, descr, payload, zipped):
    import io
    import zipfile

    buf = io.BytesIO()
    try:
        np.lib.format.write_array_header_1_0(
            buf, {"descr": descr, "fortran_order": False, "shape": tuple(shape)}
        )
    except Exception:  # noqa: BLE001 - numpy refuses some of these headers itself
        buf = io.BytesIO(b"\x93NUMPY\x01\x00\x10\x00{'descr': 1}    \n")
    raw = buf.getvalue() + payload
    if zipped:
        p = tmp_path / "h.npz"
        with zipfile.ZipFile(p, "w") as zf:
            zf.writestr("obstacle.npy", raw)
    else:
        p = tmp_path / "h.npy"
        p.write_bytes(raw)
    check(p)


@PROFILE
@given(
    res=st.sampled_from(HOSTILE_NUMBERS),
    org=st.sampled_from(HOSTILE_NUMBERS + ["1 2", "1,2"]),
    body=st.text(alphabet="#.?SG129x \t", max_size=40),
)
def test_hostile_text_maps(tmp_path, res, org, body):
    p = tmp_path / "h.txt"
    p.write_bytes(f"# resolution: {res}\n# origin: {org}\n{body}\n".encode())
    check(p)


@PROFILE
@given(
    fields=st.lists(st.sampled_from(HOSTILE_NUMBERS + ["m.map", "3", "2"]), min_size=0, max_size=10)
)
def test_hostile_scen_lines(tmp_path, seeds, fields):
    d = tmp_path / "s"
    s = setup_folder(d, seeds, ".scen", ("version 1\n" + "\t".join(fields) + "\n").encode())
    check(s)


def test_huge_declared_sizes_are_refused_before_allocation(tmp_path):
    import struct
    import zlib

    # a PNG whose header claims 60000 x 60000 pixels (3.6 G) in a file of a few dozen bytes
    def chunk(kind, data):
        return (
            struct.pack(">I", len(data))
            + kind
            + data
            + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
        )

    png = b"\x89PNG\r\n\x1a\n" + chunk(
        b"IHDR", struct.pack(">IIBBBBB", 60000, 60000, 8, 0, 0, 0, 0)
    )
    png += chunk(b"IDAT", zlib.compress(b"\x00" * 100)) + chunk(b"IEND", b"")
    (tmp_path / "big.png").write_bytes(png)
    with pytest.raises(MapError, match=r"big\.png.*needs about .*GiB"):
        read_map(tmp_path / "big.png")
    (tmp_path / "m.yaml").write_text(
        "image: big.png\nresolution: 0.05\norigin: [0, 0, 0]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    with pytest.raises(MapError, match=r"m\.yaml.*big\.png.*needs about"):
        read_map(tmp_path / "m.yaml")
    # a small PNG is refused under a small budget, with the size it would need
    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 1000, 1000, 8, 0, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(b"\x00" * 100)) + chunk(b"IEND", b"")
    (tmp_path / "mid.png").write_bytes(png)
    with pytest.raises(
        MapError, match=r"1000 x 1000 map needs about 61\.0 MiB .* budget of 1\.0 MiB"
    ):
        read_map(tmp_path / "mid.png", max_bytes=2**20)
    # text maps: the file size is checked against the budget before reading
    (tmp_path / "t.txt").write_text("." * 5000)
    with pytest.raises(MapError, match="bytes allowed"):
        read_map(tmp_path / "t.txt", max_bytes=8000)
