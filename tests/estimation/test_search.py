"""Property search: finds known minima, in batches, flags out-of-range answers, reports a belief."""

import numpy as np
import pytest

from adaptigraph.estimation.search import SearchConfig, search


class Bowl:
    """Per-push costs with a known minimum; counts the batches it is called with."""

    def __init__(self, centre, pushes=3):
        self.centre, self.pushes, self.batches = np.asarray(centre, float), pushes, []

    def __call__(self, candidates):
        self.batches.append(len(candidates))
        d = np.linalg.norm(candidates - self.centre, axis=1)
        return 0.01 + np.stack([d * (1 + 0.1 * j) for j in range(self.pushes)], axis=1)


def test_gp_search_finds_a_1d_minimum_in_batches():
    bowl = Bowl([0.3])
    config = SearchConfig(trials=50, batch=10, seed=1)
    est = search(bowl, ["stiffness"], config)
    assert abs(est.phi[0] - 0.3) < 0.05
    # the startup grid (the belief's grid) in one batch, then GP trials asked, evaluated and told one at a
    # time (gp_batch); the belief reuses the grid's evaluations, so no further batch
    assert bowl.batches == [40] + [1] * 10
    batched = Bowl([0.3])
    assert abs(search(batched, ["stiffness"], SearchConfig(trials=50, gp_batch=5, seed=1)).phi[0] - 0.3) < 0.05
    assert batched.batches == [40, 5, 5]
    assert len(est.trials) == 50 and est.cost == min(c for _, c in est.trials)
    assert abs(est.mean[0] - 0.3) < 0.05 and 0 < est.std[0] < 0.2
    assert not est.outside_training_range and not est.at_domain_edge


def test_a_2d_search_is_its_belief_grid_then_the_gp():
    """Two properties: the 6 x 6 belief grid in one batch (it is the heat map), then GP trials one at a
    time close in on a minimum between grid points; the belief costs nothing more."""
    bowl = Bowl([0.63, 0.21])
    est = search(bowl, ["a", "b"], SearchConfig(trials=50, batch=10, seed=0))
    assert bowl.batches == [36] + [1] * 14 and len(est.trials) == 50
    assert est.grid.shape == (36, 2) and np.allclose(np.unique(est.grid[:, 0]), np.linspace(-0.2, 1.2, 6))
    grid_best = np.linalg.norm(est.grid[np.argmin(est.grid_costs)] - [0.63, 0.21])
    assert np.linalg.norm(est.phi - [0.63, 0.21]) < min(0.02, grid_best / 5)
    assert np.linalg.norm(est.mean - [0.63, 0.21]) < 0.15


def test_three_properties_search_with_cmaes_from_corners_edges_and_centre():
    bowl = Bowl([0.6, 0.3, 0.5])
    est = search(bowl, ["a", "b", "c"], SearchConfig(trials=120, batch=10, seed=0))
    assert bowl.batches[:12] == [10] * 12 and est.grid.shape == (216, 3)  # corners, edges, centre first: 27
    assert np.linalg.norm(est.phi - [0.6, 0.3, 0.5]) < 0.15


def test_beyond_the_training_range_is_flagged_and_the_domain_edge_too():
    outside = search(Bowl([1.12]), ["s"], SearchConfig(trials=20, seed=0))
    assert outside.outside_training_range and not outside.at_domain_edge
    beyond = search(Bowl([3.0]), ["s"], SearchConfig(trials=20, seed=0))
    # the best trial is at the edge, flagged; the belief mean leans towards it (a broad belief: the costs
    # change little against their level there)
    assert beyond.at_domain_edge and beyond.best[0] > 1.15 and beyond.phi[0] > 0.6


def test_one_propertys_estimate_is_the_belief_mean_and_several_the_best_trial():
    """The belief weighs every push's evidence (a product over pushes): a push that fits every φ equally
    leaves it where the others put it, and one estimate is its mean, another the best trial on request."""
    def costs(candidates):  # push 0 has its minimum at 0.3, push 1 at 0.7, push 2 is flat
        x = candidates[:, 0]
        return np.stack([0.01 + (x - 0.3) ** 2, 0.01 + 0.5 * (x - 0.7) ** 2, np.full_like(x, 0.02)], axis=1)

    est = search(costs, ["s"], SearchConfig(trials=40, seed=0))
    grid = np.linspace(-0.2, 1.2, 40)
    mean_cost = costs(grid[:, None]).mean(axis=1)
    w = np.exp(-(mean_cost - mean_cost.min()) / (SearchConfig().temperature * mean_cost.min()))
    assert est.phi[0] == pytest.approx((w @ grid) / w.sum(), abs=1e-12) and est.phi[0] == est.mean[0]
    assert abs(est.phi[0] - (0.3 + 0.5 * 0.7) / 1.5) < 0.02  # the weighted minimum of the two informative pushes
    assert est.best[0] in grid and est.cost == min(c for _, c in est.trials)
    best = search(costs, ["s"], SearchConfig(trials=40, seed=0, estimate="best"))
    assert best.phi[0] == best.best[0] == est.best[0]
    two = search(Bowl([0.63, 0.21]), ["a", "b"], SearchConfig(trials=50, seed=0))
    assert np.array_equal(two.phi, two.best)
    with pytest.raises(ValueError, match="unknown estimate 'median'"):
        search(costs, ["s"], SearchConfig(trials=10, estimate="median"))


def test_same_seed_same_estimate():
    a = search(Bowl([0.4]), ["s"], SearchConfig(trials=20, seed=3))
    b = search(Bowl([0.4]), ["s"], SearchConfig(trials=20, seed=3))
    assert a.trials == b.trials


def test_a_flat_objective_gives_a_wide_belief():
    flat = lambda c: np.ones((len(c), 2))  # noqa: E731
    est = search(flat, ["s"], SearchConfig(trials=10, seed=0))
    assert est.std[0] == pytest.approx(1.4 / np.sqrt(12), rel=0.05)  # uniform over [-0.2, 1.2]


def test_the_search_runs_numpy_on_one_blas_thread_and_restores_it():
    """Threaded OpenBLAS workers left spinning after the GP's asks slow the model's next rollout ~2x."""
    from threadpoolctl import threadpool_info

    def blas_threads():
        return {d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"}

    seen = []

    def bowl(candidates):
        seen.append(blas_threads())
        return Bowl([0.4])(candidates)

    before = blas_threads()
    search(bowl, ["stiffness"], SearchConfig(trials=12, startup=8, grid=8, seed=0))
    assert seen and all(s == {1} for s in seen)
    assert blas_threads() == before
