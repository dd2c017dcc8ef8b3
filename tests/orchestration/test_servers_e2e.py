"""End to end with real servers: a Prefect server and an MLflow tracking server on 127.0.0.1 (SQLite
backends, free ports), the project's deployments, a process worker, a tiny sweep triggered through the
Prefect REST API, its runs and models checked through the MLflow client; a single-stage rerun that
executes only that stage's tasks; and a tiny sweep on a Dask LocalCluster. Every process is stopped."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
import yaml
from mlflow.tracking import MlflowClient

ROOT = Path(__file__).parents[2]
TINY = {"materials": ["rope"], "profile": "tiny", "training": {"variants": ["ours"], "seeds": 2},
        "estimation": {"objects": 1, "pushes": 1, "trials": 4}}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


RETRIED = (429, 502, 503)  # what Prefect's own client retries: a SQLite server under load answers 503 (database
# locked) for a request it did not carry out


def http(method: str, url: str, body: dict | None = None, attempts: int = 5):
    data = None if body is None else json.dumps(body).encode()
    for attempt in range(attempts):
        request = urllib.request.Request(url, data=data, method=method, headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(request, timeout=30) as response:
                return json.loads(response.read() or b"null")
        except urllib.error.HTTPError as error:
            if error.code not in RETRIED or attempt == attempts - 1:
                raise
            time.sleep(2.0 ** attempt)


def wait_for(url: str, process: subprocess.Popen, what: str, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"{what} exited with {process.returncode}")
        try:
            urllib.request.urlopen(url, timeout=2).read()
            return
        except OSError:
            time.sleep(0.5)
    raise TimeoutError(f"{what} did not answer at {url} within {timeout:.0f} s")


class Processes:
    """Started in their own process groups; stop() ends every one of them (and their children)."""

    def __init__(self, folder: Path):
        self.folder, self.started = folder, []

    def start(self, name: str, args: list[str], env: dict, cwd: Path = ROOT) -> subprocess.Popen:
        log = open(self.folder / f"{name}.log", "w")
        process = subprocess.Popen(args, env=env, cwd=cwd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        self.started.append((process, log))
        return process

    def stop(self) -> None:
        for process, _ in reversed(self.started):
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGTERM)
        for process, log in reversed(self.started):
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()
            log.close()


@pytest.fixture(scope="module")
def servers(tmp_path_factory):
    folder = tmp_path_factory.mktemp("servers")
    prefect_port, mlflow_port = free_port(), free_port()
    env = {**os.environ, "PREFECT_HOME": str(folder / "prefect"), "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
           "PREFECT_API_URL": f"http://127.0.0.1:{prefect_port}/api",
           "MLFLOW_TRACKING_URI": f"http://127.0.0.1:{mlflow_port}", "MLFLOW_DISABLE_TELEMETRY": "true",
           "ADAPTIGRAPH_HOME": str(folder / "home"), "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    for key in ("PREFECT_LOCAL_STORAGE_PATH", "ADAPTIGRAPH_REGISTRY"):
        env.pop(key, None)
    processes = Processes(folder)
    try:
        prefect = processes.start("prefect-server", [sys.executable, "-m", "prefect", "server", "start", "--host",
                                                     "127.0.0.1", "--port", str(prefect_port)], env)
        mlflow = processes.start("mlflow-server", [sys.executable, "-m", "mlflow", "server", "--backend-store-uri",
                                                   f"sqlite:///{folder / 'mlflow.db'}", "--default-artifact-root",
                                                   (folder / "artifacts").as_uri(), "--host", "127.0.0.1",
                                                   "--port", str(mlflow_port)], env)
        wait_for(f"http://127.0.0.1:{prefect_port}/api/health", prefect, "the Prefect server")
        wait_for(f"http://127.0.0.1:{mlflow_port}/health", mlflow, "the MLflow server")
        yield {"env": env, "folder": folder, "api": env["PREFECT_API_URL"], "processes": processes,
               "mlflow": MlflowClient(tracking_uri=env["MLFLOW_TRACKING_URI"])}
    finally:
        processes.stop()


def cli(args: list[str], env: dict, timeout: float = 300) -> subprocess.CompletedProcess:
    result = subprocess.run(args, env=env, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-4000:]
    return result


def run_deployment(api: str, name: str, parameters: dict, timeout: float = 400) -> dict:
    """Create a flow run of a deployment through the REST API (what the UI's Run button does); wait for it."""
    deployment = http("POST", f"{api}/deployments/filter", {"deployments": {"name": {"any_": [name]}}})[0]
    run = http("POST", f"{api}/deployments/{deployment['id']}/create_flow_run", {"parameters": parameters})
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        run = http("GET", f"{api}/flow_runs/{run['id']}")
        if run["state"]["type"] in ("COMPLETED", "FAILED", "CRASHED", "CANCELLED"):
            return run
        time.sleep(1.0)
    raise TimeoutError(f"flow run of {name} not finished within {timeout:.0f} s")


def task_states(api: str, flow_run_id: str) -> dict[str, list[str]]:
    """{task name: [state names]} over the flow run and its subflow runs."""
    children = http("POST", f"{api}/flow_runs/filter",
                    {"flow_runs": {"parent_flow_run_id": {"any_": [flow_run_id]}}})
    ids = [flow_run_id] + [c["id"] for c in children]
    runs = http("POST", f"{api}/task_runs/filter", {"flow_runs": {"id": {"any_": ids}}, "limit": 200})
    out: dict[str, list[str]] = {}
    for r in runs:
        name = r["task_key"].split("-")[0]
        if name == "sweep_stages":  # the subflow's own placeholder task run in its parent flow run
            continue
        out.setdefault(name, []).append(r["state"]["name"])
    return out


def test_a_sweep_deployed_and_triggered_through_the_prefect_api(servers):
    env, api, client = servers["env"], servers["api"], servers["mlflow"]
    spec = servers["folder"] / "tiny.yaml"
    spec.write_text(yaml.safe_dump({"name": "e2e", "seeds": [21], **TINY}))
    cli([sys.executable, "-m", "prefect", "work-pool", "create", "adaptigraph", "--type", "process"], env)
    cli([sys.executable, "-m", "prefect", "--no-prompt", "deploy", "--name", "sweep", "--name", "estimate-stage"], env)
    servers["processes"].start("worker", [sys.executable, "-m", "prefect", "worker", "start", "--pool", "adaptigraph",
                                          "--limit", "1"], env)

    run = run_deployment(api, "sweep", {"spec_file": str(spec)})
    assert run["state"]["type"] == "COMPLETED", (servers["folder"] / "worker.log").read_text()[-4000:]

    experiment = client.get_experiment_by_name("adaptigraph/e2e")
    runs = client.search_runs([experiment.experiment_id])
    parent = next(r for r in runs if r.data.tags.get("stage") == "sweep")
    children = {r.data.tags["stage"] for r in runs if r.data.tags.get("mlflow.parentRunId") == parent.info.run_id}
    assert {"train", "evaluate", "estimate"} <= children
    train = next(r for r in runs if r.data.tags.get("stage") == "train" and r.data.tags.get("variant") == "ours"
                 and r.data.params.get("train.seed") == "21")  # the sweep's model (22: the evaluation's second)
    assert "train_loss" in train.data.metrics and "heldout.rollout_chamfer" in train.data.metrics
    versions = client.search_model_versions("name = 'adaptigraph-rope-ours'")
    assert versions and client.get_model_version_by_alias("adaptigraph-rope-ours", "champion").version
    assert parent.data.tags["lineage.rope.s21.train.ours"] == train.info.run_id
    first = task_states(api, run["id"])
    # ours and Separate GNN at seed 21 (the train stage), then both at seed 22 for the evaluation over two
    # training seeds, which finds Separate GNN at seed 21 cached
    assert sorted(first["train_model"]) == ["Cached"] + ["Completed"] * 4 and first["generate_data"] == ["Completed"]
    evaluation = next(r for r in runs if r.data.tags.get("stage") == "evaluate" and "seeds" in r.data.params)
    assert evaluation.data.params["seeds"] == "21,22" and "gap.separate_gnn.mean" in evaluation.data.metrics

    rerun = run_deployment(api, "estimate-stage", {"spec_file": str(spec), "refresh": ["estimate"]})
    assert rerun["state"]["type"] == "COMPLETED"
    states = task_states(api, rerun["id"])
    executed = {name for name, s in states.items() if "Completed" in s}
    assert executed == {"held_out_objects", "estimate_properties"}, states
    assert states["generate_data"] == ["Cached"] and states["train_model"] == ["Cached"]


def test_a_sweep_on_a_dask_local_cluster(servers):
    from distributed import Client, LocalCluster, get_task_stream

    env = servers["env"]
    keep = {k: env[k] for k in ("PREFECT_API_URL", "PREFECT_HOME", "MLFLOW_TRACKING_URI", "ADAPTIGRAPH_HOME",
                                "MLFLOW_DISABLE_TELEMETRY", "DASK_DISTRIBUTED__WORKER__DAEMON")}
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None, env=keep) as cluster, \
            Client(cluster) as client:
        spec = servers["folder"] / "dask.yaml"
        spec.write_text(yaml.safe_dump({"name": "e2e-dask", "seeds": [22], **TINY,
                                        "training": {**TINY["training"], "seeds": 1},  # pooling: the test above
                                        "cluster": {"scheduler": cluster.scheduler_address, "workers": 1}}))
        with get_task_stream(client) as stream:
            result = cli([sys.executable, "-m", "cli", "sweep", "--spec", str(spec), "--json"], env)
        out = json.loads(result.stdout)
        ran = {item["key"].rsplit("-", 1)[0] for item in stream.data}
    assert {"generate_data", "train_model", "evaluate_models"} <= ran  # simulation and training on the cluster
    assert "rope.s22.train.ours" in out["executed"] and "rope.s22.estimate" in out["executed"]
    assert servers["mlflow"].get_experiment_by_name("adaptigraph/e2e-dask") is not None
