"""Fixtures of the browser tests: Debian's Chromium driven by Playwright, and a live ``hjbplan view``.

The browser is ``$HJBPLAN_CHROMIUM`` or ``chromium`` on the PATH, started through Playwright's
``executable_path`` (no browser download). When it or Playwright is missing the tests are skipped
with the reason, except under ``CI=true``, where that fails the run (``.ci/run`` installs it).
Screenshots go to ``test-artifacts/e2e/`` (ignored by git; ``$HJBPLAN_ARTIFACTS`` overrides).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

LAUNCH_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync"]
ROOT = Path(__file__).resolve().parents[2]


def _missing(reason: str):
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"{reason} (CI=true: the browser tests must run; .ci/install-browser.sh "
                    "installs Debian's chromium)", pytrace=False)
    pytest.skip(reason)


@pytest.fixture(scope="session")
def artifacts() -> Path:
    d = Path(os.environ.get("HJBPLAN_ARTIFACTS", ROOT / "test-artifacts")) / "e2e"
    d.mkdir(parents=True, exist_ok=True)
    return d


@pytest.fixture(scope="session")
def browser():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _missing('Playwright is not installed (pip install "hjbplan[viewer]")')
    try:
        import bokeh  # noqa: F401
    except ImportError:
        _missing('Bokeh is not installed (pip install "hjbplan[viewer]")')
    exe = os.environ.get("HJBPLAN_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    if not exe:
        _missing("no chromium on the PATH (apt-get install chromium, or set HJBPLAN_CHROMIUM)")
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=exe, args=LAUNCH_FLAGS)
        yield b
        b.close()


class Server:
    """``hjbplan view MAP --no-browser --port 0`` in a subprocess; ``url`` is what it printed."""

    def __init__(self, map_arg: str, *extra: str):
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen([sys.executable, "-m", "hjbplan", "view", map_arg, "--no-browser",
                                      "--port", "0", "-q", *extra], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
        self.url = self.proc.stdout.readline().strip()
        if not self.url.startswith("http://127.0.0.1:"):
            self.close()
            raise RuntimeError(f"hjbplan view did not start: {self.url!r} {self.proc.stderr.read()[:2000]}")

    def close(self):
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:  # pragma: no cover
            self.proc.kill()


@pytest.fixture(scope="module")
def maze_server():
    s = Server("paper-maze", "--no-ladder")
    yield s
    s.close()


@pytest.fixture
def page(browser, maze_server):
    ctx = browser.new_context(viewport={"width": 1180, "height": 720}, accept_downloads=True)
    pg = ctx.new_page()
    pg.goto(maze_server.url)
    pg.wait_for_selector("canvas", timeout=20_000)
    # the first picture is up. With a cold numba cache (a fresh venv, as in CI) the server compiles
    # the solver's kernels first: 37–39 s to the first picture on the idle 2-core machine, more
    # while the other pytest worker runs (a 30 s wait failed a CI run), hence 120 s
    pg.get_by_test_id("sigma").wait_for(state="attached", timeout=120_000)
    yield pg
    ctx.close()
