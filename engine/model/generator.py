"""The shipped generative model as a mechanism generator: a curve in, mechanisms out.

`load_generator()` loads `engine/data/generator.pt` (CPU, no network). `Generator.generate`
maps a user's curve (any units, position and orientation) into the canonical frame (centroid
at the origin, RMS radius 1, `engine.model.frame`), fits its 64 B-spline control points,
decodes token sequences and maps the mechanisms back to the user's frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine.curves.geometry import Affine, fit_bspline, is_closed
from engine.kinematics.mechanism import MechanismError, validate
from engine.kinematics.topologies import TYPES
from engine.model import tokens
from engine.model.checkpoint import load_model
from engine.model.frame import canonical_frame

DEFAULT_PATH = Path(__file__).resolve().parents[1] / "data" / "generator.pt"


@dataclass(frozen=True)
class Generated:
    """One decoded mechanism, in the user's curve frame.

    mech_type: str, one of engine.TYPES
    joints: (n, 2) float64, user units (the curve's), n the type's joint count
    tokens: (19,) int64, the decoded DSL token sequence, PAD-padded
    error: None for a valid mechanism, else why it is not one (e.g. coincident joints)
    """

    mech_type: str
    joints: np.ndarray
    tokens: np.ndarray
    error: str | None = None

    @property
    def valid(self) -> bool:
        return self.error is None


@dataclass(frozen=True)
class CurveInput:
    """A curve prepared for the model.

    norm: Normalization, the map from user units to the canonical frame (`canonical_frame`)
    ctrl: (64, 2) float64, B-spline control points of the curve in the canonical frame
    closed: bool, the curve is treated as closed (periodic spline)
    """

    norm: object
    ctrl: np.ndarray
    closed: bool


def prepare_curve(curve: np.ndarray, closed: bool | None = None) -> CurveInput:
    """curve: (m, 2) user units -> its canonical frame and B-spline control points."""
    curve = np.asarray(curve, dtype=np.float64)
    closed = is_closed(curve) if closed is None else bool(closed)
    norm = canonical_frame(curve, closed)
    return CurveInput(norm, fit_bspline(norm.apply(curve), 64, closed), closed)


def crank_bins(r: float, theta: float) -> np.ndarray:
    """The crank prefix p(r, theta) = (r cos theta, r sin theta), canonical units -> (2,) bins."""
    return tokens.to_bin(np.array([r * np.cos(theta), r * np.sin(theta)]))


# The model's default sampling setting, chosen on the tuning split (never the validation
# set) by `python -m engine.evaluation.tune`; its record: engine/data/sampling_tuning.json
# (a test checks that this is the record's choice).
SAMPLING = {"temperature": 0.2, "top_k": 8}


def sampling_args(temperature: float | None, top_k: int | None) -> tuple[float, int | None]:
    """(temperature, top_k) with None taking SAMPLING's value; top_k 0 means no top-k cut."""
    t = SAMPLING["temperature"] if temperature is None else float(temperature)
    k = SAMPLING["top_k"] if top_k is None else (int(top_k) or None)
    return t, k


class Generator:
    """The generative model with its training record.

    model: MechTransformer, the network (from `load_generator`: eval mode, CPU)
    record: dict, the checkpoint's training settings and results
    """

    def __init__(self, model, record: dict | None = None):
        self.model = model
        self.record = dict(record or {})

    @property
    def sampling(self) -> dict:
        """The default sampling setting (SAMPLING), as a new dict."""
        return dict(SAMPLING)

    def decode(self, ctrl: np.ndarray, closed, n=1, *, temperature: float | None = None,
               top_k: int | None = None, type_prefix=None, crank_prefix=None,
               seed: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Batched decoding in the canonical frame (see `engine.model.decoding`).

        ctrl: (C, 64, 2); closed (C,); n per curve. temperature / top_k None: the tuned
        default (SAMPLING); top_k 0: no top-k cut. Returns tokens (R, 19), type_idx (R,),
        joints (R, 8, 2) canonical (NaN past each type's joint count).
        """
        from engine.model.decoding import generate_tokens

        temperature, top_k = sampling_args(temperature, top_k)
        seq = generate_tokens(self.model, ctrl, closed, n, temperature=temperature, top_k=top_k,
                              type_prefix=type_prefix, crank_prefix=crank_prefix, seed=seed)
        ok, type_idx, joints = tokens.decode_batch(seq)
        assert ok.all(), "constrained decoding produced a malformed sequence"
        return seq, type_idx, joints

    def generate(self, curve, n: int, *, temperature: float | None = None, top_k: int | None = None,
                 mech_type: str | None = None, crank: tuple[float, float] | None = None,
                 seed: int | None = None, affine: Affine | None = None) -> list[Generated]:
        """n mechanisms for `curve` ((m, 2), user units), in the curve's own frame.

        temperature 0 is greedy; temperature / top_k None take the tuned default (SAMPLING), top_k
        0 means no top-k cut. mech_type fixes the type prefix; crank = (r, theta) fixes the
        crank prefix p(r, theta) relative to the crank's ground pivot, r in canonical units.
        affine: a transform of the canonical input (affine sampling); outputs are mapped back.
        """
        inp = prepare_curve(curve)
        ctrl = inp.ctrl if affine is None else affine.apply(inp.ctrl)
        type_prefix = None if mech_type is None else tokens.type_index(mech_type)
        crank_prefix = None if crank is None else crank_bins(*crank)
        seq, type_idx, joints = self.decode(ctrl[None], [inp.closed], n, temperature=temperature,
                                            top_k=top_k, type_prefix=type_prefix,
                                            crank_prefix=crank_prefix, seed=seed)
        return [to_user(inp, seq[i], int(type_idx[i]), joints[i], affine) for i in range(len(seq))]


def to_user(inp: CurveInput, seq: np.ndarray, t: int, joints_canon: np.ndarray,
            affine: Affine | None = None) -> Generated:
    """A decoded row (canonical, possibly affine-transformed frame) -> Generated, user units."""
    n = int(tokens.N_JOINTS[t])
    j = joints_canon[:n].astype(np.float64)
    if affine is not None:
        j = affine.invert(j)
    j = inp.norm.invert(j)
    mech_type = TYPES[t]
    try:
        validate(mech_type, j)
        error = None
    except MechanismError as exc:
        error = str(exc)
    return Generated(mech_type, j, np.asarray(seq), error)


def load_generator(path: str | Path | None = None) -> Generator:
    """The shipped generator (engine/data/generator.pt), or the checkpoint at `path`."""
    p = Path(path) if path is not None else DEFAULT_PATH
    if not p.exists():
        raise FileNotFoundError(f"{p}: no trained generator (train one with `smoothsynth train`)")
    model = load_model(p)
    return Generator(model, getattr(model, "record", {}))
