"""Tuning records made in parts: runs on the same curves, side by side, joined into one
(`engine.evaluation.tune_refine --merge`, `engine.evaluation.choose_generator --merge`)."""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["same_run"]


def same_run(records: Sequence[dict], keys: Sequence[str]) -> dict:
    """The first of `records` once every one agrees with it on `keys` (the settings that make
    them parts of one run); ValueError naming the first key on which two differ."""
    first = records[0]
    for r in records[1:]:
        for key in keys:
            if r[key] != first[key]:
                raise ValueError(f"records differ in {key}: {first[key]!r} and {r[key]!r}")
    return first
