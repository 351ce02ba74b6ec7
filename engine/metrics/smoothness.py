"""Motion-quality metrics: the paper's speed-invariant smoothness loss (Section 3.4) and peers.

Smoothness (Eqs. 1-4), for a trajectory p_1..p_T sampled at equal steps of the input:
    v_t = p_{t+1} - p_t (t = 1..T-1),  a_t = v_{t+1} - v_t,  j_t = a_{t+1} - a_t (t = 1..T-3),
    s_t = ||v_t||,  s_bar = mean(s),
    CV_s  = std(s) / s_bar                      (population std, ddof = 0),
    J_hat = sqrt(mean(||j_t||^2)) / s_bar,
    L_smooth = alpha CV_s + (1 - alpha) J_hat.
Finite differences never wrap around, closed trajectory or not. Both terms are ratios of
per-step differences, hence invariant to the trajectory's scale, position, orientation and to
the time unit (the number of samples per cycle is what they depend on).

Peers (Balasubramanian et al., the published `smoothness` reference code): the spectral arc
length `sparc`, `dimensionless_jerk`, `log_dimensionless_jerk`, and the speed metric
(mean / peak speed). `transmission_angle` is the classical four-bar quality measure.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from engine.options import check_alpha

__all__ = [
    "extra_metrics",
    "Smoothness",
    "SmoothnessBatch",
    "dimensionless_jerk",
    "log_dimensionless_jerk",
    "smoothness",
    "smoothness_batch",
    "smoothness_loss",
    "sparc",
    "speed_metric",
    "speed_profile",
    "transmission_angle",
]


@dataclass(frozen=True)
class Smoothness:
    """Eqs. 1-4 of one trajectory.

    cv_s: float >= 0, dimensionless, coefficient of variation of the per-step speeds (Eq. 2)
    j_hat: float >= 0, dimensionless, RMS jerk over the mean speed (Eq. 3)
    loss: float, L_smooth = alpha cv_s + (1 - alpha) j_hat (Eq. 4)
    alpha: float in [0, 1], the weight `loss` was combined with
    """

    cv_s: float
    j_hat: float
    loss: float
    alpha: float


@dataclass(frozen=True, eq=False)
class SmoothnessBatch:
    """Eqs. 1-4 of N trajectories.

    cv_s: (N,) float64 read-only, dimensionless, coefficient of variation of the speeds
    j_hat: (N,) float64 read-only, dimensionless, RMS jerk over the mean speed
    loss: (N,) float64 read-only, alpha cv_s + (1 - alpha) j_hat
    alpha: float in [0, 1], the weight `loss` was combined with

    Recombine at another alpha without recomputing: ``smoothness_loss(b.cv_s, b.j_hat, a)``.
    """

    cv_s: np.ndarray
    j_hat: np.ndarray
    loss: np.ndarray
    alpha: float


def _trajectory(x, name: str = "trajectory", min_len: int = 4) -> np.ndarray:
    """Validate a finite (T, 2) trajectory with T >= min_len -> float64 array."""
    p = np.asarray(x, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"{name} must have shape (T, 2), got {np.shape(x)}")
    if p.shape[0] < min_len:
        raise ValueError(f"{name} needs at least {min_len} samples, got {p.shape[0]}")
    if not np.isfinite(p).all():
        raise ValueError(f"{name} contains non-finite values")
    return p


def _speeds(p: np.ndarray) -> np.ndarray:
    """(..., T, 2) -> (..., T-1) per-step speeds ||p_{t+1} - p_t||."""
    return np.sqrt((np.diff(p, axis=-2) ** 2).sum(axis=-1))


def _components(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(..., T, 2) -> (cv_s, j_hat, s_bar), each (...)."""
    s = _speeds(p)
    s_bar = s.mean(axis=-1)
    jerk = np.diff(p, n=3, axis=-2)
    rms_jerk = np.sqrt((jerk**2).sum(axis=-1).mean(axis=-1))
    with np.errstate(divide="ignore", invalid="ignore"):
        return s.std(axis=-1) / s_bar, rms_jerk / s_bar, s_bar


def smoothness_loss(cv_s, j_hat, alpha: float = 0.5):
    """Eq. 4 from cached components: alpha * cv_s + (1 - alpha) * j_hat (scalars or arrays)."""
    a = check_alpha(alpha)
    out = a * np.asarray(cv_s, dtype=np.float64) + (1.0 - a) * np.asarray(j_hat, dtype=np.float64)
    return float(out) if out.ndim == 0 else out


def smoothness(trajectory, alpha: float = 0.5) -> Smoothness:
    """Smoothness of a (T, 2) trajectory, T >= 4: CV_s, J_hat and L_smooth (dimensionless).

    Raises ValueError for T < 4, non-finite samples, alpha outside [0, 1], or a trajectory
    that never moves (zero mean speed: both ratios are undefined).
    """
    a = check_alpha(alpha)
    p = _trajectory(trajectory)
    cv, jh, s_bar = _components(p)
    if not s_bar > 0.0:
        raise ValueError("trajectory has zero mean speed (it never moves); smoothness undefined")
    cv, jh = float(cv), float(jh)
    return Smoothness(cv, jh, a * cv + (1.0 - a) * jh, a)


def smoothness_batch(
    trajectories: np.ndarray | Sequence[np.ndarray], alpha: float = 0.5
) -> SmoothnessBatch:
    """Smoothness of N trajectories: an (N, T, 2) array or a sequence of (T_i, 2) arrays.

    Vectorized over trajectories of equal length. Same validation as `smoothness`; a
    trajectory with zero mean speed raises ValueError naming its index.
    """
    a = check_alpha(alpha)
    if isinstance(trajectories, np.ndarray) and trajectories.ndim == 3:
        arr = np.asarray(trajectories, dtype=np.float64)
        if arr.shape[2] != 2 or arr.shape[1] < 4:
            raise ValueError(f"trajectories must have shape (N, T >= 4, 2), got {arr.shape}")
        if not np.isfinite(arr).all():
            raise ValueError("trajectories contain non-finite values")
        cv, jh, s_bar = _components(arr)
    else:
        items = [_trajectory(t, f"trajectories[{i}]") for i, t in enumerate(trajectories)]
        cv = np.empty(len(items))
        jh = np.empty(len(items))
        s_bar = np.empty(len(items))
        by_len: dict[int, list[int]] = {}
        for i, t in enumerate(items):
            by_len.setdefault(t.shape[0], []).append(i)
        for idx in by_len.values():  # one vectorized pass per distinct length
            c, j, s = _components(np.stack([items[i] for i in idx]))
            cv[idx], jh[idx], s_bar[idx] = c, j, s
    bad = np.flatnonzero(~(s_bar > 0.0))
    if bad.size:
        raise ValueError(f"trajectories {bad.tolist()} have zero mean speed; smoothness undefined")
    loss = a * cv + (1.0 - a) * jh
    for arr_ in (cv, jh, loss):
        arr_.setflags(write=False)
    return SmoothnessBatch(cv, jh, loss, a)


def speed_profile(trajectory) -> np.ndarray:
    """(T, 2) trajectory -> (T-1,) per-step speed over its mean, s_t / s_bar (for plots)."""
    p = _trajectory(trajectory, min_len=2)
    s = _speeds(p)
    s_bar = s.mean()
    if not s_bar > 0.0:
        raise ValueError("trajectory has zero mean speed (it never moves)")
    return s / s_bar


def speed_metric(trajectory) -> float:
    """(T, 2) trajectory -> mean speed / peak speed, in (0, 1]; 1 for constant speed."""
    p = _trajectory(trajectory, min_len=2)
    s = _speeds(p)
    peak = s.max()
    if not peak > 0.0:
        raise ValueError("trajectory has zero mean speed (it never moves)")
    return float(s.mean() / peak)


def _movement(movement, fs) -> tuple[np.ndarray, float]:
    m = np.asarray(movement, dtype=np.float64)
    if m.ndim != 1 or m.shape[0] < 3:
        raise ValueError(f"movement must be a 1-D speed profile of >= 3 samples, got {m.shape}")
    if not np.isfinite(m).all():
        raise ValueError("movement contains non-finite values")
    fs = float(fs)
    if not fs > 0.0:
        raise ValueError(f"fs must be positive, got {fs!r}")
    return m, fs


def sparc(movement, fs: float, padlevel: int = 4, fc: float = 10.0, amp_th: float = 0.05):
    """Spectral arc length of a (N,) speed profile sampled at `fs` Hz (dimensionless, <= 0).

    Balasubramanian et al.'s reference algorithm: zero-padded magnitude spectrum normalized
    to its peak, cut at `fc` Hz, then to the band where it stays >= `amp_th`, and the negated
    arc length of that curve with frequency normalized to the band. Returns
    ``(value, (f, Mf), (f_sel, Mf_sel))``: the full and the selected spectrum.
    """
    m, fs = _movement(movement, fs)
    nfft = int(2 ** (np.ceil(np.log2(m.shape[0])) + int(padlevel)))
    f = np.arange(nfft) * (fs / nfft)
    mf = np.abs(np.fft.fft(m, nfft))
    peak = mf.max()
    if not peak > 0.0:
        raise ValueError("movement has an all-zero spectrum")
    mf = mf / peak
    keep = f <= fc
    f_sel = f[keep]
    mf_sel = mf[keep]
    inx = np.nonzero(mf_sel >= amp_th)[0]
    band = slice(inx[0], inx[-1] + 1)
    f_sel = f_sel[band]
    mf_sel = mf_sel[band]
    if f_sel.shape[0] < 2:
        raise ValueError("spectrum above amp_th spans a single frequency bin; SPARC undefined")
    df = np.diff(f_sel) / (f_sel[-1] - f_sel[0])
    value = -float(np.sum(np.sqrt(df**2 + np.diff(mf_sel) ** 2)))
    return value, (f, mf), (f_sel, mf_sel)


def dimensionless_jerk(movement, fs: float) -> float:
    """Dimensionless jerk (<= 0) of a (N,) speed profile sampled at `fs` Hz.

    -(dur^3 / peak^2) * sum((d^2 v / dt^2)^2) * dt with dur = N / fs, as the published
    reference code has it (dur = (N - 1) / fs would give -330.74 instead of its documented
    -335.74684 for exp(-5 t^2), t = -1:0.01:1, fs = 100).
    """
    m, fs = _movement(movement, fs)
    delt = 1.0 / fs
    dur = m.shape[0] * delt
    jerk = np.diff(m, 2) / delt**2
    peak = np.max(np.abs(m))
    if not peak > 0.0:
        raise ValueError("movement is identically zero; dimensionless jerk undefined")
    return -float(dur**3 / peak**2 * np.sum(jerk**2) * delt)


def log_dimensionless_jerk(movement, fs: float) -> float:
    """LDLJ = -ln|dimensionless jerk| of a (N,) speed profile sampled at `fs` Hz."""
    dj = dimensionless_jerk(movement, fs)
    if dj == 0.0:
        raise ValueError("movement has zero jerk; log dimensionless jerk undefined")
    return -float(np.log(abs(dj)))


def transmission_angle(poses) -> float:
    """Minimum transmission angle (degrees, in [0, 90]) of a four-bar RRRR over its motion.

    poses: (n_steps, J >= 4, 2) joint positions in RRRR order (0 crank ground pivot, 1 crank
    pin, 2 follower ground pivot, 3 coupler-follower joint, 4 coupler point). At each step the
    angle at joint 3 between the coupler (joint 1 - joint 3) and the follower (joint 2 -
    joint 3), folded to the acute angle; the minimum over steps.
    """
    q = np.asarray(poses, dtype=np.float64)
    if q.ndim != 3 or q.shape[1] < 4 or q.shape[2] != 2 or q.shape[0] < 1:
        raise ValueError(f"poses must have shape (n_steps, J >= 4, 2), got {q.shape}")
    if not np.isfinite(q[:, 1:4]).all():
        raise ValueError("poses contain non-finite joint positions")
    u = q[:, 1] - q[:, 3]
    w = q[:, 2] - q[:, 3]
    cross = np.abs(u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0])
    dot = np.abs(u[:, 0] * w[:, 0] + u[:, 1] * w[:, 1])
    if np.any((cross == 0.0) & (dot == 0.0)):
        raise ValueError("a coupler or follower link has zero length; angle undefined")
    return float(np.degrees(np.arctan2(cross, dot)).min())


def extra_metrics(traj, poses, mech_type: str, steps: int):
    """(speed_metric, sparc, transmission angle in degrees) of a candidate's coupler path
    traj (T, 2) and poses (T, n, 2) at `steps` poses per revolution; None where undefined
    (the transmission angle is defined for RRRR only)."""
    try:
        sm = speed_metric(traj)
    except ValueError:
        sm = None
    try:
        sp = sparc(speed_profile(traj), fs=float(steps))[0]
    except (ValueError, IndexError):
        sp = None
    ta = None
    if mech_type == "RRRR":
        try:
            ta = transmission_angle(poses)
        except ValueError:
            ta = None
    return sm, sp, ta
