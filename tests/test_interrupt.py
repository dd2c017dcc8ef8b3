"""Killing a generation leaves no data set, no temporary file and no cache entry; the rerun regenerates."""

import json
import os
import signal
import subprocess
import sys
import time

import yaml

from registry import DEFAULT_PATH


def test_kill_during_generation_then_rerun_regenerates(tmp_path):
    data = yaml.safe_load(DEFAULT_PATH.read_text())
    data["materials"]["rope"]["profiles"]["short"] = {"episodes": 8, "pushes": 2}  # long enough to be killed mid-way
    registry = tmp_path / "materials.yaml"
    registry.write_text(yaml.safe_dump(data))
    env = {**os.environ, "ADAPTIGRAPH_HOME": str(tmp_path / "home"), "ADAPTIGRAPH_REGISTRY": str(registry)}
    cmd = [sys.executable, "-m", "cli", "generate", "--material", "rope", "--profile", "short",
           "--workers", "1", "--json"]
    out_dir = tmp_path / "home" / "data" / "datasets"

    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    deadline = time.time() + 120
    def written() -> int:  # bytes in the temporary file; > 10 kB once the first episode is in
        return max([p.stat().st_size for p in out_dir.glob(".*.tmp-*")] or [0]) if out_dir.exists() else 0

    while time.time() < deadline and written() < 10_000 and proc.poll() is None:
        time.sleep(0.05)
    assert written() >= 10_000, "generation never started writing"
    proc.send_signal(signal.SIGTERM)
    stdout, _ = proc.communicate(timeout=60)
    assert proc.returncode != 0 and "error" in json.loads(stdout)
    assert list(out_dir.iterdir()) == []

    faster = [*cmd[:-3], "--workers", "2", "--json"]  # the same data: the bytes do not depend on the workers
    rerun = subprocess.run(faster, env=env, capture_output=True, text=True, timeout=240)
    result = json.loads(rerun.stdout)
    assert rerun.returncode == 0, rerun.stderr
    assert result["cache_hit"] is False and os.path.isfile(result["dataset"])
    assert [p.name for p in out_dir.iterdir()] == [os.path.basename(result["dataset"])]


def test_kill_during_training_ends_the_command_within_its_grace_even_when_its_reader_has_gone(tmp_path):
    """Worker threads (two trainings of 400 epochs here) are cut off after the grace; the result cannot be
    written when the caller that read stdout was killed first, and the process must end all the same."""
    import threading

    spec = tmp_path / "long.yaml"
    spec.write_text(yaml.safe_dump({"name": "killed", "materials": ["rope"], "profile": "tiny", "seeds": [77],
                                    "stages": ["generate", "train"],
                                    "training": {"variants": ["ours", "separate_gnn"], "epochs": 400}}))
    env = {**os.environ, "ADAPTIGRAPH_KILL_GRACE": "3", "ADAPTIGRAPH_HOME": str(tmp_path / "home")}
    cmd = [sys.executable, "-m", "cli", "sweep", "--spec", str(spec), "--json"]  # two trainings, two threads
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    started = threading.Event()

    def watch():
        for line in proc.stderr:
            if "epoch 2/400" in line:
                started.set()

    threading.Thread(target=watch, daemon=True).start()
    assert started.wait(180), "training never started"
    proc.stdout.close()  # the reader goes away, as a killed parent's pipe does
    proc.send_signal(signal.SIGTERM)
    killed = time.monotonic()
    assert proc.wait(timeout=60) != 0
    assert time.monotonic() - killed < 30, "the process outlived its grace"


def test_a_signal_whose_exception_was_swallowed_still_ends_the_command_as_interrupted(tmp_path):
    """A kill whose exception a destructor dropped lets the work run on; the command still reports it: a
    non-zero exit and an error object, the completed result inside it."""
    script = tmp_path / "swallowed.py"
    script.write_text(
        "import os, signal, sys, time\n"
        "import cli.main, cli.parser\n"
        "class Swallowing:\n"
        "    def __del__(self):\n"
        "        os.kill(os.getpid(), signal.SIGTERM)\n"
        "        time.sleep(0.5)  # the handler runs in here and its KeyboardInterrupt is ignored\n"
        "def work(args):\n"
        "    Swallowing()\n"
        "    return {'done': True}\n"
        "parser = cli.parser.build_parser()\n"
        "real = parser.parse_args\n"
        "def parse(argv=None):\n"
        "    args = real(argv)\n"
        "    args.fn = work\n"
        "    return args\n"
        "parser.parse_args = parse\n"
        "cli.main.build_parser = lambda: parser\n"
        "sys.exit(cli.main.main(['registry', '--json']))\n")
    env = {**os.environ, "ADAPTIGRAPH_HOME": str(tmp_path / "home"), "PYTHONPATH": os.getcwd()}
    done = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=60)
    assert "Exception ignored" in done.stderr, done.stderr  # the exception was indeed swallowed
    assert done.returncode == 130, done.stderr
    result = json.loads(done.stdout)
    assert result["error"] == "interrupted" and result["result"]["done"] is True
