"""Imports point one way: cli -> flows -> tasks -> library. The library never imports prefect or mlflow."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ["sim", "registry", "adaptigraph"]
FORBIDDEN = {"prefect", "mlflow", "tasks", "flows", "cli"}


def imported_roots(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module.split(".")[0]


def test_library_never_imports_orchestration():
    offenders = []
    for package in LIBRARY:
        for path in sorted((ROOT / package).rglob("*.py")):
            rel = str(path.relative_to(ROOT))
            bad = FORBIDDEN & set(imported_roots(path))
            if bad:
                offenders.append(f"{rel}: {sorted(bad)}")
    assert not offenders, offenders
    assert sum(1 for p in LIBRARY for _ in (ROOT / p).rglob("*.py")) > 10  # the scan really saw the library


def test_tasks_never_import_flows():
    for path in sorted((ROOT / "tasks").rglob("*.py")):
        assert not {"flows", "cli"} & set(imported_roots(path)), path


def test_flows_never_import_the_command_line():
    for path in sorted((ROOT / "flows").rglob("*.py")):
        assert "cli" not in set(imported_roots(path)), path
    assert any("flows" in set(imported_roots(p)) for p in (ROOT / "cli").rglob("*.py"))  # the scan sees cli's imports


def test_flows_define_no_tasks():
    """A flow composes the tasks of tasks/: a task defined in a flow module escapes the layer's rules."""
    offenders = []
    for path in sorted((ROOT / "flows").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                for deco in node.decorator_list:
                    target = deco.func if isinstance(deco, ast.Call) else deco
                    if (target.id if isinstance(target, ast.Name) else getattr(target, "attr", None)) == "task":
                        offenders.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}")
    assert not offenders, offenders


def test_flows_never_import_mlflow():
    """MLflow bookkeeping (parent runs, lineage, aliases) is the tasks' job: a flow reads as its stages."""
    offenders = [str(p.relative_to(ROOT)) for p in sorted((ROOT / "flows").rglob("*.py"))
                 if "mlflow" in set(imported_roots(p))]
    assert not offenders, offenders
