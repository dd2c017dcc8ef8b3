"""Test session set-up: an isolated project folder, so tests never touch a user's data or Prefect home."""

import atexit
import os
import shutil
import sys
import tempfile

os.environ["ADAPTIGRAPH_HOME"] = tempfile.mkdtemp(prefix="adaptigraph-test-home-")
# registered before Prefect or MLflow is imported, so it runs after their own exit handlers
atexit.register(shutil.rmtree, os.environ["ADAPTIGRAPH_HOME"], ignore_errors=True)
os.environ.pop("PREFECT_API_URL", None)
for _key in ("PREFECT_HOME", "PREFECT_LOCAL_STORAGE_PATH", "MLFLOW_TRACKING_URI", "ADAPTIGRAPH_REGISTRY"):
    os.environ.pop(_key, None)

from adaptigraph.settings import configure_environment  # noqa: E402

configure_environment()


# the slowest files (seconds each, one worker alone), run first: two workers (`-n 2 --dist loadfile`, a file
# stays on one worker) then finish together instead of one waiting out the last long file
SLOWEST_FIRST = ("tests/discovery/test_discovery_flows.py", "tests/orchestration/test_servers_e2e.py",
                 "tests/planning/test_plan_cli.py", "tests/discovery/test_box_discovery.py", "tests/test_cli.py",
                 "tests/test_interrupt.py", "tests/orchestration/test_sweep.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(SLOWEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::")[0], len(rank)))  # stable: a file keeps its order


def pytest_sessionfinish(session, exitstatus):
    """Stop Prefect's temporary server while pytest's streams are still open (it logs as it stops)."""
    server = sys.modules.get("prefect.server.api.server")
    if server is not None:
        for instance in list(server.SubprocessASGIServer._instances.values()):
            instance.stop()
