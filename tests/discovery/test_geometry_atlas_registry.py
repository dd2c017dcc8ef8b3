"""Discovery building blocks that need no simulator: curve ordering, the residual atlas, the registry edit."""

import numpy as np
import pytest
import yaml

from adaptigraph.discovery.atlas import atlas
from adaptigraph.discovery.compare import Residuals
from adaptigraph.discovery.fit import LocalFit
from adaptigraph.pointcloud import natural_spline, order_chain, resample_polyline, smooth_curve
from registry import DEFAULT_PATH, RegistryError, load_registry
from registry.edit import promote_effect


def curve(n=30):
    t = np.linspace(0, 1, n)
    return np.stack([0.27 * t, 0.05 * np.sin(6 * t), np.full(n, 0.005)], axis=1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_order_chain_recovers_the_curve_from_any_permutation(seed):
    points = curve()
    perm = np.random.default_rng(seed).permutation(len(points))
    order = perm[order_chain(points[perm])]
    assert list(order) in (list(range(30)), list(range(29, -1, -1)))


def test_resample_polyline_spacing_is_equal_and_ends_are_kept():
    out = resample_polyline(curve(), 40)
    gaps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    assert np.allclose(out[[0, -1]], curve()[[0, -1]])
    assert gaps.std() / gaps.mean() < 0.05


def test_natural_spline_is_scipys_natural_cubic_spline():
    from scipy.interpolate import CubicSpline

    rng = np.random.default_rng(5)
    for n in (2, 3, 4, 41):
        s = np.concatenate([[0.0], np.cumsum(rng.uniform(0.001, 0.01, n - 1))])
        y = rng.normal(scale=0.05, size=(n, 3))
        x = np.concatenate([np.linspace(0.0, s[-1], 300), s])  # the knots themselves included
        reference = CubicSpline(s, y, bc_type="natural")(x)
        np.testing.assert_allclose(natural_spline(s, y, x), reference, rtol=0, atol=1e-15)


def test_smooth_curve_keeps_clean_samples_and_smooths_noisy_ones():
    """A curve through 30 clean samples of a smooth curve (curvature up to ~15 /m) lies on it; through
    30 samples of a line with 2 mm of noise it lies at less than half the samples' distance from the
    line and keeps the line's length (the polyline through them is 5-10% longer)."""
    fine = np.linspace(0, 1, 3000)
    truth = np.stack([0.27 * fine, 0.02 * np.sin(6 * fine), np.full(3000, 0.005)], axis=1)
    samples = truth[np.linspace(0, 2999, 30).round().astype(int)]
    out = smooth_curve(samples, 200)
    gaps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    assert gaps.std() / gaps.mean() < 0.02 and np.allclose(out[[0, -1]], samples[[0, -1]], atol=1e-4)
    assert np.min(np.linalg.norm(out[:, None] - truth[None], axis=2), axis=1).max() < 1e-4

    t = np.linspace(0, 0.29, 30)
    line = np.stack([t, 0.5 * t, np.full(30, 0.005)], axis=1)
    along = (line[-1] - line[0]) / np.linalg.norm(line[-1] - line[0])

    def off_line(points):  # RMS distance from the line: the shape's error, not a slide along it
        d = points - line[0]
        return np.sqrt(((d - np.outer(d @ along, along)) ** 2).sum(axis=1).mean())

    length = lambda p: np.linalg.norm(np.diff(p, axis=0), axis=1).sum()  # noqa: E731
    for seed in range(3):
        noisy = line + np.random.default_rng(seed).normal(scale=0.002, size=line.shape)
        out = smooth_curve(noisy, 100)
        assert off_line(out) < 0.5 * off_line(noisy)
        assert abs(length(out) / length(line) - 1) < 0.03 < length(noisy) / length(line) - 1


def test_parabola_vertex_finds_a_parabolas_minimum_and_keeps_an_edge_best():
    from adaptigraph.discovery.fit import parabola_vertex

    x = np.array([0.0, 1.0, 2.0, 3.0])
    assert parabola_vertex(x, (x - 1.3) ** 2 + 2) == pytest.approx(1.3)
    assert parabola_vertex(x, x) == 0.0  # best at an edge: the edge
    assert parabola_vertex(x, np.array([3.0, 1.0, 1.0, 3.0])) == pytest.approx(1.5)


def test_the_profile_search_brackets_in_the_coarse_grids_step_when_the_default_splits_one():
    """Damping's default (1) lies inside its first grid interval (0, 3.3): the bracket must still move in
    steps of 3.3 and reach a large value from a low coarse best (it stopped at 8.7 for a true 18.1)."""
    from adaptigraph.discovery.fit import PhysicsFit
    from registry import get_material

    material = get_material("rope")
    effect = material.effects["damping"]
    values = np.unique(np.concatenate([np.linspace(*effect.range, 7), [effect.default]]))
    search = PhysicsFit.__new__(PhysicsFit)  # the search alone: refits replaced by a known cost
    search.material, search.props, search.say = material, [], lambda _msg: None
    search.local_fits = lambda start, name, vs, known=None: [LocalFit((v - 14.2) ** 2, np.full(3, v), start) for v in vs]
    coarse = np.where(values == values[3], 0.0, 1.0)  # the coarse grid (at the base's φ) best at 6.7
    best, errors = search.profile_search("damping", values, coarse, np.zeros((2, 1)))
    assert best == pytest.approx(14.2)  # three moves of the bracket, then the parabola's vertex
    assert errors[0] == best


def test_the_profile_search_walks_from_the_default_to_a_large_damping_without_refitting_a_value_twice():
    """The coarse grid at the base's φ is best at the default (φ was fitted there): a true damping of 18.1
    is five grid steps away, and each move refits one new value only (17.7 - 3.3 is 14.3 again)."""
    from adaptigraph.discovery.fit import PhysicsFit
    from registry import get_material

    material = get_material("rope")
    effect = material.effects["damping"]
    values = np.unique(np.concatenate([np.linspace(*effect.range, 7), [effect.default]]))
    search = PhysicsFit.__new__(PhysicsFit)
    search.material, search.props, search.say = material, [], lambda _msg: None
    tried = []

    def local_fits(start, name, vs, known=None):
        tried.extend(vs)
        return [LocalFit((v - 18.1) ** 2, np.full(3, v), start) for v in vs]

    search.local_fits = local_fits
    best, _ = search.profile_search("damping", values, np.where(values == effect.default, 0.0, 1.0), np.zeros((2, 1)))
    assert best == pytest.approx(18.1)
    assert min(np.diff(np.sort(tried))) > 1e-6


def test_the_refit_polish_steps_towards_the_better_neighbour_into_a_notch():
    """After steps of 1, 1/2 and 1/4 of a grid step either side, one step of 1/8 on the side of the better
    nearest neighbour: a φ the quarter step's lattice left 0.015 off a notch at 0.622 comes within 0.005,
    at one more replay a lane."""
    from adaptigraph.discovery.fit import PhysicsFit, towards_better

    assert towards_better({0.0: 3.0, 1.0: 1.0, 2.0: 2.0}, 0.25) == 1.25
    assert towards_better({0.0: 3.0, 1.0: 1.0, 1.2: 2.0}, 0.5) == pytest.approx(1.1)  # at most half-way
    assert towards_better({1.0: 1.0, 2.0: 2.0}, 0.5) == 1.5 and towards_better({1.0: 1.0}, 0.5) == 1.0
    search = PhysicsFit.__new__(PhysicsFit)
    search.grid = np.linspace(-0.2, 1.2, 10)
    search.props, search.objects = [("stiffness", None)], 1
    search.owner, search.fit_mask = np.zeros(2, dtype=int), np.ones(2, dtype=bool)
    search.params = lambda row, effects=None: float(row[0])
    runs = []

    def run(settings):
        runs.append(len(settings))
        return None, [np.full(2, abs(s[0] - 0.622)) for s in settings]

    search.run = run
    for polish, off in ((0, 0.016), (1, 0.005)):
        phis, costs, errs = [np.array([[0.5681]])], [np.array([0.622 - 0.5681])], [np.full(2, 0.622 - 0.5681)]
        runs.clear()
        search.pattern_search(phis, [None], costs, errs, search.grid[1] - search.grid[0], 3, polish)
        assert abs(phis[0][0, 0] - 0.622) < off and runs == [2, 2, 2] + [1] * polish
        assert polish or abs(phis[0][0, 0] - 0.622) > 0.014  # the lattice alone stays off
        assert costs[0][0] == pytest.approx(abs(phis[0][0, 0] - 0.622)) and errs[0][0] == costs[0][0]


def test_the_profile_search_refits_from_the_phi_of_the_best_value_near():
    """φ follows the trade-off along the value: every refit after the first bracket starts from the φ found
    at the best value tried so far, not from the base's (a tilt's refits from the base's φ stalled); and a
    cost sharper than a parabola is refined by golden-section steps, each into the wider gap beside the best
    value. The first bracket's starts are the coarse grid's replays, not replayed again."""
    from adaptigraph.discovery.fit import PhysicsFit
    from registry import get_material

    material = get_material("rope")
    values = np.linspace(-0.35, 0.35, 7)
    search = PhysicsFit.__new__(PhysicsFit)
    search.material, search.props, search.say = material, [], lambda _msg: None
    starts, calls = [], []

    def local_fits(start, name, vs, known=None):  # φ found at a value: the value itself
        starts.append((tuple(vs), float(start[0, 0])))
        calls.append(known)
        return [LocalFit(abs(v - 0.3208), np.full(3, v), np.full_like(start, v)) for v in vs]  # sharper than a parabola

    search.local_fits = local_fits
    coarse_errors = [np.full(3, 100.0 + g) for g in values]  # what the coarse grid replayed at the base's φ
    best, _ = search.profile_search("table_tilt", values, np.where(values == values[4], 0.0, 1.0), np.full((2, 1), -9.0),
                                    coarse_errors)
    assert best == pytest.approx(0.3208, abs=0.002)  # the grid's 0.35, then 0.305, 0.278 (worse), 0.322
    assert starts[0][1] == -9.0  # the first bracket from the base's φ
    assert [float(k[0]) for k in calls[0]] == pytest.approx([100.0 + v for v in starts[0][0]])  # not replayed again
    assert all(known is None for known in calls[1:])
    # each step one value, 0.382 of the wider gap from the best: below 0.35 (nothing above), below 0.305
    # (0.072 to 0.233 against 0.045 to 0.35), then above it (0.045 against 0.028 to 0.278)
    g = (3 - 5 ** 0.5) / 2
    first = 0.35 - g * (0.35 - values[5])
    second = first - g * (first - values[5])
    assert [vs for vs, _ in starts[-3:]] == [(pytest.approx(first),), (pytest.approx(second),),
                                             (pytest.approx(first + g * (0.35 - first)),)]
    assert all(start != -9.0 for _, start in starts[1:])
    for vs, start in starts[1:]:  # each from the best value's φ tried before
        assert all(abs(v - start) <= (values[1] - values[0]) + 1e-9 for v in vs)


def test_the_profile_search_finds_a_lopsided_minimum_on_the_far_side_of_the_grid_point():
    """A slippery table's cost (friction 0.185, refitted φ, seed 6184 of the tuning base): steep below the
    truth, shallow above, so the coarse grid's best is 0.258 and every value tried above it (the parabola's
    vertex among them) is better than 0.05. Steps towards the better neighbour stayed at 0.258 (+40%);
    the golden-section steps go into the wider gap below it."""
    from adaptigraph.discovery.fit import PhysicsFit
    from registry import get_material

    material = get_material("rope")
    effect = material.effects["table_friction"]
    values = np.unique(np.concatenate([np.linspace(*effect.range, 7), [effect.default]]))
    search = PhysicsFit.__new__(PhysicsFit)
    search.material, search.props, search.say = material, [], lambda _msg: None
    cost = lambda v: 127.0 * (0.185 - v) if v < 0.185 else 45.0 * (v - 0.185)  # mm, as measured around 0.185
    search.local_fits = lambda start, name, vs, known=None: [LocalFit(cost(v), np.full(3, v), start) for v in vs]
    coarse = np.where(values == effect.default, 0.0, 1.0)  # at the base's φ (fitted at the default) the default is best
    best, _ = search.profile_search("table_friction", values, coarse, np.full((2, 1), 0.5), None)
    assert best == pytest.approx(0.185, rel=0.05)


def test_an_effects_search_reaches_beyond_its_declared_range_within_its_bounds():
    """The searched range: 20% of the declared width beyond either end, clipped to the physical bounds;
    the profile search follows a cost whose minimum lies beyond the declared end (a rig's friction of 1.4
    that slides like 1.65 in the simulator) and stops there, not at 1.5."""
    from adaptigraph.discovery.fit import PhysicsFit, searched_range
    from registry import get_material

    material = get_material("rope")
    friction, damping, tilt = (material.effects[n] for n in ("table_friction", "damping", "table_tilt"))
    assert searched_range(friction, 0.2) == pytest.approx((0.0, 1.79))  # 0.05 - 0.29 clipped to the bound 0
    assert searched_range(damping, 0.2) == pytest.approx((0.0, 24.0))
    assert searched_range(tilt, 0.2) == pytest.approx((-0.49, 0.49))
    assert searched_range(friction.model_copy(update={"bounds": None}), 0.2) == pytest.approx((0.05, 1.5))
    assert searched_range(friction, 0.0) == pytest.approx((0.05, 1.5))
    values = np.unique(np.concatenate([np.linspace(*friction.range, 7), [friction.default]]))
    cost = lambda v: abs(v - 1.65)
    for extension, expected in ((0.2, 1.65), (0.0, 1.5)):
        search = PhysicsFit.__new__(PhysicsFit)
        search.material, search.props, search.say = material, [], lambda _msg: None
        search.effect_extension = extension
        search.local_fits = lambda start, name, vs, known=None: [LocalFit(cost(v), np.full(3, v), start) for v in vs]
        best, _ = search.profile_search("table_friction", values, np.array([cost(v) for v in values]),
                                        np.full((2, 1), 0.5), None)
        assert best == pytest.approx(expected, abs=0.02)


def test_a_rope_outline_is_its_shape_whichever_particles_sampled_it():
    """Chamfer between outlines compares shapes: 30 farthest-point samples of a 40-particle rope match its
    outline to a fraction of a millimetre (the particles themselves are mm apart), and a 2 mm shift shows.
    The rope bends at up to 10 /m, the registry's largest initial curvature."""
    import torch

    from adaptigraph.metrics import chamfer
    from adaptigraph.pointcloud import farthest_point_indices
    from registry import get_material
    from sim import outline

    rope = get_material("rope")
    t = np.linspace(0, 1, 30)
    full = resample_polyline(np.stack([0.27 * t, 0.02 * np.sin(6 * t), np.full(30, 0.005)], axis=1), 40)
    sampled = full[np.random.default_rng(0).permutation(farthest_point_indices(full, 30))]
    cd = lambda a, b: float(chamfer(torch.from_numpy(a), torch.from_numpy(b)))  # noqa: E731
    assert cd(full, sampled) > 1e-3
    assert cd(outline(rope, full, ordered=True), outline(rope, sampled)) < 3e-4
    shifted = outline(rope, sampled + [0.0, 0.002, 0.0])
    assert 3e-3 < cd(outline(rope, full, ordered=True), shifted) < 4.2e-3  # both directions summed: ~2 x 2 mm


def residuals(rng, pushes=10, per_push=200, bias=None, scale=0.003):
    n = pushes * per_push
    res = rng.normal(scale=scale, size=(n, 3))
    near = rng.uniform(0, 0.2, n)
    if bias is not None:
        res[near < 0.02] += bias
    return Residuals(residual=res, tool_distance=near, pushing=rng.uniform(size=n) < 0.8,
                     speed=rng.uniform(0, 0.01, n), radial=rng.uniform(0, 1, n), direction=rng.uniform(-3, 3, n),
                     x=rng.uniform(-0.3, 0.3, n), push=np.repeat(np.arange(pushes), per_push), exact=np.ones(n, bool))


def test_atlas_flags_the_group_with_a_bias_and_nothing_on_null_like_data():
    rng = np.random.default_rng(0)
    null = residuals(rng)
    same = atlas(residuals(rng), null)
    assert not any(g.flagged for g in same)
    biased = atlas(residuals(rng, bias=np.array([0.006, 0.0, 0.0])), null)
    flagged = {(g.stratum, g.label) for g in biased if g.flagged}
    assert ("distance to tool", "< 2 cm") in flagged
    near = next(g for g in biased if g.label == "< 2 cm")
    assert near.bias[0] == pytest.approx(0.006, abs=0.001) and near.ratio > 1.3
    assert ("distance to tool", "> 10 cm") not in flagged


def test_promote_effect_moves_it_to_the_properties_and_keeps_comments(tmp_path):
    target = promote_effect(DEFAULT_PATH, tmp_path / "registry.yaml", "rope", "table_tilt")
    rope = load_registry(target).materials["rope"]
    assert list(rope.properties) == ["stiffness", "table_tilt"] and "table_tilt" not in rope.effects
    tilt = rope.properties["table_tilt"]
    assert tilt.range == (-0.35, 0.35) and tilt.bounds == (-0.6, 0.6) and tilt.sampling == "uniform"
    assert "# The one place where materials are declared" in target.read_text()
    shipped = yaml.safe_load(DEFAULT_PATH.read_text())
    assert "table_tilt" in shipped["materials"]["rope"]["effects"]  # the shipped file is untouched


def test_promote_effect_rejects_an_undeclared_effect_and_writes_nothing(tmp_path):
    with pytest.raises(RegistryError, match=r"no effect 'glue'.*declared: table_friction, mass, damping, table_tilt"):
        promote_effect(DEFAULT_PATH, tmp_path / "registry.yaml", "rope", "glue")
    assert not (tmp_path / "registry.yaml").exists()


def test_an_effect_a_property_absorbs_exactly_is_not_promoted(tmp_path):
    """Rope mass: only EI/m enters the motion, so as a property it could never be told from stiffness."""
    with pytest.raises(RegistryError, match=r"'mass' of 'rope' is absorbed exactly by the property 'stiffness'"):
        promote_effect(DEFAULT_PATH, tmp_path / "registry.yaml", "rope", "mass")
    assert not (tmp_path / "registry.yaml").exists()


def test_an_effect_declared_invisible_is_not_promoted_nor_probed(tmp_path):
    """Box mass: every force on a pushed box scales with its mass, so its motion does not depend on it."""
    from adaptigraph.discovery.probe import candidate_effects
    from registry import get_material

    with pytest.raises(RegistryError, match=r"'mass' of 'box' is declared invisible"):
        promote_effect(DEFAULT_PATH, tmp_path / "registry.yaml", "box", "mass")
    assert not (tmp_path / "registry.yaml").exists()
    tried = candidate_effects(get_material("box"))
    assert "mass" not in tried and {"table_tilt", "stick_friction"} <= set(tried)


def test_a_candidate_confused_with_a_property_is_named_only_when_scored_with_the_property_refitted():
    """Signatures are local: a knob moving the outcome like stiffness may still explain what no stiffness
    can, which the profile search (stiffness refitted along the value) shows; a gain at the base's φ could
    be the property's to take and is not trusted."""
    from adaptigraph.discovery.probe import Candidate, Probe, answer

    along = np.array([1.0, 0.0, 0.0])
    sigs = {"stiffness": along, "table_friction": along, "damping": np.array([0.0, 1.0, 0.0])}

    def verdict(refitted):
        friction = Candidate("table_friction", 1.3, 0.5, 0.8, (0.7, 0.9), null_gain=0.02, null_threshold=0.1,
                             refitted=refitted)
        damping = Candidate("damping", 1.0, 1.0, 0.01, (-0.01, 0.02), null_gain=0.0, null_threshold=0.05)
        return answer(Probe("rope", {}, 0.01, [friction, damping], sigs, (2, 2)), ["stiffness"])

    assert verdict(refitted=True) == "table_friction"
    assert verdict(refitted=False) == "none"
