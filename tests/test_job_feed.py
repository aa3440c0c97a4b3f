"""The job event feed: one database poll for every open stream, stopped when none listens."""

import asyncio

from app.api.job_feed import JobFeed, JobSnapshot
from app.context import Context


class CountingFeed(JobFeed):
    """A feed whose poll counts its calls and returns one running job."""

    def __init__(self) -> None:
        super().__init__(Context.__new__(Context), interval_s=0.01)
        self.polls = 0

    def _poll(self, also: set[int]) -> dict[int, JobSnapshot]:
        self.polls += 1
        return {7: JobSnapshot(("running", self.polls / 100, "measure"), "{}")}


def test_streams_share_one_poll_and_the_feed_stops_when_the_last_leaves() -> None:
    feed = CountingFeed()

    async def listener(seen: list[int]) -> None:
        async with feed.listening():
            generation = 0
            while len(seen) < 5:
                generation, _jobs = await feed.after(generation)
                seen.append(generation)

    async def main() -> tuple[list[int], list[int], list[int]]:
        streams: list[list[int]] = [[], [], []]
        await asyncio.gather(*(listener(s) for s in streams))
        return streams[0], streams[1], streams[2]

    a, b, c = asyncio.run(main())
    # three streams, one poll per generation: no stream polled on its own
    assert feed.polls <= max(a + b + c) + 1
    assert feed._task is None  # the last listener stopped it
    polls = feed.polls
    asyncio.run(asyncio.sleep(0.05))
    assert feed.polls == polls
