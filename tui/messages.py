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
    """A stage of a run ('loading generator', 'sampling 112 candidates'); coalesced."""

    def __init__(self, run_id: int, text: str) -> None:
        super().__init__()
        self.run_id = run_id
        self.text = text

    def can_replace(self, message: Message) -> bool:
        return isinstance(message, RunProgress)


class PoolReady(Message):
    """A run finished: its synthesized `pool`, its `settings` and its `wall` time (s, the curve
    load and generator included)."""

    def __init__(self, run_id: int, pool, settings: RunSettings, wall: float) -> None:
        super().__init__()
        self.run_id = run_id
        self.pool = pool
        self.settings = settings
        self.wall = wall


class RefineReady(Message):
    """A refinement finished: the engine's refinement `report` (engine.synthesis.pipeline._refine)."""

    def __init__(self, run_id: int, report) -> None:
        super().__init__()
        self.run_id = run_id
        self.report = report
