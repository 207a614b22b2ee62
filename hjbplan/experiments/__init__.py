"""The paper's experiments: the Figure 2 maze, Figure 2 itself, and the convergence theorems."""

from .paper_maze import paper_maze

__all__ = ["paper_maze"]
