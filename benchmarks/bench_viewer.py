"""The viewer's latency: from a σ slider change to the updated picture, cold and cached.

A 256 × 256 map (the paper's Figure-2 maze scaled ×4 with δ = 1, padded with wall to 256²; the
``maze`` family of ``benchmarks/bench.py``) is served by ``hjbplan view MAP --no-ladder`` (so that
"cold" means a solve) and opened in headless Chromium through Playwright. A start is clicked in
the upper area; then for each σ ∈ {0, 0.5, 1, 50, ∞} the σ slider's model is set in the page (as a
drag does) and the time is taken in the page, from the change to the first animation frame after
the page shows the result of that request (the picture and the status arrive in one patch). The
first pass is cold (each σ solved on demand), the next passes are cached (best of ``--repeat``).

Run: ``python benchmarks/bench_viewer.py [--repeat 3] [--out docs/benchmarks_viewer.md]``.
Needs the ``viewer`` extra and Debian's ``chromium`` (``$HJBPLAN_CHROMIUM`` overrides). The numba
kernels are compiled by a warm-up solve at σ = 0.2 before timing. Targets: ≤ 1 s cold,
≤ 100 ms cached.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SIGMAS = (0.0, 0.5, 1.0, 50.0, math.inf)
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]

# set the slider's value as a drag would, then wait (in the page) for the result of that request
CHANGE = """async ([idx, label]) => {
  const doc = Bokeh.documents[0];
  const status = Bokeh.index.all_views().find(v => v.model.name === 'status');
  const q = (id) => status.el.shadowRoot.querySelector(`[data-testid=${id}]`);
  const seq0 = q('seq') ? q('seq').textContent : '';
  const t0 = performance.now();
  doc.get_model_by_name('sigma').value = idx;
  for (;;) {
    await new Promise(r => requestAnimationFrame(r));
    const s = q('seq'), g = q('sigma');
    if (s && g && s.textContent !== seq0 && g.textContent === label) break;
    if (performance.now() - t0 > 120000) return -1;
  }
  await new Promise(r => requestAnimationFrame(r));
  const t1 = performance.now() - t0;
  for (;;) {      // the flow lines follow the picture on a cold solve
    const f = q('flow');
    if (!f || f.textContent !== 'pending') break;
    await new Promise(r => requestAnimationFrame(r));
    if (performance.now() - t0 > 120000) return [t1, -1];
  }
  await new Promise(r => requestAnimationFrame(r));
  return [t1, performance.now() - t0];
}"""


def make_map(path: Path) -> None:
    from hjbplan.experiments.paper_maze import paper_maze
    from hjbplan.maps import MapData, write_map
    from hjbplan.problems.mapgen import scaled

    w = scaled(paper_maze(), 4, keep_spacing=True)          # 240², δ = 1
    pad = (256 - w.shape[0]) // 2
    ob = np.pad(w.obstacle, pad, constant_values=True)
    goal = np.pad(w.goal, pad, constant_values=False)
    labels = np.zeros(ob.shape, np.int32)
    labels[goal] = 1
    write_map(path, MapData(ob, resolution=1.0, origin=(0.0, 0.0), goal_labels=labels))


def _open(browser, url):
    page = browser.new_page(viewport={"width": 1180, "height": 800})
    page.goto(url)
    page.wait_for_selector("canvas", timeout=30_000)
    page.get_by_test_id("sigma").wait_for(state="attached", timeout=120_000)
    # a start in the upper area (x 96, y 180 m: above the wall across the map)
    xy = page.evaluate("""([x, y]) => { const pv = Bokeh.index.all_views().find(
        v => v.model.name === 'map'); const r = pv.canvas_view.el.getBoundingClientRect();
        return [r.left + pv.frame.x_scale.compute(x), r.top + pv.frame.y_scale.compute(y)]; }""",
                        [96.0, 180.0])
    page.mouse.click(*xy)
    page.get_by_test_id("outcome").wait_for(state="attached", timeout=60_000)
    return page


def run(repeat: int) -> tuple[dict, dict]:
    from playwright.sync_api import sync_playwright

    from hjbplan.viewer.session import SIGMA_LADDER, sigma_label

    tmp = Path(tempfile.mkdtemp(prefix="hjbplan-bench-viewer-"))
    make_map(tmp / "maze256.npz")
    # compile the numba kernels in this process's cache before the server solves anything
    subprocess.run([sys.executable, "-c", "import hjbplan; from hjbplan.experiments.paper_maze import "
                    "paper_maze; hjbplan.solve_hjb(paper_maze(), sigma=0.2, gamma=0.95)"], check=True)
    srv = subprocess.Popen([sys.executable, "-m", "hjbplan", "view", str(tmp / "maze256.npz"),
                            "--no-browser", "--port", "0", "-q", "--no-ladder"],
                           stdout=subprocess.PIPE, text=True)
    cold, cached = {}, {}
    try:
        url = srv.stdout.readline().strip()
        exe = os.environ.get("HJBPLAN_CHROMIUM") or shutil.which("chromium")
        with sync_playwright() as pw:
            b = pw.chromium.launch(executable_path=exe, args=FLAGS)
            # one page (one session, its own cache) opened at σ = ∞ times the finite σ cold, then
            # every σ cached; a second page opened at σ = 0 times ∞ cold
            page = _open(b, url + "?sigma=inf")
            for s in SIGMAS[:-1]:
                cold[s] = page.evaluate(CHANGE, [SIGMA_LADDER.index(s), sigma_label(s)])
            for _ in range(repeat):
                for s in SIGMAS:
                    away = SIGMAS[(SIGMAS.index(s) + 1) % len(SIGMAS)]    # step away: a real change
                    page.evaluate(CHANGE, [SIGMA_LADDER.index(away), sigma_label(away)])
                    t = page.evaluate(CHANGE, [SIGMA_LADDER.index(s), sigma_label(s)])
                    cached[s] = min(cached.get(s, (math.inf,)), t, key=lambda v: v[0])
            page.screenshot(path=str(tmp / "bench_viewer.png"))
            page2 = _open(b, url + "?sigma=0")
            cold[math.inf] = page2.evaluate(CHANGE, [SIGMA_LADDER.index(math.inf), sigma_label(math.inf)])
            b.close()
    finally:
        srv.terminate()
        srv.wait(timeout=10)
    return {s: cold[s] for s in SIGMAS}, cached, tmp / "maze256.npz"


def breakdown(path: Path) -> dict:
    """Server-side parts of a cold update, timed in this process (best of 2): solve, descent, flow."""
    from hjbplan.paths.planned import plan_path
    from hjbplan.viewer.app import load_source
    from hjbplan.viewer.session import Params, flow_lines, solve

    world = load_source(str(path))[0]
    out = {}
    for s in SIGMAS:
        best = [math.inf] * 3
        for _ in range(2):
            t0 = time.perf_counter()
            sol = solve(world, Params("hjb", s))
            t1 = time.perf_counter()
            plan_path(sol, (96.0, 180.0))
            t2 = time.perf_counter()
            flow_lines(sol)
            t3 = time.perf_counter()
            best = [min(a, b) for a, b in zip(best, (t1 - t0, t2 - t1, t3 - t2), strict=True)]
        out[s] = best
    return out


def report(cold: dict, cached: dict, repeat: int, load: str, parts: dict) -> str:
    import bokeh

    from hjbplan.viewer.session import sigma_label

    rows = [f"| σ | cold [ms] | cold, flow lines too [ms] | cached [ms] (best of {repeat}) | cold ≤ 1 s "
            "| cached ≤ 100 ms |", "|---|---:|---:|---:|:---:|:---:|"]
    for s in SIGMAS:
        (c, cf), h = cold[s], cached[s][1]
        rows.append(f"| {sigma_label(s)} | {c:.0f} | {cf:.0f} | {h:.0f} | {'met' if c <= 1000 else 'missed'} "
                    f"| {'met' if h <= 100 else 'missed'} |")
    rows += ["", "Server-side parts of a cold update on the same map, timed in the benchmark's process "
             "(best of 2): the rest of the cold time is the page's round trip, transfer and drawing.", "",
             "| σ | solve [ms] | descent [ms] | flow lines [ms] |", "|---|---:|---:|---:|"]
    for s in SIGMAS:
        a, b, c = parts[s]
        rows.append(f"| {sigma_label(s)} | {a * 1e3:.0f} | {b * 1e3:.0f} | {c * 1e3:.0f} |")
    head = f"""# Viewer latency (issue 12)

`python benchmarks/bench_viewer.py --repeat {repeat}` on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}:
{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, Bokeh {bokeh.__version__},
Chromium headless; load average before the run {load}.

Time from a σ slider change in the page to the first animation frame after the page shows that
request's picture (value image, path and status arrive in one Bokeh patch; on a cold solve the flow
lines of −∇J are traced after it and follow in a second patch: the "flow lines too" column), on a
256 × 256 map (Figure-2 maze ×4, δ = 1, padded with wall), start (96, 180) m, γ = 0.95, paper
control rule, flow lines on. *Cold*: the server solves σ on demand (`--no-ladder`); *cached*: σ
was shown before (the viewer's per-σ cache; the background ladder makes every slider stop cached).
Cold includes the solve and the descent; "cached" includes the flow lines (cached with the solution).

"""
    return head + "\n".join(rows) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=None, help="the Markdown table's file (docs/benchmarks_viewer.md)")
    args = ap.parse_args(argv)
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    cold, cached, mapfile = run(args.repeat)
    text = report(cold, cached, args.repeat, load, breakdown(mapfile))
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
