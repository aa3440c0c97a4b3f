"""Per-process handles: settings, database and blob store, built once after fork/spawn."""

import importlib
from dataclasses import dataclass

from app.blobs import LocalBlobStore
from app.db.engine import Database
from app.settings import Settings


@dataclass
class Context:
    settings: Settings
    db: Database
    blobs: LocalBlobStore

    @classmethod
    def create(cls, settings: Settings) -> "Context":
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        for module in settings.pipeline_modules:
            importlib.import_module(module)
        return cls(settings, Database(settings.sqlalchemy_url), LocalBlobStore(settings.blob_dir))
