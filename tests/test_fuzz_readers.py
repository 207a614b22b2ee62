"""Fuzzing every map reader (issue 11): each reader, fed well-formed files, mutated files and
garbage, returns a MapData or raises the documented MapError; never another exception, never a
hang. Derandomized (the same examples every run); ``HJBPLAN_FUZZ_EXAMPLES`` sets the count per
reader (default 2,000). Examples are tiny so that the six readers take well under a minute."""

from __future__ import annotations

import io
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hjbplan.maps import (
    MapData,
    MapError,
    read_image,
    read_movingai,
    read_nav2,
    read_npy,
    read_npz,
    read_text,
)

EXAMPLES = int(os.environ.get("HJBPLAN_FUZZ_EXAMPLES", "2000"))
FUZZ = settings(max_examples=EXAMPLES, derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
DIR = Path(tempfile.mkdtemp(prefix="hjbplan-fuzz-"))


@st.composite
def mutated(draw, seed: st.SearchStrategy[bytes]) -> bytes:
    """A well-formed file, then a few byte edits (flip, insert, delete, truncate) or pure garbage."""
    if draw(st.integers(0, 9)) == 0:
        return draw(st.binary(max_size=64))
    data = bytearray(draw(seed))
    for _ in range(draw(st.integers(0, 3))):
        op = draw(st.sampled_from(["flip", "insert", "delete", "truncate", "none"]))
        pos = draw(st.integers(0, max(0, len(data) - 1)))
        if op == "flip" and data:
            data[pos] = draw(st.integers(0, 255))
        elif op == "insert":
            data[pos:pos] = draw(st.binary(min_size=1, max_size=8))
        elif op == "delete" and data:
            del data[pos: pos + draw(st.integers(1, 8))]
        elif op == "truncate":
            del data[pos:]
    return bytes(data)


def grids(chars: str):
    return st.integers(1, 5).flatmap(lambda w: st.lists(
        st.text(alphabet=chars, min_size=w, max_size=w), min_size=1, max_size=5))


def check(reader, path: Path, **kw) -> None:
    try:
        m = reader(path, **kw)
    except MapError as e:
        assert str(path.name) in str(e) and len(str(e)) < 2000
    else:
        assert isinstance(m, MapData) and m.obstacle.ndim == 2


# ---------------------------------------------------------------------- text and Moving AI
text_files = grids("#@.?SG123456789").flatmap(lambda rows: st.sampled_from([
    "", "# resolution: 0.5\n", "# origin: 1 2\n", "# resolution: nan\n", "# resolutoin: 1\n"]).map(
    lambda head: (head + "\n".join(rows) + "\n").encode()))




movingai_files = grids(".@TGSWO").flatmap(lambda rows: st.sampled_from(["octile", "grid", ""]).map(
    lambda kind: (f"type {kind}\nheight {len(rows)}\nwidth {len(rows[0])}\nmap\n"
                  + "\n".join(rows) + "\n").encode()))




# ---------------------------------------------------------------------- images and Nav2
def _image_bytes(arr: np.ndarray, fmt: str, mode: str) -> bytes:
    from PIL import Image

    a = arr.astype(np.uint8)
    if mode == "RGBA":
        a = np.stack([a, a, a, 255 - a], axis=-1)
    elif mode == "LA":
        a = np.stack([a, 255 - a], axis=-1)
    buf = io.BytesIO()
    Image.fromarray(a, mode=mode if mode != "L" else None).save(buf, format=fmt)
    return buf.getvalue()


small_arrays = st.tuples(st.integers(1, 5), st.integers(1, 5), st.integers(0, 2**32 - 1)).map(
    lambda t: np.random.default_rng(t[2]).integers(0, 256, (t[0], t[1])))
image_files = st.tuples(small_arrays, st.sampled_from([("PNG", "L"), ("PNG", "RGBA"), ("PNG", "LA"),
                                                       ("PPM", "L"), ("BMP", "L")])).map(
    lambda t: _image_bytes(t[0], *t[1]))




yaml_values = st.sampled_from(["0.05", "-1", "nan", "1e400", "[1, 2]", "'x'", "true", "{a: 1}", "*a",
                               "&a [1, 2, 3]", "!!binary aGk=", "2001-12-14", "0x1F", "~", ""])
nav2_yaml = st.tuples(st.sampled_from(["n.pgm", "missing.pgm", "''", "[n.pgm]", "/", "n.pgm\x00"]),
                      yaml_values, st.sampled_from(["[0, 0, 0]", "[0, 0]", "[0, 0, 0.5]", "[a, b, c]"]),
                      yaml_values, yaml_values, st.sampled_from(["0", "1", "2", "x", "true"]),
                      st.sampled_from(["", "mode: trinary\n", "mode: scale\n", "mode: raw\n", "mode: [x]\n"])
                      ).map(lambda t: (f"image: {t[0]}\nresolution: {t[1]}\norigin: {t[2]}\noccupied_thresh: "
                                       f"{t[3]}\nfree_thresh: {t[4]}\nnegate: {t[5]}\n{t[6]}").encode())
nav2_good = st.just(b"image: n.pgm\nresolution: 0.1\norigin: [0, 0, 0]\noccupied_thresh: 0.65\n"
                    b"free_thresh: 0.196\nnegate: 0\n")


@FUZZ
@given(mutated(st.one_of(nav2_yaml, nav2_good)), mutated(image_files))
def test_fuzz_nav2(yaml_bytes, image):
    p = DIR / "n.yaml"
    p.write_bytes(yaml_bytes)
    (DIR / "n.pgm").write_bytes(image)
    check(read_nav2, p)


# ---------------------------------------------------------------------- NumPy
dtypes = st.sampled_from(["?", "u1", "i4", "<f8", ">f4", "i8", "U3", "c8", "O"])


def _npy_bytes(arr, dtype) -> bytes:
    buf = io.BytesIO()
    a = arr.astype(dtype) if dtype != "O" else arr.astype(object)
    np.lib.format.write_array(buf, a % 2 if dtype not in ("U3", "O", "c8") else a, allow_pickle=True)
    return buf.getvalue()


npy_files = st.tuples(small_arrays, dtypes).map(lambda t: _npy_bytes(t[0], t[1]))




def _npz_bytes(arr, keys, dtype) -> bytes:
    ob = arr % 2
    vals = {"obstacle": ob.astype(dtype), "goal": (1 - ob), "unknown": np.zeros_like(ob, bool),
            "resolution": np.array(0.5), "origin": np.array([1.0, 2.0]), "starts": np.array([[0.0, 0.0]]),
            "extra": np.array([1])}
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: vals[k] for k in keys})
    return buf.getvalue()


npz_files = st.tuples(small_arrays, st.sets(st.sampled_from(
    ["obstacle", "goal", "unknown", "resolution", "origin", "starts", "extra"]), min_size=1),
    st.sampled_from(["?", "u1", "f8"])).map(lambda t: _npz_bytes(t[0], sorted(t[1]), t[2]))


ONE_FILE = {"text": (read_text, "t.txt", text_files), "movingai": (read_movingai, "m.map", movingai_files),
            "image": (read_image, "i.png", image_files), "npy": (read_npy, "a.npy", npy_files),
            "npz": (read_npz, "a.npz", npz_files)}


@pytest.mark.parametrize("fmt", sorted(ONE_FILE))
def test_fuzz_one_file_readers(fmt):
    reader, name, files = ONE_FILE[fmt]

    @FUZZ
    @given(mutated(files))
    def run(data):
        p = DIR / name
        p.write_bytes(data)
        check(reader, p)

    run()


def test_fuzz_settings_are_derandomized_and_large_enough():
    assert FUZZ.derandomize and FUZZ.max_examples == EXAMPLES
    if "HJBPLAN_FUZZ_EXAMPLES" not in os.environ:
        assert EXAMPLES >= 2000


@pytest.fixture(scope="module", autouse=True)
def _cleanup():
    yield
    for p in DIR.iterdir():
        p.unlink()
    DIR.rmdir()
