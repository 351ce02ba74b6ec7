"""The exception for a user mistake in a curve file (shared by the loaders)."""

from __future__ import annotations

import os
import re


class CurveError(ValueError):
    """A user mistake in a curve file: `path` (str), `line` (1-based int or None), `problem`.

    ``str(err)`` is one line fit to print as is, e.g. ``bad.csv:7: non-numeric cell 'abc'``.
    """

    def __init__(self, path, problem: str, line: int | None = None):
        self.path = os.fsdecode(path)
        self.line = line
        self.problem = re.sub(r"[\r\n]+", " ", str(problem)).strip()
        where = re.sub(r"[\r\n]+", " ", self.path)
        where += f":{line}" if line is not None else ""
        super().__init__(f"{where}: {self.problem}")

    def __reduce__(self):
        return (type(self), (self.path, self.problem, self.line))

