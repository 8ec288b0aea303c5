"""Shared meaning tools: sampling topics onto the rows, cable geometry, differentiation.

Sampling onto the rows of a frame (the state topic's stamps):

* :func:`latest_at` takes the latest sample at or before each row (what polars'
  ``join_asof(strategy="backward", tolerance=...)`` does), NaN before the first sample or when
  that sample is older than the hold limit (:func:`hold_limit_ns`). Used for setpoints,
  attitude and discrete channels.
* :func:`interp_at` interpolates linearly between the two samples around each row, NaN
  outside the topic's range or across a gap longer than the hold limit. Used for positions of
  other bodies, so that quadrotor and payload are compared at the same instant.

Rates are Savitzky-Golay derivatives (:func:`savgol_rate`): a local polynomial fit of
``polyorder`` over a window of ``window_s`` seconds, on a uniform grid (stamps that are not
uniform to within ``UNIFORM_JITTER`` are resampled by linear interpolation first, and the
result interpolated back onto the stamps).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.ingest.profile import AlignmentSettings, DerivativeSettings
from hil.recording.cdr import NS_PER_S

MIN_HOLD_S = 0.5  # a held sample is never called stale sooner than this
HOLD_PERIODS = 5.0  # ... nor before this many of the topic's median sample periods
UNIFORM_JITTER = 0.01  # steps within 1 % of the median step: the stamps are uniform
RUN_GAP_PERIODS = (
    5.0  # a step longer than this many median steps ends a run (no derivative over it)
)


def median_period_ns(stamps_ns: np.ndarray) -> float:
    """Median step between distinct sorted stamps (0 for fewer than two)."""
    steps = np.diff(np.unique(np.asarray(stamps_ns, dtype=np.int64)))
    return float(np.median(steps.astype(np.float64))) if steps.size else 0.0


def hold_limit_ns(stamps_ns: np.ndarray) -> int:
    """How long a sample of this topic may be held: max(MIN_HOLD_S, HOLD_PERIODS periods)."""
    return int(max(MIN_HOLD_S * NS_PER_S, HOLD_PERIODS * median_period_ns(stamps_ns)))


def _sorted(src_ns: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    src = np.asarray(src_ns, dtype=np.int64)
    vals = np.asarray(values, dtype=float)
    order = np.argsort(src, kind="stable")
    return src[order], vals[order]


def latest_at(
    base_ns: np.ndarray, src_ns: np.ndarray, values: np.ndarray, max_age_ns: int | None = None
) -> np.ndarray:
    """Latest source value at or before each base stamp; NaN before the first or when stale."""
    src, vals = _sorted(src_ns, values)
    base = np.asarray(base_ns, dtype=np.int64)
    out = np.full((base.size, *vals.shape[1:]), np.nan)
    if src.size == 0:
        return out
    idx = np.searchsorted(src, base, side="right") - 1
    ok = idx >= 0
    if max_age_ns is not None:
        ok &= base - src[np.clip(idx, 0, None)] <= max_age_ns
    out[ok] = vals[idx[ok]]
    return out


def interp_at(
    base_ns: np.ndarray, src_ns: np.ndarray, values: np.ndarray, max_gap_ns: int | None = None
) -> np.ndarray:
    """Linear interpolation of each column onto the base stamps (NaN outside / across gaps)."""
    src, vals = _sorted(src_ns, values)
    base = np.asarray(base_ns, dtype=np.int64)
    vals2 = vals.reshape(vals.shape[0], -1)
    out = np.full((base.size, vals2.shape[1]), np.nan)
    if src.size < 2:
        return out.reshape((base.size, *vals.shape[1:]))
    t0 = src[0]
    xs = (src - t0).astype(float)
    xb = (base - t0).astype(float)
    inside = (base >= src[0]) & (base <= src[-1])
    if max_gap_ns is not None:
        hi = np.clip(np.searchsorted(src, base, side="left"), 1, src.size - 1)
        inside &= (src[hi] - src[hi - 1] <= max_gap_ns) | (base == src[hi])
    for j in range(vals2.shape[1]):
        finite = np.isfinite(vals2[:, j])
        if finite.sum() < 2:
            continue
        col = np.interp(xb, xs[finite], vals2[finite, j])
        out[:, j] = np.where(inside, col, np.nan)
    return out.reshape((base.size, *vals.shape[1:]))


def align(
    base_ns: np.ndarray, src_ns: np.ndarray, values: np.ndarray, settings: AlignmentSettings
) -> np.ndarray:
    """A setpoint's values at the base stamps, as ``settings`` say: ``hold`` (:func:`latest_at`
    with an age limit) or ``interpolate`` (:func:`interp_at` across gaps up to the limit, and
    where there is no later sample within it, the latest one held up to the limit); the limit
    is ``settings.limit_s``, else :func:`hold_limit_ns` of the setpoint's stamps."""
    limit = hold_limit_ns(src_ns) if settings.limit_s is None else int(settings.limit_s * NS_PER_S)
    held = latest_at(base_ns, src_ns, values, limit)
    if settings.method == "hold":
        return held
    out = interp_at(base_ns, src_ns, values, limit)
    # where no later sample is near (after the last one, inside a longer gap) the latest one
    # still stands, up to the same limit: a setpoint holds until it is replaced
    return np.where(np.isnan(out), held, out)


@dataclass(frozen=True)
class RateSettingsUsed:
    """What :func:`savgol_rate` did: window in samples and seconds, order, grid, resampling."""

    window_samples: int
    window_s: float
    polyorder: int
    rate_hz: float
    resampled: bool

    def describe(self) -> str:
        grid = "resampled onto a uniform" if self.resampled else "on the uniform"
        return (
            f"Savitzky-Golay derivative, window {self.window_samples} samples "
            f"({self.window_s:.3f} s), polyorder {self.polyorder}, {grid} "
            f"{self.rate_hz:.1f} Hz grid"
        )


def _window(n: int, dt: float, settings: DerivativeSettings) -> int:
    p = settings.polyorder
    w = round(settings.window_s / dt)
    w += 1 - w % 2  # odd
    w_min = p + 1 if (p + 1) % 2 == 1 else p + 2
    w = max(w, w_min)
    if w > n:
        w = n if n % 2 == 1 else n - 1
    return w


def savgol_rate(
    t_s: np.ndarray, y: np.ndarray, settings: DerivativeSettings
) -> tuple[np.ndarray, RateSettingsUsed | None]:
    """d y / d t at the stamps ``t_s`` (NaN where y is NaN); None settings if too few samples."""
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(y, dtype=float)
    out = np.full(y.shape, np.nan)
    finite = np.isfinite(y) & np.isfinite(t)
    if finite.sum() < settings.polyorder + 2:
        return out, None
    steps = np.diff(t)
    dt = float(np.median(steps))
    if not dt > 0:
        return out, None
    resampled = bool(np.any(np.abs(steps - dt) > UNIFORM_JITTER * dt)) or not finite.all()
    from scipy.signal import savgol_filter  # here: importing scipy.signal takes ~0.7 s

    if not resampled:
        w = _window(y.size, dt, settings)
        if w <= settings.polyorder:
            return out, None
        out[:] = savgol_filter(y, w, settings.polyorder, deriv=1, delta=dt)
        return out, RateSettingsUsed(w, w * dt, settings.polyorder, 1.0 / dt, False)
    # resampled run by run: a gap of more than RUN_GAP_PERIODS steps ends a run, so the grid
    # never holds more than RUN_GAP_PERIODS points per sample (a damaged stamp far away does
    # not make it huge) and nothing is interpolated across the gap
    tf, yf = t[finite], y[finite]
    breaks = np.flatnonzero(np.diff(tf) > RUN_GAP_PERIODS * dt) + 1
    d_f = np.full(tf.size, np.nan)
    used = None
    for run in np.split(np.arange(tf.size), breaks):
        if run.size < settings.polyorder + 2:
            continue
        n = int(np.floor((tf[run[-1]] - tf[run[0]]) / dt)) + 1
        grid = tf[run[0]] + dt * np.arange(n)
        y_grid = np.interp(grid, tf[run], yf[run])
        w = _window(y_grid.size, dt, settings)
        if w <= settings.polyorder:
            continue
        d_grid = savgol_filter(y_grid, w, settings.polyorder, deriv=1, delta=dt)
        d_f[run] = np.interp(tf[run], grid, d_grid)
        used = RateSettingsUsed(w, w * dt, settings.polyorder, 1.0 / dt, True)
    out[finite] = d_f
    return out, used
