"""How computations report their progress and time their stages."""

import re
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager

Progress = Callable[[float, str], None]
"""progress(fraction 0..1, stage name); the caller may raise from it to stop the work."""


class StageClock:
    """Reports progress at each stage start and records the milliseconds each stage took."""

    def __init__(self, progress: Progress, stages: Sequence[str]) -> None:
        self._progress = progress
        self._stages = list(stages)
        self.ms: dict[str, float] = {}

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        self._progress(self._stages.index(name) / len(self._stages), name)
        start = time.perf_counter()
        yield
        self.ms[name] = (time.perf_counter() - start) * 1e3


COUNTER = re.compile(r"\s*\(\d+/\d+\)$")


class StageTimes:
    """A Progress that passes each report on and adds up the milliseconds between reports
    per stage they name (a name's trailing "(k/n)" counter belongs to one stage; "done" ends
    the last)."""

    def __init__(self, progress: Progress) -> None:
        self._progress = progress
        self.ms: dict[str, float] = {}
        self._stage: str | None = None
        self._since = time.perf_counter()

    def __call__(self, fraction: float, stage: str) -> None:
        self._progress(fraction, stage)
        now = time.perf_counter()
        if self._stage is not None:
            self.ms[self._stage] = self.ms.get(self._stage, 0.0) + (now - self._since) * 1e3
        name = COUNTER.sub("", stage)
        self._stage, self._since = (None if name == "done" else name), now
