"""The package layout: old flat module paths still import (with a DeprecationWarning) and resolve
to the very module at the new path; the CLI lists user commands only."""

import importlib
import subprocess
import sys

import pytest

from hjbplan._compat import MOVED


@pytest.mark.parametrize("old", sorted(MOVED))
def test_old_module_path_warns_and_is_the_new_module(old):
    code = (
        "import importlib, warnings, sys\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        f"    old = importlib.import_module({old!r})\n"
        f"new = importlib.import_module({MOVED[old]!r})\n"
        "assert old is new, (old, new)\n"
        f"assert new.__spec__.name == {MOVED[old]!r}, new.__spec__.name\n"
        "assert any(issubclass(x.category, DeprecationWarning) for x in w), [str(x.message) for x in w]\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_new_paths_import_without_warning():
    with __import__("warnings").catch_warnings():
        __import__("warnings").simplefilter("error")
        for new in MOVED.values():
            importlib.import_module(new)


def test_help_lists_user_commands_only():
    from hjbplan.cli import build_parser

    text = build_parser().format_help()
    assert "bench" not in text
    for cmd in ("plan", "solve", "plot", "figure2", "convergence"):
        assert cmd in text
