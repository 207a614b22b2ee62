"""End to end in headless Chromium: click a start, move σ from 0 to ∞, upload, export.

The expected paths are the library's (``solve_hjb`` / ``solve_harmonic`` + ``descend``) and the
command line's (``hjbplan plan``) on the same input: the page must show and export what they give.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from hjbplan import descend, solve_harmonic, solve_hjb
from hjbplan.experiments.paper_maze import goal_names, paper_maze

from .conftest import ROOT

TO_PAGE = """([x, y]) => { const pv = Bokeh.index.all_views().find(v => v.model.name === 'map');
  const r = pv.canvas_view.el.getBoundingClientRect();
  return [r.left + pv.frame.x_scale.compute(x), r.top + pv.frame.y_scale.compute(y)]; }"""


def _text(page, testid: str) -> str:
    return page.get_by_test_id(testid).text_content()


def _click_start(page, x: float, y: float) -> tuple[float, float]:
    page.mouse.click(*page.evaluate(TO_PAGE, [x, y]))
    page.get_by_test_id("outcome").wait_for(timeout=20_000)
    sx, sy = (float(v) for v in _text(page, "start").split(","))
    return sx, sy


def _wait_sigma(page, label: str) -> None:
    # a σ whose solver path the server has not compiled yet (cold numba cache) waits for the JIT
    page.get_by_test_id("sigma").filter(has_text=label).wait_for(state="attached", timeout=60_000)
    page.get_by_test_id("outcome").wait_for(timeout=60_000)


def _drag_sigma_to_end(page) -> None:
    handle = page.locator(".hjb-sigma .noUi-handle")
    base = page.locator(".hjb-sigma .noUi-base").bounding_box()
    h = handle.bounding_box()
    page.mouse.move(h["x"] + h["width"] / 2, h["y"] + h["height"] / 2)
    page.mouse.down()
    page.mouse.move(base["x"] + base["width"] + 30, h["y"] + h["height"] / 2, steps=12)
    page.mouse.up()


def _expected(sol, start):
    tr = descend(sol, np.asarray([start]))
    names = goal_names(sol.world)
    label = tr.labels[0]
    return f"{label} ({names[int(label.split()[1])]})", float(tr.length[0])


def test_sigma_zero_to_infinity_switches_goal(page, artifacts):
    world = paper_maze()
    start = _click_start(page, 20.0, 45.0)
    assert world.free[tuple(world.nearest_node(start))]
    label0, len0 = _expected(solve_hjb(world, sigma=0.0, gamma=0.95), start)
    assert label0.endswith("(G1)")          # σ = 0: through the corridor to the far goal
    assert _text(page, "outcome") == label0
    assert float(_text(page, "length")) == pytest.approx(len0, abs=1e-4)
    page.screenshot(path=str(artifacts / "sigma0.png"))

    _drag_sigma_to_end(page)
    _wait_sigma(page, "∞")
    label_inf, len_inf = _expected(solve_harmonic(world), start)
    assert label_inf.endswith("(G2)")       # harmonic limit: the near goal
    assert _text(page, "outcome") == label_inf
    assert float(_text(page, "length")) == pytest.approx(len_inf, abs=1e-4)
    assert _text(page, "start") == f"{start[0]!r},{start[1]!r}"
    page.screenshot(path=str(artifacts / "sigma_inf.png"))


def _plan(tmp_path, *args):
    return subprocess.run([sys.executable, "-m", "hjbplan", "plan", *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)


def test_bad_upload_shows_the_cli_message(page, tmp_path, artifacts):
    bad = tmp_path / "bad.map"
    bad.write_text("type octile\nheight 3\nwidth two\nmap\n...\n...\n...\n")
    page.locator("input[type=file]").set_input_files(str(bad))
    page.get_by_test_id("error").wait_for(timeout=20_000)
    cli = _plan(tmp_path, "bad.map", "--start", "1,1", "--out", "p.csv")
    assert cli.returncode == 3
    assert cli.stderr.strip().startswith("hjbplan: error: map file 'bad.map'")
    assert _text(page, "error") == cli.stderr.strip()
    page.screenshot(path=str(artifacts / "bad_upload.png"))


def _download(page, button: str, dest):
    with page.expect_download(timeout=20_000) as d:
        page.get_by_role("button", name=button).click()
    d.value.save_as(str(dest))
    return dest


def test_export_matches_hjbplan_plan(page, tmp_path):
    start = _click_start(page, 30.0, 40.0)
    csv = _download(page, "path CSV", tmp_path / "page.csv").read_text()
    summary = json.loads(_download(page, "summary JSON", tmp_path / "page.json").read_text())
    png = _download(page, "picture PNG", tmp_path / "page.png").read_bytes()
    cli = _plan(tmp_path, "paper-maze", "--start", f"{start[0]!r},{start[1]!r}", "--sigma", "0",
                "--out", "cli.csv", "--json", "cli.json")
    assert cli.returncode == 0, cli.stderr
    assert csv == (tmp_path / "cli.csv").read_text()
    ref = json.loads((tmp_path / "cli.json").read_text())
    assert list(summary) == list(ref)
    for k in ("solve_time",):
        summary.pop(k), ref.pop(k)
    assert summary == ref
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert ROOT.exists()


def test_websocket_from_a_foreign_origin_is_refused(maze_server):
    import http.client
    from urllib.parse import urlsplit

    u = urlsplit(maze_server.url)
    codes = {}
    for origin in ("http://evil.example", f"http://127.0.0.1:{u.port}"):
        conn = http.client.HTTPConnection(u.hostname, u.port, timeout=10)
        conn.request("GET", "/ws", headers={"Origin": origin, "Connection": "Upgrade", "Upgrade": "websocket",
                                            "Sec-WebSocket-Version": "13",
                                            "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ=="})
        codes[origin] = conn.getresponse().status
        conn.close()
    assert codes["http://evil.example"] == 403
    assert codes[f"http://127.0.0.1:{u.port}"] != 403
