"""Migrations produce exactly the ORM models, on SQLite and PostgreSQL, and keep data."""

import json
from collections.abc import Iterator

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Connection, create_engine, inspect, text

from app.db.migrate import alembic_config, current_revision, head_revision, upgrade
from app.db.models import Base
from tests.conftest import postgres_database


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request: pytest.FixtureRequest, tmp_path) -> Iterator[str]:  # type: ignore[no-untyped-def]
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'm.db'}"
    else:
        yield from postgres_database()


def test_migrations_match_the_models(database_url: str) -> None:
    upgrade(database_url)
    engine = create_engine(database_url)
    with engine.connect() as conn:
        diff = compare_metadata(
            MigrationContext.configure(conn, opts={"compare_type": True}), Base.metadata
        )
    assert diff == [], f"models and migrations differ: {diff}"
    assert current_revision(engine) == head_revision()
    engine.dispose()


@pytest.mark.parametrize("previous", ["0003", "0004"])
def test_upgrade_keeps_existing_rows(database_url: str, previous: str) -> None:
    """Rows written at an earlier revision survive the upgrade to head (and a re-run)."""
    revisions = [
        r.revision
        for r in ScriptDirectory.from_config(alembic_config(database_url)).walk_revisions()
    ]
    assert previous in revisions[1:]
    upgrade(database_url, previous)
    engine = create_engine(database_url)
    with engine.begin() as c:
        job_id = _a_job(c)
        c.execute(
            text(
                "INSERT INTO feature_results (job_id, name, unit, measured, details) "
                "VALUES (:j, 'diameter', 'mm', 16.01, '{}')"
            ),
            {"j": job_id},
        )
        c.execute(
            text(
                "INSERT INTO feature_results (job_id, name, unit, measured, passed, decision, "
                "details) VALUES (:j, 'hole_06.x', 'mm', NULL, false, 'not_measured', "
                '\'{"not_measured": "covered", "datum": "best_fit"}\')'
            ),
            {"j": job_id},
        )
        c.execute(  # not measured and without a tolerance: no decision
            text(
                "INSERT INTO feature_results (job_id, name, unit, measured, details) "
                "VALUES (:j, 'hole_06.y', 'mm', NULL, '{\"not_measured\": \"covered\"}')"
            ),
            {"j": job_id},
        )
    upgrade(database_url)
    upgrade(database_url)  # every start runs it again
    with engine.connect() as c:
        assert c.execute(text("SELECT count(*) FROM rigs WHERE name = 'kept'")).scalar() == 1
        assert c.execute(text("SELECT count(*) FROM cameras")).scalar() == 1
        # the jobs table is rebuilt by a batch migration on SQLite: children must survive
        assert c.execute(text("SELECT requester FROM jobs")).scalar() == "mes"
        assert (
            c.execute(text("SELECT measured FROM feature_results WHERE name = 'diameter'")).scalar()
            == 16.01
        )
        if previous == "0003":  # the not-measured reason moves from details to its column
            rows = c.execute(
                text(
                    "SELECT name, not_measured, details FROM feature_results "
                    "WHERE measured IS NULL ORDER BY name"
                )
            ).all()
            assert [(name, reason) for name, reason, _ in rows] == [
                ("hole_06.x", "covered"),
                ("hole_06.y", "covered"),
            ]
            details = [json.loads(d) if isinstance(d, str) else d for _, _, d in rows]
            assert details == [{"datum": "best_fit"}, {}]
    engine.dispose()


def _a_job(c: Connection) -> int:
    """A rig with a camera, a recipe and a succeeded job on it; returns the job's id."""
    c.execute(
        text(
            "INSERT INTO rigs (name, description, created_at) "
            "VALUES ('kept', '', CURRENT_TIMESTAMP)"
        )
    )
    rig_id = c.execute(text("SELECT id FROM rigs WHERE name = 'kept'")).scalar_one()
    c.execute(
        text(
            "INSERT INTO cameras (rig_id, role, model, serial, width, height) "
            "VALUES (:r, 'c1', '', '', 640, 480)"
        ),
        {"r": rig_id},
    )
    c.execute(
        text(
            "INSERT INTO recipes (name, version, description, pipeline, pipeline_version, "
            "params, created_at) VALUES ('r', 1, '', 'circle_gauge', '1.0', '{}', "
            "CURRENT_TIMESTAMP)"
        )
    )
    recipe_id = c.execute(text("SELECT id FROM recipes")).scalar_one()
    c.execute(
        text(
            "INSERT INTO jobs (kind, recipe_id, rig_id, status, progress, stage, attempts, "
            "cancel_requested, requester, webhook_attempts, created_at) VALUES "
            "('measurement', :rec, :rig, 'succeeded', 1.0, 'done', 1, false, 'mes', 0, "
            "CURRENT_TIMESTAMP)"
        ),
        {"rec": recipe_id, "rig": rig_id},
    )
    return int(c.execute(text("SELECT id FROM jobs")).scalar_one())


def test_downgrade_to_0003_puts_back_what_the_old_code_reads(database_url: str) -> None:
    """0004's downgrade: not-measured reasons back into details, the group index back as
    station, vector results dropped; upgrading again restores the reasons' column."""
    upgrade(database_url)
    engine = create_engine(database_url)
    with engine.begin() as c:
        job_id = _a_job(c)
        c.execute(
            text(
                "INSERT INTO blobs (sha256, size, media_type, created_at) VALUES "
                "('ab', 1, 'image/png', CURRENT_TIMESTAMP)"
            )
        )
        c.execute(
            text(
                'INSERT INTO job_inputs (job_id, "index", camera_role, filename, group_index, '
                "timestamp_s, blob_sha256) VALUES (:j, 0, 'left', 'a.png', 2, 0.5, 'ab')"
            ),
            {"j": job_id},
        )
        c.execute(
            text(
                "INSERT INTO feature_results (job_id, name, unit, measured, not_measured, "
                "details) VALUES (:j, 'hole_06.x', 'mm', NULL, 'covered', '{\"datum\": \"holes\"}')"
            ),
            {"j": job_id},
        )
        c.execute(
            text(
                "INSERT INTO vector_results (job_id, name, frame, components, units, "
                "\"values\") VALUES (:j, 'hole_01.centre', 'part', '[]', '[]', '[]')"
            ),
            {"j": job_id},
        )
    command.downgrade(alembic_config(database_url), "0003")
    with engine.connect() as c:
        assert c.execute(text("SELECT station FROM job_inputs")).scalar() == 2
        details = c.execute(text("SELECT details FROM feature_results")).scalar()
        details = json.loads(details) if isinstance(details, str) else details
        assert details == {"datum": "holes", "not_measured": "covered"}
        tables = set(inspect(c).get_table_names())
        assert "vector_results" not in tables
    upgrade(database_url)
    with engine.connect() as c:
        row = c.execute(text("SELECT not_measured, details FROM feature_results")).one()
        assert row[0] == "covered"
        assert (json.loads(row[1]) if isinstance(row[1], str) else row[1]) == {"datum": "holes"}
        assert c.execute(text("SELECT group_index FROM job_inputs")).scalar() == 2
    engine.dispose()


def test_sqlite_connection_settings(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from app.db.engine import Database

    db = Database(f"sqlite:///{tmp_path / 'p.db'}")
    with db.engine.connect() as c:
        assert c.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert c.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        assert c.exec_driver_sql("PRAGMA busy_timeout").scalar() == 30000
    db.dispose()


def test_concurrent_upgrades_serialise(database_url: str, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A server and a worker starting together on a fresh database both come up."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    cmd = [
        sys.executable,
        "-m",
        "app.cli",
        "--data-dir",
        str(tmp_path),
        "--database-url",
        database_url,
        "db",
        "upgrade",
    ]
    procs = [
        subprocess.Popen(cmd, cwd=root, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        for _ in range(3)
    ]
    outputs = [p.communicate(timeout=120)[0].decode() for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0], outputs
    engine = create_engine(database_url)
    assert current_revision(engine) == head_revision()
    engine.dispose()
