"""The `cellgauge` command: serve, worker, db upgrade."""

import argparse
import logging
import signal
import threading

from app.settings import Settings


def _settings(args: argparse.Namespace) -> Settings:
    overrides = {
        k: v for k, v in vars(args).items() if k in Settings.model_fields and v is not None
    }
    return Settings(**overrides)


def serve(args: argparse.Namespace) -> None:
    import uvicorn

    from app.main import create_app

    settings = _settings(args)
    app = create_app(settings, demo=args.demo)
    print(f"CellGauge on http://{settings.host}:{settings.port}/  (API docs: /docs)", flush=True)
    uvicorn.run(app, host=settings.host, port=settings.port, log_level="info")


def worker(args: argparse.Namespace) -> None:
    """Workers without the web server: they take queued jobs from the shared database."""
    from app.context import Context
    from app.db.migrate import upgrade
    from app.worker.local_pool import LocalPoolDispatcher
    from app.worker.supervisor import Supervisor

    settings = _settings(args)
    if settings.workers < 1:
        raise SystemExit("cellgauge worker needs --workers of at least 1")
    upgrade(settings.sqlalchemy_url)
    ctx = Context.create(settings)
    supervisor = Supervisor(ctx, lambda lost: LocalPoolDispatcher(settings, on_worker_lost=lost))
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    supervisor.start()
    logging.getLogger(__name__).info("worker running %d processes", settings.workers)
    done.wait()
    supervisor.stop()


def db_upgrade(args: argparse.Namespace) -> None:
    from app.db.migrate import upgrade

    settings = _settings(args)
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    upgrade(settings.sqlalchemy_url)
    print(f"database at the latest revision: {settings.sqlalchemy_url}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="cellgauge", description=__doc__)
    parser.add_argument("--data-dir", dest="data_dir", help="default: ./data")
    parser.add_argument(
        "--database-url", dest="database_url", help="default: SQLite file in the data directory"
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("serve", help="API, UI and a local worker pool")
    p.add_argument("--host")
    p.add_argument("--port", type=int)
    p.add_argument("--workers", type=int, help="worker processes (default: CPU count)")
    p.add_argument("--demo", action="store_true", help="seed demo data and jobs on start")
    p.set_defaults(func=serve)

    p = sub.add_parser("worker", help="worker processes only, taking jobs from the database")
    p.add_argument("--workers", type=int)
    p.set_defaults(func=worker)

    db = sub.add_parser("db", help="database maintenance")
    dbsub = db.add_subparsers(dest="db_command", required=True)
    dbsub.add_parser("upgrade", help="apply migrations").set_defaults(func=db_upgrade)

    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    logging.getLogger("alembic").setLevel(logging.WARNING)
    args.func(args)


if __name__ == "__main__":
    main()
