"""Measurements the project's rope simulator did not make: another engine, another frame rate, another
spacing, each a valid episode file with its recording said in the truth file."""

import json

import numpy as np
import pytest

from adaptigraph.episodes import EpisodeReader, validate_file
from cli.main import main
from tests.test_cli import one_json


def run(capfd, *argv):
    code = main(list(argv))
    out, err = capfd.readouterr()
    return code, out, err


def test_measure_with_the_pymunk_rope_writes_a_valid_file_and_says_which_engine(tmp_path, capfd):
    out = tmp_path / "pymunk.h5"
    code, stdout, err = run(capfd, "measure", "--material", "rope", "--effect", "table_tilt=0.2", "--episodes", "2",
                            "--pushes", "2", "--seed", "3", "--simulator", "pymunk_rope", "--frame-rate", "12",
                            "--workers", "1", "--out", str(out), "--no-progress", "--json")
    assert code == 0, err
    result = one_json(stdout)
    validate_file(out)
    truth = json.loads(open(result["truth"]).read())
    assert truth["simulator"] == "pymunk_rope" and truth["frame_rate"] == 12 and truth["effects"] == {"table_tilt": 0.2}
    with EpisodeReader(out) as reader:
        assert "pymunk_rope" in reader.source
        episodes = list(reader)
    push = episodes[0].pushes[0]
    assert np.allclose(np.diff(push.time), 1 / 12, atol=1e-5)
    assert push.object.shape[1] == 30 and episodes[0].properties is None
    moved = np.linalg.norm(push.object[-1] - push.object[0], axis=1).max()
    assert moved > 0.01  # the stick pushed the rope


@pytest.mark.parametrize("args, message", [
    (("--simulator", "bullet"), "--simulator 'bullet': not a registered simulator"),
    (("--frame-rate", "0"), "frame_rate 0: must be > 0 Hz"),
    (("--particles", "10"), "fewer than the 30 recorded"),
])
def test_measure_rejects_an_unknown_recording_in_one_line_writing_nothing(tmp_path, capfd, args, message):
    out = tmp_path / "m.h5"
    code, stdout, err = run(capfd, "measure", "--material", "rope", "--effect", "none", "--out", str(out), *args,
                            "--json")
    assert code == 2 and message in one_json(stdout)["error"]
    assert not out.exists()


def test_measure_at_a_finer_spacing_and_another_frame_rate_keeps_the_rope_on_the_table(tmp_path, capfd):
    """64 particles (a spacing below the rope's radius) at 20 Hz: the second mismatched source of
    bench_discovery.py. At this seed the rope was launched out of the workspace while it settled, and no
    push could be sampled, when self-contact held particles two apart along the rope 2r apart."""
    out = tmp_path / "fine.h5"
    code, stdout, err = run(capfd, "measure", "--material", "rope", "--effect", "none", "--episodes", "2",
                            "--pushes", "2", "--seed", "996003", "--particles", "64", "--frame-rate", "20",
                            "--workers", "1", "--out", str(out), "--no-progress", "--json")
    assert code == 0, err
    validate_file(out)
    from registry import get_material

    x0, x1, y0, y1 = get_material("rope").interaction.workspace
    with EpisodeReader(out) as reader:
        for episode in reader:
            for push in episode.pushes:
                assert np.allclose(np.diff(push.time), 1 / 20, atol=1e-5)
                xyz = push.object
                assert ((xyz[..., 0] > x0) & (xyz[..., 0] < x1) & (xyz[..., 1] > y0) & (xyz[..., 1] < y1)).all()
                assert np.abs(xyz[..., 2]).max() < 0.02  # on the table
                assert np.linalg.norm(np.diff(xyz, axis=0), axis=2).max() < 0.05  # no point jumps 5 cm a frame
