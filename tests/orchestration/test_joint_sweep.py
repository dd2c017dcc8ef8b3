"""A sweep over rope and box: ONE material- and property-conditioned model on both data sets, the
paper's baselines (Separate GNN per material, Unified GNN over both, ours on each material alone), and one
comparison and one estimate per material."""

import json

import numpy as np
import pytest
from mlflow.tracking import MlflowClient

from adaptigraph.dynamics.io import load_model
from adaptigraph.experiment import model_groups, parse_spec
from flows.sweep import run_spec
from tasks.tracking import resolve_model

SEED = 13  # no other test uses it
KEY = f"box+rope.s{SEED}"
SPEC = {"name": "joint-test", "materials": ["rope", "box"], "profile": "tiny", "seeds": [SEED],
        "training": {"variants": ["ours"], "seeds": 1},
        "estimation": {"objects": 1, "pushes": 1, "trials": 4}}


@pytest.fixture(scope="module")
def swept():
    return run_spec(parse_spec(SPEC), ["generate", "train", "evaluate", "estimate"])


def test_several_materials_make_one_model_unless_the_spec_says_otherwise():
    assert model_groups(parse_spec(SPEC)) == [["box", "rope"]]
    apart = parse_spec({**SPEC, "training": {**SPEC["training"], "joint": False}})
    assert model_groups(apart) == [["rope"], ["box"]]


def test_one_model_knows_both_materials_and_each_baseline_what_the_paper_says(swept):
    result = swept["results"][KEY]
    trained = result["train"]
    model = load_model(resolve_model(trained["ours"]["model_uri"]))[0]
    assert [m.name for m in model.config.materials] == ["box", "rope"]
    assert model.config.use_material and model.config.use_properties
    unified = load_model(resolve_model(trained["unified_gnn"]["model_uri"]))[0].config
    assert [m.name for m in unified.materials] == ["box", "rope"] and not unified.use_material
    for material in ("box", "rope"):  # one Separate GNN and one single-material ours per material
        assert trained[f"separate_gnn.{material}"]["materials"] == [material]
        alone = load_model(resolve_model(trained[f"ours_single_material.{material}"]["model_uri"]))[0].config
        assert [m.name for m in alone.materials] == [material] and alone.use_properties
    assert set(result["generate"]) == {"box", "rope"}


def test_the_evaluation_is_one_table_per_material_with_every_method(swept):
    result = swept["results"][KEY]
    assert set(result["evaluate"]) == {"box", "rope"}
    for material, e in result["evaluate"].items():
        assert set(e["methods"]) == {"ours_true_phi", "ours_without_adaptation", "separate_gnn", "unified_gnn",
                                     "ours_single_material"}
        assert all(m["rollout_chamfer"] > 0 for m in e["methods"].values())
    box_phi = result["estimate"]["box"]["estimates"]
    assert [set(e["phi"]) for e in box_phi.values()] == [{"cop_x", "cop_y"}]
    rope_phi = result["estimate"]["rope"]["estimates"]
    assert [set(e["phi"]) for e in rope_phi.values()] == [{"stiffness"}]


def test_the_joint_model_is_crowned_and_its_lineage_is_on_the_parent_run(swept):
    client = MlflowClient()
    champion = client.get_model_version_by_alias("adaptigraph-box+rope-ours", "champion")
    assert swept["champions"]["box+rope"] == f"models:/adaptigraph-box+rope-ours/{champion.version}"
    metrics = client.get_run(champion.run_id).data.metrics
    assert {"heldout.box.rollout_chamfer", "heldout.rope.rollout_chamfer"} <= set(metrics)
    tags = client.get_run(swept["run_id"]).data.tags
    assert tags["lineage.box-rope.s13.train.ours"] == swept["results"][KEY]["train"]["ours"]["run_id"]
    assert f"{KEY}.evaluate.box" in swept["executed"] and f"{KEY}.estimate.rope" in swept["executed"]


def _rig_file(path):
    """Box measurements as another program would write them (raw h5py, the spec only): 20 points (the 4
    corners, then 16 of the top face), 15 frames a second, 1 mm noise, no properties, no effects."""
    import h5py

    from registry import get_material
    from sim.box import BoxScene
    from sim.episode import record_push

    box = get_material("box")
    scene = BoxScene(box)
    scene.build(np.array([0.0, 0.0]), 0.3, (0.24, 0.12, 0.05), box.physical_parameters({"cop_x": 0.3, "cop_y": -0.2}))
    rng = np.random.default_rng(5)
    keep = np.concatenate([np.arange(4), 4 + rng.choice(len(scene.positions()) - 4, 16, replace=False)])
    with h5py.File(path, "w") as f:
        f.attrs.update({"format": "adaptigraph-episodes", "version": 1, "material": "box", "source": "a rig"})
        episode = f.create_group("episodes/rig-0")
        episode.attrs.update({"tool": "stick", "tool_radius": 0.01})
        for k, action in enumerate(([-0.2, 0.03, 0.05, 0.03], [0.25, -0.1, 0.1, -0.02], [0.0, 0.2, 0.0, 0.05])):
            push = record_push(scene, np.array(action), box, keep)
            frames = slice(None, None, 2)
            group = episode.create_group(f"pushes/{k:02d}")
            group["object"] = (push.object[frames] + rng.normal(0, 0.001, push.object[frames].shape)).astype(np.float32)
            group["tool"] = push.tool[frames]
            group["time"] = push.time[frames]
            group["action"] = push.action
            group.attrs["correspondence"] = True
    return path


def test_box_measurements_from_another_program_are_estimated_and_compared_unchanged(swept, tmp_path, capfd):
    from cli.main import main

    path = _rig_file(tmp_path / "rig.h5")
    model = swept["results"][KEY]["train"]["ours"]["model_uri"]
    capfd.readouterr()
    assert main(["estimate", "--model", model, "--measurements", str(path), "--trials", "4", "--json"]) == 0
    estimates = json.loads(capfd.readouterr().out)["estimates"]
    assert set(estimates) == {"rig-0"} and set(estimates["rig-0"]["phi"]) == {"cop_x", "cop_y"}
    assert estimates["rig-0"]["truth"] is None
    assert main(["compare", "--model", model, "--measurements", str(path), "--trials", "4", "--json"]) == 0
    compared = json.loads(capfd.readouterr().out)
    assert compared["summary"]["rollout_chamfer"] > 0 and compared["null_summary"]["rollout_chamfer"] > 0
    assert set(compared["estimates"]) == {"rig-0"}
