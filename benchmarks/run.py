"""Run the issue-5 benchmark and write docs/benchmarks.md (same options as ``python -m benchmarks.bench``).

    python -m benchmarks.run              # the full run (about 25 minutes on 2 cores)
    python -m benchmarks.run --quick         # 256² and 512² only, one repetition
    python -m benchmarks.run --sizes 256,1024 --families maze

See benchmarks/README.md for what is measured and how.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from benchmarks.bench import main

if __name__ == "__main__":
    argv = sys.argv[1:]
    root = Path(__file__).resolve().parent.parent
    if "--out" not in argv:
        argv += ["--out", os.path.relpath(root / "docs" / "benchmarks.md")]
    if "--json" not in argv:
        argv += ["--json", os.path.relpath(root / "benchmarks" / "results.json")]
    raise SystemExit(main(argv))
