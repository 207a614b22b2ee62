"""Collection rules for the doctests of the installed package (``--doctest-modules`` over
``hjbplan/``, see ``[tool.pytest.ini_options]`` in pyproject.toml): modules that import an optional
extra at import time are collected only where that extra is installed."""

import importlib.util

collect_ignore = []
if importlib.util.find_spec("numba") is None:  # the [fast] extra: numba kernels
    collect_ignore += ["hjbplan/solvers/_mg_kernels.py", "hjbplan/solvers/_mg_order_kernels.py"]
