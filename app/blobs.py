"""Content-addressed blob storage: the BlobStore interface, and files under
data_dir/objects/ab/cd/<sha256>.

Every process that runs jobs must reach the same store: with Celery workers on several
machines the data directory is a shared volume (NFS, a compose volume). Writes go to a
temporary file in the same file system, are fsynced and moved into place with os.replace, so
a crash leaves either no object or a complete one. Identical content is stored once.
"""

import hashlib
import os
import tempfile
from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path
from typing import BinaryIO, Protocol

CHUNK = 1 << 20


class BlobTooLarge(Exception):
    def __init__(self, limit_bytes: int) -> None:
        super().__init__(f"file exceeds the upload limit of {limit_bytes / 1e6:g} MB")


class BlobStore(Protocol):
    """What the service needs of a blob store, keyed by SHA-256 hex.

    An S3-compatible store would implement it with the same keys as object names: staged
    hashes into a local temporary file as here, commit uploads it (skipped when the object
    exists), put_bytes uploads, exists asks for the object's head, and path downloads into
    a local cache (never stale: the content of a key cannot change).
    """

    def path(self, sha256: str) -> Path:
        """A local file holding the blob."""
        ...

    def exists(self, sha256: str) -> bool: ...

    def staged(
        self, source: BinaryIO, max_bytes: int
    ) -> AbstractContextManager[tuple[str, int, Path]]:
        """Receive source into a temporary file; yields (sha256, size, temp path)."""
        ...

    def commit(self, staged_path: Path, sha256: str) -> None:
        """Store a staged file under its hash."""
        ...

    def put_bytes(self, data: bytes) -> str:
        """Store data; returns its hash."""
        ...


class LocalBlobStore:
    def __init__(self, root: Path) -> None:
        self.root = root
        self._tmp = root / "tmp"
        self._tmp.mkdir(parents=True, exist_ok=True)

    def path(self, sha256: str) -> Path:
        return self.root / sha256[:2] / sha256[2:4] / sha256

    def exists(self, sha256: str) -> bool:
        return self.path(sha256).is_file()

    @contextmanager
    def staged(self, source: BinaryIO, max_bytes: int) -> Iterator[tuple[str, int, Path]]:
        """Copy ``source`` to a temporary file while hashing it, chunk by chunk.

        Yields (sha256, size, temp path) so the caller can validate the file before
        :meth:`commit`; the temporary file is removed afterwards whatever happens.
        """
        digest = hashlib.sha256()
        size = 0
        fd, name = tempfile.mkstemp(dir=self._tmp)
        tmp = Path(name)
        try:
            with os.fdopen(fd, "wb") as out:
                while chunk := source.read(CHUNK):
                    size += len(chunk)
                    if size > max_bytes:
                        raise BlobTooLarge(max_bytes)
                    digest.update(chunk)
                    out.write(chunk)
                out.flush()
                os.fsync(out.fileno())
            yield digest.hexdigest(), size, tmp
        finally:
            tmp.unlink(missing_ok=True)

    def commit(self, staged_path: Path, sha256: str) -> None:
        """Move a staged file into place (a no-op when the content is already stored)."""
        final = self.path(sha256)
        if final.exists():
            return
        final.parent.mkdir(parents=True, exist_ok=True)
        os.replace(staged_path, final)

    def put_bytes(self, data: bytes) -> str:
        sha = hashlib.sha256(data).hexdigest()
        if not self.exists(sha):
            fd, name = tempfile.mkstemp(dir=self._tmp)
            with os.fdopen(fd, "wb") as out:
                out.write(data)
                out.flush()
                os.fsync(out.fileno())
            self.commit(Path(name), sha)
        return sha
