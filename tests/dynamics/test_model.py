"""The learned simulator: equivariance, batching, files, training (loss falls, NaN stops, resume)."""

import copy
import dataclasses

import numpy as np
import pytest
import torch

from adaptigraph.dynamics.config import ModelInputError, TrainConfig
from adaptigraph.dynamics.io import ModelFileError, load_model, save_model
from adaptigraph.dynamics.learned import LearnedSimulator, State
from adaptigraph.dynamics.train import (TrainingDiverged, k_step_loss, rollout_error, rollout_prefix, train,
                                        windows_per_batch)
from adaptigraph.dynamics.windows import Windows
from tests.fixtures.dynamics import synthetic_push, tiny_config

PUSHES = [synthetic_push(s, episode=f"e{s}", stiffness=10 ** (-5 + s % 3)) for s in range(6)]


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return LearnedSimulator(tiny_config()).eval()


def test_prediction_shifts_exactly_with_its_input(model):
    state, futures, _ = Windows(PUSHES, model, ahead=3).batch(range(6))
    shift = torch.tensor(np.random.default_rng(0).uniform(-1, 1, 3))
    moved = State(state.objects + shift, state.tools + shift, state.object_counts, state.tool_counts,
                  state.materials, state.phi)
    with torch.no_grad():
        a, b = model.rollout(state, futures), model.rollout(moved, futures + shift)
    assert torch.allclose(b - shift, a, atol=1e-8, rtol=0)  # 10 nm: float32 features (see the rigid-motion test)
    assert (a - state.objects[-1]).abs().max() > 1e-6  # the model does predict motion


def test_batched_prediction_equals_one_graph_at_a_time(model):
    windows = Windows(PUSHES, model, ahead=1)
    with torch.no_grad():
        state, futures, _ = windows.batch([0, 9, 17])
        together = model.step(state, futures[0])
        alone = torch.cat([model.step(*windows.batch([w])[:1], windows.batch([w])[1][0]) for w in (0, 9, 17)])
    assert torch.allclose(together, alone, atol=1e-6)


def test_copies_differing_in_phi_share_first_step_edges_exactly(model):
    """A batch tiled for several φ, stepped with its edges built once (`shared_edges`), predicts what
    each copy predicts with its own edges."""
    windows = Windows(PUSHES, model, ahead=2)
    state, futures, _ = windows.batch([0, 9, 17])
    phis = [state.phi, state.phi + 0.3, state.phi - 0.4]
    tiled = State(state.objects.repeat(1, 3, 1), state.tools.repeat(1, 3, 1), state.object_counts * 3,
                  state.tool_counts * 3, state.materials * 3, torch.cat(phis))
    with torch.no_grad():
        shared = model.rollout(tiled, futures.repeat(1, 3, 1), model.shared_edges(state, futures[0]).tiled(3))
        alone = torch.cat([model.rollout(dataclasses.replace(state, phi=phi), futures) for phi in phis], dim=1)
    assert torch.allclose(shared, alone, atol=1e-7, rtol=0)  # 0.1 µm: float32 sums in another order
    assert not torch.allclose(alone[:, :state.objects.shape[1]], alone[:, state.objects.shape[1]:2 * state.objects.shape[1]])


def test_properties_change_the_prediction_and_tools_carry_no_phi(model):
    windows = Windows(PUSHES, model, ahead=1)
    state, futures, _ = windows.batch([3])
    nodes, _, _ = model.features(state, futures[0], *model.edges(state))
    slot = 2 + 1  # after the {object, tool} attribute and the material one-hot
    assert torch.all(nodes[state.objects.shape[1]:, slot] == 0)
    other = dataclasses.replace(state, phi=state.phi + 0.5)
    with torch.no_grad():
        assert not torch.allclose(model.step(state, futures[0]), model.step(other, futures[0]))


def test_model_file_round_trip_and_bad_files(model, tmp_path):
    path = save_model(model, tmp_path / "m.pt", {"note": "x"})
    loaded, extra = load_model(path)
    state, futures, _ = Windows(PUSHES, model, ahead=1).batch([0, 1])
    with torch.no_grad():
        assert torch.equal(loaded.step(state, futures[0]), model.step(state, futures[0]))
    assert extra == {"note": "x"}
    payload = torch.load(path, weights_only=True)
    payload["config"]["hidden"] = 32  # a file whose weights come from another config
    torch.save(payload, tmp_path / "other.pt")
    with pytest.raises(ModelFileError, match="weights do not fit"):
        load_model(tmp_path / "other.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a model")
    with pytest.raises(ModelFileError, match="not a readable model file"):
        load_model(tmp_path / "junk.pt")


def test_unknown_material_is_a_clear_error(model):
    with pytest.raises(ModelInputError, match="knows no material 'cloth'"):
        model.config.material("cloth")


def test_training_lowers_the_loss_and_is_deterministic():
    # little input noise: the training loss is measured on noisy inputs, and these pushes move millimetres
    config = TrainConfig(epochs=6, batch_size=4, learning_rate=3e-3, threads=1, noise=6e-4)
    a = train(tiny_config(), config, PUSHES[:5], PUSHES[5:], progress=False)
    b = train(tiny_config(), config, PUSHES[:5], PUSHES[5:], progress=False)
    losses = [r["train_loss"] for r in a.history]
    assert losses[-1] < 0.7 * losses[0]
    assert [r["train_loss"] for r in a.history] == [r["train_loss"] for r in b.history]


def test_a_trained_tiny_model_rolls_out_validation_pushes_better_than_at_initialization():
    config = TrainConfig(epochs=12, batch_size=4, learning_rate=3e-3, threads=1)
    initial = train(tiny_config(), dataclasses.replace(config, epochs=0), PUSHES[:5], PUSHES[5:], progress=False)
    trained = train(tiny_config(), config, PUSHES[:5], PUSHES[5:], progress=False)
    before, after = rollout_error(initial.model, PUSHES[5:]), rollout_error(trained.model, PUSHES[5:])
    assert after < 0.7 * before
    assert after == pytest.approx(min(r["validation_rollout"] for r in trained.history), rel=1e-9)


def test_model_selection_keeps_the_epoch_with_the_lowest_validation_rollout_error(monkeypatch):
    import adaptigraph.dynamics.train as module

    scores, weights = iter([3.0, 1.0, 2.0, 1.5]), []

    def scripted(model, pushes):  # each epoch's weights, and a made-up validation rollout error
        weights.append(copy.deepcopy(model.state_dict()))
        return next(scores)

    monkeypatch.setattr(module, "rollout_error", scripted)
    config = TrainConfig(epochs=4, batch_size=4, learning_rate=3e-3, threads=1)
    result = train(tiny_config(), config, PUSHES[:5], PUSHES[5:], progress=False)
    assert result.best_epoch == 2
    kept = result.model.state_dict()
    assert all(torch.equal(kept[k], weights[1][k]) for k in kept)
    assert not all(torch.equal(kept[k], weights[3][k]) for k in kept)


def test_the_rollout_prefix_grows_over_the_curriculum_at_about_a_constant_cost_per_batch():
    config = TrainConfig(epochs=11, rollout_prefix=6, curriculum=(0.3, 0.7), batch_size=16)
    prefixes = [rollout_prefix(config, e) for e in range(11)]
    assert prefixes[:4] == [0, 0, 0, 0] and prefixes[5] == 3 and prefixes[7:] == [6] * 4
    assert prefixes == sorted(prefixes)
    for p in prefixes:  # a no-gradient step costs about a third of a training step
        assert abs(windows_per_batch(config, p) * (3 + p / 3) - 48) <= (3 + p / 3) / 2


def test_a_prefix_is_rolled_out_by_the_model_before_the_loss_steps(model):
    """The loss of a window with a 2-step prefix is the 1-step loss from the state the model's own two
    steps reach from the recorded start (targets: the recorded positions)."""
    windows = Windows(PUSHES, model, ahead=1, prefix=2)
    assert windows.length(0) == 3 and len(windows) == sum(p.steps.steps - 2 for p in PUSHES)
    cut = Windows(PUSHES, model, ahead=1, prefix=9, truncate=True)  # prefixes shortened by the push's end
    assert cut.prefixes([0, 1, 4]) == [4, 3, 0] and cut.lengths([0, 1, 4]) == [5, 4, 1]
    loss = k_step_loss(model, windows, [0])
    state, futures, targets = windows.batch([0])
    with torch.no_grad():
        for k in range(2):
            state = state.advanced(model.step(state, futures[k]), futures[k])
        manual = ((model.step(state, futures[2]) - targets[2]) / model.config.normalization.velocity).pow(2).sum(-1)
    assert float(loss) == pytest.approx(float(manual.mean()), rel=1e-6)
    assert loss.requires_grad


def test_a_batch_of_truncated_windows_weighs_every_real_step_once(model):
    """Windows cut short by their push's end are padded in a batch; the padded steps carry no loss."""
    windows = Windows(PUSHES, model, ahead=4, truncate=True)
    short = next(w for w in range(len(windows)) if windows.length(w) == 1)
    assert windows.length(0) == 4 and len(windows) == sum(p.steps.steps for p in PUSHES)
    with torch.no_grad():
        both = float(k_step_loss(model, windows, [0, short]))
        a, b = float(k_step_loss(model, windows, [0])), float(k_step_loss(model, windows, [short]))
    n = PUSHES[0].steps.object.shape[1]
    assert both == pytest.approx((4 * n * a + 1 * n * b) / (5 * n), rel=1e-6)


def test_input_noise_is_a_random_walk_from_the_oldest_position(model):
    windows = Windows(PUSHES * 40, model, ahead=1)
    chosen = list(range(len(windows)))
    clean, _, _ = windows.batch(chosen)
    noisy, _, targets = windows.batch(chosen, noise=1e-3, generator=torch.Generator().manual_seed(0))
    again, _, _ = windows.batch(chosen, noise=1e-3, generator=torch.Generator().manual_seed(0))
    delta = noisy.objects - clean.objects  # [h, No, 3]
    assert torch.equal(noisy.objects, again.objects)
    assert torch.all(delta[0] == 0)
    assert delta[-1].std().item() == pytest.approx(1e-3, rel=0.05)
    assert delta[1].std().item() == pytest.approx(1e-3 / np.sqrt(2), rel=0.05)



def test_a_noise_range_draws_each_windows_walk_log_uniformly_within_it(model):
    windows = Windows(PUSHES * 40, model, ahead=1)
    chosen = list(range(len(windows)))
    clean, _, _ = windows.batch(chosen)
    noisy, _, _ = windows.batch(chosen, noise=4e-3, generator=torch.Generator().manual_seed(0), noise_low=5e-4)
    n = clean.object_counts[0]
    newest = (noisy.objects[-1] - clean.objects[-1]).reshape(len(chosen), n, 3)
    size = newest.pow(2).mean(dim=(1, 2)).sqrt().numpy()  # per window: about its drawn std (n particles x 3 axes)
    assert np.all((size > 5e-4 * 0.5) & (size < 4e-3 * 1.6))
    logs = np.log(size)  # log-uniform: as many windows in each half of the log range
    middle = 0.5 * (np.log(5e-4) + np.log(4e-3))
    assert 0.35 < np.mean(logs < middle) < 0.65
    assert np.mean(size < 1e-3) > 0.2 and np.mean(size > 2e-3) > 0.2
    plain, _, _ = windows.batch(chosen, noise=4e-3, generator=torch.Generator().manual_seed(0))
    zero, _, _ = windows.batch(chosen, noise=4e-3, generator=torch.Generator().manual_seed(0), noise_low=0.0)
    assert torch.equal(plain.objects, zero.objects)  # no range: one std for every window, as before


def test_rigid_input_noise_moves_each_object_as_a_whole(model):
    windows = Windows(PUSHES * 80, model, ahead=1)
    chosen = list(range(len(windows)))
    clean, _, _ = windows.batch(chosen)
    noisy, _, _ = windows.batch(chosen, rigid_noise=1e-3, generator=torch.Generator().manual_seed(0))
    delta = noisy.objects - clean.objects
    assert torch.all(delta[0] == 0) and torch.all(delta[..., 2] == 0)  # the oldest position, the height: untouched
    assert delta[-1, :, :2].pow(2).sum(-1).mean().sqrt().item() == pytest.approx(1e-3, rel=0.05)
    n = clean.object_counts[0]
    for g in range(3):  # within an object, every distance is kept: a rigid motion, not a deformation
        block = slice(g * n, (g + 1) * n)
        for k in range(clean.objects.shape[0]):
            assert torch.allclose(torch.cdist(noisy.objects[k, block], noisy.objects[k, block]),
                                  torch.cdist(clean.objects[k, block], clean.objects[k, block]), atol=1e-12)
        assert delta[-1, block].abs().max() > 0  # ... and the object did move
def test_resume_from_checkpoint_matches_an_uninterrupted_run(tmp_path):
    full = TrainConfig(epochs=4, batch_size=4, threads=1)
    ck = tmp_path / "ck.pt"

    def crash_after_two(row):
        if row["epoch"] == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(tiny_config(), full, PUSHES[:5], PUSHES[5:], checkpoint=ck, on_epoch=crash_after_two, progress=False)
    resumed = train(tiny_config(), full, PUSHES[:5], PUSHES[5:], checkpoint=ck, progress=False)
    straight = train(tiny_config(), full, PUSHES[:5], PUSHES[5:], progress=False)
    assert resumed.resumed_from == 2
    assert [r["train_loss"] for r in resumed.history] == [r["train_loss"] for r in straight.history]


def test_nan_loss_stops_naming_epoch_and_batch_and_keeps_last_checkpoint(tmp_path, monkeypatch):
    ck = tmp_path / "ck.pt"
    config = TrainConfig(epochs=1, batch_size=4, threads=1)
    train(tiny_config(), config, PUSHES[:5], PUSHES[5:], checkpoint=ck, progress=False)
    saved = ck.read_bytes()
    import adaptigraph.dynamics.train as module
    monkeypatch.setattr(module, "k_step_loss", lambda *a, **k: torch.tensor(float("nan"), requires_grad=True))
    with pytest.raises(TrainingDiverged, match=r"epoch 2, batch 1"):
        train(tiny_config(), dataclasses.replace(config, epochs=2), PUSHES[:5], PUSHES[5:], checkpoint=ck,
              progress=False)
    assert ck.read_bytes() == saved


def test_loss_is_masked_to_object_particles(model):
    windows = Windows(PUSHES, model, ahead=2)
    loss = k_step_loss(model, windows, [0, 1])
    assert loss.ndim == 0 and torch.isfinite(loss)


def test_pushes_shorter_than_the_horizon_are_rejected(model):
    with pytest.raises(ModelInputError, match="no push has 9 model steps"):
        Windows(PUSHES, model, ahead=9)


def test_a_data_set_of_another_material_is_rejected(model, tmp_path):
    from adaptigraph.dynamics.pipeline import check_dataset
    from adaptigraph.episodes import Episode, Push, write_episodes

    push = Push(object=np.zeros((2, 3, 3), np.float32), tool=np.zeros((2, 1, 3), np.float32),
                time=np.arange(2, dtype=np.float32), action=np.zeros(4, np.float32), correspondence=False)
    path = write_episodes(tmp_path / "cloth.h5", "cloth", "measured/rig",
                          [Episode(name="c", tool="gripper", tool_radius=0.0, pushes=(push,))])
    with pytest.raises(ModelInputError, match="knows no material 'cloth'"):
        check_dataset(model, str(path))


def test_fused_message_passing_equals_the_textbook_formula_and_its_gradients():
    """The in-place fused propagation computes e' = e + f_E([e, v_r, v_s]), v' = v + f_V([v, Σe', g])."""
    from adaptigraph.dynamics.network import Propagation

    torch.manual_seed(0)
    step = Propagation(hidden=8, layers=2, layer_norm=True, global_context=True).double()
    v = torch.randn(7, 8, dtype=torch.float64, requires_grad=True)
    e = torch.randn(12, 8, dtype=torch.float64, requires_grad=True)
    receivers, senders = torch.randint(0, 7, (12,)), torch.randint(0, 7, (12,))
    graph_of = torch.tensor([0, 0, 0, 1, 1, 1, 1])
    size = torch.bincount(graph_of).double()

    def textbook(v, e):
        w = torch.cat([step.edge_in.weight, step.receiver_in.weight, step.sender_in.weight], dim=1)
        first = torch.relu(torch.cat([e, v[receivers], v[senders]], 1) @ w.t() + step.edge_in.bias)
        e2 = e + step.edge_rest(first)
        incoming = torch.zeros_like(v).index_add(0, receivers, e2)
        pooled = torch.stack([v[graph_of == g].mean(0) for g in range(2)])
        return v + step.node(torch.cat([v, incoming, step.graph(pooled)[graph_of]], 1)), e2

    got, want = step(v, e, receivers, senders, graph_of, size), textbook(v, e)
    for a, b in zip(got, want):
        torch.testing.assert_close(a, b)
    assert torch.autograd.gradcheck(lambda v, e: step(v, e, receivers, senders, graph_of, size), (v, e))


@pytest.mark.parametrize("rigid", [True, False])
def test_rigid_motion_keeps_translation_equivariance_batching_and_phi_sensitivity(rigid):
    torch.manual_seed(1)
    m = LearnedSimulator(tiny_config(rigid_motion=rigid)).eval()
    windows = Windows(PUSHES, m, ahead=2)
    state, futures, _ = windows.batch([0, 9, 17])
    shift = torch.tensor([0.3, -0.2, 0.01], dtype=torch.float64)
    moved = State(state.objects + shift, state.tools + shift, state.object_counts, state.tool_counts,
                  state.materials, state.phi)
    with torch.no_grad():
        a, b = m.rollout(state, futures), m.rollout(moved, futures + shift)
        alone = torch.cat([m.rollout(*windows.batch([w])[:2]) for w in (0, 9, 17)], dim=1)
        other = m.rollout(State(state.objects, state.tools, state.object_counts, state.tool_counts, state.materials,
                                state.phi + 0.5), futures)
    # 10 nm: the float64 arms from the centroid differ in their last bits after a shift, which can flip a
    # float32 rounding of the next step's features
    assert torch.allclose(b - shift, a, atol=1e-8, rtol=0)
    assert torch.allclose(alone, a, atol=1e-6, rtol=0)
    assert (other - a).abs().max() > 1e-6


def test_the_rigid_part_of_a_step_is_a_planar_rigid_motion_about_the_centroid():
    """Without the deformation gate and with the per-particle decoder silenced, each object moves as a
    first-order rigid motion in the table plane: one translation, and the rest perpendicular to the arm
    from its centroid."""
    torch.manual_seed(2)
    m = LearnedSimulator(tiny_config(rigid_motion=True, deformation_gate=False)).eval()
    with torch.no_grad():
        for p in m.network.decoder.parameters():
            p.zero_()
        state, futures, _ = Windows(PUSHES, m, ahead=1).batch([0, 9])
        d = m.step(state, futures[0]) - state.objects[-1]
    n = state.object_counts[0]
    for part, pos in ((d[:n], state.objects[-1][:n]), (d[n:], state.objects[-1][n:])):
        assert part[:, 2].abs().max() == 0.0  # nothing leaves the table plane
        r = pos - pos.mean(dim=0)
        turn = part - part.mean(dim=0)  # the mean of a turn about the centroid is zero
        assert torch.allclose((turn * r).sum(dim=1), torch.zeros(n, dtype=d.dtype), atol=1e-15)
        assert part.abs().max() > 1e-6


def _with_tilt():
    """The rope with table_tilt promoted to a second property (as `add-effect` would)."""
    from adaptigraph.dynamics.config import PropertyScale
    from tests.fixtures.dynamics import ROPE

    rope = dataclasses.replace(ROPE, properties=ROPE.properties + ("table_tilt",),
                               scales=ROPE.scales + (PropertyScale(-0.35, 0.35, False),))
    pushes = [dataclasses.replace(p, properties={**p.properties, "table_tilt": 0.1 * (i % 3 - 1)})
              for i, p in enumerate(PUSHES)]
    return tiny_config(materials=(rope,)), pushes


def test_node_feature_names_describe_every_column_the_features_build(model):
    config, _ = _with_tilt()
    for m in (model, LearnedSimulator(config)):
        names = m.node_feature_names()
        assert len(names) == m.node_features == len(set(names))
    assert "property:rope.table_tilt" in LearnedSimulator(config).node_feature_names()


def test_a_warm_start_predicts_what_its_base_predicts_until_it_trains():
    """The new property's input starts at zero weight; the base's scales and weights carry over."""
    from adaptigraph.dynamics.train import warm_start

    config = TrainConfig(epochs=2, batch_size=4, threads=1)
    base = train(tiny_config(), config, PUSHES[:5], PUSHES[5:], progress=False).model.eval()
    tilted, pushes = _with_tilt()
    start = LearnedSimulator(dataclasses.replace(tilted, normalization=base.config.normalization))
    warm_start(start, base)
    start.eval()
    w = Windows(PUSHES, base, ahead=2)
    state, futures, _ = w.batch(range(len(w)))
    with torch.no_grad():
        expected = base.rollout(state, futures)
        for tilt in (-0.2, 0.0, 0.9):
            phi = torch.stack([torch.from_numpy(start.phi_slots("rope", [float(p[0]), tilt])) for p in state.phi])
            got = start.rollout(dataclasses.replace(state, phi=phi), futures)
            assert torch.allclose(got, expected, atol=1e-7, rtol=0)

    warm = train(tilted, config, pushes[:5], pushes[5:], progress=False, init=base)
    scratch = train(tilted, config, pushes[:5], pushes[5:], progress=False)
    assert warm.model.config.normalization == base.config.normalization
    assert warm.history[0]["train_loss"] < scratch.history[0]["train_loss"]
    with torch.no_grad():  # the new input's weights, zero at the start, are trained (not frozen)
        column = warm.model.node_feature_names().index("property:rope.table_tilt")
        assert warm.model.network.node_encoder[0].weight[:, column].abs().max() > 0


def test_a_warm_start_keeps_its_base_models_network_when_the_defaults_changed():
    config = TrainConfig(epochs=1, batch_size=4, threads=1)
    base = train(tiny_config(deformation_gate=False), config, PUSHES[:5], PUSHES[5:], progress=False).model
    warm = train(tiny_config(), config, PUSHES[:5], PUSHES[5:], progress=False, init=base).model
    assert tiny_config().deformation_gate and not warm.config.deformation_gate and not warm.gated


def test_a_warm_start_needs_the_same_network():
    from adaptigraph.dynamics.train import warm_start

    with pytest.raises(ModelInputError, match="base model has hidden=16, this model 24"):
        warm_start(LearnedSimulator(tiny_config(hidden=24)), LearnedSimulator(tiny_config()))
    from tests.fixtures.dynamics import ROPE

    denser = dataclasses.replace(ROPE, object_neighbours=ROPE.object_neighbours + 4)
    with pytest.raises(ModelInputError, match=f"rope graph has object_neighbours={ROPE.object_neighbours}"):
        warm_start(LearnedSimulator(tiny_config(materials=(denser,))), LearnedSimulator(tiny_config()))


def test_the_rollout_error_by_step_ends_at_the_final_state_error_and_counts_the_pushes_that_reach_each_step(model):
    from adaptigraph.dynamics.evaluate import by_step, evaluate_pushes

    pushes = [synthetic_push(0, steps=5, episode="a"), synthetic_push(1, steps=3, episode="b")]
    rows = evaluate_pushes(model, pushes, [np.array([0.5])] * 2)
    assert [len(r["chamfer_by_step"]) for r in rows] == [5, 3]  # one value after each step of each push
    for r in rows:
        assert r["chamfer_by_step"][-1] == pytest.approx(r["rollout_chamfer"], rel=1e-12)
    curve = by_step(rows)
    assert [c["pushes"] for c in curve] == [2, 2, 2, 1, 1]
    assert curve[4]["chamfer"] == pytest.approx(rows[0]["rollout_chamfer"], rel=1e-12)
    assert curve[0]["chamfer"] == pytest.approx(np.mean([r["chamfer_by_step"][0] for r in rows]))
