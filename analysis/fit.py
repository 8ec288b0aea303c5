"""Offline fit of the resistance coefficients of (7) from the canonical frame of one flight.

The outer loop (7), ``M_c(q) q_ddot + V_c(q, q_dot) q_dot + G(q) = F + F_r``, is linear in the
resistance coefficients: ``F_r = Y(q, q_dot) theta`` with ``theta = [d_x, d_y, d_z, d_l, d_p]``
(:func:`hil.model.dynamics.regressor`). From one flight:

1. Positions: the motion-capture markers (``x_meas``.., ``x_p_meas``..) when the frame has them,
   else the state columns (``x``.., ``x_p``..). A marker stream recorded by sample-and-hold on a
   faster frame clock (a row repeating the previous row's six values exactly) is used at the rows
   where a new frame arrived only: the held copies carry no information and their staircase
   would distort the derivatives.
2. ``q`` from the two positions (``l = |xi_p - xi|``, ``theta_y = asin(d_y / l)``,
   ``theta_x = atan2(d_x, -d_z)``), smoothed by a Savitzky-Golay filter
   (``scipy.signal.savgol_filter``); it gives ``M_c``, ``J`` and the cable directions.
3. Rates through one filter. Every row of (7) is linear in the two positions and in ``F`` up to
   the slowly varying cable directions (:func:`inertial_terms_cartesian`,
   :func:`regressor_cartesian`), so all of them are taken through the same kernel: the
   Savitzky-Golay second-derivative filter on the sample grid, applied to the positions
   (accelerations), to their running integral (velocities) and to the double integral of
   ``F = [f R e3, f_l, 0, 0]`` (Table I; ``f``, attitude quaternion ``qw``..``qz`` body FLU to
   world, ``f_l``; integrated on the frame's own clock as a zero-order hold). For a filter with
   weights ``c_j``, ``sum_j c_j P(t + j h) = int k(s) P_ddot(t + s) ds`` for one kernel ``k``,
   so both sides of (7) see the same ``k``. (Differentiating ``q`` with separate first- and
   second-derivative filters and smoothing ``F`` on its own leaves a filter mismatch on the
   noisy 100 Hz thrust and winch commands: about -1 % on ``d_l`` for a noise-free sim1_group2
   recording, against < 0.01 % with one kernel.) Default filter: cubic over 0.2 s; the kernel
   is 3 dB below an ideal second derivative at about 3.3 Hz, above the trajectory, the swing
   (~0.5 Hz) and the closed-loop motion that carries the drag, and 0.5 mm marker noise
   differentiated twice stays near 0.07 m/s^2 per 100 Hz sample.
4. The resistance samples ``F_r = M_c q_ddot + V_c q_dot + G - F`` and the regression
   ``F_r = Y theta`` with ``theta >= 0``, iteratively reweighted with a Huber loss. Each of the
   six rows of (7) has its own units and noise, so residuals are standardised per row by a robust
   scale (1.4826 * MAD) before the Huber weights.
5. Instruments (default). In closed loop the controller feeds the marker noise back through
   ``f`` and ``f_l``: the true motion at ``t`` carries the noise of the samples just before, and
   that noise is also inside the filter window of the differentiated data at ``t``. Least squares
   is then biased (over six sim1_group2 flights with 0.5 mm noise: ``d_l`` -2.1 %, ``d_p``
   +0.4 %, spread 0.2 % and 0.06 %). The regressors lagged by 1.25 filter windows serve as
   instruments: their noise shares no sample with the current window, while the slow motion
   they carry is strongly correlated with the current regressors. ``theta >= 0`` minimises the
   projected (two-stage) objective, see the comment over the regression code. With
   ``instrumental=False`` it is weighted non-negative least squares.

Samples used: payload on the cable (``payload_mode == 0`` where the column exists), cable taut
(``tension >= 0`` where it exists), ``l`` away from the spool end stops (their reaction is not in
(7)), finite data, and at least half a filter window away from the edges of each contiguous run.
Still air is assumed unless a constant ``wind`` is given.

Confidence intervals (95 %): by default a moving-block bootstrap over time (blocks of
``block_s`` = 1 s, percentile intervals) of the per-sample moments, with the robust weights of
the full fit held fixed; with ``bootstrap=0`` a block (batch-means) sandwich covariance instead.
Both capture noise and its correlation over time, not a bias of the model or of the filter.
They are conservative: the noise of a second-derivative filter cancels along a continuous
record, and cutting it into blocks breaks that cancellation at every block edge. On
sim1_group2 the bootstrap half-widths came out 1.5 to 2.5 times the spread of the estimates over
repeated noise draws.

Identifiability: a coefficient is "excited" when the RMS of the speed that multiplies it (the
axis velocity for ``d_x``..``d_l``, the payload speed for ``d_p``, i.e. the norm of its regressor
column) reaches ``MIN_EXCITATION_SPEED``, and the record holds at least ``MIN_BLOCKS`` bootstrap
blocks of usable samples. Below it the drag force is under ~0.01 N for
coefficients of order 0.5 N s/m, which is less than the force noise of differentiated
motion-capture data: the estimate is flagged and not written into the returned ``params`` (the
model's value is kept there). The condition number of the regressor as the estimator weights
it (rows by the robust weights, columns scaled to unit norm) is reported as well.

The adaptive law (17) estimates ``omega_k = [d_k + d_p, d_p]``; when the frame carries the online
estimates ``omega_hat_*`` their final values are compared with the fitted ``d_k + d_p`` and ``d_p``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import polars as pl
import scipy.integrate
import scipy.linalg
import scipy.optimize
import scipy.signal

from hil import frames
from hil.model.params import PlantParams

COEFFICIENTS = ("d_x", "d_y", "d_z", "d_l", "d_p")
ROWS = ("x", "y", "z", "l", "theta_x", "theta_y")  # the six equations of (7)

DEFAULT_WINDOW_S = 0.2  # Savitzky-Golay span (s)
DEFAULT_POLYORDER = 3  # Savitzky-Golay polynomial order
HUBER_K = 1.345  # Huber threshold (robust standard deviations): 95 % efficiency, Gaussian noise
MAD_TO_STD = 1.4826  # MAD of a Gaussian sample times this is its standard deviation
IRLS_MAX_ITER = 50
IRLS_RTOL = 1e-7  # relative change of theta that ends the iteration
DEFAULT_BOOTSTRAP = 400  # bootstrap replicates
BLOCK_S = 1.0  # bootstrap / covariance block length (s)
MIN_EXCITATION_SPEED = 0.02  # m/s: RMS speed below which a coefficient is "not excited"
MIN_BLOCKS = 10  # fewer usable samples than this many bootstrap blocks: nothing is "excited"
END_STOP_MARGIN_M = 1e-3  # samples with l this close to l_min or l_max are dropped
GAP_FACTOR = 1.5  # a sample interval over this many nominal intervals starts a new run
INSTRUMENT_LAG_WINDOWS = 1.25  # instrument lag in filter windows (> 1: no shared noise)
MIN_SAMPLES = 10

MARKER_COLUMNS = ("x_meas", "y_meas", "z_meas", "x_p_meas", "y_p_meas", "z_p_meas")
STATE_POSITION_COLUMNS = ("x", "y", "z", "x_p", "y_p", "z_p")
FORCE_COLUMNS = ("f", "qw", "qx", "qy", "qz", "f_l")
ONLINE_COLUMNS = tuple(f"omega_hat_{axis}{k}" for axis in "xyzl" for k in (1, 2))  # (17)'s
# Every column the fit reads: one of our recordings decodes only these (hil fit)
FIT_COLUMNS = (
    *MARKER_COLUMNS, *STATE_POSITION_COLUMNS, *FORCE_COLUMNS, "payload_mode", "tension",
    *ONLINE_COLUMNS,
)  # fmt: skip


class FitError(ValueError):
    """The frame cannot be fitted (missing columns, too few usable samples)."""


@dataclass(frozen=True)
class Smoothing:
    """Savitzky-Golay settings: span in seconds (rounded to an odd sample count) and order."""

    window_s: float = DEFAULT_WINDOW_S
    polyorder: int = DEFAULT_POLYORDER


@dataclass(frozen=True)
class FitResult:
    """Fitted coefficients of (7), their 95 % intervals, identifiability and the plant record."""

    coefficients: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    ci_method: str
    excitation: dict[str, float]  # RMS speed of each coefficient's regressor column (m/s)
    excited: dict[str, bool]
    condition_number: float
    residual_rms: dict[str, float]  # per row of (7): N for x, y, z, l; N m for theta_x, theta_y
    n_samples: int
    settings: dict[str, Any]
    online: dict[str, dict[str, float]] | None  # final omega_hat vs the fit, per axis
    params: PlantParams

    @property
    def not_excited(self) -> list[str]:
        return [k for k in COEFFICIENTS if not self.excited[k]]

    def to_dict(self) -> dict[str, Any]:
        """Plain data: the coefficients at the top level, then intervals and diagnostics."""
        out: dict[str, Any] = dict(self.coefficients)
        out["ci95"] = {k: [lo, hi] for k, (lo, hi) in self.ci95.items()}
        out["ci_method"] = self.ci_method
        out["excitation"] = dict(self.excitation)
        out["excited"] = dict(self.excited)
        out["condition_number"] = self.condition_number
        out["residual_rms"] = dict(self.residual_rms)
        out["n_samples"] = self.n_samples
        out["settings"] = dict(self.settings)
        out["online"] = self.online
        out["params"] = self.params.to_dict()
        return out


# ---------------------------------------------------------------------------------------------
# Vectorised model terms (N samples at once); hil.model.dynamics holds the per-sample reference.


def generalized_coordinates(p_quad: np.ndarray, p_payload: np.ndarray) -> np.ndarray:
    """q = [x, y, z, l, theta_x, theta_y] (N x 6) from the two positions (N x 3 each)
    (:func:`hil.frames.cable_coordinates`)."""
    return np.column_stack([p_quad, *frames.cable_coordinates(p_quad, p_payload)])


def _directions(q: np.ndarray) -> tuple[np.ndarray, ...]:
    """u, du/dthx, du/dthy and the second derivatives u_xx, u_xy, u_yy (each N x 3)."""
    sx, cx = np.sin(q[:, 4]), np.cos(q[:, 4])
    sy, cy = np.sin(q[:, 5]), np.cos(q[:, 5])
    zero = np.zeros_like(sx)
    u = np.column_stack([sx * cy, sy, -cx * cy])
    ux = np.column_stack([cx * cy, zero, sx * cy])
    uy = np.column_stack([-sx * sy, cy, cx * sy])
    uxx = np.column_stack([-sx * cy, zero, cx * cy])
    uxy = np.column_stack([-cx * sy, zero, -sx * sy])
    return u, ux, uy, uxx, uxy, -u


def payload_jacobian_batch(q: np.ndarray) -> np.ndarray:
    """J = [u, l du/dthx, l du/dthy] for each sample (N x 3 x 3)."""
    u, ux, uy, *_ = _directions(q)
    l = q[:, 3:4]
    return np.stack([u, l * ux, l * uy], axis=2)


def inertial_terms_cartesian(
    q: np.ndarray, a_quad: np.ndarray, a_payload: np.ndarray, model: PlantParams
) -> np.ndarray:
    """M_c q_ddot + V_c q_dot + G of (7) (N x 6) from the accelerations of the two bodies.

    Lagrange's equations for the two point masses give
    ``[M xi_ddot + m xi_p_ddot + (M + m) g e3, m J^T (xi_p_ddot + g e3)]``: the xi rows are linear
    in the positions, the l and swing rows are the payload's Newton equation along the cable and
    across it (scaled by l).
    """
    J = payload_jacobian_batch(q)
    out = np.empty((q.shape[0], 6))
    out[:, 0:3] = model.M * a_quad + model.m * a_payload
    out[:, 2] += (model.M + model.m) * model.g
    a_g = a_payload.copy()
    a_g[:, 2] += model.g
    out[:, 3:6] = model.m * np.einsum("nji,nj->ni", J, a_g)
    return out


def inertial_terms(
    q: np.ndarray, qdot: np.ndarray, qddot: np.ndarray, model: PlantParams
) -> np.ndarray:
    """M_c q_ddot + V_c q_dot + G of (7) for N samples (N x 6), from q, q_dot, q_ddot.

    The payload acceleration is ``xi_p_ddot = xi_ddot + J eta_dot + Jdot eta`` with
    ``eta = [l_dot, thx_dot, thy_dot]``; then :func:`inertial_terms_cartesian`.
    """
    u, ux, uy, uxx, uxy, uyy = _directions(q)
    l = q[:, 3:4]
    ld, tx, ty = qdot[:, 3:4], qdot[:, 4:5], qdot[:, 5:6]
    J = np.stack([u, l * ux, l * uy], axis=2)
    jdot_eta = 2.0 * ld * (tx * ux + ty * uy) + l * (
        tx * tx * uxx + 2.0 * tx * ty * uxy + ty * ty * uyy
    )
    a_p = qddot[:, 0:3] + np.einsum("nij,nj->ni", J, qddot[:, 3:6]) + jdot_eta
    return inertial_terms_cartesian(q, qddot[:, 0:3], a_p, model)


def applied_force(f: np.ndarray, quat_wxyz: np.ndarray, f_l: np.ndarray) -> np.ndarray:
    """[f R e3, f_l] (N x 4) of F = [f R e3, f_l, 0, 0]; R from the body FLU to world quaternion."""
    qw, qx, qy, qz = (quat_wxyz[:, i] for i in range(4))
    re3 = np.column_stack(frames.body_z_axis_world(qw, qx, qy, qz))
    return np.column_stack([f[:, None] * re3, f_l])


def regressor_cartesian(
    q: np.ndarray, v_quad: np.ndarray, v_payload: np.ndarray, wind: np.ndarray | None = None
) -> np.ndarray:
    """Y (N x 6 x 5) of F_r = Y [d_x, d_y, d_z, d_l, d_p] from the two bodies' velocities.

    F_r = [-D_xi (xi_dot - w) + f_p, -d_l l_dot + u.f_p, l u_x.f_p, l u_y.f_p] with
    f_p = -d_p (xi_p_dot - w) and l_dot = u.(xi_p_dot - xi_dot): (7)'s resistance, i.e.
    -[D_alpha alpha_dot; 0; 0] - d_p [I, J]^T xi_p_dot in still air.
    """
    w = np.zeros(3) if wind is None else np.asarray(wind, dtype=float)
    J = payload_jacobian_batch(q)
    l_dot = np.einsum("ni,ni->n", J[:, :, 0], v_payload - v_quad)
    vp = v_payload - w
    Y = np.zeros((q.shape[0], 6, 5))
    for i in range(3):
        Y[:, i, i] = -(v_quad[:, i] - w[i])
    Y[:, 3, 3] = -l_dot
    Y[:, 0:3, 4] = -vp
    Y[:, 3:6, 4] = -np.einsum("nji,nj->ni", J, vp)
    return Y


def regressor_batch(q: np.ndarray, qdot: np.ndarray, wind: np.ndarray | None = None) -> np.ndarray:
    """Y (N x 6 x 5) from q, q_dot: :func:`hil.model.dynamics.regressor` for N samples."""
    J = payload_jacobian_batch(q)
    v_payload = qdot[:, 0:3] + np.einsum("nij,nj->ni", J, qdot[:, 3:6])
    return regressor_cartesian(q, qdot[:, 0:3], v_payload, wind)


def resistance_samples(
    q: np.ndarray, qdot: np.ndarray, qddot: np.ndarray, force: np.ndarray, model: PlantParams
) -> np.ndarray:
    """F_r = M_c q_ddot + V_c q_dot + G - F of (7) (N x 6); force is [f R e3, f_l] (N x 4)."""
    Fr = inertial_terms(q, qdot, qddot, model)
    Fr[:, 0:4] -= force
    return Fr


# ---------------------------------------------------------------------------------------------
# Sampling and differentiation


def _odd_window(window_s: float, dt: float, polyorder: int) -> int:
    n = round(window_s / dt)
    n = max(n, polyorder + 2)
    return n if n % 2 else n + 1


def _runs(index: np.ndarray, t: np.ndarray, bad_rows: np.ndarray, dt: float) -> list[np.ndarray]:
    """Split the sample rows ``index`` into runs with no gap and no bad row in between; each run
    is an array of positions into ``index``."""
    if index.size == 0:
        return []
    bad_before = np.concatenate([[0], np.cumsum(bad_rows)])  # bad rows in [0, i)
    gap = np.diff(t[index]) > GAP_FACTOR * dt
    bad_between = (bad_before[index[1:]] - bad_before[index[:-1] + 1]) > 0
    cuts = np.flatnonzero(gap | bad_between) + 1
    return np.split(np.arange(index.size), cuts)


def _savgol_runs(
    values: np.ndarray,
    runs: list[np.ndarray],
    window: int,
    polyorder: int,
    dt: float,
    deriv: int,
) -> np.ndarray:
    """Savitzky-Golay on each run (positions into ``values``); NaN within half a window of a run's
    edges and on runs shorter than a window."""
    out = np.full(values.shape, np.nan)
    half = window // 2
    for r in runs:
        n = r.size
        if n >= window:
            y = scipy.signal.savgol_filter(
                values[r], window, polyorder, deriv=deriv, delta=dt, axis=0
            )
            y[:half] = np.nan
            y[n - half :] = np.nan
            out[r] = y
    return out


def _column(frame: pl.DataFrame, name: str) -> np.ndarray:
    return frame[name].cast(pl.Float64).to_numpy()


def _positions(frame: pl.DataFrame) -> tuple[np.ndarray, str]:
    """The six position columns (N x 6): measured markers when present, else the state."""
    if all(c in frame.columns for c in MARKER_COLUMNS):
        P = np.column_stack([_column(frame, c) for c in MARKER_COLUMNS])
        if np.isfinite(P).all(axis=1).any():
            return P, "markers"
    missing = [c for c in STATE_POSITION_COLUMNS if c not in frame.columns]
    if missing:
        raise FitError(
            f"frame has neither the marker columns {list(MARKER_COLUMNS)} nor the state "
            f"positions (missing {missing}); columns: {frame.columns}"
        )
    return np.column_stack([_column(frame, c) for c in STATE_POSITION_COLUMNS]), "state"


@dataclass
class _Samples:
    """Everything the regression needs at its sample instants."""

    t: np.ndarray
    q: np.ndarray  # Savitzky-Golay smoothed q
    v_quad: np.ndarray  # xi_dot, through the second-derivative kernel k
    v_payload: np.ndarray  # xi_p_dot, through k
    a_quad: np.ndarray  # xi_ddot, through k
    a_payload: np.ndarray  # xi_p_ddot, through k
    force: np.ndarray  # [f R e3, f_l], through k
    source: str
    sample_dt: float
    frame_dt: float
    window_samples: int
    held_rows: int


def _double_integral(F_start: np.ndarray, F_end: np.ndarray, t: np.ndarray) -> np.ndarray:
    """int_0^t int_0^s F (rows x k) for F linear over each row interval, from F_start at row i
    to F_end at row i + 1 (F_end[-1] is unused)."""
    h = np.diff(t)[:, None]
    a, b = F_start[:-1], F_end[:-1]
    zero = np.zeros((1, F_start.shape[1]))
    i1 = np.concatenate([zero, np.cumsum(0.5 * h * (a + b), axis=0)])
    step = i1[:-1] * h + h * h * (a / 3.0 + b / 6.0)
    return np.concatenate([zero, np.cumsum(step, axis=0)])


def _prepare(frame: pl.DataFrame, model: PlantParams, smoothing: Smoothing) -> _Samples:
    """Steps 1-3 of the module docstring: sample instants, q, and the rates through one kernel."""
    missing = [c for c in ("t", *FORCE_COLUMNS) if c not in frame.columns]
    if missing:
        raise FitError(f"frame lacks {missing} (needed for F = [f R e3, f_l, 0, 0])")
    t = _column(frame, "t")
    if t.size < 3 or not np.all(np.diff(t) > 0):
        raise FitError("column t must be strictly increasing with at least 3 rows")
    P, source = _positions(frame)
    raw = np.column_stack([_column(frame, c) for c in FORCE_COLUMNS])
    usable = np.isfinite(P).all(axis=1) & np.isfinite(raw).all(axis=1)
    if "payload_mode" in frame.columns:
        usable &= _column(frame, "payload_mode") == 0.0
    if "tension" in frame.columns:
        usable &= ~(_column(frame, "tension") < 0.0)  # slack cable: (7) does not hold
    # F on the frame's own clock, integrated twice: the commands f and f_l are held from a row
    # to the next (zero-order hold), the thrust direction R e3 moves linearly in between.
    raw[~usable] = (0.0, 1.0, 0.0, 0.0, 0.0, 0.0)  # no force (identity attitude) off the fit
    start = applied_force(raw[:, 0], raw[:, 1:5], raw[:, 5])
    end = start.copy()
    end[:-1] = applied_force(raw[:-1, 0], raw[1:, 1:5], raw[:-1, 5])
    end[:-1][~usable[1:]] = start[:-1][~usable[1:]]
    f_mean = start[usable].mean(axis=0) if usable.any() else np.zeros(4)
    force_int = _double_integral(start - f_mean, end - f_mean, t)
    # sample instants: drop exact repeats of the previous row (sample-and-hold recording)
    held = np.zeros(t.size, dtype=bool)
    held[1:] = np.all(P[1:] == P[:-1], axis=1)
    index = np.flatnonzero(usable & ~held)
    if index.size < 3:
        raise FitError(f"only {index.size} usable position samples (payload on the cable)")
    sample_dt = float(np.median(np.diff(t[index])))
    frame_dt = float(np.median(np.diff(t)))
    po = smoothing.polyorder
    window = _odd_window(smoothing.window_s, sample_dt, po)
    runs = _runs(index, t, ~usable, sample_dt)
    Pi = P[index]
    q_raw = generalized_coordinates(Pi[:, 0:3], Pi[:, 3:6])
    q = _savgol_runs(q_raw, runs, window, po, sample_dt, 0)
    p_mean = Pi.mean(axis=0)
    p_int = scipy.integrate.cumulative_trapezoid(Pi - p_mean, t[index], axis=0, initial=0.0)
    vel = _savgol_runs(p_int, runs, window, po, sample_dt, 2)
    accel = _savgol_runs(Pi, runs, window, po, sample_dt, 2)
    force = _savgol_runs(force_int[index], runs, window, po, sample_dt, 2) + f_mean
    ok = np.isfinite(q).all(axis=1) & np.isfinite(vel).all(axis=1)
    ok &= np.isfinite(accel).all(axis=1) & np.isfinite(force).all(axis=1)
    ok &= (q[:, 3] > model.l_min + END_STOP_MARGIN_M) & (q[:, 3] < model.l_max - END_STOP_MARGIN_M)
    return _Samples(
        t=t[index][ok],
        q=q[ok],
        v_quad=vel[ok, 0:3],
        v_payload=vel[ok, 3:6],
        a_quad=accel[ok, 0:3],
        a_payload=accel[ok, 3:6],
        force=force[ok],
        source=source,
        sample_dt=sample_dt,
        frame_dt=frame_dt,
        window_samples=window,
        held_rows=int(np.count_nonzero(usable & held)),
    )


# ---------------------------------------------------------------------------------------------
# Regression
#
# One code path for least squares and instrumental variables: with instruments Z (Z = Y for
# least squares) and weights W, theta >= 0 minimises the projected (two-stage / GMM) objective
# (b - Y theta)^T W Z (Z^T W Z)^-1 Z^T W (b - Y theta), i.e. theta^T H theta - 2 h^T theta with
# H = A^T (Z^T W Z)^-1 A, h = A^T (Z^T W Z)^-1 Z^T W b, A = Z^T W Y. With Z = Y, H and h are the
# normal equations of weighted least squares.


def _nnls_normal(G: np.ndarray, g: np.ndarray) -> np.ndarray:
    """argmin_{theta >= 0} theta^T G theta - 2 g^T theta (G symmetric PSD, 5 x 5)."""
    c = np.sqrt(np.maximum(np.diag(G), 0.0))
    active = c > 0.0
    theta = np.zeros(g.size)
    if not active.any():
        return theta
    ca = c[active]
    Gs = G[np.ix_(active, active)] / np.outer(ca, ca)
    gs = g[active] / ca
    ridge = 1e-12 * np.trace(Gs)
    L = scipy.linalg.cholesky(Gs + ridge * np.eye(Gs.shape[0]), lower=True)
    rhs = scipy.linalg.solve_triangular(L, gs, lower=True)
    xs, _ = scipy.optimize.nnls(L.T, rhs)
    theta[active] = xs / ca
    return theta


def _moments(
    Y: np.ndarray, Z: np.ndarray, b: np.ndarray, w: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A = Z^T W Y, C = Z^T W Z, c = Z^T W b summed over all samples and rows."""
    k = Y.shape[2]
    Zw = (Z * w[:, :, None]).reshape(-1, k)
    return Zw.T @ Y.reshape(-1, k), Zw.T @ Z.reshape(-1, k), Zw.T @ b.reshape(-1)


def _solve(A: np.ndarray, C: np.ndarray, c: np.ndarray) -> np.ndarray:
    """theta >= 0 of the projected objective from the moments (see the section comment)."""
    s = np.sqrt(np.maximum(np.diag(C), 0.0))
    s[s == 0.0] = 1.0
    Cs = C / np.outer(s, s)
    Cs += 1e-12 * np.trace(Cs) * np.eye(Cs.shape[0])
    Mt = np.linalg.solve(Cs, A / s[:, None]) / s[:, None]  # C^-1 A
    H = A.T @ Mt
    return _nnls_normal(0.5 * (H + H.T), Mt.T @ c)


def _robust_scale(r: np.ndarray) -> np.ndarray:
    """Per-row robust standard deviation 1.4826 * MAD (with a tiny floor for exact data)."""
    med = np.median(r, axis=0)
    scale = MAD_TO_STD * np.median(np.abs(r - med), axis=0)
    floor = 1e-12 * max(float(np.max(np.abs(r))), 1e-300)
    return np.maximum(scale, floor)


def _irls(
    Y: np.ndarray, Z: np.ndarray, b: np.ndarray, huber_k: float | None
) -> tuple[np.ndarray, np.ndarray, int]:
    """Iteratively reweighted fit: per-row robust scales, Huber weights (None: scales only)."""
    theta = _solve(*_moments(Y, Z, b, np.ones_like(b)))
    n_iter = 0
    w = np.ones_like(b)
    for n_iter in range(1, IRLS_MAX_ITER + 1):  # noqa: B007 - the count is reported
        r = b - np.einsum("nrk,k->nr", Y, theta)
        scale = _robust_scale(r)
        w = np.broadcast_to(1.0 / scale**2, r.shape).copy()
        if huber_k is not None:
            u = np.abs(r) / scale
            w *= np.where(u <= huber_k, 1.0, huber_k / np.maximum(u, 1e-300))
        new = _solve(*_moments(Y, Z, b, w))
        step = np.max(np.abs(new - theta) / (1e-12 + np.abs(new) + np.abs(theta)))
        theta = new
        if step < IRLS_RTOL:
            break
    return theta, w, n_iter


def _block_bootstrap(
    Y: np.ndarray,
    Z: np.ndarray,
    b: np.ndarray,
    w: np.ndarray,
    block: int,
    n_boot: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """Moving-block bootstrap replicates of theta (n_boot x 5), robust weights held fixed.

    The per-sample moments are summed by prefix sums, so a replicate costs a few block sums and
    one 5 x 5 solve.
    """
    n, _, k = Y.shape
    block = min(block, n)
    Zw = Z * w[:, :, None]
    Zt = Zw.transpose(0, 2, 1)
    per_sample = (np.matmul(Zt, Y), np.matmul(Zt, Z), np.einsum("nrk,nr->nk", Zw, b))
    prefix = [
        np.concatenate([np.zeros((1, *m.shape[1:])), np.cumsum(m, axis=0)]) for m in per_sample
    ]
    n_full, last = divmod(n, block)
    starts_max = n - block + 1
    out = np.empty((n_boot, k))
    for i in range(n_boot):
        s = rng.integers(0, starts_max, size=n_full)
        sums = [(p[s + block] - p[s]).sum(axis=0) for p in prefix]
        if last:
            s1 = int(rng.integers(0, starts_max))
            sums = [m + p[s1 + last] - p[s1] for m, p in zip(sums, prefix, strict=True)]
        out[i] = _solve(*sums)
    return out


def _block_covariance(
    Y: np.ndarray, Z: np.ndarray, b: np.ndarray, w: np.ndarray, theta: np.ndarray, block: int
) -> np.ndarray:
    """Sandwich covariance A^-1 S A^-T, S summed over consecutive blocks (batch means)."""
    r = b - np.einsum("nrk,k->nr", Y, theta)
    score = np.einsum("nrk,nr,nr->nk", Z, w, r)
    sums = np.add.reduceat(score, np.arange(0, score.shape[0], block), axis=0)
    A, _, _ = _moments(Y, Z, b, w)
    A_inv = np.linalg.pinv(A)
    return A_inv @ (sums.T @ sums) @ A_inv.T


def _lagged(t: np.ndarray, dt: float, lag: int) -> tuple[np.ndarray, np.ndarray]:
    """Samples i that have the sample i - lag exactly lag intervals earlier (same run), and
    those earlier indices."""
    i = np.arange(lag, t.size)
    keep = np.abs(t[i] - t[i - lag] - lag * dt) < 0.5 * dt
    return i[keep], i[keep] - lag


def _online_comparison(
    frame: pl.DataFrame, theta: dict[str, float]
) -> dict[str, dict[str, float]] | None:
    """Final omega_hat_k1, omega_hat_k2 of (17) against the fitted d_k + d_p and d_p."""
    out: dict[str, dict[str, float]] = {}
    rows = frame
    if "payload_mode" in frame.columns:
        rows = frame.filter(pl.col("payload_mode") == 0.0)
    for axis in ("x", "y", "z", "l"):
        c1, c2 = f"omega_hat_{axis}1", f"omega_hat_{axis}2"  # ONLINE_COLUMNS
        if c1 not in rows.columns or c2 not in rows.columns:
            continue
        v1, v2 = _column(rows, c1), _column(rows, c2)
        ok = np.isfinite(v1) & np.isfinite(v2)
        if not ok.any():
            continue
        i = int(np.flatnonzero(ok)[-1])
        out[axis] = {
            "omega_hat_1": float(v1[i]),
            "fit_d_k_plus_d_p": theta[f"d_{axis}"] + theta["d_p"],
            "omega_hat_2": float(v2[i]),
            "fit_d_p": theta["d_p"],
        }
    return out or None


def fit_resistance(
    frame: pl.DataFrame,
    model: PlantParams,
    *,
    smoothing: Smoothing | None = None,
    robust: float | None = HUBER_K,
    instrumental: bool = True,
    bootstrap: int = DEFAULT_BOOTSTRAP,
    block_s: float = BLOCK_S,
    wind: tuple[float, float, float] | None = None,
    rng: np.random.Generator | None = None,
) -> FitResult:
    """Fit theta = [d_x, d_y, d_z, d_l, d_p] >= 0 of F_r = Y(q, q_dot) theta in (7).

    ``model`` supplies M, m, g and the spool travel (its resistance values are only the fallback
    for coefficients that are not excited). ``robust``: Huber threshold in robust standard
    deviations (None: weighted least squares). ``instrumental``: lagged regressors as
    instruments (module docstring), else plain least squares. ``bootstrap``: replicates of the
    moving-block bootstrap (0: block sandwich covariance). ``rng`` drives the bootstrap; None
    means a generator seeded with 0, so the result is reproducible.
    """
    smoothing = Smoothing() if smoothing is None else smoothing
    if smoothing.polyorder < 2:
        raise FitError(
            f"smoothing.polyorder: must be >= 2 (accelerations), got {smoothing.polyorder}"
        )
    rng = np.random.default_rng(0) if rng is None else rng
    smp = _prepare(frame, model, smoothing)
    w_air = None if wind is None else np.asarray(wind, dtype=float)
    b = inertial_terms_cartesian(smp.q, smp.a_quad, smp.a_payload, model)
    b[:, 0:4] -= smp.force
    Y = regressor_cartesian(smp.q, smp.v_quad, smp.v_payload, w_air)
    t = smp.t
    lag = 0
    if instrumental:
        lag = math.ceil(INSTRUMENT_LAG_WINDOWS * smp.window_samples)
        rows, earlier = _lagged(t, smp.sample_dt, lag)
        Z = Y[earlier]
        Y, b, t = Y[rows], b[rows], t[rows]
    else:
        Z = Y
    n = t.size
    if n < MIN_SAMPLES:
        raise FitError(f"only {n} usable samples (payload on the cable, taut, away from edges)")
    theta, w, n_iter = _irls(Y, Z, b, robust)
    coefficients = {k: float(v) for k, v in zip(COEFFICIENTS, theta, strict=True)}

    block = max(1, round(block_s / smp.sample_dt))
    if bootstrap > 0:
        reps = _block_bootstrap(Y, Z, b, w, block, bootstrap, rng)
        lo, hi = np.percentile(reps, [2.5, 97.5], axis=0)
        ci_method = f"moving-block bootstrap, {bootstrap} replicates, {block_s:g} s blocks"
    else:
        cov = _block_covariance(Y, Z, b, w, theta, block)
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
        lo, hi = np.maximum(theta - 1.96 * sd, 0.0), theta + 1.96 * sd
        ci_method = f"block sandwich covariance, {block_s:g} s blocks, normal 95 %"
    ci95 = {k: (float(lo[i]), float(hi[i])) for i, k in enumerate(COEFFICIENTS)}

    # identifiability: excitation speed per coefficient, conditioning
    speed = np.empty(5)
    for i in range(4):
        speed[i] = math.sqrt(float(np.mean(Y[:, i, i] ** 2)))
    speed[4] = math.sqrt(float(np.mean(np.sum(Y[:, 0:3, 4] ** 2, axis=1))))
    excitation = {k: float(speed[i]) for i, k in enumerate(COEFFICIENTS)}
    excited = {k: excitation[k] >= MIN_EXCITATION_SPEED for k in COEFFICIENTS}
    if n < MIN_BLOCKS * block:
        # Too short a record to tell noise from drag (and to resample blocks of): a fragmented
        # log, e.g. 100 Hz rows of a noisy flight broken by slack-cable spells, once gave 67
        # samples, d_x 37 % off and zero-width intervals. Nothing counts as excited then.
        excited = dict.fromkeys(COEFFICIENTS, False)
    G, _, _ = _moments(Y, Y, b, w)
    c = np.sqrt(np.diag(G))
    condition = math.inf
    if np.all(c > 0):
        ev = np.linalg.eigvalsh(G / np.outer(c, c))
        if ev[0] > 0:
            condition = float(math.sqrt(ev[-1] / ev[0]))

    r = b - np.einsum("nrk,k->nr", Y, theta)
    residual_rms = {k: float(np.sqrt(np.mean(r[:, i] ** 2))) for i, k in enumerate(ROWS)}

    d_alpha = tuple(
        coefficients[k] if excited[k] else model.d_alpha[i] for i, k in enumerate(COEFFICIENTS[:4])
    )
    d_p = coefficients["d_p"] if excited["d_p"] else model.d_p
    params = model.replace(d_alpha=d_alpha, d_p=d_p)

    settings: dict[str, Any] = {
        **asdict(smoothing),
        "window_samples": smp.window_samples,
        "position_source": smp.source,
        "sample_interval_s": smp.sample_dt,
        "frame_interval_s": smp.frame_dt,
        "held_rows_dropped": smp.held_rows,
        "estimator": "instrumental variables" if instrumental else "least squares",
        "instrument_lag_s": lag * smp.sample_dt,
        "huber_k": robust,
        "irls_iterations": n_iter,
        "bootstrap": bootstrap,
        "block_s": block_s,
        "min_excitation_speed": MIN_EXCITATION_SPEED,
        "min_samples_for_excitation": MIN_BLOCKS * block,
        "wind": None if wind is None else list(wind),
    }
    return FitResult(
        coefficients=coefficients,
        ci95=ci95,
        ci_method=ci_method,
        excitation=excitation,
        excited=excited,
        condition_number=condition,
        residual_rms=residual_rms,
        n_samples=n,
        settings=settings,
        online=_online_comparison(frame, coefficients),
        params=params,
    )


__all__ = [
    "COEFFICIENTS",
    "MIN_EXCITATION_SPEED",
    "FitError",
    "FitResult",
    "Smoothing",
    "applied_force",
    "fit_resistance",
    "generalized_coordinates",
    "inertial_terms",
    "inertial_terms_cartesian",
    "payload_jacobian_batch",
    "regressor_batch",
    "regressor_cartesian",
    "resistance_samples",
]
