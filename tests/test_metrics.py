"""Distances against outside references (scipy) and their defining properties."""

import numpy as np
import pytest
import torch
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from adaptigraph.metrics import chamfer, emd, mse


@pytest.fixture
def clouds():
    rng = np.random.default_rng(0)
    return rng.normal(size=(40, 3)) * 0.05, rng.normal(size=(55, 3)) * 0.05


def reference_chamfer(x, y):
    return cKDTree(y).query(x)[0].mean() + cKDTree(x).query(y)[0].mean()


def test_chamfer_matches_kdtree_reference(clouds):
    x, y = clouds
    assert float(chamfer(torch.tensor(x), torch.tensor(y))) == pytest.approx(reference_chamfer(x, y), abs=1e-12)


def test_chamfer_float32_of_a_cloud_with_itself_is_exactly_zero(clouds):
    x = torch.tensor(clouds[1], dtype=torch.float32) + 0.3  # cdist's mm formula gives ~1e-4 here
    assert float(chamfer(x, x)) == 0.0


def test_chamfer_is_symmetric_and_batched(clouds):
    x, y = (torch.tensor(c) for c in clouds)
    assert float(chamfer(x, y)) == pytest.approx(float(chamfer(y, x)), abs=1e-15)
    batch = torch.stack([x, x + 1.0])
    assert chamfer(batch, torch.stack([x, x])).shape == (2,)


def test_batched_and_planar_chamfer_match_the_reference_object_by_object():
    rng = np.random.default_rng(4)
    x, y = rng.normal(size=(5, 30, 2)) * 0.05, rng.normal(size=(5, 21, 2)) * 0.05
    got = chamfer(torch.tensor(x), torch.tensor(y)).numpy()
    np.testing.assert_allclose(got, [reference_chamfer(a, b) for a, b in zip(x, y)], rtol=0, atol=1e-13)


def planar_cloud(n=30):
    x = np.random.default_rng(1).uniform(size=(n, 3))
    x[:, 2] = 0.0  # for t normal to the plane, every point's nearest image is its own: |d|² + |t|² >= |t|²
    return x


def test_chamfer_of_a_translation_is_twice_its_length():
    x = torch.tensor(planar_cloud())
    t = torch.tensor([0.0, 0.0, 0.013], dtype=torch.float64)
    assert float(chamfer(x, x + t)) == pytest.approx(0.026, rel=1e-12)


def test_emd_matches_linear_sum_assignment_and_its_properties(clouds):
    x = clouds[0]
    y = np.random.default_rng(2).normal(size=x.shape) * 0.05
    cost = np.linalg.norm(x[:, None] - y[None], axis=-1)
    r, c = linear_sum_assignment(cost)
    assert emd(x, y) == pytest.approx(cost[r, c].mean(), abs=1e-15)
    assert emd(x, x[np.random.default_rng(3).permutation(len(x))]) == 0.0
    plane = planar_cloud()
    assert emd(plane, plane + np.array([0.0, 0.0, 0.02])) == pytest.approx(0.02, rel=1e-12)


def test_mse_of_corresponding_points():
    x = torch.zeros(4, 3)
    y = torch.tensor([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 0], [0, 0, 1.0]])
    assert float(mse(x, y)) == pytest.approx((1 + 4 + 0 + 1) / 4)


def test_rate_upper_bound_is_the_exact_one_sided_binomial_bound():
    from scipy.stats import binomtest

    from adaptigraph.metrics import rate_upper_bound

    assert rate_upper_bound(0, 20) == pytest.approx(1 - 0.05 ** (1 / 20))  # closed form with no events: 13.9%
    for k, n in ((1, 20), (3, 25), (7, 50)):
        exact = binomtest(k, n, alternative="less").proportion_ci(confidence_level=0.95, method="exact").high
        assert rate_upper_bound(k, n) == pytest.approx(exact, rel=1e-9)
    assert rate_upper_bound(5, 5) == 1.0
    with pytest.raises(ValueError, match="3 events in 2 trials"):
        rate_upper_bound(3, 2)


def test_the_two_sided_rate_interval_is_clopper_pearsons():
    from adaptigraph.metrics import rate_interval

    low, high = rate_interval(0, 20)
    assert low == 0.0 and high == pytest.approx(0.1684, abs=1e-4)  # 1 - 0.025 ** (1 / 20)
    low, high = rate_interval(10, 20)
    assert low == pytest.approx(0.2720, abs=1e-4) and high == pytest.approx(0.7280, abs=1e-4)
    assert rate_interval(20, 20)[1] == 1.0
