"""Training budgets live in the registry's profiles: an unknown profile or setting is an error, and the
budget is no part of what the data are keyed on."""

import dataclasses

import pytest

from adaptigraph.dynamics.config import TrainConfig, profile_budget, training_settings
from registry import RegistryError, get_material


def test_each_profile_declares_its_budget_and_model_size():
    rope = get_material("rope")
    config, model = profile_budget(rope, "tiny")
    assert isinstance(config, TrainConfig) and (config.epochs, config.batch_size) == (1, 8)
    assert model == {"hidden": 16, "propagation_steps": 1, "mlp_layers": 1}
    assert profile_budget(rope, "quick") == (TrainConfig(epochs=20, threads=1), {})
    assert training_settings(rope, "quick", None, 5)[0] == dataclasses.asdict(TrainConfig(epochs=20, threads=1, seed=5))


def test_an_unknown_profile_is_an_error_not_the_quick_budget():
    with pytest.raises(RegistryError, match=r"material 'rope' has no profile 'huge' \(declared: tiny, small"):
        training_settings(get_material("rope"), "huge", None, 0)


def test_an_unknown_setting_names_its_place_in_the_registry():
    rope = get_material("rope")
    bad = rope.model_copy(update={"profiles": {**rope.profiles, "tiny": rope.profiles["tiny"].model_copy(
        update={"training": {"epochs": 1, "epoch": 2}})}})
    with pytest.raises(RegistryError, match=r"profiles\.tiny\.training\.epoch: not a TrainConfig setting"):
        profile_budget(bad, "tiny")
    bad = rope.model_copy(update={"profiles": {**rope.profiles, "tiny": rope.profiles["tiny"].model_copy(
        update={"model": {"width": 3}})}})
    with pytest.raises(RegistryError, match=r"profiles\.tiny\.model\.width: not a ModelConfig setting"):
        profile_budget(bad, "tiny")


def test_the_training_budget_is_not_part_of_the_data_key():
    import tasks.data

    rope = get_material("rope")
    longer = rope.model_copy(update={"profiles": {**rope.profiles, "tiny": rope.profiles["tiny"].model_copy(
        update={"training": {"epochs": 9}})}})
    fewer = rope.model_copy(update={"profiles": {**rope.profiles, "tiny": rope.profiles["tiny"].model_copy(
        update={"episodes": 3})}})
    assert tasks.data.dataset_name(longer, "tiny", 0, None) == tasks.data.dataset_name(rope, "tiny", 0, None)
    assert tasks.data.dataset_name(fewer, "tiny", 0, None) != tasks.data.dataset_name(rope, "tiny", 0, None)


def test_one_model_over_several_materials_needs_one_budget():
    from adaptigraph.dynamics.config import joint_training_settings

    rope, box = get_material("rope"), get_material("box")
    assert joint_training_settings([box, rope], "tiny", None, 3) == training_settings(rope, "tiny", None, 3)
    longer = box.model_copy(update={"profiles": {**box.profiles, "tiny": box.profiles["tiny"].model_copy(
        update={"training": {"epochs": 2, "batch_size": 8}})}})
    with pytest.raises(RegistryError, match=r"materials 'rope' and 'box' declare different budgets for profile "
                                            r"'tiny' \(training\.epochs\): a model over both needs one"):
        joint_training_settings([rope, longer], "tiny", None, 0)


def test_a_list_of_materials_is_sorted_and_each_one_declared():
    from registry import material_list

    assert material_list("rope, box") == ["box", "rope"] and material_list("rope") == ["rope"]
    with pytest.raises(RegistryError, match=r"unknown material 'clay'"):
        material_list("rope,clay")
    with pytest.raises(RegistryError, match=r"name one material"):
        material_list(" , ")
