"""The real entry point, run as a subprocess on the shipped sample maps."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SAMPLES = Path(__file__).resolve().parents[1] / "hjbplan" / "data" / "maps"


def run(*args, cwd=None):
    env = dict(os.environ, PYTHONIOENCODING="utf-8")
    return subprocess.run([sys.executable, "-m", "hjbplan", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=300)


def test_help_and_version():
    r = run("--help")
    assert r.returncode == 0 and "exit codes" in r.stdout and "plan" in r.stdout
    r = run("plan", "--help")
    assert r.returncode == 0 and "--start" in r.stdout and "examples:" in r.stdout
    r = run("--version")
    assert r.returncode == 0 and r.stdout.startswith("hjbplan ")
    assert run().returncode == 2


@pytest.mark.parametrize("planner", ["hjb", "harmonic"])
def test_plan_success_writes_path_summary_plot(tmp_path, planner):
    out, js, png, nav = (tmp_path / n for n in ("p.csv", "s.json", "f.png", "nav.json"))
    r = run("plan", SAMPLES / "office.txt", "--start", "0.5,0.5", "--planner", planner,
            "--sigma", "0.1", "--out", out, "--json", js, "--plot", png, "--nav-path", nav)
    assert r.returncode == 0, r.stderr
    pts = np.loadtxt(out, delimiter=",", skiprows=1)
    assert out.read_text().startswith("x,y\n") and pts.shape[1] == 2
    np.testing.assert_allclose(pts[0], [0.5, 0.5])
    s = json.loads(js.read_text())
    assert s["outcome"].startswith("goal ") and s["planner"] == planner
    assert s["length"] == pytest.approx(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    poses = json.loads(nav.read_text())["poses"]
    assert len(poses) == len(pts) and poses[0]["pose"]["position"]["x"] == pytest.approx(0.5)
    # deterministic: the same run gives the same path
    out2 = tmp_path / "p2.csv"
    run("plan", SAMPLES / "office.txt", "--start", "0.5,0.5", "--planner", planner,
        "--sigma", "0.1", "--out", out2, "-q")
    assert out2.read_text() == out.read_text()


def test_solve_then_plot(tmp_path):
    field, png = tmp_path / "f.npz", tmp_path / "f.png"
    r = run("solve", "paper-maze", "--sigma", "1", "--save", field)
    assert r.returncode == 0, r.stderr
    with np.load(field) as z:
        assert z["value"].shape == (60, 60) and z["policy"].shape == (60, 60, 2)
        assert json.loads(str(z["meta"]))["sigma"] == 1.0
    r = run("plot", field, "--out", png, "--start", "20,40")
    assert r.returncode == 0, r.stderr
    assert png.stat().st_size > 1000


def assert_failure(r, code, *needles):
    assert r.returncode == code, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr
    for n in needles:
        assert n in r.stderr, r.stderr


def test_exit_2_usage(tmp_path):
    out = tmp_path / "p.csv"
    assert_failure(run("plan", "paper-maze", "--start", "50,40", "--sigma", "-1", "--out", out),
                   2, "--sigma: must be >= 0")
    assert_failure(run("plan", "paper-maze", "--start", "50,40", "--gamma", "1.5", "--out", out),
                   2, "--gamma: must be in (0, 1]")
    assert_failure(run("plan", "paper-maze", "--start", "fifty", "--out", out), 2, "--start must be")
    assert_failure(run("plan", "paper-maze", "--out", out), 2)
    assert not out.exists()


def test_exit_3_bad_map_names_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("image: missing.pgm\nresolution: -1\norigin: [0, 0, 0]\n")
    out = tmp_path / "p.csv"
    r = run("plan", bad, "--start", "1,1", "--goal", "2,2", "--out", out)
    assert_failure(r, 3, "bad.yaml")
    assert_failure(run("plan", tmp_path / "nope.map", "--start", "1,1", "--goal", "2,2", "--out", out),
                   3, "nope.map")
    assert_failure(run("plot", bad, "--out", tmp_path / "x.png"), 3)
    assert not out.exists()


def test_exit_4_start_or_goal_misplaced(tmp_path):
    out = tmp_path / "p.csv"
    m = SAMPLES / "office.txt"
    assert_failure(run("plan", m, "--start", "100,100", "--out", out), 4, "outside")
    assert_failure(run("plan", m, "--start", "0.0,0.0", "--out", out), 4, "obstacle")
    assert_failure(run("plan", m, "--start", "0.5,0.5", "--goal", "50,50", "--out", out), 4, "outside")
    assert not out.exists()


def test_exit_5_no_path(tmp_path):
    walled = tmp_path / "walled.txt"
    walled.write_text("#######\n#S#..G#\n#######\n")
    out, js = tmp_path / "p.csv", tmp_path / "s.json"
    r = run("plan", walled, "--start", "1,1", "--out", out, "--json", js)
    assert_failure(r, 5, "cannot reach any goal")
    assert json.loads(js.read_text())["outcome"] == "unreachable" and not out.exists()
    # inside the right-side room of paper-maze at σ = 1 waiting beats moving (J has a local
    # minimum there, descending J stalled with exit 5); the path follows −log G and arrives
    r = run("plan", "paper-maze", "--start", "50,40", "--sigma", "1", "--out", out, "--json", js)
    assert r.returncode == 0, r.stderr
    s = json.loads(js.read_text())
    assert s["outcome"] == "goal 1" and s["descended"] == "log_goal_measure" and out.exists()


def test_exit_6_not_converged_and_good_file_kept(tmp_path):
    out = tmp_path / "p.csv"
    out.write_text("x,y\n1,2\n")
    r = run("plan", "paper-maze", "--start", "20,40", "--sigma", "1", "--method", "jacobi",
            "--max-iter", "3", "--out", out)
    assert_failure(r, 6, "did not converge")
    assert out.read_text() == "x,y\n1,2\n"  # never overwritten by a failed run
    assert [p.name for p in tmp_path.iterdir()] == ["p.csv"]  # and no temporary left behind


def test_harmonic_plan_works_down_a_long_corridor(tmp_path):
    m = tmp_path / "corridor.txt"
    m.write_text("#" * 402 + "\n#G" + "." * 399 + "#\n" + "#" * 402 + "\n")
    out, js = tmp_path / "p.csv", tmp_path / "s.json"
    r = run("plan", m, "--start", "399,1", "--planner", "harmonic", "--out", out, "--json", js)
    assert r.returncode == 0, r.stderr
    s = json.loads(js.read_text())
    assert s["outcome"] == "goal 1" and s["descended"] == "log_goal_measure"
    assert s["length"] == pytest.approx(397.5, abs=1e-6)
