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


def pytest_sessionfinish(session, exitstatus):
    """Stop Prefect's temporary server while pytest's streams are still open (it logs as it stops)."""
    server = sys.modules.get("prefect.server.api.server")
    if server is not None:
        for instance in list(server.SubprocessASGIServer._instances.values()):
            instance.stop()
