"""Messages the engine worker posts to the app (thread-safe `post_message`).

Every message carries the `run_id` of the run that produced it; the app drops those of a
stale run (one that was cancelled or superseded).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from textual.message import Message


@dataclass(frozen=True)
class RunSettings:
    """What one engine run was asked for: the curve file, strategy, generator name, seed."""

    curve: Path
    strategy: str
    generator: str
    seed: int | None


class RunProgress(Message):
    """A phase of a run ('loading the model', 'generating'); coalesced. background: the run
    already has a pool on screen and this is its further work (the status line shows it)."""

    def __init__(self, run_id: int, text: str, background: bool = False) -> None:
        super().__init__()
        self.run_id = run_id
        self.text = text
        self.background = background

    def can_replace(self, message: Message) -> bool:
        return isinstance(message, RunProgress)


class PoolReady(Message):
    """A run's pools are ready: `pools` maps 'raw' (the generator's placements, the paper's
    pipeline) and 'aligned' (every candidate aligned to the target) to a Pool; its `settings`
    and its `wall` time (s, the curve load and generator included). partial: the model's
    candidates of a hybrid run, shown while the retrieval database is built (the full pools
    follow)."""

    def __init__(self, run_id: int, pools: dict, settings: RunSettings, wall: float,
                 partial: bool = False) -> None:
        super().__init__()
        self.run_id = run_id
        self.pools = pools
        self.settings = settings
        self.wall = wall
        self.partial = partial


class Refined(Message):
    """A refinement finished: `part` is the refined candidate's fields (None: no improvement)
    for the pool `mode` ('raw' or 'aligned'), `parent` the id it started from; `done` of
    `total` refinements of this batch; `pick`: select it if it scores better (the `r` key)."""

    def __init__(self, run_id: int, mode: str, parent: int, part: dict | None, done: int,
                 total: int, pick: bool) -> None:
        super().__init__()
        self.run_id = run_id
        self.mode = mode
        self.parent = parent
        self.part = part
        self.done = done
        self.total = total
        self.pick = pick
