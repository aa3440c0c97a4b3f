"""Per-process handles: settings, database and blob store, built once after fork/spawn."""

import importlib
from dataclasses import dataclass

from app.blobs import BlobStore, LocalBlobStore
from app.db.engine import Database
from app.settings import Settings


def import_pipeline_modules(settings: Settings) -> None:
    """Import the extra modules that register pipelines (settings.pipeline_modules)."""
    for module in settings.pipeline_modules:
        importlib.import_module(module)


@dataclass
class Context:
    settings: Settings
    db: Database
    blobs: BlobStore

    @classmethod
    def create(cls, settings: Settings) -> "Context":
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        import_pipeline_modules(settings)
        return cls(settings, Database(settings.sqlalchemy_url), LocalBlobStore(settings.blob_dir))
