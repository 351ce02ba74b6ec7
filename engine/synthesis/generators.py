"""Mechanism generators by name: the trained model, the retrieval database, or both.

A generator is any object with `engine.model.generator.Generator.decode`'s contract (the
model's `Generator`, `engine.synthesis.retrieval.RetrievalGenerator`, a test's stand-in).
`generator_members` turns a `synthesize(generator=...)` argument into the members that decode
the grid: one, or for 'hybrid' the model and the retrieval database, whose candidates then
share one pool (each records its generator).
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

from engine.model.generator import DEFAULT_PATH, Generator, load_generator
from engine.options import GENERATORS

__all__ = ["generator_label", "generator_members", "get_generator", "resolve_generator_spec"]


@lru_cache(maxsize=4)
def _load_cached(path: str) -> Generator:
    return load_generator(path)


def get_generator(path: str | os.PathLike | None = None) -> Generator:
    """The generator at `path` (default: the shipped engine/data/generator.pt), loaded once per
    process and path (a read-only cache). FileNotFoundError when the file does not exist."""
    p = Path(path) if path is not None else DEFAULT_PATH
    p = p.expanduser().resolve()
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no trained generator (train one with `smoothsynth train`)")
    return _load_cached(str(p))


def resolve_generator_spec(generator) -> Generator:
    """The generator object of a `synthesize(generator=...)` argument (module doc)."""
    if isinstance(generator, Generator):
        return generator
    if generator == "model":
        return get_generator()
    if generator == "retrieval":
        from engine.synthesis.retrieval import get_retrieval

        return get_retrieval()
    if generator == "hybrid":
        raise ValueError("'hybrid' has two members: use generator_members")
    if isinstance(generator, str):
        raise ValueError(f"unknown generator {generator!r}; choose one of: {', '.join(GENERATORS)}"
                         " (or pass a Generator)")
    if hasattr(generator, "decode"):  # duck-typed generator
        return generator
    raise TypeError(f"generator must be 'model' or a Generator, got {type(generator).__name__}")


def generator_label(gen) -> str:
    """The name a generator's candidates record: its `name` attribute, 'model' for a
    Generator, else its class name."""
    name = getattr(gen, "name", None)
    if isinstance(name, str):
        return name
    return "model" if isinstance(gen, Generator) else type(gen).__name__


def generator_members(generator, model_path=None) -> tuple[tuple[str, object], ...]:
    """((label, generator), ...) that decode a pool's grid: 'hybrid' -> the model (at
    `model_path`, default the shipped weights) and the retrieval database; 'model' -> the
    model at `model_path`; anything else -> `resolve_generator_spec` of it alone; a list or
    tuple of generators -> each of them."""
    if generator == "hybrid":
        from engine.synthesis.retrieval import get_retrieval

        return (("model", get_generator(model_path)), ("retrieval", get_retrieval()))
    if generator == "model" and model_path is not None:
        gen = get_generator(model_path)
        return ((generator_label(gen), gen),)
    if isinstance(generator, (list, tuple)):
        gens = [resolve_generator_spec(g) for g in generator]
        return tuple((generator_label(g), g) for g in gens)
    gen = resolve_generator_spec(generator)
    return ((generator_label(gen), gen),)
