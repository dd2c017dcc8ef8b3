"""The estimation figure (the paper's Fig. 7, and Fig. 5a's cost over the CoP plane for two properties)."""

import numpy as np
import pytest

from adaptigraph.estimation.plots import plot_estimate
from adaptigraph.estimation.search import Estimate


@pytest.mark.parametrize("dims", [1, 2])
def test_the_figure_draws_the_trajectory_and_the_landscape_for_one_or_two_properties(tmp_path, dims):
    axes = np.meshgrid(*[np.linspace(-0.2, 1.2, 15)] * dims, indexing="ij")
    grid = np.stack([a.ravel() for a in axes], axis=1)
    truth = np.full(dims, 0.4)
    costs = 0.01 + np.linalg.norm(grid - truth, axis=1) * 0.02
    trials = [(list(g), float(c)) for g, c in zip(grid[::7], costs[::7])]
    best = grid[np.argmin(costs)]
    estimate = Estimate(best, float(costs.min()), best, np.full(dims, 0.05), False, False, trials, grid, costs)
    path = tmp_path / "estimate.png"
    plot_estimate(estimate, ["cop_x", "cop_y"][:dims], str(path), truth, "corner_mse" if dims == 2 else "chamfer")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000
