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
