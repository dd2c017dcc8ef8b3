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
    data["materials"]["rope"]["profiles"]["short"] = {"episodes": 16, "pushes": 2}  # long enough to be killed mid-way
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

    rerun = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)
    result = json.loads(rerun.stdout)
    assert rerun.returncode == 0, rerun.stderr
    assert result["cache_hit"] is False and os.path.isfile(result["dataset"])
    assert [p.name for p in out_dir.iterdir()] == [os.path.basename(result["dataset"])]
