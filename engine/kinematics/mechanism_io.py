"""Reading mechanisms from a user's file: JSON or CSV, by joints or as DSL strings.

JSON: a list whose items are DSL strings or objects ``{"type": T, "joints": [[x, y], ...]}``
(or ``{"dsl": "..."}``; an object with both reads its exact joints, not the quantized DSL;
other keys are ignored). CSV: a header row; either a ``dsl`` column, or a ``type`` column and
``x0, y0, x1, y1, ...`` columns (blank cells past the type's joint count are ignored).
Every user mistake raises `MechFileError` with one printable line naming the file (and line).
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from engine.kinematics.mechanism import Mechanism, MechanismError, parse_dsl
from engine.kinematics.topologies import get_topology


class MechFileError(ValueError):
    """A user mistake in a mechanisms file; ``str()`` is ``file[:line]: problem``."""

    def __init__(self, path, problem: str, line: int | None = None):
        self.path, self.line, self.problem = str(path), line, problem
        super().__init__(f"{path}{f':{line}' if line is not None else ''}: {problem}")


def _mechanism(path, where, item) -> Mechanism:
    try:
        if isinstance(item, str):
            return parse_dsl(item)
        if isinstance(item, dict) and "type" in item and "joints" in item:  # exact, before a dsl
            joints = np.asarray(item["joints"], dtype=np.float64)
            return Mechanism(str(item["type"]), joints)
        if isinstance(item, dict) and "dsl" in item:
            return parse_dsl(str(item["dsl"]))
    except MechanismError as exc:
        raise MechFileError(path, f"{where}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise MechFileError(path, f"{where}: bad joints ({exc})") from None
    raise MechFileError(path, f"{where}: expected a DSL string or an object with type and joints")


def _from_json(path, text: str) -> list[Mechanism]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MechFileError(path, f"malformed JSON: {exc.msg}", exc.lineno) from None
    if isinstance(data, dict) and "mechanisms" in data:
        data = data["mechanisms"]
    elif isinstance(data, dict) and "candidates" in data:  # a pool: `smoothsynth select --json`
        data = data["candidates"]
    if not isinstance(data, list):
        raise MechFileError(path, "expected a JSON list of mechanisms")
    return [_mechanism(path, f"item {k}", item) for k, item in enumerate(data)]


def _from_csv(path, text: str) -> list[Mechanism]:
    rows = list(csv.reader(io.StringIO(text)))
    rows = [(k + 1, r) for k, r in enumerate(rows) if any(c.strip() for c in r)]
    if not rows:
        raise MechFileError(path, "empty file")
    header = [c.strip().lower() for c in rows[0][1]]
    out = []
    for line, row in rows[1:]:
        cells = dict(zip(header, (c.strip() for c in row)))
        if "dsl" in header:
            out.append(_mechanism(path, f"line {line}", cells.get("dsl", "")))
            continue
        if "type" not in header:
            raise MechFileError(path, "CSV needs a 'dsl' column or a 'type' column with x0, y0, ...", 1)
        mech_type = cells.get("type", "")
        try:
            n = get_topology(mech_type).n_joints
        except KeyError:
            raise MechFileError(path, f"unknown mechanism type {mech_type!r}", line) from None
        joints = []
        for j in range(n):
            try:
                joints.append([float(cells[f"x{j}"]), float(cells[f"y{j}"])])
            except KeyError:
                raise MechFileError(path, f"{mech_type} needs columns x{j}, y{j}", line) from None
            except ValueError:
                raise MechFileError(path, f"non-numeric joint {j} coordinate", line) from None
        try:
            out.append(Mechanism(mech_type, np.array(joints)))
        except MechanismError as exc:
            raise MechFileError(path, str(exc), line) from None
    return out


def load_mechanisms(path) -> list[Mechanism]:
    """Mechanisms from a JSON or CSV file; raises MechFileError on any user mistake."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise MechFileError(path, "no such file") from None
    except OSError as exc:
        raise MechFileError(path, f"cannot read ({exc.strerror or exc})") from None
    if b"\0" in data:
        raise MechFileError(path, "binary file, expected JSON or CSV text")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise MechFileError(path, "not UTF-8 text") from None
    if not text.strip():
        raise MechFileError(path, "empty file")
    mechs = _from_json(path, text) if text.lstrip()[:1] in "[{" else _from_csv(path, text)
    if not mechs:
        raise MechFileError(path, "no mechanisms in file")
    return mechs
