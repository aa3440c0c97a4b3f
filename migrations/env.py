"""Alembic environment: the URL comes from the caller or from the service settings.

Migrations run in one transaction that also serialises concurrent upgrades (a server and a
worker starting together): BEGIN EXCLUSIVE on SQLite, an advisory lock on PostgreSQL.
"""

from typing import Any

from alembic import context
from sqlalchemy import Connection, create_engine, event, pool, text

from app.db.models import Base
from app.settings import get_settings

config = context.config
PG_MIGRATION_LOCK = 7_141_592


def run_with(connection: Connection) -> None:
    context.configure(
        connection=connection,
        target_metadata=Base.metadata,
        render_as_batch=connection.dialect.name == "sqlite",
        compare_type=True,
        transactional_ddl=True,
    )
    with context.begin_transaction():
        if connection.dialect.name == "postgresql":
            connection.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": PG_MIGRATION_LOCK})
        context.run_migrations()


def run_online() -> None:
    url = config.get_main_option("sqlalchemy.url") or get_settings().sqlalchemy_url
    engine = create_engine(url, poolclass=pool.NullPool)
    if engine.dialect.name == "sqlite":

        @event.listens_for(engine, "connect")
        def _pragmas(dbapi_conn: Any, _record: Any) -> None:
            # Batch migrations recreate tables; with foreign keys on, ON DELETE CASCADE would
            # empty every child table. Transactions are ours (BEGIN below), so DDL is atomic.
            dbapi_conn.isolation_level = None
            dbapi_conn.execute("PRAGMA foreign_keys=OFF")
            dbapi_conn.execute("PRAGMA busy_timeout=60000")

        @event.listens_for(engine, "begin")
        def _begin(conn: Any) -> None:
            conn.exec_driver_sql("BEGIN EXCLUSIVE")

    with engine.connect() as connection:
        run_with(connection)
    engine.dispose()


if context.is_offline_mode():
    raise SystemExit("offline (SQL script) migrations are not supported; run them online")
run_online()
