"""Embedded defaults: one project folder holding Prefect's home, MLflow's SQLite file and the data.

Only environment variables are set here (no prefect or mlflow import); values a user exported win.
"""

from __future__ import annotations

import os
from pathlib import Path

HOME_VARIABLE = "ADAPTIGRAPH_HOME"
DEFAULT_HOME = "adaptigraph_home"  # relative to the working directory


def project_home() -> Path:
    """The project folder: $ADAPTIGRAPH_HOME, else ./adaptigraph_home."""
    return Path(os.environ.get(HOME_VARIABLE) or DEFAULT_HOME).resolve()


def data_dir() -> Path:
    return project_home() / "data"


def configure_environment() -> Path:
    """Point Prefect and MLflow at the project folder (ephemeral Prefect, SQLite MLflow), telemetry off."""
    home = project_home()
    home.mkdir(parents=True, exist_ok=True)
    defaults = {
        HOME_VARIABLE: str(home),
        "PREFECT_HOME": str(home / "prefect"),
        "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
        "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "90",  # a busy 2-core machine starts it slowly
        "PREFECT_SERVER_UI_SHOW_PROMOTIONAL_CONTENT": "false",
        "PREFECT_LOCAL_STORAGE_PATH": str(home / "prefect" / "results"),
        "MLFLOW_TRACKING_URI": f"sqlite:///{home / 'mlflow.db'}",
        "MLFLOW_DISABLE_TELEMETRY": "true",
        "DO_NOT_TRACK": "1",
        "TI_LOG_LEVEL": "warn",
    }
    for key, value in defaults.items():
        os.environ.setdefault(key, value)
    return home


class ServerUnreachable(RuntimeError):
    """A configured server (Prefect API, MLflow tracking) does not answer; one line naming its URL."""


def check_servers(timeout: float = 5.0) -> None:
    """Fail fast when PREFECT_API_URL or an http(s) MLFLOW_TRACKING_URI is set but does not answer."""
    import urllib.error
    import urllib.request

    checks = []
    if os.environ.get("PREFECT_API_URL"):
        checks.append(("Prefect API", os.environ["PREFECT_API_URL"].rstrip("/"), "/health",
                       "start it (prefect server start) or unset PREFECT_API_URL for the embedded one"))
    tracking = os.environ.get("MLFLOW_TRACKING_URI", "")
    if tracking.startswith(("http://", "https://")):
        checks.append(("MLflow tracking server", tracking.rstrip("/"), "/health",
                       "start it (mlflow server) or unset MLFLOW_TRACKING_URI for the project's SQLite file"))
    for what, url, path, advice in checks:
        try:
            with urllib.request.urlopen(url + path, timeout=timeout) as response:
                response.read(64)
        except urllib.error.HTTPError:
            continue  # it answered (an error page still means the server is up)
        except (urllib.error.URLError, OSError) as exc:
            reason = getattr(exc, "reason", exc)
            raise ServerUnreachable(f"{what} at {url} could not be reached ({reason}); {advice}") from None
