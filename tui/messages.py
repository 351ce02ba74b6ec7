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
    """What one engine run is asked for.

    curve: Path, the target curve file
    strategy: str, the sampling strategy (one of engine.synthesis.sampling.STRATEGIES)
    generator: str, the generator name ('model', 'retrieval', 'hybrid', ...)
    seed: int or None, the run's random seed (None: the engine's default)
    """

    curve: Path
    strategy: str
    generator: str
    seed: int | None


class RunProgress(Message):
    """A phase of a run; a newer RunProgress replaces a queued one (coalesced).

    run_id: int, the run that posts it
    text: str, the phase ('loading the model', 'generating', ...)
    background: bool, the run already has a pool on screen and this is its further work (the
        status line shows it)
    """

    def __init__(self, run_id: int, text: str, background: bool = False) -> None:
        super().__init__()
        self.run_id = run_id
        self.text = text
        self.background = background

    def can_replace(self, message: Message) -> bool:
        return isinstance(message, RunProgress)


class PoolReady(Message):
    """A run's pools are ready.

    run_id: int, the run that posts it
    pools: dict mode -> Pool, 'raw' (the generator's placements, the paper's pipeline) and
        'aligned' (every candidate aligned to the target)
    settings: RunSettings, what the run was asked for
    wall: float, the run's wall time in seconds, the curve load and generator included
    partial: "" for a run's full pools; else what is still coming, for the status line
        (the model's candidates of a hybrid run while the retrieval database is built; the raw
        pool of a first run while the alignment's kernels compile): more pools follow
    """

    def __init__(self, run_id: int, pools: dict, settings: RunSettings, wall: float,
                 partial: str = "") -> None:
        super().__init__()
        self.run_id = run_id
        self.pools = pools
        self.settings = settings
        self.wall = wall
        self.partial = partial


class Refined(Message):
    """A refinement finished.

    run_id: int, the run that posts it
    mode: str, the pool it belongs to, 'raw' or 'aligned'
    parent: int, the candidate id the refinement started from
    refined: engine.synthesis.fidelity.RefinedMechanism or None (None: no improvement)
    done: int, refinements of this batch finished so far
    total: int, refinements in this batch
    pick: bool, select the result if it scores better (the `r` key)
    """

    def __init__(self, run_id: int, mode: str, parent: int, refined, done: int,
                 total: int, pick: bool) -> None:
        super().__init__()
        self.run_id = run_id
        self.mode = mode
        self.parent = parent
        self.refined = refined
        self.done = done
        self.total = total
        self.pick = pick
