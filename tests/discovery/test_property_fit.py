"""The probe's per-object fit of φ (adaptigraph/discovery/fit.py) on a known cost: a 2-D property whose
cost has a second, shallower valley where one property at a time from the start looks first (as a
box's CoP: each coordinate alone finds another way to turn the box), searched from its product grid,
and one property after the other for comparison."""

import numpy as np

from adaptigraph.discovery.fit import PhysicsFit
from registry import get_material
from registry.schema import to_unit

TRUTH = np.array([[0.2, 0.9], [0.85, 0.1]])  # normalized φ of two objects
TRAP = np.array([[0.8, 0.5], [0.2, 0.5]])  # a shallower valley each, across the start's axes


class KnownCost:
    """ReplayErrors' interface over two objects of two pushes each, the error a function of φ."""

    def __init__(self, material):
        self.material, self.episodes = material, [None, None]
        self.props = list(material.properties.items())

    def masks(self):
        return np.array([True, False, True, False]), np.array([False, True, False, True])

    def episode_of(self):
        return np.array([0, 0, 1, 1])

    def cost(self, params: dict, e: int) -> float:
        u = np.array([to_unit(params[n], *q.range, False) for n, q in self.props])
        return float(min(4 * np.sum((u - TRUTH[e]) ** 2), 0.02 + 4 * np.sum((u - TRAP[e]) ** 2)))

    def run(self, settings, pushes=None):
        owner, errors = self.episode_of(), []
        for per_object in settings:
            err = np.array([self.cost(per_object[e], e) for e in owner])
            errors.append(np.where(pushes if pushes is not None else True, err, np.nan))
        return [[None] * 4 for _ in settings], errors


def fitted(joint: bool) -> np.ndarray:
    box = get_material("box")
    fit = PhysicsFit(box, KnownCost(box), np.linspace(-0.2, 1.2, 10))
    fit.joint = joint
    phi, replays = fit.fit_properties(np.full((2, 2), 0.5))
    assert len(replays) == 2 and all(len(r) == 10 for r in replays)  # each property's grid, for the signatures
    return phi


def test_a_2d_property_is_found_from_its_product_grid_where_one_axis_at_a_time_stops_in_another_valley():
    assert PhysicsFit(get_material("box"), KnownCost(get_material("box")), np.linspace(-0.2, 1.2, 10)).joint
    joint, axes = np.abs(fitted(True) - TRUTH).max(axis=1), np.abs(fitted(False) - TRUTH).max(axis=1)
    assert (joint < 0.02).all(), joint  # the grid's step is 0.156: refined to within its eighth
    assert (axes > 0.3).all(), axes  # both objects in the other valley
