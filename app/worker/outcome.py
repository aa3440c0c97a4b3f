"""What a finished piece of work hands back to the runner to store."""

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sqlalchemy.orm import Session


@dataclass
class Outcome:
    """Values for the job row, and further rows: ``write`` runs inside the transaction that
    marks the job succeeded (and only if the runner still holds the job)."""

    values: dict[str, Any]
    write: Callable[[Session], None]
