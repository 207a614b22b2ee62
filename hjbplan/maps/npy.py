"""NumPy masks: ``.npy`` (one boolean obstacle array) and ``.npz`` (named arrays).

Arrays use the project's convention: axis 0 = y with **row 0 = smallest y**, axis 1 = x (no flip
on reading or writing).

``.npy``: a 2-D array, boolean or 0/1 numbers; True/1 = obstacle.

``.npz`` keys:

* ``obstacle`` (required): 2-D mask as above;
* ``goal`` (optional): boolean mask or non-negative integer labels (0 = no goal), same shape, never
  on obstacles;
* ``unknown`` (optional): boolean mask of unknown cells (obstacles unless ``unknown="free"``);
* ``resolution`` (optional): one number, metres per cell (default 1);
* ``origin`` (optional): two numbers, world (x, y) of node (0, 0) = the lower-left cell's centre;
* ``starts`` (optional): array ``(k, 2)`` of start points (x, y) in metres.

Other keys are ignored (their names go to ``meta["extra_keys"]``), so a saved solution that also
holds these keys reads as its map. Nothing is unpickled, and every array's header (shape, dtype)
is checked against the memory budget before its data is read.
"""

from __future__ import annotations

import ast
import io
import math
import os
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Literal

import numpy as np
from numpy.typing import NDArray

from .._validate import quote
from ..atomic import atomic_write
from ..memory import ENV_CAP, human_bytes
from ..world import as_mask
from .base import (
    DEFAULT_MAX_BYTES,
    MapData,
    apply_unknown,
    check_options,
    effective_budget,
    override,
    regular_file_size,
)
from .errors import MapError

__all__ = ["read_npy", "read_npz", "write_npy", "write_npz"]

_MAX_MEMBERS = 1024
_KINDS = "biuf"


_MAGIC = b"\x93NUMPY"
_MAX_HEADER = 64 * 1024  # NumPy writes a few hundred bytes; refuse a lying length unread


def _read_header(fh: IO[bytes], path: Path, field: str) -> tuple[tuple[int, ...], bool, np.dtype]:
    """Parse a ``.npy`` header of format 1.0, 2.0 or 3.0 (NEP 1) without NumPy private functions:
    magic, version, little-endian header length (2 bytes in 1.0, 4 in 2.0/3.0), then a Python
    literal dict ``{'descr', 'fortran_order', 'shape'}`` (latin-1 in 1.0/2.0, UTF-8 in 3.0)."""

    def bad(problem: str) -> MapError:
        return MapError(path, f"is not a valid .npy array ({problem})", field=field)

    head = fh.read(8)
    if len(head) < 8 or head[:6] != _MAGIC:
        raise bad("no .npy magic number; write it with numpy.save")
    major, minor = head[6], head[7]
    if (major, minor) not in ((1, 0), (2, 0), (3, 0)):
        raise bad(f"format version {major}.{minor}; this reader knows 1.0, 2.0 and 3.0")
    nlen = 2 if major == 1 else 4
    raw_len = fh.read(nlen)
    if len(raw_len) != nlen:
        raise bad("truncated header")
    hlen = int.from_bytes(raw_len, "little")
    if hlen > _MAX_HEADER:
        raise bad(f"a header of {hlen} bytes; NumPy writes a few hundred")
    raw = fh.read(hlen)
    if len(raw) != hlen:
        raise bad(f"truncated header: {len(raw)} of {hlen} bytes")
    try:
        text = raw.decode("utf-8" if major == 3 else "latin-1")
        d = ast.literal_eval(text)
    except (UnicodeDecodeError, ValueError, SyntaxError, MemoryError, RecursionError, TypeError):
        raise bad("the header is not a Python literal dict") from None
    if not isinstance(d, dict) or set(d) != {"descr", "fortran_order", "shape"}:
        raise bad(f"the header must hold exactly descr, fortran_order and shape; got {quote(d)}")
    descr, fortran, shape = d["descr"], d["fortran_order"], d["shape"]
    if not isinstance(fortran, bool):
        raise bad(f"fortran_order must be True or False; got {quote(fortran)}")
    if not (isinstance(shape, tuple) and len(shape) <= 32
            and all(isinstance(n, int) and not isinstance(n, bool) for n in shape)):
        raise bad(f"shape must be a tuple of integers; got {quote(shape)}")
    if not isinstance(descr, str) or len(descr) > 16:
        raise MapError(path, f"'{field}' has dtype {quote(descr)}; give booleans or numbers", field=field)
    try:
        dtype = np.dtype(descr)
    except (TypeError, ValueError):
        raise bad(f"unknown dtype {quote(descr)}") from None
    return tuple(shape), fortran, dtype


def _read_array(
    fh: IO[bytes],
    path: Path,
    field: str,
    max_bytes: int,
    *,
    ndim: int | None = None,
    max_size: int | None = None,
    unicode: bool = False,
) -> NDArray:
    shape, fortran, dtype = _read_header(fh, path, field)
    kinds = _KINDS + ("U" if unicode else "")
    if dtype.hasobject or dtype.kind not in kinds or dtype.fields is not None or dtype.subdtype:
        raise MapError(path, f"'{field}' has dtype {dtype}; give booleans or numbers", field=field)
    if any(n < 0 for n in shape):
        raise MapError(path, f"'{field}' has a negative dimension in shape {shape}", field=field)
    if ndim is not None and len(shape) != ndim:
        raise MapError(path, f"'{field}' must be a {ndim}-D array; got shape {shape}", field=field)
    count = math.prod(shape)
    if max_size is not None and count > max_size:
        raise MapError(
            path, f"'{field}' must hold at most {max_size} values; got shape {shape}", field=field
        )
    need = count * (dtype.itemsize + 3)
    limit = effective_budget(max_bytes)
    if need > limit:
        raise MapError(
            path,
            f"'{field}' of shape {shape} needs about {human_bytes(need)} to load, more than the "
            f"budget of {human_bytes(limit)} (max_bytes, free memory, ulimit -v, cgroup limit or "
            f"{ENV_CAP}); crop or downsample it, or raise the limit",
            field=field,
        )
    nbytes = count * dtype.itemsize
    data = fh.read(nbytes)
    if len(data) != nbytes:
        raise MapError(
            path, f"'{field}' is truncated: {len(data)} of {nbytes} data bytes", field=field
        )
    arr = np.frombuffer(data, dtype=dtype)
    return arr.reshape(shape, order="F" if fortran else "C")


def _mask(path: Path, a: NDArray, field: str) -> NDArray[np.bool_]:
    try:
        return as_mask(f"'{field}'", a)
    except ValueError as e:
        raise MapError(path, str(e), field=field) from None


def _check_2d(path: Path, a: NDArray, field: str) -> None:
    if 0 in a.shape:
        raise MapError(
            path, f"'{field}' is empty (shape {a.shape}); give at least one cell", field=field
        )


def _open(path: Path):
    try:
        return open(path, "rb")
    except OSError as e:
        raise MapError(path, f"cannot be read ({e.strerror or e})") from None


def read_npy(
    path: str | os.PathLike[str],
    *,
    resolution: float | None = None,
    origin: Sequence[float] | None = None,
    unknown: Literal["obstacle", "free"] = "obstacle",
    max_bytes: int = DEFAULT_MAX_BYTES,
) -> MapData:
    """Read a ``.npy`` obstacle mask (2-D, boolean or 0/1, row 0 = smallest y).

    ``resolution`` (default 1 m) and ``origin`` (default (0, 0)) place it in the world;
    ``unknown`` is accepted for a uniform interface (the format has no unknown cells).
    """
    check_options(unknown, max_bytes, resolution, origin)
    path = Path(os.fspath(path))
    regular_file_size(path)
    with _open(path) as fh:
        a = _read_array(fh, path, "obstacle", max_bytes, ndim=2)
    _check_2d(path, a, "obstacle")
    ob = _mask(path, a, "obstacle")
    res, org = override(resolution, origin, 1.0, (0.0, 0.0))
    return MapData(ob, resolution=res, origin=org, source=str(path), meta=dict(format="npy"))


def read_npz(
    path: str | os.PathLike[str],
    *,
    resolution: float | None = None,
    origin: Sequence[float] | None = None,
    unknown: Literal["obstacle", "free"] = "obstacle",
    max_bytes: int = DEFAULT_MAX_BYTES,
) -> MapData:
    """Read a ``.npz`` map (keys in the module docstring). Options override the file's values."""
    check_options(unknown, max_bytes, resolution, origin)
    path = Path(os.fspath(path))
    regular_file_size(path)
    keys = {"obstacle": (2, None), "goal": (2, None), "unknown": (2, None),
            "resolution": (None, 1), "origin": (None, 2), "starts": (2, 2 * 100_000)}
    arrays, extra = _read_members(path, keys, ("obstacle",), max_bytes, ())
    ob_raw = arrays["obstacle"]
    _check_2d(path, ob_raw, "obstacle")
    occupied = _mask(path, ob_raw, "obstacle")
    shape = occupied.shape
    unk = None
    if "unknown" in arrays:
        if arrays["unknown"].shape != shape:
            raise MapError(
                path,
                f"'unknown' has shape {arrays['unknown'].shape}, not the obstacle shape {shape}",
                field="unknown",
            )
        unk = _mask(path, arrays["unknown"], "unknown")
    labels = None
    if "goal" in arrays:
        g = arrays["goal"]
        if g.shape != shape:
            raise MapError(
                path, f"'goal' has shape {g.shape}, not the obstacle shape {shape}", field="goal"
            )
        if g.dtype == np.bool_:
            labels = g.astype(np.int32)
        else:
            with np.errstate(invalid="ignore"):
                ok = (
                    (g >= 0) & (g == np.floor(g)) & (g <= 2**31 - 1)
                    if g.dtype.kind == "f"
                    else (g >= 0) & (g <= 2**31 - 1)
                )
            if not ok.all():
                raise MapError(
                    path,
                    "'goal' must be a boolean mask or labels 0, 1, 2, ... (0 = no goal)",
                    field="goal",
                )
            labels = g.astype(np.int32)
        obstacle_now = apply_unknown(occupied, unk, unknown)
        clash = (labels > 0) & obstacle_now
        if clash.any():
            r, c = (int(v) for v in np.argwhere(clash)[0])
            raise MapError(
                path,
                f"'goal' marks {int(clash.sum())} obstacle cell(s) (first at row "
                f"{r}, column {c}); a cell is a goal or an obstacle",
                field="goal",
            )
    file_res = 1.0
    if "resolution" in arrays:
        r = arrays["resolution"].ravel()
        v = float(r[0]) if r.size == 1 and r.dtype != np.bool_ else math.nan
        if not (math.isfinite(v) and v > 0):
            raise MapError(
                path,
                f"'resolution' must be one finite number > 0 (metres per cell); got {r.tolist()}",
                field="resolution",
            )
        file_res = v
    file_org: tuple[float, ...] = (0.0, 0.0)
    if "origin" in arrays:
        o = arrays["origin"].ravel()
        if o.size != 2 or o.dtype == np.bool_ or not np.isfinite(o.astype(float)).all():
            raise MapError(
                path,
                f"'origin' must be two finite numbers (x, y); got {o.tolist()}",
                field="origin",
            )
        file_org = tuple(float(v) for v in o)
    starts: tuple[tuple[float, float], ...] = ()
    if "starts" in arrays:
        s = arrays["starts"]
        if (
            s.ndim != 2
            or s.shape[1] != 2
            or s.dtype == np.bool_
            or not np.isfinite(s.astype(float)).all()
        ):
            raise MapError(
                path,
                f"'starts' must be a (k, 2) array of finite (x, y) points; got shape {s.shape}",
                field="starts",
            )
        starts = tuple((float(x), float(y)) for x, y in s)
    res, org = override(resolution, origin, file_res, file_org)
    return MapData(
        apply_unknown(occupied, unk, unknown),
        resolution=res,
        origin=org,
        unknown=unk,
        goal_labels=labels,
        starts=starts,
        source=str(path),
        meta=dict(format="npz", extra_keys=extra),
    )


def read_npz_arrays(
    path: str | os.PathLike[str],
    keys: dict[str, tuple[int | None, int | None]],
    *,
    required: Sequence[str] = (),
    allow_unicode: Sequence[str] = (),
    max_bytes: int = DEFAULT_MAX_BYTES,
) -> dict[str, NDArray]:
    """Named arrays of any ``.npz`` with the map reader's guards: a regular file, at most 1024
    members, every header checked (dtype, dimensions, size) against the memory budget before its
    data is decompressed, nothing unpickled. Used for saved fields (``hjbplan plot``).

    ``keys``: name -> (required number of dimensions or None, largest size or None). Raises
    :class:`MapError` for anything else (missing required key, truncated or corrupt data).
    """
    path = Path(os.fspath(path))
    return _read_members(path, keys, tuple(required), max_bytes, tuple(allow_unicode))[0]


def _read_members(path: Path, keys, required, max_bytes, allow_unicode):
    regular_file_size(path)
    arrays: dict[str, NDArray] = {}
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
            if len(infos) > _MAX_MEMBERS:
                raise MapError(path, f"holds {len(infos)} arrays; a map .npz holds a handful")
            names = {i.filename: i for i in infos}
            for key in required:
                if f"{key}.npy" not in names:
                    have = sorted(n.removesuffix(".npy") for n in names)[:10]
                    raise MapError(
                        path,
                        f"has no {key!r} array (keys: {quote(have)}); save it as "
                        f"np.savez(path, {key}=..., ...)",
                        field=key,
                    )
            extra = tuple(sorted(n.removesuffix(".npy") for n in names
                                 if n.removesuffix(".npy") not in keys))
            budget = effective_budget(max_bytes)
            for key, (ndim, max_size) in keys.items():
                info = names.get(f"{key}.npy")
                if info is None:
                    continue
                with zf.open(info) as fh:
                    arrays[key] = _read_array(fh, path, key, budget, ndim=ndim, max_size=max_size,
                                              unicode=key in allow_unicode)
                budget -= arrays[key].nbytes
    except MapError:
        raise
    except zipfile.BadZipFile:
        raise MapError(path, "is not a valid .npz (zip) file; write it with numpy.savez") from None
    except Exception as e:  # noqa: BLE001 - zlib.error, EOFError, NotImplementedError, ...
        raise MapError(
            path,
            f"cannot be read as .npz ({type(e).__name__}: {str(e)[:80]}); the file is corrupt or "
            "truncated",
        ) from None
    return arrays, extra


def write_npy(path: str | os.PathLike[str], map_: MapData) -> None:
    """Write the obstacle mask alone as a boolean ``.npy`` (row 0 = smallest y)."""
    with atomic_write(path, "wb") as f:
        np.lib.format.write_array(f, np.ascontiguousarray(map_.obstacle), allow_pickle=False)


def write_npz(path: str | os.PathLike[str], map_: MapData) -> None:
    """Write a map as ``.npz`` with the keys of the module docstring (deterministic bytes).

    ``obstacle``, ``resolution`` and ``origin`` always; ``unknown``, ``goal`` (from
    ``map_.goal_labels``) and ``starts`` when the map has them.
    """
    arrays: dict[str, NDArray] = {
        "obstacle": np.ascontiguousarray(map_.obstacle),
        "resolution": np.array(map_.resolution),
        "origin": np.array(map_.origin, dtype=float),
    }
    if map_.unknown is not None:
        arrays["unknown"] = np.ascontiguousarray(map_.unknown)
    if map_.goal_labels is not None:
        arrays["goal"] = np.ascontiguousarray(map_.goal_labels)
    if map_.starts:
        arrays["starts"] = np.array(map_.starts, dtype=float).reshape(-1, 2)
    with atomic_write(path, "wb") as f:
        with zipfile.ZipFile(f, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for key, arr in arrays.items():
                buf = io.BytesIO()
                np.lib.format.write_array(buf, arr, allow_pickle=False)
                info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, buf.getvalue())
