"""Every example runs on a small grid and shows what it claims."""

import importlib.util
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_every_example_is_listed():
    assert {p.stem for p in EXAMPLES.glob("*.py")} == set(SMALL)


SMALL = {
    "boundary_variants": dict(n=40),
    "goal_costs": dict(n=15),
    "running_cost": dict(n=30),
    "incremental_updates": dict(n=24),
    "car_maze": dict(n=40),
    "arm": dict(n=40),
    "building": dict(floors=2),
}


@pytest.mark.parametrize("name", sorted(SMALL))
def test_example_runs(name, capsys):
    out = _load(name).main(**SMALL[name])
    assert capsys.readouterr().out.strip()
    if name == "boundary_variants":
        assert out["harmonic Neumann"][0] < out["harmonic Dirichlet"][0]
        assert out["sigma=0.5 Neumann"][0] < out["sigma=0.5 Dirichlet"][0]
    elif name == "goal_costs":
        assert out[-3.0]["goal 2"] > out[-1.0]["goal 2"]
    elif name == "running_cost":
        assert out["c = 0"]["in_patch"] > 0 and out["costly patch"]["in_patch"] == 0
    elif name == "incremental_updates":
        assert all(v["max_diff"] < 1e-8 for v in out.values())
    elif name == "car_maze":
        assert all(lab.startswith("goal") for lab in out["harmonic"] + out["sigma=0.5"])
        assert "stalled" in out["point with c > 0"]
    elif name == "arm":
        assert all(lab.startswith("goal") for lab in out["harmonic"] + out["sigma=0.1"])
    elif name == "building":
        assert all(v[0] == "goal 1" for v in out.values())
