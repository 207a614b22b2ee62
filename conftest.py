"""Collection rules for the doctests of the installed package (``--doctest-modules`` over
``hjbplan/``, see ``[tool.pytest.ini_options]`` in pyproject.toml): modules that import an optional
extra at import time are collected only where that extra is installed."""

import importlib.util
from pathlib import Path

_ROOT = Path(__file__).parent
collect_ignore = []
if importlib.util.find_spec("numba") is None:  # the [fast] extra: modules that import numba unguarded
    collect_ignore += [
        str(p.relative_to(_ROOT)) for p in sorted(_ROOT.glob("hjbplan/**/*.py"))
        if any(line.startswith(("import numba", "from numba")) for line in p.read_text("utf-8").splitlines())
    ]
