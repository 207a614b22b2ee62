"""The viewer's solve queue (no browser): newest request wins, cache per parameter set, σ ladder,
errors as messages; and the exports in the formats of ``hjbplan plan``."""

from __future__ import annotations

import base64
import json
import math
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from hjbplan import World, descend, solve_harmonic, solve_hjb
from hjbplan.experiments.paper_maze import paper_maze
from hjbplan.paths.planned import path_csv, path_summary, plan_path, summary_json
from hjbplan.viewer.session import Params, SolveQueue


class Collect:
    def __init__(self):
        self.results = []
        self.done = threading.Event()

    def __call__(self, r):
        self.results.append(r)
        self.done.set()


@pytest.fixture(scope="module")
def maze():
    return paper_maze()


def _queue(world, **kw):
    c = Collect()
    q = SolveQueue(world, c, flow=False, **kw)
    return q, c


def test_newest_request_wins_and_superseded_solves_are_abandoned(maze):
    q, c = _queue(maze, precompute=False)
    try:
        a = Params("hjb", 0.5, 0.95, "paper")     # several policy iterations: still running ...
        b = Params("hjb", 1.0, 0.95, "paper")     # ... when b and c arrive; b never starts
        last = Params("hjb", 0.0, 0.9, "paper")
        q.request(a, (30.0, 40.0))
        q.request(b, (30.0, 40.0))
        seq = q.request(last, (30.0, 40.0))
        assert q.idle(60)
        assert [r.seq for r in c.results] == [seq]
        assert q.solves == [last.key]             # a was cancelled mid-solve, b dropped
        r = c.results[0]
        ref = solve_hjb(maze, sigma=0.0, gamma=0.9)
        np.testing.assert_array_equal(r.entry.solution.value, ref.value)
        tr = descend(ref, [(30.0, 40.0)])
        assert r.path.label == tr.labels[0] and r.path.length == float(tr.length[0])
    finally:
        q.close()


def test_cache_serves_a_shown_sigma_again_without_solving(maze):
    c = Collect()
    busy = []
    q = SolveQueue(maze, c, on_busy=busy.append, flow=False, precompute=False)
    try:
        p = Params("hjb", 1.0, 0.95, "exact")
        q.request(p, (10.0, 40.0))
        assert q.idle(60)
        q.request(Params("harmonic"), (10.0, 40.0))
        assert q.idle(60)
        q.request(p, (20.0, 20.0))
        assert q.idle(60)
        assert q.solves == [p.key, ("harmonic",)]
        first, _h, again = c.results
        assert not first.cached and again.cached and again.entry is first.entry
        assert Params("hjb", math.inf, 0.5, "paper").key == ("harmonic",)   # σ = ∞ is the harmonic limit
        # the progress indicator: on for each solve, off after each result; not on for a cached one
        assert busy == [p.describe(), None, "harmonic (σ = ∞)", None, None]
    finally:
        q.close()


def test_ladder_fills_in_the_background_nearest_sigma_first(maze):
    ladder = (0.0, 0.1, 1.0, 10.0, math.inf)
    q, c = _queue(maze, ladder=ladder)
    try:
        q.request(Params("hjb", 10.0, 0.95, "paper"))
        assert q.idle(120)
        assert set(q.cached_keys()) == {Params("hjb", s, 0.95, "paper").key for s in ladder}
        assert q.solves[:3] == [Params("hjb", s, 0.95, "paper").key for s in (10.0, 1.0, math.inf)]
        assert len(c.results) == 1               # only the request is reported
    finally:
        q.close()


def test_new_world_empties_the_cache_and_errors_are_messages(maze):
    q, c = _queue(maze, precompute=False)
    try:
        q.request(Params("hjb", 0.0, 0.95, "paper"), (1.0, 1.0))
        assert q.idle(60)
        ob = np.zeros((6, 9), bool)
        goal = np.zeros_like(ob)
        goal[3, 8] = True
        q.set_world(World(ob, goal))
        assert q.cached_keys() == []
        q.request(Params("hjb", 0.0, 1.0, "paper"), (1.0, 1.0))       # γ = 1 needs σ > 0
        assert q.idle(60)
        q.request(Params("hjb", 0.0, 0.95, "paper"), (40.0, 1.0))     # off the map
        assert q.idle(60)
        gamma_err, off_map = c.results[-2:]
        assert c.results[0].error is None and c.results[0].path.reached
        assert gamma_err.entry is None and gamma_err.error.startswith("gamma = 1 with sigma = 0")
        assert off_map.path is None and "outside the map" in off_map.error
    finally:
        q.close()


def _cli_plan(*args):
    from hjbplan.cli import main

    return main(["-q", "plan", *args])


@pytest.mark.parametrize("planner", ["hjb", "harmonic"])
def test_exports_are_the_bytes_of_hjbplan_plan(maze, tmp_path, planner):
    start = (30.0, 40.0)
    sol = solve_hjb(maze, sigma=0.0, gamma=0.95) if planner == "hjb" else solve_harmonic(maze)
    p = plan_path(sol, start)
    out, js = tmp_path / "p.csv", tmp_path / "s.json"
    rc = _cli_plan("paper-maze", "--start", "30,40", "--planner", planner,
                   "--out", str(out), "--json", str(js))
    assert rc == 0
    assert path_csv(p.points) == out.read_text()
    ours = path_summary("paper-maze", sol, p, 0.0)
    ref = json.loads(js.read_text())
    assert list(ours) == list(ref)
    ours.pop("solve_time"), ref.pop("solve_time")
    assert json.loads(summary_json(ours)) == ref
    lines = path_csv(p.points).splitlines()
    assert lines[0] == "x,y" and tuple(map(float, lines[1].split(","))) == start


def test_viewer_page_logic_without_a_browser(tmp_path):
    pytest.importorskip("bokeh")
    from bokeh.document import Document

    from hjbplan.viewer.app import Viewer

    v = Viewer(Document(), "paper-maze", precompute=False)
    try:
        assert v.fig.x_range.start == -0.5 and v.fig.y_range.end == 59.5      # metres, cell edges
        n_goal = int(v.goal.sum())
        v._edit_goal((30.0, 20.0), add=True)
        assert v.world.goal[20, 30] and int(v.goal.sum()) > n_goal
        v._edit_goal((30.0, 20.0), add=False)
        assert int(v.goal.sum()) == n_goal and not v.world.goal[20, 30]
        bad = b"type octile\nheight 3\nwidth two\nmap\n...\n"
        (tmp_path / "bad.map").write_bytes(bad)
        msg = v._load_upload(["../../bad.map"], [base64.b64encode(bad).decode()])
        cli = subprocess.run([sys.executable, "-m", "hjbplan", "plan", "bad.map", "--start", "1,1",
                              "--out", "x.csv"], cwd=tmp_path, capture_output=True, text=True)
        assert cli.returncode == 3 and msg == cli.stderr.strip()
        good = b"type octile\nheight 3\nwidth 4\nmap\n....\n.@..\n....\n"
        assert v._load_upload(["room.map"], [base64.b64encode(good).decode()]) is None
        assert v.obstacle.shape == (3, 4) and v.world is None      # no goal in the file: add one
        assert v.map_name == "room.map"
    finally:
        v.queue.close()


def test_import_hjbplan_does_not_import_bokeh():
    code = "import sys, hjbplan; hjbplan.view; print('bokeh' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_view_command_reports_a_bad_map_before_serving(tmp_path, capsys):
    pytest.importorskip("bokeh")
    from hjbplan.cli import main

    assert main(["view", str(tmp_path / "missing.map"), "--no-browser"]) == 3
    assert "missing.map" in capsys.readouterr().err
    assert main(["view", "paper-maze", "--no-browser", "--port", "70000"]) == 2


def _b64(path):
    return base64.b64encode(path.read_bytes()).decode()


def test_upload_yaml_with_its_image_and_refuse_other_paths(tmp_path):
    pytest.importorskip("bokeh")
    from bokeh.document import Document

    from hjbplan.maps import read_map, sample_path
    from hjbplan.viewer.app import Viewer

    yaml_file, pgm = Path(sample_path("office.yaml")), Path(sample_path("office.pgm"))
    v = Viewer(Document(), "paper-maze", precompute=False)
    try:
        assert v._load_upload([pgm.name, yaml_file.name], [_b64(pgm), _b64(yaml_file)]) is None
        ref = read_map(yaml_file)
        np.testing.assert_array_equal(v.obstacle, ref.obstacle)
        assert v.spacing == ref.resolution and v.origin == tuple(ref.origin)
        assert v.map_name == "office.yaml"
        msg = v._load_upload([yaml_file.name], [_b64(yaml_file)])          # the image is missing
        assert msg.startswith("hjbplan: error: map file 'office.yaml': its image 'office.pgm'")
        (tmp_path / "x.yaml").write_text("image: /etc/hostname\nresolution: 1\norigin: [0, 0, 0]\n")
        msg = v._load_upload(["x.yaml"], [_b64(tmp_path / "x.yaml")])
        assert "was not uploaded with it" in msg
        scen = Path(sample_path("office.map.scen"))
        assert "cannot be loaded from the page" in v._load_upload([scen.name], [_b64(scen)])
    finally:
        v.queue.close()


def test_view_returns_a_bokeh_application_for_jupyter():
    pytest.importorskip("bokeh")
    from bokeh.application import Application

    import hjbplan

    app = hjbplan.view(paper_maze(), precompute=False)
    assert isinstance(app, Application)
    doc = app.create_document()
    try:
        names = {m.name for m in doc.roots[0].references() if m.name}
        assert {"map", "sigma", "gamma", "planner", "control", "mode", "upload"} <= names
    finally:
        for cb in doc.session_destroyed_callbacks:      # what the server does: stops the worker
            cb(None)
