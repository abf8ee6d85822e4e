"""The pipeline is a plain library: it never imports the web app, the database or Celery."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PIPELINE = Path(__file__).resolve().parents[2] / "worker" / "pipeline"
FORBIDDEN = ("app", "sqlalchemy", "alembic", "celery", "kombu", "fastapi", "starlette", "redis",
             "psycopg", "worker.tasks", "worker.jobs", "worker.celery_app")  # fmt: skip


def imported_modules(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


@pytest.mark.parametrize("path", sorted(PIPELINE.rglob("*.py")), ids=lambda p: p.name)
def test_no_web_db_or_queue_imports(path: Path) -> None:
    bad = {
        name for name in imported_modules(path)
        if any(name == f or name.startswith(f + ".") for f in FORBIDDEN)
    }  # fmt: skip
    assert not bad, f"{path.relative_to(PIPELINE)} imports {sorted(bad)}"
