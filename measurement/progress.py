"""How computations report their progress and time their stages."""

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
