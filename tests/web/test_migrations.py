"""Alembic on PostgreSQL: upgrade from empty matches the models; downgrade by one step works."""

from __future__ import annotations

import os
from collections.abc import Iterator

import psycopg
import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import inspect

from app import migrate
from app.db import make_engine
from app.models import Base

from .conftest import PG_BASE, _pg_url


@pytest.fixture()
def empty_schema() -> Iterator[str]:
    schema = f"mig_{os.getpid()}"
    dsn = PG_BASE.replace("postgresql+psycopg", "postgresql")
    with psycopg.connect(dsn, autocommit=True) as conn:
        conn.execute(f"DROP SCHEMA IF EXISTS {schema} CASCADE")
        conn.execute(f"CREATE SCHEMA {schema}")
    yield _pg_url(schema)
    with psycopg.connect(dsn, autocommit=True) as conn:
        conn.execute(f"DROP SCHEMA IF EXISTS {schema} CASCADE")


def _tables(url: str) -> set[str]:
    engine = make_engine(url)
    try:
        return set(inspect(engine).get_table_names())
    finally:
        engine.dispose()


def _columns(url: str, table: str) -> set[str]:
    engine = make_engine(url)
    try:
        return {c["name"] for c in inspect(engine).get_columns(table)}
    finally:
        engine.dispose()


def test_upgrade_from_empty_matches_models(empty_schema: str) -> None:
    assert _tables(empty_schema) == set()
    migrate.upgrade(empty_schema)
    engine = make_engine(empty_schema)
    with engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
        version = conn.exec_driver_sql("SELECT version_num FROM alembic_version").scalar()
    engine.dispose()
    assert diff == []
    assert version == migrate.head()
    assert {t.name for t in Base.metadata.sorted_tables} <= _tables(empty_schema)


def test_downgrade_step_by_step_and_back(empty_schema: str) -> None:
    migrate.upgrade(empty_schema)
    migrate.downgrade(empty_schema, "0002")  # every later revision undone, one step at a time
    tables = _tables(empty_schema)
    assert "camera_setups" not in tables and "scores" in tables
    assert "camera_setup_id" not in _columns(empty_schema, "recordings")
    migrate.downgrade(empty_schema, "-1")
    tables = _tables(empty_schema)
    assert {"reference_sets", "reference_members", "scores"}.isdisjoint(tables)
    assert {"users", "patients", "visits", "recordings", "audit_events"} <= tables
    migrate.upgrade(empty_schema)
    assert {"scores", "camera_setups"} <= _tables(empty_schema)
    assert "camera_setup_id" in _columns(empty_schema, "recordings")
    migrate.downgrade(empty_schema, "base")
    assert _tables(empty_schema) <= {"alembic_version"}


def test_sqlite_upgrade(tmp_path) -> None:  # type: ignore[no-untyped-def]
    url = f"sqlite:///{tmp_path / 'x.sqlite3'}"
    migrate.upgrade(url)
    assert {t.name for t in Base.metadata.sorted_tables} <= _tables(url)
    migrate.downgrade(url, "0002")
    assert "camera_setups" not in _tables(url)
    assert "camera_setup_id" not in _columns(url, "recordings")
    migrate.upgrade(url)
    assert "camera_setup_id" in _columns(url, "recordings")
