"""The benchmark runner: its numerics (extrapolation, exponent fit, Laplace assembly) and a tiny
end-to-end run on 32² maps whose hjbplan and reference values must agree."""

import json
from pathlib import Path

import numpy as np
import pytest

from benchmarks import bench
from hjbplan.problems.mapgen import open_room, random_map


def test_extrapolate_sweeps_recovers_a_geometric_rate():
    rho = 0.97
    r = 3.0 * rho ** np.arange(1, 201)
    est_rho, sweeps = bench.extrapolate_sweeps(r, 1e-10)
    assert est_rho == pytest.approx(rho, rel=1e-9)
    exact = np.log(1e-10 / 3.0) / np.log(rho)  # r_k = tol at this k
    assert sweeps == pytest.approx(exact, rel=1e-6)


def test_extrapolate_sweeps_converged_and_stalled():
    assert bench.extrapolate_sweeps([1.0, 1e-3, 1e-12], 1e-10)[1] == 3
    rho, sweeps = bench.extrapolate_sweeps(np.ones(50), 1e-10)
    assert sweeps == np.inf and rho >= 1.0


def test_fit_exponent_of_a_power_law():
    cells = np.array([256, 512, 1024, 2048]) ** 2
    assert bench.fit_exponent(cells, 2e-7 * cells**1.3) == pytest.approx(1.3)
    assert np.isnan(bench.fit_exponent([10], [1.0]))


def _naive_laplace(world):
    """Dense (2n+1)-point system written out cell by cell."""
    free = np.argwhere(world.free)
    index = {tuple(p): k for k, p in enumerate(free)}
    m = len(free)
    A = np.zeros((m, m))
    b = np.zeros(m)
    ny, nx = world.shape
    for k, (r, c) in enumerate(free):
        A[k, k] = 4.0
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            rr, cc = r + dr, c + dc
            if not (0 <= rr < ny and 0 <= cc < nx):
                b[k] += world.edge_cost
            elif (rr, cc) in index:
                A[k, index[(rr, cc)]] = -1.0
            else:
                b[k] += world.cost[rr, cc]
    return A, b


def test_laplace_system_matches_a_naive_assembly():
    w = random_map(12, 0.3, seed=2).replace(edge_cost=0.5)
    A, b, free_flat = bench.laplace_system(w)
    An, bn = _naive_laplace(w)
    assert np.array_equal(free_flat, np.flatnonzero(w.free))
    np.testing.assert_array_equal(A.toarray(), An)
    np.testing.assert_allclose(b, bn)


def test_build_world_families_and_errors():
    for f in bench.FAMILIES:
        w, _ = bench.build_world(f, 64)
        assert w.ndim == 2 and abs(w.shape[0] - 64) <= 30 and w.goal.any()
    with pytest.raises(ValueError, match="unknown map family"):
        bench.build_world("nope", 64)


def test_main_rejects_an_unknown_family(tmp_path, capsys):
    assert bench.main(["--families", "nope", "--out", str(tmp_path / "x.md")]) == 2
    assert "unknown map family" in capsys.readouterr().err


def test_smoke_run_writes_the_table_and_values_agree(tmp_path):
    pytest.importorskip("skfmm", reason="the run compares with scikit-fmm (the [bench] extra)")
    out = tmp_path / "bench.md"
    js = tmp_path / "bench.json"
    rc = bench.main([
        "--sizes", "32", "--families", "room,longmaze", "--inline", "--no-warmup", "--reps", "1",
        "--vi-size", "32", "--vi-cap", "20", "--out", str(out), "--json", str(js),
    ])
    assert rc == 0
    text = out.read_text()
    for heading in ("## Machine", "## Targets (issue 9)", "## Harmonic", "## σ = 0",
                    "## Optimal control", "## Scaling"):
        assert heading in text
    res = json.loads(js.read_text())["results"]
    assert not [r for r in res if "error" in r], [r["error"] for r in res if "error" in r]
    by = {(r["spec"]["family"], r["spec"]["solver"], r["spec"].get("sigma"),
           r["spec"].get("control")): r for r in res}
    for fam in ("room", "longmaze"):
        # harmonic: hjbplan, pyamg and the direct solve give the same Φ, all with small residuals
        assert by[(fam, "direct", None, None)]["maxdiff"] < 1e-8
        assert by[(fam, "pyamg", None, None)]["maxdiff"] < 1e-8
        for s in ("hjbplan-harmonic", "pyamg", "direct"):
            assert by[(fam, s, None, None)]["relres"] <= 1e-9
        # σ = 0: J against −γ^T of scikit-fmm (first-order discrepancy only)
        r0 = by[(fam, "hjbplan-hjb", 0.0, "paper")]
        assert r0["fmm_meandiff"] < 0.05 and r0["fmm_T_median_rel"] < 0.15
        # every fast solve reaches the Bellman tolerance
        for s in bench.SIGMAS:
            for c in ("paper", "exact"):
                assert by[(fam, "hjbplan-hjb", s, c)]["bellman"] <= 1e-9
    assert "| room | 32×32 |" in text
    # the paper rule's σ > 0 cases timed the harmonic solve before and after each run, the
    # exact rule's cases (σ = 0 included) the paper rule's solve
    for fam in ("room", "longmaze"):
        for s in bench.SIGMAS:
            for c in ("paper", "exact"):
                r = by[(fam, "hjbplan-hjb", s, c)]
                if c == "exact":
                    assert "paired" not in r
                    pr = r["paired_rule"]
                    assert pr["control"] == "paper"
                    times = pr["times"]
                elif s == 0:
                    assert "paired" not in r and "paired_rule" not in r
                    continue
                else:
                    assert "paired_rule" not in r
                    pr = r["paired"]
                    times = pr["harmonic_times"]
                assert len(pr["ratios"]) == r["reps"] == 1 and len(times) == 2
                h0, h1 = times
                assert pr["ratios"][0] == pytest.approx(r["time"] / (0.5 * (h0 + h1)))
        # our harmonic solve timed pyamg's beside its run; pyamg's own case did not
        r = by[(fam, "hjbplan-harmonic", None, None)]
        pr = r["paired_ref"]
        assert pr["solver"] == "pyamg" and len(pr["times"]) == 2 and pr["ratios"][0] > 0
        assert pr["ratios"][0] == pytest.approx(r["time"] / (0.5 * sum(pr["times"])))
        assert not {"paired", "paired_ref", "paired_rule"} & set(by[(fam, "pyamg", None, None)])
    # no maze: no target rows to show it in (the table's rows; the hand-written analysis.md
    # that the report embeds below them may use the words)
    targets = text.split("## Targets (issue 9)", 1)[1].split("\n#", 1)[0]
    assert "| target |" in targets
    assert "timed beside" not in targets


def _fake(solver, t, **spec):
    return {"spec": dict(family="maze", n=1024, solver=solver, **spec), "time": t, "relres": 1e-11,
            "bellman": 1e-11}


@pytest.mark.parametrize("paired_ratio, verdict", [(2.5, "**met**"), (3.5, "**missed**")])
def test_sigma_target_is_judged_on_the_paired_ratio(paired_ratio, verdict):
    # the separate harmonic case says 4× (missed) / 2× (met): the paired ratio decides
    sep = 4.0 if paired_ratio < 3 else 2.0
    R = [_fake("hjbplan-harmonic", 1.0), _fake("pyamg", 5.0)]
    for s in bench.SIGMAS:
        for c in ("paper", "exact"):
            r = _fake("hjbplan-hjb", sep, sigma=float(s), control=c)
            if c == "paper" and s > 0:
                r["paired"] = dict(ratio=paired_ratio, ratios=[paired_ratio], harmonic=1.0)
            R.append(r)
    R.append(_fake("skfmm", 1.0))
    rows = {row[0]: row for row in bench._targets(R, {})}
    row = rows["σ = 50, paper rule ≤ 3× our harmonic, Bellman ≤ 1e-10"]
    assert row[2].startswith(verdict), row
    assert f"**{paired_ratio:.2f}×** the harmonic solve timed beside it" in row[1]
    assert f"{sep:.2f}× the harmonic case above" in row[1]


@pytest.mark.parametrize("paired_ratio, verdict", [(0.2, "**met**"), (0.3, "**missed**")])
def test_harmonic_target_is_judged_on_the_ratio_to_pyamg_timed_beside_it(paired_ratio, verdict):
    # the two separate rows say 0.4× (missed) / 0.1× (met): the paired ratio decides
    sep = 0.1 if paired_ratio > 0.25 else 0.4
    h = _fake("hjbplan-harmonic", sep)
    h["paired_ref"] = dict(solver="pyamg", ratio=paired_ratio, ratios=[paired_ratio], time=1.0,
                           times=[1.0, 1.0])
    R = [h, _fake("pyamg", 1.0), _fake("skfmm", 1.0)]
    row = bench._targets(R, {})[0]
    assert row[0].startswith("harmonic ≤ 0.25× pyamg") and row[2].startswith(verdict), row
    assert f"**{paired_ratio:.2f}×** pyamg timed beside it" in row[1]
    assert f"{sep:.2f}× the pyamg row" in row[1]


@pytest.mark.parametrize("paired_ratio, verdict", [(1.3, "**met**"), (1.7, "**missed**")])
def test_exact_rule_target_is_judged_on_the_paired_ratio(paired_ratio, verdict, tmp_path):
    # the two separate rows say 2× (missed) / 1× (met): the ratio to the paper solve timed
    # beside the exact case decides, in the verdict and in the table's exact / paper column
    sep = 1.0 if paired_ratio > 1.5 else 2.0
    R = [_fake("hjbplan-harmonic", 1.0), _fake("pyamg", 5.0), _fake("skfmm", 1.0)]
    for s in bench.SIGMAS:
        R.append(_fake("hjbplan-hjb", 1.0, sigma=float(s), control="paper", group="hjb"))
        e = _fake("hjbplan-hjb", sep, sigma=float(s), control="exact", group="hjb")
        e["paired_rule"] = dict(control="paper", ratio=paired_ratio, ratios=[paired_ratio],
                                time=1.0, times=[1.0, 1.0])
        R.append(e)
    rows = {row[0]: row for row in bench._targets(R, {})}
    row = rows["σ = 1: exact rule ≤ 1.5× paper rule"]
    assert row[2].startswith(verdict), row
    assert f"**{paired_ratio:.2f}×** the paper rule timed beside it" in row[1]
    assert f"{sep:.2f}× the paper row" in row[1]
    # the table: the committed results, their maze exact rows given a paired ratio
    meta, R = bench._load_results(Path(bench.__file__).parent / "results.json")
    n = 0
    for r in R:
        sp = r["spec"]
        if sp["solver"] == "hjbplan-hjb" and sp["family"] == "maze" and sp["control"] == "exact":
            r["paired_rule"] = dict(control="paper", ratio=paired_ratio + n / 100,
                                    ratios=[paired_ratio], time=1.0, times=[1.0, 1.0])
            n += 1
    assert n >= len(bench.SIGMAS)
    text = bench.write_report(R, meta, tmp_path / "b.md")
    table = text.split("## Optimal control, hjbplan's fast path", 1)[1].split("\n## ", 1)[0]
    cells = [[c.strip() for c in ln.split("|")[1:-1]] for ln in table.splitlines()
             if ln.startswith("| maze |") and "| exact |" in ln]
    assert sorted(c[10] for c in cells) == [f"{paired_ratio + k / 100:.2f}" for k in range(n)]
    assert "**The exact rule against the paper rule**" in text


def test_value_iteration_case_is_extrapolated():
    w = open_room(24, walls=1)
    assert w.shape == (24, 24)
    spec = dict(family="room", n=24, solver="vi", sigma=1.0, control="paper",
                method="gauss-seidel", cap=60, reps=1, id="t")
    r = bench.run_case(spec, None, None, warm=False)
    assert r["iterations"] == 60 and len(r["stamps"]) == 60
    bench._vi_est(r)
    assert 0 < r["vi_rho"] < 1 and r["vi_sweeps_est"] > 60 and r["vi_time_est"] > r["time"] * 0.5


def test_the_sigma_dial_table_lists_every_sigma_in_order(tmp_path):
    # the committed results with made-up dial rows (copies of the σ = 0.5 row, other σ and values)
    meta, R = bench._load_results(Path(bench.__file__).parent / "results.json")
    R = [r for r in R if r["spec"].get("group") != "dial"]
    base = bench._one(R, family="maze", n=bench.DIAL_N, solver="hjbplan-hjb", sigma=0.5,
                      control="paper")
    assert base is not None and base.get("paired")
    for i, s in enumerate(bench.DIAL_SIGMAS):
        r = json.loads(json.dumps(base))
        r["spec"].update(group="dial", sigma=float(s))
        r["time"], r["iterations"] = 100.0 + i, 90 + i
        r["paired"]["ratio"] = 50.0 + i
        R.append(r)
    text = bench.write_report(R, meta, tmp_path / "b.md")
    table = text.split(f"## The σ dial (maze {bench.DIAL_N}², paper rule)", 1)[1].split("\n## ", 1)[0]
    rows = [[c.strip() for c in ln.split("|")[1:-1]] for ln in table.splitlines()
            if ln.startswith("| ") and ln[2].isdigit()]
    want = sorted(set(bench.DIAL_SIGMAS) | {s for s in bench.SIGMAS if s > 0})
    assert [float(c[0]) for c in rows] == want  # every σ > 0 in order; σ = 0 is not on it
    for c in rows:
        s = float(c[0])
        if s in bench.DIAL_SIGMAS:
            i = bench.DIAL_SIGMAS.index(s)
            assert c[1] == f"{100.0 + i:.3f}"
            assert c[3] == f"{50.0 + i:.2f}" and c[4] == str(90 + i)
        else:
            r = bench._one(R, family="maze", n=bench.DIAL_N, solver="hjbplan-hjb", sigma=s,
                           control="paper")
            assert c[4] == str(r["iterations"])
