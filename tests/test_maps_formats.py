"""Plain images, NumPy masks, the text format, read_map dispatch and the shipped samples."""

from __future__ import annotations

import importlib.util
import zipfile
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from hjbplan.maps import (
    FORMATS,
    MapData,
    MapError,
    read_map,
    sample_names,
    sample_path,
    write_map,
)

# ---------------------------------------------------------------- plain images


def test_image_threshold_negate_and_flip(tmp_path):
    px = np.array([[0, 127, 128, 255]], np.uint8)
    Image.fromarray(np.vstack([px, np.full((1, 4), 255, np.uint8)])).save(tmp_path / "a.png")
    m = read_map(tmp_path / "a.png", resolution=0.2, origin=(1.0, 1.0))
    assert m.obstacle[1].tolist() == [True, True, False, False]  # top image row -> grid row 1
    assert not m.obstacle[0].any()
    assert m.unknown is None and m.resolution == 0.2 and m.origin == (1.0, 1.0)
    assert read_map(tmp_path / "a.png", threshold=0.2).obstacle[1].tolist() == [True] + [False] * 3
    # negate: light pixels (shade > 1 - 0.5) are the obstacles
    assert read_map(tmp_path / "a.png", negate=True).obstacle[1].tolist() == [
        False,
        False,
        True,
        True,
    ]


def test_image_rgb_shade_is_the_channel_mean(tmp_path):
    px = np.array([[[255, 0, 0], [255, 255, 0], [0, 0, 200]]], np.uint8)  # means 85, 170, 66.7
    Image.fromarray(px).save(tmp_path / "a.bmp")
    assert read_map(tmp_path / "a.bmp").obstacle[0].tolist() == [True, False, True]


def test_image_transparent_pixels_are_unknown(tmp_path):
    px = np.array([[[255, 255], [255, 0], [0, 255]]], np.uint8)  # LA: white, transparent, black
    Image.fromarray(px).save(tmp_path / "a.png")
    m = read_map(tmp_path / "a.png")
    assert m.unknown[0].tolist() == [False, True, False]
    assert m.obstacle[0].tolist() == [False, True, True]
    assert read_map(tmp_path / "a.png", unknown="free").obstacle[0].tolist() == [False, False, True]


@pytest.mark.parametrize("suffix", [".png", ".pgm", ".bmp"])
def test_image_round_trip(tmp_path, suffix):
    rng = np.random.default_rng(2)
    ob = rng.random((9, 13)) < 0.3
    unk = (rng.random((9, 13)) < 0.2) & ~ob
    m = MapData(ob | unk, unknown=unk)
    write_map(tmp_path / f"a{suffix}", m)
    back = read_map(tmp_path / f"a{suffix}")
    np.testing.assert_array_equal(back.obstacle, ob | unk)
    if suffix == ".png":  # only PNG carries alpha, hence unknown cells
        np.testing.assert_array_equal(back.unknown, unk)


# ---------------------------------------------------------------- numpy


def test_npy_masks(tmp_path):
    ob = np.zeros((3, 4), bool)
    ob[0, 1] = True
    np.save(tmp_path / "a.npy", ob)
    m = read_map(tmp_path / "a.npy", resolution=0.5)
    np.testing.assert_array_equal(m.obstacle, ob)  # no flip: row 0 = smallest y
    assert m.resolution == 0.5 and m.origin == (0.0, 0.0)
    np.save(tmp_path / "b.npy", ob.astype(np.float32))
    np.testing.assert_array_equal(read_map(tmp_path / "b.npy").obstacle, ob)
    np.save(tmp_path / "c.npy", np.full((2, 2), 0.5))
    with pytest.raises(MapError, match=r"0/1.*index \(0, 0\)"):
        read_map(tmp_path / "c.npy")
    np.save(tmp_path / "d.npy", np.zeros((2, 2, 2), bool))
    with pytest.raises(MapError, match="2-D"):
        read_map(tmp_path / "d.npy")
    np.save(tmp_path / "e.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(MapError, match="dtype object"):
        read_map(tmp_path / "e.npy")
    write_map(tmp_path / "f.npy", MapData(ob))
    assert np.load(tmp_path / "f.npy").dtype == np.bool_


def test_npz_keys_and_round_trip(tmp_path):
    ob = np.zeros((4, 5), bool)
    ob[1, :3] = True
    goal = np.zeros((4, 5), np.int32)
    goal[3, 4] = 2
    unk = np.zeros((4, 5), bool)
    unk[0, 0] = True
    np.savez(
        tmp_path / "a.npz",
        obstacle=ob,
        goal=goal,
        unknown=unk,
        resolution=0.1,
        origin=[2.0, 3.0],
        starts=[[2.0, 3.0]],
        value=np.zeros(3),
    )
    m = read_map(tmp_path / "a.npz")
    np.testing.assert_array_equal(m.obstacle, ob | unk)
    np.testing.assert_array_equal(m.goal_labels, goal)
    assert m.resolution == 0.1 and m.origin == (2.0, 3.0) and m.starts == ((2.0, 3.0),)
    assert m.meta["extra_keys"] == ("value",)
    write_map(tmp_path / "b.npz", m)
    b = read_map(tmp_path / "b.npz")
    for f in ("obstacle", "unknown", "goal_labels"):
        np.testing.assert_array_equal(getattr(b, f), getattr(m, f))
    assert (b.resolution, b.origin, b.starts) == (m.resolution, m.origin, m.starts)
    # deterministic bytes: writing twice gives the same file
    write_map(tmp_path / "c.npz", m)
    assert (tmp_path / "b.npz").read_bytes() == (tmp_path / "c.npz").read_bytes()


@pytest.mark.parametrize(
    "arrays, field",
    [
        (dict(goal=np.ones((2, 2), bool)), "goal"),  # goal on the obstacle at (0, 0)
        (dict(goal=np.ones((3, 2), bool)), "goal"),
        (dict(resolution=np.nan), "resolution"),
        (dict(resolution=[0.1, 0.2]), "resolution"),
        (dict(origin=[1.0]), "origin"),
        (dict(origin=[1.0, np.inf]), "origin"),
        (dict(starts=[1.0, 2.0]), "starts"),
        (dict(unknown=np.ones((1, 2), bool)), "unknown"),
    ],
)
def test_npz_bad_keys_are_named(tmp_path, arrays, field):
    ob = np.zeros((2, 2), bool)
    ob[0, 0] = True
    np.savez(tmp_path / "a.npz", obstacle=ob, **arrays)
    with pytest.raises(MapError) as e:
        read_map(tmp_path / "a.npz")
    assert e.value.field == field and "a.npz" in str(e.value)


def test_npz_without_obstacle_and_huge_header(tmp_path):
    np.savez(tmp_path / "a.npz", mask=np.zeros((2, 2), bool))
    with pytest.raises(MapError, match="no 'obstacle' array"):
        read_map(tmp_path / "a.npz")
    # a member whose header claims 10^12 cells is refused before its data is read
    header = {"descr": "|b1", "fortran_order": False, "shape": (10**6, 10**6)}
    import io

    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, header)
    with zipfile.ZipFile(tmp_path / "b.npz", "w") as zf:
        zf.writestr("obstacle.npy", buf.getvalue() + b"\x00" * 100)
    with pytest.raises(MapError, match=r"needs about .* GiB") as e:
        read_map(tmp_path / "b.npz")
    assert e.value.field == "obstacle"


# ---------------------------------------------------------------- text format

DOC_EXAMPLE = """\
# hjbplan text map: anything after "# " is a comment
# resolution: 0.5
# origin: 0.25 0.25
##########
#S...#..1#
#....#...#
#.......G#
##########
"""


def test_text_format_docstring_example(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text(DOC_EXAMPLE)
    m = read_map(p)
    assert m.shape == (5, 10) and m.resolution == 0.5 and m.origin == (0.25, 0.25)
    assert m.obstacle[0].all() and m.obstacle[4].all()  # walls top and bottom
    assert m.obstacle[2:4, 5].all() and not m.obstacle[1, 5]
    # goals: '1' on the second line (grid row 3), 'G' on the fourth (row 1): both label 1
    assert m.goal_labels[3, 8] == 1 and m.goal_labels[1, 8] == 1 and m.goal_labels.sum() == 2
    # the start: second text line, column 1 -> grid row 3, col 1 -> (0.25 + 0.5, 0.25 + 1.5)
    assert m.starts == ((0.75, 1.75),)
    w = m.to_world()
    assert w.goal.sum() == 2 and w.spacing == 0.5


def test_text_labels_unknown_and_round_trip(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text("# resolution: 2\n?.3.\n#2.S\n")
    m = read_map(p)
    assert m.goal_labels.tolist() == [[0, 2, 0, 0], [0, 0, 3, 0]]
    assert m.unknown.tolist() == [[False, False, False, False], [True, False, False, False]]
    assert m.obstacle.tolist() == [[True, False, False, False], [True, False, False, False]]
    assert m.starts == ((6.0, 0.0),)
    write_map(tmp_path / "b.txt", m)
    assert (tmp_path / "b.txt").read_text().splitlines()[-2:] == ["?.3.", "#2.S"]
    b = read_map(tmp_path / "b.txt")
    for f in ("obstacle", "unknown", "goal_labels"):
        np.testing.assert_array_equal(getattr(b, f), getattr(m, f))
    assert (b.resolution, b.origin, b.starts) == (m.resolution, m.origin, m.starts)


@pytest.mark.parametrize(
    "text, match, line",
    [
        ("#..\n#.\n", "has 2 characters but the first row", 2),
        ("#..\n\n#..\n", "blank line", 2),
        ("#..\n#x.\n", "column 2 holds 'x'", 2),
        ("#resolution: 1\n...\n", "header lines start with '# '", 1),
        ("# resolution: 0\n...\n", "resolution must be a number > 0", 1),
        ("# resolution: nan\n...\n", "resolution must be a number > 0", 1),
        ("# origin: 1\n...\n", "origin must be two numbers", 1),
        ("# resolution: 1\n# resolution: 2\n...\n", "given twice", 2),
        ("# resoluton: 1\n...\n", "did you mean 'resolution'", 1),
        ("# only a comment\n", "holds no map rows", None),
        ("..\t.\n", "'\\\\t'", 1),
    ],
)
def test_text_errors_name_the_line(tmp_path, text, match, line):
    p = tmp_path / "bad.txt"
    p.write_text(text)
    with pytest.raises(MapError, match=match) as e:
        read_map(p)
    assert e.value.line == line and "bad.txt" in str(e.value)


def test_text_comments_and_trailing_space(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text("\n# a note: not a header\n#.#  \n# between rows\n...\r\n\n")
    m = read_map(p)
    assert m.obstacle.tolist() == [[False, False, False], [True, False, True]]


# ---------------------------------------------------------------- dispatch


def test_read_map_dispatch_and_options(tmp_path):
    (tmp_path / "a.xyz").write_text("...")
    with pytest.raises(MapError, match=r"suffix '\.xyz'"):
        read_map(tmp_path / "a.xyz")
    m = read_map(tmp_path / "a.xyz", format="text")
    assert m.shape == (1, 3)
    with pytest.raises(TypeError, match="lethal_threshold"):
        read_map(tmp_path / "a.xyz", format="text", lethal_threshold=50)
    with pytest.raises(ValueError, match="unknown must be"):
        read_map(tmp_path / "a.xyz", format="text", unknown="maybe")
    with pytest.raises(MapError, match="no such file"):
        read_map(tmp_path / "missing.yaml")
    with pytest.raises(MapError, match="is a folder"):
        read_map(tmp_path, format="text")
    assert set(FORMATS.values()) == {"nav2", "movingai", "scen", "image", "npy", "npz", "text"}


def test_read_map_refuses_a_fifo_without_blocking(tmp_path):
    import os

    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs on this platform")
    os.mkfifo(tmp_path / "pipe.txt")
    with pytest.raises(MapError, match="not a regular file"):
        read_map(tmp_path / "pipe.txt")


# ---------------------------------------------------------------- shipped samples


def test_every_sample_reads_and_they_agree():
    names = sample_names()
    assert {
        "office.yaml",
        "office.map",
        "office.map.scen",
        "office.png",
        "office.npz",
        "office.txt",
        "corridor.txt",
    } <= set(names)
    maps = {n: read_map(sample_path(n)) for n in names}
    ref = maps["office.yaml"]
    assert ref.shape == (88, 128) and ref.shape[0] <= 200 and ref.shape[1] <= 200
    assert ref.unknown.any() and ref.resolution == 0.05
    for n in ("office.map", "office.png", "office.npz", "office.txt"):
        np.testing.assert_array_equal(maps[n].obstacle, ref.obstacle, err_msg=n)
    # read as a plain image, the Nav2 PGM's unknown grey (205) is light, hence free
    np.testing.assert_array_equal(maps["office.pgm"].obstacle, ref.obstacle & ~ref.unknown)
    for n in ("office.npz", "office.txt"):
        assert maps[n].origin == pytest.approx(ref.origin, abs=1e-12)
        np.testing.assert_array_equal(maps[n].goal_labels, maps["office.npz"].goal_labels)
        np.testing.assert_allclose(maps[n].starts, maps["office.npz"].starts, atol=1e-12)
    # the goals and the start lie on free cells; the office solves as a World
    w = maps["office.txt"].to_world()
    assert w.goal.sum() == 2 and not (w.goal & ref.obstacle).any()


def _load_make_samples():
    path = Path(__file__).resolve().parent.parent / "scripts" / "make_samples.py"
    spec = importlib.util.spec_from_file_location("make_samples", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_samples_are_reproducible(tmp_path):
    written = _load_make_samples().main(tmp_path)
    for p in written:
        shipped = sample_path(p.name)
        if p.suffix in (".png", ".npz"):  # compressed: compare content (zlib may differ)
            a, b = read_map(p), read_map(shipped)
            np.testing.assert_array_equal(a.obstacle, b.obstacle)
        else:
            assert p.read_bytes() == shipped.read_bytes(), p.name


def test_text_byte_order_mark_is_ignored(tmp_path):
    p = tmp_path / "bom.txt"
    p.write_bytes(b"\xef\xbb\xbf#.\n..\n")
    assert read_map(p).obstacle.tolist() == [[False, False], [True, False]]
