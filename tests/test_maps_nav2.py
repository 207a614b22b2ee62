"""Nav2 / ROS map_server maps: semantics checked against a per-pixel reference of map_io.cpp."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image

from hjbplan.maps import MapData, MapError, nav2_occupancy, point_to_index, read_map, write_nav2
from hjbplan.maps.nav2 import read_nav2, read_nav2_yaml

MAXQ = 65535


def write_yaml(
    path,
    image="map.png",
    *,
    mode=None,
    negate=0,
    occ=0.65,
    free=0.196,
    res=0.1,
    origin=(0.0, 0.0, 0.0),
    extra="",
):
    lines = [
        f"image: {image}",
        f"resolution: {res!r}",
        f"origin: [{origin[0]!r}, {origin[1]!r}, {origin[2]!r}]",
        f"negate: {negate}",
        f"occupied_thresh: {occ!r}",
        f"free_thresh: {free!r}",
    ]
    if mode is not None:
        lines.append(f"mode: {mode}")
    path.write_text("\n".join(lines) + "\n" + extra)
    return path


def reference_occupancy(img_path, mode, negate, occ_t, free_t):
    """A literal per-pixel transcription of nav2_map_server loadMapFromFile (GraphicsMagick Q16)."""
    im = Image.open(img_path)
    matte = im.mode in ("LA", "RGBA", "PA") or "transparency" in im.info
    rgba = im.convert("RGBA") if matte else im.convert("RGB")
    w, h = im.size
    data = [[0] * w for _ in range(h)]
    for y in range(h):
        for x in range(w):
            px = rgba.getpixel((x, y))
            channels = [px[0] * 257, px[1] * 257, px[2] * 257]
            alpha_q = px[3] * 257 if matte else MAXQ  # opacity, 65535 = opaque
            if mode == "trinary" and matte:
                channels.append(alpha_q)
            quantum = int(sum(channels) / len(channels))  # the Quantum parameter truncates
            shade = quantum / MAXQ
            occ = shade if negate else 1.0 - shade
            if mode == "trinary":
                cell = 100 if occ_t < occ else 0 if occ < free_t else -1
            elif mode == "scale":
                if alpha_q != MAXQ:
                    cell = -1
                elif occ_t < occ:
                    cell = 100
                elif occ < free_t:
                    cell = 0
                else:
                    v = (occ - free_t) / (occ_t - free_t) * 100.0
                    cell = int(round(v))  # std::rint and Python's round: ties to even
            else:
                p = math.floor(shade * 255 + 0.5)
                cell = p if 0 <= p <= 100 else -1
            data[h - y - 1][x] = cell  # msg.data[width * (height - y - 1) + x]
    return np.array(data, dtype=np.int8)


def gray_ramp(path, mode="L"):
    """All 256 grey levels in a 16 x 16 image (and alpha variants)."""
    v = np.arange(256, dtype=np.uint8).reshape(16, 16)
    if mode == "L":
        Image.fromarray(v).save(path)
    elif mode == "LA":
        a = np.flipud(v.T).copy()
        Image.fromarray(np.stack([v, a], -1)).save(path)
    elif mode == "RGBA":
        rng = np.random.default_rng(3)
        rgba = rng.integers(0, 256, (16, 16, 4), dtype=np.uint8)
        rgba[0, :, 3] = 255
        rgba[1, :, 3] = 0
        Image.fromarray(rgba).save(path)
    elif mode == "RGB":
        rng = np.random.default_rng(4)
        Image.fromarray(rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)).save(path)
    return path


@pytest.mark.parametrize("mode", ["trinary", "scale", "raw"])
@pytest.mark.parametrize("img_mode", ["L", "LA", "RGB", "RGBA"])
@pytest.mark.parametrize("negate", [0, 1])
def test_occupancy_matches_reference(tmp_path, mode, img_mode, negate):
    gray_ramp(tmp_path / "map.png", img_mode)
    y = write_yaml(tmp_path / "m.yaml", mode=mode, negate=negate, occ=0.65, free=0.25)
    got = nav2_occupancy(y)
    want = reference_occupancy(tmp_path / "map.png", mode, negate, 0.65, 0.25)
    np.testing.assert_array_equal(got, want)


def occ_of(v):
    return 1.0 - (v * 257) / MAXQ


def test_trinary_thresholds_are_strict_at_the_boundary(tmp_path):
    # pixels 99, 100, 101 and 199, 200, 201; thresholds exactly at the occupancy of 100 and 200
    px = np.array([[99, 100, 101, 199, 200, 201]], np.uint8)
    Image.fromarray(px).save(tmp_path / "map.pgm")
    y = write_yaml(tmp_path / "m.yaml", "map.pgm", occ=occ_of(100), free=occ_of(200))
    np.testing.assert_array_equal(nav2_occupancy(y)[0], [100, -1, -1, -1, -1, 0])


def test_negate_swaps_light_and_dark(tmp_path):
    Image.fromarray(np.array([[0, 254, 205]], np.uint8)).save(tmp_path / "map.pgm")
    plain = write_yaml(tmp_path / "a.yaml", "map.pgm", negate=0)
    neg = write_yaml(tmp_path / "b.yaml", "map.pgm", negate=1)
    np.testing.assert_array_equal(nav2_occupancy(plain)[0], [100, 0, -1])
    # negate: occ = shade, so 0 is free, 254 occupied, 205 (occ 0.804) occupied
    np.testing.assert_array_equal(nav2_occupancy(neg)[0], [0, 100, 100])
    assert read_nav2_yaml(write_yaml(tmp_path / "c.yaml", "map.pgm", negate="true")).negate


def test_trinary_averages_alpha_in_as_a_fourth_channel(tmp_path):
    # (r, g, b, a): black transparent -> shade 0 -> occupied; white transparent -> 0.75 -> occ
    # 0.25 -> unknown; opaque 205 grey -> trunc((3*205*257 + 65535)/4)/65535 = 0.8529 -> free
    px = np.array(
        [[[0, 0, 0, 0], [255, 255, 255, 0], [205, 205, 205, 255], [0, 0, 0, 255]]], np.uint8
    )
    Image.fromarray(px).save(tmp_path / "map.png")
    y = write_yaml(tmp_path / "m.yaml")
    np.testing.assert_array_equal(nav2_occupancy(y)[0], [100, -1, 0, 100])
    assert (3 * 205 * 257 + MAXQ) // 4 == 55897 and 1 - 55897 / MAXQ < 0.196


def test_scale_mode_intermediate_values_and_transparency(tmp_path):
    px = np.array(
        [[[128, 128, 128, 255], [128, 128, 128, 254], [0, 0, 0, 255], [255, 255, 255, 255]]],
        np.uint8,
    )
    Image.fromarray(px).save(tmp_path / "map.png")
    y = write_yaml(tmp_path / "m.yaml", mode="scale", occ=0.65, free=0.25)
    # 128: occ = 1 - 128/255 = 0.49804; (0.49804 - 0.25) / 0.4 * 100 = 62.01 -> 62
    np.testing.assert_array_equal(nav2_occupancy(y)[0], [62, -1, 100, 0])
    m = read_nav2(y)
    assert not m.obstacle[0, 0]  # 62 < lethal 100
    assert read_nav2(y, lethal_threshold=60).obstacle[0, 0]


def test_raw_mode_passes_values_and_ignores_negate(tmp_path):
    Image.fromarray(np.array([[0, 37, 100, 101, 255]], np.uint8)).save(tmp_path / "map.pgm")
    for neg in (0, 1):
        y = write_yaml(tmp_path / "m.yaml", "map.pgm", mode="raw", negate=neg)
        np.testing.assert_array_equal(nav2_occupancy(y)[0], [0, 37, 100, -1, -1])


def test_16_bit_image_uses_full_precision(tmp_path):
    # 16-bit grey: shade = v / 65535; thresholds between neighbouring 16-bit values separate them
    v = np.array([[30000, 30001]], np.uint16)
    Image.fromarray(v).save(tmp_path / "map.png")
    thr = 1.0 - 30000.5 / MAXQ
    y = write_yaml(tmp_path / "m.yaml", occ=thr, free=thr)
    np.testing.assert_array_equal(nav2_occupancy(y)[0], [100, 0])


def test_top_image_row_is_the_last_grid_row_and_cell_centres(tmp_path):
    px = np.full((3, 4), 254, np.uint8)
    px[0, 3] = 0  # top-right pixel of the image
    Image.fromarray(px).save(tmp_path / "map.pgm")
    y = write_yaml(tmp_path / "m.yaml", "map.pgm", res=0.5, origin=(1.0, 2.0, 0.0))
    m = read_map(y)
    assert m.obstacle[2, 3] and m.obstacle.sum() == 1
    assert m.origin == (1.25, 2.25)  # yaml origin + resolution / 2
    assert m.extent == (1.0, 3.0, 2.0, 3.5)  # the cells span exactly the yaml's rectangle
    assert point_to_index(m, (1.0 + 3.5 * 0.5, 2.0 + 2.5 * 0.5)) == (2, 3)  # centre of the pixel


def test_relative_image_path_is_resolved_against_the_yaml_folder(tmp_path, monkeypatch):
    (tmp_path / "maps" / "img").mkdir(parents=True)
    Image.fromarray(np.zeros((2, 2), np.uint8)).save(tmp_path / "maps" / "img" / "a.pgm")
    write_yaml(tmp_path / "maps" / "m.yaml", "img/a.pgm")
    monkeypatch.chdir(tmp_path)  # a cwd where img/a.pgm does not exist
    assert read_map("maps/m.yaml").obstacle.all()
    absolute = write_yaml(tmp_path / "abs.yaml", str(tmp_path / "maps" / "img" / "a.pgm"))
    assert read_map(absolute).obstacle.all()


def test_unknown_policy(tmp_path):
    Image.fromarray(np.array([[0, 205, 254]], np.uint8)).save(tmp_path / "map.pgm")
    y = write_yaml(tmp_path / "m.yaml", "map.pgm")
    assert read_map(y).obstacle[0].tolist() == [True, True, False]
    m = read_map(y, unknown="free")
    assert m.obstacle[0].tolist() == [True, False, False]
    assert m.unknown[0].tolist() == [False, True, False]
    assert m.meta["occupancy"][0].tolist() == [100, -1, 0]


def test_mode_defaults_to_trinary_and_bad_mode_is_named(tmp_path):
    Image.fromarray(np.zeros((2, 2), np.uint8)).save(tmp_path / "map.png")
    assert read_nav2_yaml(write_yaml(tmp_path / "m.yaml")).mode == "trinary"
    with pytest.raises(MapError, match="'mode'") as e:
        read_map(write_yaml(tmp_path / "m.yaml", mode="Trinary"))
    assert e.value.field == "mode" and e.value.line == 7


def test_yaw_is_refused_unless_allowed(tmp_path):
    Image.fromarray(np.zeros((2, 2), np.uint8)).save(tmp_path / "map.png")
    y = write_yaml(tmp_path / "m.yaml", origin=(0.0, 0.0, 0.5))
    with pytest.raises(MapError, match="allow_yaw"):
        read_map(y)
    assert read_map(y, allow_yaw=True).meta["yaw"] == 0.5


@pytest.mark.parametrize(
    "drop, field",
    [
        ("image", "image"),
        ("resolution", "resolution"),
        ("origin", "origin"),
        ("negate", "negate"),
        ("occupied_thresh", "occupied_thresh"),
        ("free_thresh", "free_thresh"),
    ],
)
def test_missing_required_keys_are_named(tmp_path, drop, field):
    y = write_yaml(tmp_path / "m.yaml")
    y.write_text("".join(ln + "\n" for ln in y.read_text().splitlines() if not ln.startswith(drop)))
    with pytest.raises(MapError) as e:
        read_map(y)
    assert e.value.field == field and "m.yaml" in str(e.value) and f"add '{drop}:" in str(e.value)


@pytest.mark.parametrize(
    "line, field",
    [
        ("resolution: .nan", "resolution"),
        ("resolution: -0.05", "resolution"),
        ("resolution: abc", "resolution"),
        ("resolution: true", "resolution"),
        ("origin: [0, 0]", "origin"),
        ("origin: [0, .inf, 0]", "origin"),
        ("origin: 3", "origin"),
        ("negate: maybe", "negate"),
        ("image: ''", "image"),
        ("occupied_thresh: [1]", "occupied_thresh"),
    ],
)
def test_invalid_values_name_the_field_and_line(tmp_path, line, field):
    y = write_yaml(tmp_path / "m.yaml")
    key = line.split(":")[0]
    text = "".join(
        (line if ln.startswith(key + ":") else ln) + "\n" for ln in y.read_text().splitlines()
    )
    y.write_text(text)
    with pytest.raises(MapError) as e:
        read_map(y)
    assert e.value.field == field
    assert e.value.line == next(i for i, ln in enumerate(text.splitlines(), 1) if ln == line)


def test_missing_or_broken_image_names_both_files(tmp_path):
    y = write_yaml(tmp_path / "m.yaml", "nothere.pgm")
    with pytest.raises(MapError, match=r"m\.yaml.*nothere\.pgm.*no such file") as e:
        read_map(y)
    assert e.value.field == "image"
    (tmp_path / "bad.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 20)
    with pytest.raises(MapError, match=r"bad\.png"):
        read_map(write_yaml(tmp_path / "m.yaml", "bad.png"))


def test_write_nav2_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    ob = rng.random((17, 23)) < 0.3
    unk = rng.random((17, 23)) < 0.1
    m = MapData(ob | unk, resolution=0.05, origin=(-3.025, 7.325), unknown=unk)
    img = write_nav2(tmp_path / "out.yaml", m)
    assert img == tmp_path / "out.pgm"
    back = read_map(tmp_path / "out.yaml")
    np.testing.assert_array_equal(back.obstacle, m.obstacle)
    np.testing.assert_array_equal(back.unknown, unk)
    assert back.resolution == 0.05
    assert back.origin == pytest.approx(m.origin, abs=1e-12)
    # the picture Nav2 gets: 0 on occupied, 205 unknown, 254 free, top row = last grid row
    px = np.asarray(Image.open(img))
    np.testing.assert_array_equal(px[::-1], np.where(unk, 205, np.where(ob, 0, 254)))
    assert (tmp_path / "out.yaml").read_text().startswith("image: out.pgm\nmode: trinary\n")
    # the "free" reading keeps unknown cells apart and also round-trips
    mf = read_map(tmp_path / "out.yaml", unknown="free")
    write_nav2(tmp_path / "f.yaml", mf, image="sub.png")
    back = read_map(tmp_path / "f.yaml", unknown="free")
    np.testing.assert_array_equal(back.obstacle, ob & ~unk)


def test_write_nav2_refuses_thresholds_that_would_misread(tmp_path):
    m = MapData(np.zeros((2, 2), bool), unknown=np.ones((2, 2), bool))
    with pytest.raises(ValueError, match="205"):
        write_nav2(tmp_path / "m.yaml", m, free_thresh=0.25)  # Nav2's saver default: 205 -> free
