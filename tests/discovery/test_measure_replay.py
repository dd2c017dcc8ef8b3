"""Hidden-effect measurements (written like a rig's files) and the simulator replay of recorded pushes."""

import json

import h5py
import numpy as np
import pytest
import torch

from cli.main import main
from adaptigraph.episodes import EpisodeReader
from adaptigraph.metrics import chamfer
from registry import get_material
from sim.replay import replay, tool_motion


@pytest.fixture(scope="module")
def tilted(tmp_path_factory):
    out = tmp_path_factory.mktemp("measure") / "tilted.h5"
    assert main(["measure", "--material", "rope", "--effect", "table_tilt=0.3", "--episodes", "2", "--pushes", "2",
                 "--seed", "3", "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    return out


def test_measurements_carry_no_truth_and_the_truth_file_does(tilted):
    with h5py.File(tilted, "r") as f:  # read raw, as another program would
        for name, group in f["episodes"].items():
            assert "properties" not in group.attrs and "effects" not in group.attrs and "seed" not in group.attrs
            assert set(group["pushes"]) == {"00", "01"}
    truth = json.loads((tilted.parent / "tilted.h5.truth.json").read_text())
    assert truth["hidden"] == ["table_tilt"] and truth["effects"] == {"table_tilt": 0.3}
    assert set(truth["episodes"]) == {"000000", "000001"}
    assert all(e["effects"]["table_tilt"] == 0.3 and "stiffness" in e["properties"] for e in truth["episodes"].values())


def test_an_undeclared_effect_is_one_clear_error_and_nothing_is_written(tmp_path, capfd):
    out = tmp_path / "x.h5"
    assert main(["measure", "--material", "rope", "--effect", "glue=1", "--out", str(out)]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no effect 'glue'" in err[0] and "table_tilt" in err[0]
    assert not out.exists() and not list(tmp_path.iterdir())


def test_replay_with_the_true_physics_matches_and_a_wrong_tilt_does_not(tilted):
    rope = get_material("rope")
    truth = json.loads((tilted.parent / "tilted.h5.truth.json").read_text())
    with EpisodeReader(tilted) as reader:
        episode = next(iter(reader))
    physics = truth["episodes"][episode.name]
    push = episode.pushes[1]
    start, end, speed = tool_motion(push)
    assert speed == pytest.approx(rope.interaction.tool_speed, rel=1e-3)
    assert np.allclose(start, push.action[:2], atol=1e-4) and np.allclose(end, push.action[2:], atol=1e-4)
    measured = torch.from_numpy(push.object[-1].astype(np.float64))

    def error(effects):
        final = replay(rope, push, rope.physical_parameters(physics["properties"], effects))[-1]
        return float(chamfer(torch.from_numpy(final), measured))

    right, wrong = error(physics["effects"]), error({})
    moved = float(chamfer(torch.from_numpy(push.object[0].astype(np.float64)), measured))
    assert right < 0.005 < moved  # the rebuilt rope (30 of 40 particles) replays to within a few mm
    assert wrong > 2 * right


def test_the_physics_null_is_pushed_as_fast_as_the_measurements(tilted):
    """The null simulates the measurements' tool speed (their pushes' median): at the registry's speed the
    material is unchanged (one cached null serves all), three times faster it is pushed at 0.3 m/s."""
    import dataclasses

    from adaptigraph.discovery.measurements import null_material

    rope = get_material("rope")
    with EpisodeReader(tilted) as reader:
        episodes = list(reader)
    assert null_material(rope, episodes) is rope
    fast = [dataclasses.replace(e, pushes=tuple(dataclasses.replace(p, time=p.time / 3) for p in e.pushes))
            for e in episodes]
    assert null_material(rope, fast).interaction.tool_speed == pytest.approx(3 * rope.interaction.tool_speed)
    assert null_material(rope, fast).properties == rope.properties


def test_pushes_at_two_speeds_are_measured_so_and_the_null_mirrors_them(tmp_path, capfd):
    """`--tool-speed 0.1,0.3`: each object's pushes alternate slow and fast (read back from the tool's track),
    the truth says so, and the physics null is pushed at the same speed push by push."""
    from adaptigraph.discovery.measurements import null_material

    rope = get_material("rope")
    out = tmp_path / "two.h5"
    assert main(["measure", "--material", "rope", "--effect", "none", "--episodes", "1", "--pushes", "3",
                 "--tool-speed", "0.1,0.3", "--seed", "5", "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    with EpisodeReader(out) as reader:
        episodes = list(reader)
    speeds = [tool_motion(p)[2] for p in episodes[0].pushes]
    assert speeds == pytest.approx([0.1, 0.3, 0.1], rel=1e-3)
    assert json.loads((tmp_path / "two.h5.truth.json").read_text())["tool_speed"] == [0.1, 0.3]
    mirrored = null_material(rope, episodes).interaction
    assert [mirrored.push_speed(k) for k in range(4)] == pytest.approx([0.1, 0.3, 0.1, 0.1])  # the 4th: as the 1st
    capfd.readouterr()
    for bad in ("0.1,-0.3", "0.1,fast"):
        assert main(["measure", "--material", "rope", "--effect", "none", "--tool-speed", bad,
                     "--out", str(tmp_path / "bad.h5")]) == 2
        err = capfd.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--tool-speed" in err[0], err
    assert not (tmp_path / "bad.h5").exists()


def test_replay_errors_are_the_outline_chamfer_and_a_repeated_setting_is_not_simulated_again(tilted):
    from adaptigraph.discovery.replay_errors import ReplayErrors, check_frames
    from adaptigraph.metrics import shape_distance
    from sim import outline
    from sim.replay import Replays

    rope = get_material("rope")
    with EpisodeReader(tilted) as reader:
        episodes = list(reader)
    soft, stiff = (rope.physical_parameters({"stiffness": s}) for s in (1e-4, 1e-3))
    runs = []
    for workers in (1, 2):
        with Replays(rope, workers) as replays:
            errors = ReplayErrors(replays, episodes, rope)
            # the same setting twice in one batch, then once more in the next
            _, first = errors.run([[soft, soft], [stiff, stiff], [soft, soft]])
            _, again = errors.run([[stiff, soft]])
            runs.append((first, again, errors.replayed))
    (first, again, replayed), other = runs
    assert replayed == 2 * 4  # two settings x four pushes, each simulated once
    assert np.array_equal(first[0], first[2]) and np.array_equal(again[0][:2], first[1][:2])
    assert np.array_equal(again[0][2:], first[0][2:])
    assert all(np.array_equal(a, b) for a, b in zip(first + again, other[0] + other[1]))  # 1 or 2 workers alike
    push = episodes[1].pushes[0]  # flattened push 2: the second rope's first push, soft
    frames = check_frames(push)
    states = replay(rope, push, soft, frames, episodes[1].tool_radius)
    direct = np.mean([shape_distance(outline(rope, s, ordered=True), outline(rope, push.object[f]))
                      for s, f in zip(states, frames)])
    assert first[0][2] == direct and 0 < direct < 0.05
