"""The database handle: engine, sessions and write transactions.

SQLite gets WAL, a busy timeout and foreign keys, and write transactions that take the write
lock at BEGIN (BEGIN IMMEDIATE): a deferred transaction that reads and then writes fails at
once with "database is locked" when another writer committed in between.
"""

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar, cast

from sqlalchemy import CursorResult, Engine, Executable, create_engine, event
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

_IMMEDIATE = "cellgauge_begin_immediate"
T = TypeVar("T")


def make_engine(url: str) -> Engine:
    if not url.startswith("sqlite"):
        return create_engine(url, pool_pre_ping=True)
    engine = create_engine(url, connect_args={"timeout": 30})

    @event.listens_for(engine, "connect")
    def _pragmas(dbapi_conn: Any, _record: Any) -> None:
        dbapi_conn.isolation_level = None  # we emit BEGIN ourselves, below
        cur = dbapi_conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.execute("PRAGMA busy_timeout=30000")
        cur.execute("PRAGMA foreign_keys=ON")
        cur.close()

    @event.listens_for(engine, "begin")
    def _begin(conn: Any) -> None:
        immediate = conn.get_execution_options().get(_IMMEDIATE, False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

    return engine


class Database:
    """One per process: create it after forking, never share it across processes."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.engine = make_engine(url)
        self._sessions = sessionmaker(self.engine, expire_on_commit=False)
        self._writers = sessionmaker(
            self.engine.execution_options(**{_IMMEDIATE: True}), expire_on_commit=False
        )

    def session(self) -> Session:
        """A session for reads (and single-statement writes)."""
        return self._sessions()

    @contextmanager
    def transaction(self) -> Iterator[Session]:
        """A read-modify-write transaction: commits on success, rolls back on error."""
        with self._writers() as session, session.begin():
            yield session

    def retrying(self, work: Callable[[Session], T], attempts: int = 3) -> T:
        """Run ``work`` in a write transaction, again if it lost a unique-constraint race
        (PostgreSQL's check-then-insert); the retry sees the winner's row and decides anew."""
        for attempt in range(attempts):
            try:
                with self.transaction() as session:
                    return work(session)
            except IntegrityError:
                if attempt == attempts - 1:
                    raise
        raise AssertionError("unreachable")

    def dispose(self) -> None:
        self.engine.dispose()


def rows_updated(session: Session, statement: Executable) -> int:
    """Rows an UPDATE or DELETE changed: how many its WHERE guard held for."""
    return cast(CursorResult[Any], session.execute(statement)).rowcount
