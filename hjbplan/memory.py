"""Memory: how much a solve needs, how much the process may use, and the guard between them.

One budget for every consumer: :func:`memory_budget` is the smallest of

* the memory the machine has available now (``MemAvailable`` in ``/proc/meminfo``),
* the headroom left under the process's address-space limit (``RLIMIT_AS``, as set by
  ``ulimit -v`` or ``prlimit``),
* the headroom left in the process's cgroup (v2 ``memory.max − memory.current``, or v1
  ``memory.limit_in_bytes − memory.usage_in_bytes``),
* a user cap: the ``cap`` argument, else the environment variable ``HJBPLAN_MAX_BYTES``
  (a byte count, e.g. ``HJBPLAN_MAX_BYTES=500000000``).

The map readers check a file's declared size against it **before decoding** (a small compressed
file that would decode to a huge map is refused unread), and the numerical core calls
:func:`check_memory` before it allocates, so a grid too large for the machine is refused with a
:class:`MemoryError` that says what to do, not by the OOM killer.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

__all__ = ["BYTES_PER_CELL", "BYTES_PER_CELL_PLAIN", "ENV_CAP", "bytes_per_cell", "available_bytes",
           "memory_budget", "check_memory", "human_bytes"]

#: Memory per grid cell that a solve adds to the process (peak RSS over the RSS before it), measured
#: on the scaled paper maze at γ = 0.99 with int32 stencil indices: policy iteration (σ > 0) 247–267 B
#: at 1020² (σ = 0.5 the most; 417–451 B before policy iteration stopped keeping five (m, 2n)
#: float64 arrays) and 266 B at 720², harmonic 306 B at 1020² and 272 B at 4080² (199 B at 720²
#: since the red–black fine level), the σ = 0 ordered pass 36 B at 1020² and 37 B at 4080² (the
#: pass, its check, value and policy); with ~30 % margin. The map and the interpreter are already
#: resident and not counted. Scaled by n/2 in n-D.
BYTES_PER_CELL = {"hjb": 350, "harmonic": 400, "sigma0": 50}

#: The same without numba (the plain install): the σ = 0 pass runs on heapq and the linear solves on
#: pyamg, measured at 456 B (σ = 0) and 450 B (harmonic) per cell on the 720² maze; policy iteration
#: at σ = 0.5 834 B per free cell there (pyamg's Ruge–Stüben hierarchy of the nonsymmetric
#: evaluation matrix and GMRES's up to 101 Householder vectors; σ = 1 414 B, σ = 50 216 B): the
#: earlier all-planner figure of 700 B was below it.
BYTES_PER_CELL_PLAIN = {"hjb": 1100, "harmonic": 600, "sigma0": 600}


def bytes_per_cell(planner: str) -> int:
    """The estimate :func:`check_memory` uses for ``planner`` with the installed backend (2-D)."""
    import importlib.util

    fast = importlib.util.find_spec("numba") is not None
    return (BYTES_PER_CELL if fast else BYTES_PER_CELL_PLAIN)[planner]

ENV_CAP = "HJBPLAN_MAX_BYTES"
"""Environment variable holding the user's memory cap in bytes (optional)."""


def _read_int(path: str | Path) -> int | None:
    try:
        text = Path(path).read_text().split()[0]
    except (OSError, IndexError):
        return None
    try:
        return int(text)
    except ValueError:  # "max" (no limit)
        return None


def available_bytes() -> int | None:
    """``MemAvailable`` of ``/proc/meminfo`` in bytes (None where it cannot be read)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _rlimit_headroom() -> int | None:
    try:
        import resource
    except ImportError:  # pragma: no cover - not on Windows
        return None
    soft, _hard = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY or soft < 0:
        return None
    used = None
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    used = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    return max(0, soft - (used or 0))


def _cgroup_headroom() -> int | None:
    try:
        lines = Path("/proc/self/cgroup").read_text().splitlines()
    except OSError:
        return None
    best = None
    for line in lines:
        parts = line.split(":", 2)
        if len(parts) != 3:
            continue
        _, controllers, rel = parts
        rel = rel.lstrip("/")
        if controllers == "":  # cgroup v2
            base = Path("/sys/fs/cgroup") / rel
            limit, used = _read_int(base / "memory.max"), _read_int(base / "memory.current")
        elif "memory" in controllers.split(","):  # cgroup v1 (the mount shows the own group)
            base = Path("/sys/fs/cgroup/memory")
            limit = _read_int(base / "memory.limit_in_bytes")
            used = _read_int(base / "memory.usage_in_bytes")
        else:
            continue
        if limit is None or limit >= 2**62:  # no limit
            continue
        head = max(0, limit - (used or 0))
        best = head if best is None else min(best, head)
    return best


def _user_cap(cap: int | None) -> int | None:
    if cap is not None:
        return int(cap)
    text = os.environ.get(ENV_CAP, "").strip()
    if not text:
        return None
    try:
        v = int(float(text))
    except (ValueError, OverflowError):
        raise ValueError(f"{ENV_CAP} must be a byte count such as 2000000000; got {text[:40]!r}") from None
    if v <= 0:
        raise ValueError(f"{ENV_CAP} must be a positive byte count; got {text[:40]!r}")
    return v


def memory_budget(cap: int | None = None) -> int | None:
    """Bytes this process may still allocate: the smallest of the limits in the module docstring.

    Parameters
    ----------
    cap : int, optional
        The user's cap in bytes; default the ``HJBPLAN_MAX_BYTES`` environment variable, if set.

    Returns
    -------
    int or None
        None where no limit can be read (non-Linux without a cap).

    >>> memory_budget(1000) <= 1000
    True
    """
    vals = [v for v in (_user_cap(cap), available_bytes(), _rlimit_headroom(), _cgroup_headroom())
            if v is not None]
    return min(vals) if vals else None


def check_memory(world, planner: str) -> None:
    """Refuse, before allocating, a solve that would not fit in :func:`memory_budget`.

    ``planner`` is a key of :data:`BYTES_PER_CELL` (``"hjb"``, ``"harmonic"``, ``"sigma0"``: the
    ordered σ = 0 pass); the estimate is the installed backend's (:func:`bytes_per_cell`). Raises
    MemoryError with the estimate and what to do; skipped where no limit can be read.
    """
    need = bytes_per_cell(planner) * max(world.ndim, 2) / 2 * float(np.prod(world.shape))
    have = memory_budget()
    if have is not None and need > have:
        raise MemoryError(
            f"the {world.shape} grid needs about {human_bytes(need)} to solve ({planner}) but only "
            f"{human_bytes(have)} is available; coarsen the map (a larger spacing), crop it, or run "
            "on a machine with more memory (the budget is the least of free memory, ulimit -v, the "
            f"cgroup limit and {ENV_CAP})")


def human_bytes(n: float) -> str:
    """``1536`` -> ``'1.5 KiB'``: a byte count for a message."""
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if n < 1024 or unit == "EiB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError("unreachable")  # pragma: no cover
