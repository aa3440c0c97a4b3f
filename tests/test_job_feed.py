"""The job event feed: one database poll for every open stream, stopped when none listens,
forgetting what it saw once stopped, and outliving a poll that fails."""

import asyncio
import logging

import pytest

from app.api.job_feed import JobFeed, JobSnapshot
from app.context import Context


class FakeFeed(JobFeed):
    """A feed whose poll counts its calls and returns job 7 in ``self.status``."""

    def __init__(self) -> None:
        super().__init__(Context.__new__(Context), interval_s=0.01)
        self.polls = 0
        self.status = "running"
        self.fail: Exception | None = None

    def _poll(self, recent: set[int], followed: set[int]) -> dict[int, JobSnapshot]:
        self.polls += 1
        if self.fail is not None:
            raise self.fail
        return {7: JobSnapshot((self.status, self.polls / 100, "measure"), "{}")}  # type: ignore[arg-type]


async def _read(feed: JobFeed, generations: int) -> list[dict[int, JobSnapshot]]:
    seen = []
    async with feed.listening() as generation:
        while len(seen) < generations:
            generation, jobs = await feed.after(generation)
            seen.append(jobs)
    return seen


def test_streams_share_one_poll_and_the_feed_stops_when_the_last_leaves() -> None:
    feed = FakeFeed()

    async def main() -> None:
        await asyncio.gather(*(_read(feed, 5) for _ in range(3)))

    asyncio.run(main())
    # three streams read five snapshots each: a poll per stream would be 15
    assert feed.polls <= 7
    assert feed._task is None
    polls = feed.polls
    asyncio.run(asyncio.sleep(0.05))
    assert feed.polls == polls  # nobody listens: no poll


def test_a_stream_opened_later_is_not_told_of_jobs_as_they_were() -> None:
    feed = FakeFeed()

    async def main() -> dict[int, JobSnapshot]:
        await _read(feed, 2)
        assert feed._task is None
        feed.status = "succeeded"  # ended while nobody listened
        return (await _read(feed, 1))[0]

    assert asyncio.run(main())[7].state[0] == "succeeded"


def test_a_failing_poll_does_not_end_the_feed(caplog: pytest.LogCaptureFixture) -> None:
    """...and a database away for a while is logged when it goes and when it is back, not at
    every poll in between."""
    feed = FakeFeed()

    async def main() -> list[dict[int, JobSnapshot]]:
        feed.fail = ValueError("a row that will not serialise")
        reader = asyncio.create_task(_read(feed, 1))
        await asyncio.sleep(0.05)
        assert not reader.done() and feed._task is not None and not feed._task.done()
        feed.fail = None
        return await reader

    with caplog.at_level(logging.WARNING, "app.api.job_feed"):
        (jobs,) = asyncio.run(main())
    assert jobs[7].state[0] == "running" and feed.polls > 2
    said = [r.getMessage() for r in caplog.records]
    assert said[0].startswith("job feed: the poll failed") and len(said) == 2
    assert said[1].startswith("job feed: polling again after")
