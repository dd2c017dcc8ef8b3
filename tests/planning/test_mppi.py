"""MPPI against closed forms and against random shooting at the same sample budget."""

import numpy as np
import pytest

from adaptigraph.planning.mppi import MPPIConfig, correlated_noise, mppi, random_shooting, shifted, weights

HORIZON, DIMS = 6, 2
LOW, HIGH = np.full(DIMS, -1.0), np.full(DIMS, 1.0)
TARGET = np.stack([np.linspace(-0.6, 0.7, HORIZON), 0.5 * np.sin(np.linspace(0, 3, HORIZON))], axis=1)


def quadratic(sequences):
    return np.sum((sequences - TARGET) ** 2, axis=(1, 2))


def test_mppi_beats_random_shooting_on_a_quadratic_at_the_same_sample_budget():
    config = MPPIConfig(samples=64, iterations=4, temperature=0.05)
    ours, shooting = [], []
    for seed in range(10):
        result = mppi(quadratic, np.zeros((HORIZON, DIMS)), LOW, HIGH, np.full(DIMS, 0.3), config,
                      np.random.default_rng(seed))
        ours.append(quadratic(result.mean[None])[0])
        shooting.append(random_shooting(quadratic, HORIZON, LOW, HIGH, 64 * 4, np.random.default_rng(seed))[1])
        assert np.all(np.diff(result.costs) <= 0) and result.best_cost == pytest.approx(result.costs[-1])
    assert np.median(ours) < 0.1 * np.median(shooting), (np.median(ours), np.median(shooting))
    assert max(ours) < min(shooting)


def test_the_plan_respects_the_bounds_and_warm_starts_closer():
    beyond = TARGET * 3.0  # the optimum lies outside the box: the plan must stop on its faces

    def cost(v):
        return np.sum((v - beyond) ** 2, axis=(1, 2))

    config = MPPIConfig(samples=128, iterations=5, temperature=0.02)
    result = mppi(cost, np.zeros((HORIZON, DIMS)), LOW, HIGH, np.full(DIMS, 0.5), config, np.random.default_rng(0))
    assert np.all(result.mean >= LOW - 1e-12) and np.all(result.mean <= HIGH + 1e-12)
    assert np.abs(result.best - np.clip(beyond, LOW, HIGH)).max() < 0.35
    warm = mppi(cost, result.mean, LOW, HIGH, np.full(DIMS, 0.5), MPPIConfig(samples=8, iterations=1),
                np.random.default_rng(1))
    cold = mppi(cost, np.zeros((HORIZON, DIMS)), LOW, HIGH, np.full(DIMS, 0.5), MPPIConfig(samples=8, iterations=1),
                np.random.default_rng(1))
    assert warm.best_cost < cold.best_cost


def test_same_seed_same_plan():
    args = (quadratic, np.zeros((HORIZON, DIMS)), LOW, HIGH, np.full(DIMS, 0.3), MPPIConfig(samples=32))
    a, b = mppi(*args, np.random.default_rng(5)), mppi(*args, np.random.default_rng(5))
    assert np.array_equal(a.mean, b.mean) and a.best_cost == b.best_cost


def test_the_noise_has_its_std_and_its_step_to_step_correlation():
    eps = correlated_noise(np.random.default_rng(0), 20000, 5, np.array([0.2, 0.05]), 0.6)
    assert np.allclose(eps.std(axis=0), [[0.2, 0.05]] * 5, rtol=0.03)
    lag = [np.corrcoef(eps[:, t, 0], eps[:, t + 1, 0])[0, 1] for t in range(4)]
    assert np.allclose(lag, 0.6, atol=0.03)


def test_weights_follow_the_closed_form_and_drop_infeasible_samples():
    w = weights(np.array([0.0, 1.0, 2.0, np.inf]), temperature=0.5)
    expected = np.exp(-np.array([0.0, 0.5, 1.0]) / 0.5)
    assert np.allclose(w[:3], expected / expected.sum()) and w[3] == 0.0
    assert np.allclose(weights(np.array([3.0, 3.0]), 0.1), 0.5)


def test_shifted_moves_the_plan_forward_and_repeats_its_last_action():
    plan = np.arange(6.0).reshape(3, 2)
    assert np.array_equal(shifted(plan), [[2, 3], [4, 5], [4, 5]])


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="temperature"):
        MPPIConfig(temperature=0)
    with pytest.raises(ValueError, match="correlation"):
        MPPIConfig(correlation=1.0)
