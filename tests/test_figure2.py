"""The paper's described behaviours on paper-maze (Figure 2), asserted."""

import numpy as np
import pytest

from hjbplan.experiments.figure2 import figure2
from hjbplan.experiments.paper_maze import goal_names, paper_maze


@pytest.fixture(scope="module")
def fig():
    return figure2()


def shares(panel, upper_only=None):
    labels = np.array(panel.trajectories.labels)
    return labels if upper_only is None else labels[upper_only]


def test_map_is_the_papers_layout():
    w = paper_maze()
    assert w.shape == (60, 60) and w.spacing == 1.0
    names = goal_names(w)
    labels, k = w.goal_labels()
    assert k == 2 and sorted(names.values()) == ["G1", "G2"]
    g1 = np.argwhere(labels == [n for n, v in names.items() if v == "G1"][0])
    g2 = np.argwhere(labels == [n for n, v in names.items() if v == "G2"][0])
    assert g1[:, 0].min() > 45 and g1[:, 1].max() < 10      # top left
    assert g2[:, 0].max() < 30 and g2[:, 1].min() > 40      # lower right


def test_sigma_zero_upper_starts_take_the_corridor_to_g1(fig):
    g1 = f"goal {[k for k, v in fig.goal_names.items() if v == 'G1'][0]}"
    upper = fig.starts[:, 1] >= 30
    lab = shares(fig.panel(0.0))
    assert np.mean(lab[upper] == g1) >= 0.40
    # σ = 0.5: the corridor is hazardous; G1's share at most half of σ = 0's
    share0 = np.mean(lab == g1)
    share05 = np.mean(shares(fig.panel(0.5)) == g1)
    assert share05 <= 0.5 * share0


def test_stalls_appear_at_sigma_one_and_grow_at_fifty(fig):
    n = len(fig.starts)
    s1 = np.sum(shares(fig.panel(1.0)) == "stalled")
    s50 = np.sum(shares(fig.panel(50.0)) == "stalled")
    assert s1 >= 0.05 * n and s50 >= s1
    # the stalls at σ = 1 are the starts in the right-side room (x > 44, 30 < y < 51)
    lab = shares(fig.panel(1.0))
    room = (fig.starts[:, 0] > 44) & (fig.starts[:, 1] > 30) & (fig.starts[:, 1] < 51)
    assert np.all(room[lab == "stalled"])


def test_sigma_500_moves_again(fig):
    assert np.mean(shares(fig.panel(500.0)) == "stalled") <= 0.02


def test_sigma_1e6_matches_harmonic(fig):
    a, b = fig.panel(1e6).trajectories, fig.panel(None).trajectories
    assert a.labels == b.labels
    # closeness: symmetric discrete Hausdorff distance between each pair of paths (metres)
    worst = 0.0
    for p, q in zip(a.points, b.points, strict=True):
        d = np.linalg.norm(p[:, None, :] - q[None, :, :], axis=2)
        worst = max(worst, d.min(axis=1).max(), d.min(axis=0).max())
    assert worst <= 0.01 * fig.world.spacing
    # and every panel is a converged solve
    assert all(p.solution.converged for p in fig.panels)
    assert [p.sigma for p in fig.panels] == [0.0, 0.4, 0.5, 1.0, 50.0, 500.0, 1e6, None]
    row = fig.table()[0]
    assert set(row) == {"sigma", "planner", "counts", "iterations"} and "G1" in row["counts"]
