"""Prefect flows composing the project's tasks.

Importing the package applies the embedded defaults (project folder, MLflow's SQLite file, Prefect
analytics off) for values the environment does not set, so a deployment's flow run, started by a
worker in a fresh process, logs where the command line does.
"""

from adaptigraph.settings import configure_environment

configure_environment()
