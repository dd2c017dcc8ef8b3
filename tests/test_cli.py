"""The `adaptigraph` command as a user runs it: one JSON object on stdout, one-line errors, exit codes."""

import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from adaptigraph.episodes import Episode, Push, write_episodes


def run(*args, home=None, timeout=240):
    env = dict(os.environ)
    if home is not None:
        env["ADAPTIGRAPH_HOME"] = str(home)
    proc = subprocess.run([sys.executable, "-m", "cli", *args], capture_output=True, text=True,
                          env=env, timeout=timeout)
    return proc.returncode, proc.stdout, proc.stderr


def one_json(stdout):
    lines = [line for line in stdout.splitlines() if line.strip()]
    assert len(lines) == 1, f"stdout must hold exactly one JSON object, got: {stdout!r}"
    return json.loads(lines[0])


@pytest.fixture
def valid_file(tmp_path):
    push = Push(object=np.zeros((3, 4, 3), np.float32), tool=np.ones((3, 1, 3), np.float32),
                time=np.arange(3, dtype=np.float32), action=np.zeros(4, np.float32), correspondence=True)
    return write_episodes(tmp_path / "ok.h5", "rope", "test",
                          [Episode(name="e0", tool="stick", tool_radius=0.01, pushes=(push,))])


def test_registry_lists_properties_effects_units_ranges_defaults():
    code, out, _ = run("registry", "--json")
    rope = one_json(out)["materials"]["rope"]
    assert code == 0
    assert rope["properties"]["stiffness"]["unit"] == "N*m^2" and len(rope["properties"]["stiffness"]["range"]) == 2
    assert rope["effects"]["table_friction"]["default"] == 0.5


def test_validate_accepts_a_valid_file(valid_file):
    code, out, _ = run("validate", str(valid_file), "--json")
    summary = one_json(out)
    assert code == 0 and summary["episodes"] == 1 and summary["material"] == "rope"


def test_validate_rejects_a_broken_file_with_one_line_naming_it(valid_file):
    with h5py.File(valid_file, "a") as f:
        f["episodes/e0/pushes/00/time"][...] = np.array([0, 2, 1], np.float32)
    code, out, err = run("validate", str(valid_file))
    lines = [line for line in err.splitlines() if "error" in line]
    assert code != 0 and len(lines) == 1
    assert str(valid_file) in lines[0] and "'e0'" in lines[0] and "'00'" in lines[0] and "increasing" in lines[0]


def test_validate_rejects_a_file_that_is_not_hdf5(tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_text("not hdf5")
    code, out, err = run("validate", str(bad), "--json")
    assert code != 0 and "not a readable HDF5 file" in one_json(out)["error"]


@pytest.mark.parametrize("args, message", [
    (("--material", "clay"), "unknown material 'clay'"),
    (("--material", "rope", "--profile", "huge"), "no profile 'huge'"),
    (("--material", "rope", "--range", "stiffness=1e-3:1"), "outside the declared bounds"),
    (("--material", "rope", "--range", "stiffness=nan:1"), "not finite"),
    (("--material", "rope", "--effect", "mass=inf"), "not finite"),
    (("--material", "rope", "--effect", "wind=1"), "no effect 'wind'"),
])
def test_generate_bad_input_fails_fast_writing_nothing(tmp_path, args, message):
    code, out, err = run("generate", *args, "--json", home=tmp_path)
    assert code == 2 and message in one_json(out)["error"]
    assert not (tmp_path / "data").exists()


def test_generate_twice_reports_a_cache_hit(capfd):
    """In this process (the session's Prefect): the second call finds the first one's data set by its key."""
    from cli.main import main
    from adaptigraph.settings import data_dir

    argv = ["generate", "--material", "rope", "--profile", "tiny", "--seed", "913", "--no-progress", "--json"]
    code = main(argv)
    out, err = capfd.readouterr()
    first = one_json(out)
    assert code == 0, err
    assert set(first) >= {"dataset", "sha256", "episodes", "cache_hit", "seconds"}
    assert first["cache_hit"] is False and os.path.isfile(first["dataset"])
    assert first["dataset"].startswith(str(data_dir()))
    code = main(argv)
    second = one_json(capfd.readouterr().out)
    assert code == 0 and second["cache_hit"] is True and second["sha256"] == first["sha256"]


@pytest.mark.parametrize("args, message", [
    (("train", "--material", "rope", "--variant", "transformer"), "--variant 'transformer'"),
    (("train", "--material", "clay"), "unknown material 'clay'"),
    (("train", "--material", "rope,clay"), "unknown material 'clay'"),
    (("train", "--material", "rope", "--epochs", "0"), "--epochs 0"),
    (("evaluate", "--model", "missing.pt"), "no such file"),
    (("train", "--material", "rope", "--profile", "tiny", "--init-from", "missing.pt"), "'missing.pt': no such file"),
])
def test_train_and_evaluate_bad_input_is_one_line(tmp_path, args, message):
    code, out, err = run(*args, "--json", home=tmp_path)
    assert code == 2 and message in one_json(out)["error"]
    assert len([line for line in err.splitlines() if "error:" in line]) == 1


def test_evaluate_rejects_a_file_that_is_not_a_model(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x00junk")
    code, out, _ = run("evaluate", "--model", str(bad), "--json", home=tmp_path)
    assert code == 2 and "not a readable model file" in one_json(out)["error"]


def test_commands_started_together_on_a_fresh_project_both_get_a_server(tmp_path):
    """Each embedded server migrates the project's Prefect database as it starts: two at once used to fail."""
    env = {k: v for k, v in os.environ.items() if k != "PREFECT_API_URL"}
    env["PREFECT_HOME"] = str(tmp_path / "prefect")
    code = ("import urllib.request, os; from cli.servers import start_flows; start_flows(); "
            "urllib.request.urlopen(os.environ['PREFECT_API_URL'] + '/health', timeout=10).read(); print('up')")
    started = [subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True) for _ in range(2)]
    results = [p.communicate(timeout=240) for p in started]
    assert [p.returncode for p in started] == [0, 0], [err[-400:] for _, err in results]
    assert all(out.strip() == "up" for out, _ in results)
