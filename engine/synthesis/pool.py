"""The scored candidate pool: `Candidate`, `Pool`, re-selection and the pool's JSON/CSV rows.

A `Pool` (built by `engine.synthesis.pipeline.synthesize`) caches each candidate's raw objectives: DTW
to the target and the two smoothness components CV_s and J_hat. `Pool.reweight` re-selects
from them (other weights, or another alpha recombining L_smooth = alpha CV_s + (1 - alpha)
J_hat) with a few vectorized array operations: nothing is generated or simulated again.

Scores follow the paper's Algorithm 1 exactly (`engine.synthesis.selection`): min-max normalization of
DTW and L_smooth over the pool's candidates, S = w_c d~ + w_s l~, the selection is the
argmin with `engine.synthesis.selection.select`'s tie-break, and the Pareto flag is computed on the raw
(DTW, L_smooth) pair. So anyone can recompute `score` from the `dtw` and `l_smooth` of the
JSON output.
"""

from __future__ import annotations

import csv
import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from engine.kinematics.mechanism import Mechanism, format_dsl
from engine.metrics.smoothness import smoothness_loss
from engine.model.tokens import MAX_JOINTS
from engine.options import check_alpha
from engine.synthesis.sampling import PARAM_NAMES
from engine.synthesis.selection import Weights, pareto_mask, scores, select, weights_for

__all__ = ["CSV_COLUMNS", "PART_FIELDS", "Candidate", "Pool", "read_only", "resolve_weights"]

CSV_COLUMNS = (
    ("id", "strategy", "generator", "parent") + PARAM_NAMES + ("type", "dsl")
    + tuple(f"{a}{k}" for k in range(MAX_JOINTS) for a in "xy")
    + ("closed", "dtw_raw", "dtw", "l_smooth", "cv_s", "j_hat", "speed_metric", "sparc",
       "transmission_angle", "score", "pareto", "selected")
)
"""Columns of `Pool.csv_rows`, in order (documented in the README)."""


@dataclass(frozen=True, eq=False)
class Candidate:
    """One scored candidate of a pool.

    id: stable under `Pool.reweight`; for a generated candidate, member * G + g, where g is
    its grid point's index in the strategy's grid (`engine.synthesis.sampling.grid`), G the
    grid's size and member the index of its generator in `Pool.generators`; a refined
    candidate takes the next id after every other (>= `Pool.grid_size`).
    strategy: the grid point's strategy, or 'refined'.
    params: the grid point's parameters (a refined candidate keeps its parent's).
    mechanism: the mechanism, user units (aligned when the pool is aligned).
    trajectory: (T, 2) read-only, the simulated coupler path of `mechanism`, user units, one
    pose per equal crank step (T = the poses reached, ordered by crank angle).
    closed: the crank turned a full revolution.
    dtw: DTW to the pool's target (target-RMS units, `Pool.dtw_mode`).
    cv_s, j_hat: Eqs. 1-3.
    speed_metric: mean / peak speed.
    sparc: SPARC of the speed profile s_t / s_bar sampled at fs = steps per crank revolution
    (the time unit is one revolution, so the 10 Hz cut-off keeps the first 10 harmonics of the
    crank rate); None where undefined.
    transmission_angle: minimum transmission angle in degrees (RRRR only, else None).
    l_smooth: Eq. 4 at `Pool.alpha`.
    score: the normalized composite score S.
    pareto: on the raw Pareto front.
    selected: the pool's selection.
    generator: the mechanism generator that proposed it ('model', 'retrieval', ...).
    dtw_raw: the DTW of the generator's own placement, before alignment (equal to dtw in a
    pool that is not aligned; a refined candidate keeps its parent's).
    parent: the id of the candidate a refined one started from (None otherwise).
    """

    id: int
    strategy: str
    params: Mapping[str, float]
    mechanism: Mechanism
    trajectory: np.ndarray = field(repr=False)
    closed: bool
    dtw: float
    l_smooth: float
    cv_s: float
    j_hat: float
    speed_metric: float | None
    sparc: float | None
    transmission_angle: float | None
    score: float
    pareto: bool
    selected: bool
    generator: str = "model"
    dtw_raw: float | None = None
    parent: int | None = None

    @property
    def mech_type(self) -> str:
        return self.mechanism.mech_type

    @property
    def joints(self) -> np.ndarray:
        return self.mechanism.joints

    @property
    def dsl(self) -> str:
        return format_dsl(self.mechanism)

    def to_dict(self) -> dict:
        """JSON-ready dict: the keys of the CLI's JSON output (module `tui.cli`)."""
        return {
            "id": self.id, "strategy": self.strategy, "generator": self.generator,
            "parent": self.parent, "params": dict(self.params),
            "type": self.mech_type, "joints": self.joints.tolist(), "dsl": self.dsl,
            "closed": self.closed, "trajectory": self.trajectory.tolist(),
            "dtw_raw": self.dtw_raw, "dtw": self.dtw, "l_smooth": self.l_smooth, "cv_s": self.cv_s, "j_hat": self.j_hat,
            "speed_metric": self.speed_metric, "sparc": self.sparc,
            "transmission_angle": self.transmission_angle,
            "score": self.score, "pareto": self.pareto, "selected": self.selected,
        }

    def csv_row(self) -> dict:
        """One CSV row (CSV_COLUMNS -> str); blank where a value does not apply."""
        row = {c: "" for c in CSV_COLUMNS}
        row.update(id=str(self.id), strategy=self.strategy, generator=self.generator,
                   parent="" if self.parent is None else str(self.parent), type=self.mech_type, dsl=self.dsl,
                   closed=str(int(self.closed)), pareto=str(int(self.pareto)),
                   selected=str(int(self.selected)))
        for k, v in self.params.items():
            row[k] = repr(float(v))
        for k, (x, y) in enumerate(self.joints):
            row[f"x{k}"], row[f"y{k}"] = repr(float(x)), repr(float(y))
        for k in ("dtw_raw", "dtw", "l_smooth", "cv_s", "j_hat", "speed_metric", "sparc",
                  "transmission_angle", "score"):
            v = getattr(self, k)
            row[k] = "" if v is None else repr(float(v))
        return row


PART_FIELDS = tuple(f.name for f in dataclasses.fields(Candidate)
                    if f.name not in ("l_smooth", "score", "pareto", "selected"))
"""A candidate's fields before scoring: what `Pool.build` and `Pool.extended` take."""


def resolve_weights(preset: str | None = None, weights: float | Weights | None = None) -> Weights:
    """`engine.synthesis.selection.weights_for(preset, w_c)`: `weights` (w_c, or a Weights) overrides the
    preset's value; ValueError for an unknown preset or a w_c outside [0, 1]."""
    w_c = weights.w_c if isinstance(weights, Weights) else weights
    return weights_for(preset, w_c)


def read_only(a) -> np.ndarray:
    """A read-only float64 copy of `a` (any shape)."""
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def _selection(dtw: np.ndarray, cv_s: np.ndarray, j_hat: np.ndarray, weights: Weights,
               alpha: float):
    """(l_smooth, score, pareto mask, selected index or None) of cached objectives."""
    loss = np.asarray(smoothness_loss(cv_s, j_hat, alpha), dtype=np.float64).reshape(-1)
    if dtw.size == 0:
        return loss, np.zeros(0), np.zeros(0, bool), None
    s = scores(dtw, loss, weights)
    return loss, s, pareto_mask(dtw, loss), select(dtw, loss, weights)


@dataclass(frozen=True, eq=False)
class Pool:
    """A scored candidate pool (Algorithm 1) and its selection.

    target: (200, 2) read-only DTW target (the curve's K = 64 B-spline fit, user units).
    candidates: the surviving candidates, ids ascending (generated ones in grid order, then the
    refined ones in the order they were made).
    selected_index: the selected candidate's index in `candidates` (None for an empty pool).
    weights, alpha: what the scores use.
    dtw_mode: 'plain' or 'invariant' (which DTW `dtw` is).
    dropped: reason -> count of decoded rows that produced no candidate (generated candidates
    + sum(dropped.values()) == grid_size).
    timings: stage -> seconds.
    strategy: the sampling strategy.
    grid_size: rows decoded: the strategy grid's size times len(generators).
    seed: the sampling seed.
    steps: poses per crank revolution.
    target_closed: whether the target curve is closed.
    generators: the mechanism generators that decoded the grid, in member order.
    aligned: every generated candidate was aligned to the target (`dtw_raw` is then the DTW
    before alignment).
    """

    target: np.ndarray = field(repr=False)
    candidates: tuple[Candidate, ...] = field(repr=False)
    selected_index: int | None
    weights: Weights
    alpha: float
    dtw_mode: str
    dropped: Mapping[str, int]
    timings: Mapping[str, float]
    strategy: str = "combined"
    grid_size: int = 0
    seed: int | None = 0
    steps: int = 360
    target_closed: bool = False
    generators: tuple[str, ...] = ("model",)
    aligned: bool = False
    _dtw: np.ndarray = field(default=None, repr=False)
    _cv_s: np.ndarray = field(default=None, repr=False)
    _j_hat: np.ndarray = field(default=None, repr=False)

    def __post_init__(self):
        if self._dtw is None:  # built from candidates (the cache is what reweight uses)
            object.__setattr__(self, "_dtw", read_only([c.dtw for c in self.candidates]))
            object.__setattr__(self, "_cv_s", read_only([c.cv_s for c in self.candidates]))
            object.__setattr__(self, "_j_hat", read_only([c.j_hat for c in self.candidates]))
        object.__setattr__(self, "dropped", MappingProxyType(dict(self.dropped)))
        object.__setattr__(self, "timings", MappingProxyType(dict(self.timings)))

    # ---- construction --------------------------------------------------------------------

    @classmethod
    def build(cls, parts: list[dict], weights: Weights, alpha: float, **kw) -> Pool:
        """A pool from unscored candidate fields (dicts of Candidate's fields but score,
        pareto, selected and l_smooth), scored and selected at `weights` and `alpha`."""
        d = read_only([p["dtw"] for p in parts])
        cv = read_only([p["cv_s"] for p in parts])
        jh = read_only([p["j_hat"] for p in parts])
        loss, s, par, sel = _selection(d, cv, jh, weights, alpha)
        cands = tuple(Candidate(**p, l_smooth=float(loss[i]), score=float(s[i]),
                                pareto=bool(par[i]), selected=i == sel)
                      for i, p in enumerate(parts))
        return cls(candidates=cands, selected_index=sel, weights=weights, alpha=alpha,
                   _dtw=d, _cv_s=cv, _j_hat=jh, **kw)

    def parts(self) -> list[dict]:
        """Each candidate's fields before scoring (dicts of `PART_FIELDS`)."""
        return [{f: getattr(c, f) for f in PART_FIELDS} for c in self.candidates]

    def rebuilt(self, parts: list[dict], **changes) -> Pool:
        """A pool of these candidates (dicts of `PART_FIELDS`) with this pool's settings (and
        `changes` to them, e.g. aligned=True), scored and selected at its weights and alpha."""
        kw = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
              if f.name not in ("candidates", "selected_index", "weights", "alpha", "_dtw", "_cv_s", "_j_hat")}
        return Pool.build(list(parts), self.weights, self.alpha, **{**kw, **changes})

    def extended(self, parts: list[dict]) -> Pool:
        """This pool with more candidates (dicts of `PART_FIELDS`), scored and selected again
        over all of them at the pool's weights and alpha."""
        return self.rebuilt(self.parts() + list(parts))

    def next_id(self) -> int:
        """The id a new (refined) candidate takes."""
        return max([self.grid_size - 1, *(c.id for c in self.candidates)]) + 1

    # ---- views ---------------------------------------------------------------------------

    @property
    def selected(self) -> Candidate | None:
        return None if self.selected_index is None else self.candidates[self.selected_index]

    @property
    def pareto_indices(self) -> tuple[int, ...]:
        """Indices (into `candidates`) on the Pareto front, by DTW ascending."""
        idx = [i for i, c in enumerate(self.candidates) if c.pareto]
        return tuple(sorted(idx, key=lambda i: (self.candidates[i].dtw, self.candidates[i].l_smooth, i)))

    @property
    def dtw(self) -> np.ndarray:
        """(N,) read-only raw DTW of the candidates."""
        return self._dtw

    @property
    def cv_s(self) -> np.ndarray:
        return self._cv_s

    @property
    def j_hat(self) -> np.ndarray:
        return self._j_hat

    def __len__(self) -> int:
        return len(self.candidates)

    # ---- re-selection --------------------------------------------------------------------

    def reweight(self, preset: str | None = None, weights: float | Weights | None = None,
                 alpha: float | None = None) -> Pool:
        """The pool re-selected at other weights and/or alpha, from the cached objectives.

        preset / weights (w_c, or a Weights; overrides the preset): both None keep the pool's
        weights. alpha None keeps the pool's alpha. ValueError on bad values.
        """
        w = self.weights if preset is None and weights is None else resolve_weights(preset, weights)
        a = self.alpha if alpha is None else check_alpha(alpha)
        loss, s, par, sel = _selection(self._dtw, self._cv_s, self._j_hat, w, a)
        rep = dataclasses.replace
        cands = tuple(rep(c, l_smooth=float(loss[i]), score=float(s[i]), pareto=bool(par[i]),
                          selected=i == sel) for i, c in enumerate(self.candidates))
        return rep(self, candidates=cands, selected_index=sel, weights=w, alpha=a)

    # ---- output --------------------------------------------------------------------------

    def to_dict(self, selected_only: bool = False) -> dict:
        """JSON-ready dict (the CLI's `--json` output): target, dtw_mode, weights, alpha,
        selected_index, candidates (only the selected one with selected_only; selected_index
        then indexes that list), and the pool's bookkeeping."""
        cands = self.candidates
        sel = self.selected_index
        if selected_only:
            cands = () if sel is None else (cands[sel],)
            sel = None if sel is None else 0
        out = {
            "target": self.target.tolist(), "dtw_mode": self.dtw_mode,
            "weights": {"w_c": self.weights.w_c, "w_s": self.weights.w_s}, "alpha": self.alpha,
            "selected_index": sel, "candidates": [c.to_dict() for c in cands],
            "strategy": self.strategy, "grid_size": self.grid_size, "seed": self.seed,
            "steps": self.steps, "target_closed": self.target_closed,
            "generators": list(self.generators), "aligned": self.aligned,
            "dropped": dict(self.dropped), "timings": dict(self.timings),
        }
        return out

    def csv_rows(self, selected_only: bool = False) -> list[dict]:
        """CSV rows (dicts over CSV_COLUMNS), all candidates or only the selected one."""
        cands = self.candidates
        if selected_only:
            cands = () if self.selected is None else (self.selected,)
        return [c.csv_row() for c in cands]

    def write_csv(self, fh, selected_only: bool = False) -> None:
        """Write csv_rows(selected_only) with a CSV_COLUMNS header to the text file fh
        (opened with newline=""), one "\n" per row."""
        w = csv.DictWriter(fh, fieldnames=CSV_COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(self.csv_rows(selected_only))
