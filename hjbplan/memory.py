"""Memory: how much a solve needs, how much the process may use, and the guard between them.

The numerical core calls :func:`check_memory` before it allocates, so a grid too large for the
machine is refused with a :class:`MemoryError` that says what to do, not by the OOM killer.
"""

from __future__ import annotations

import numpy as np

from .world import World

__all__ = ["BYTES_PER_CELL", "available_bytes", "check_memory", "human_bytes"]


#: Peak memory per grid cell of a solve, measured on the scaled paper maze (docs/benchmarks.md:
#: 2040², γ = 0.99, peak RSS over cells: policy iteration ~550 B, harmonic ~390 B), with ~25 %
#: margin. Scaled by n/2 in n-D.
BYTES_PER_CELL = {"hjb": 700, "harmonic": 500}


def available_bytes() -> int | None:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def check_memory(world: World, planner: str) -> None:
    """Refuse, before allocating, a solve that would not fit in the memory available now.

    Raises MemoryError with the estimate and what to do. Skipped where the available memory
    cannot be read (non-Linux).
    """
    need = BYTES_PER_CELL[planner] * max(world.ndim, 2) / 2 * float(np.prod(world.shape))
    have = available_bytes()
    if have is not None and need > have:
        raise MemoryError(
            f"the {world.shape} grid needs about {human_bytes(need)} to solve ({planner}) but only "
            f"{human_bytes(have)} is available; coarsen the map (a larger spacing), crop it, or run on "
            "a machine with more memory")


def human_bytes(n: float) -> str:
    """``1536`` -> ``'1.5 KiB'``: a byte count for a message."""
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if n < 1024 or unit == "EiB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError("unreachable")  # pragma: no cover
