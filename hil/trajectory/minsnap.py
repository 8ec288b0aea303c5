"""Minimum-snap trajectory through waypoints, as used for Exp I-T2 (Section IV-C, ref. [35]).

Each segment i is a 7th-order polynomial in its normalised time tau = (t - t_i) / T_i. The
coefficients minimise the integrated squared snap, sum_i int_0^T_i |p''''(t)|^2 dt, subject to

- passing through every waypoint,
- rest at the first and the last waypoint (zero velocity, acceleration and jerk),
- continuity of the derivatives 1..4 (up to snap) at the interior waypoints.

This is a quadratic programme with equality constraints, solved exactly through its KKT linear
system. The optimum is then also continuous in the 5th and 6th derivatives at interior waypoints
(the natural conditions of the problem); only the 7th derivative jumps there. The snap itself
is not constrained at the two ends, so it generally jumps to zero when the curve comes to rest.

Before the start time the trajectory holds the first waypoint at rest, after the last segment it
holds the last waypoint at rest. Any number of dimensions (x-y for Exp I-T2) and >= 2 waypoints.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from hil.trajectory.base import TrajectoryError, TrajectorySample, as_time_array

POLY_ORDER = 7
N_COEFF = POLY_ORDER + 1
CONTINUITY_ORDER = 4  # derivatives 1..4 continuous at interior waypoints by constraint
REST_ORDER = 3  # derivatives 1..3 zero at the two ends
SETTLE_SAMPLES_PER_SEGMENT = 400

# FALLING[r, k] = k! / (k - r)!: the factor of tau^(k - r) in the r-th derivative of tau^k.
FALLING = np.array(
    [[math.perm(k, r) if k >= r else 0 for k in range(N_COEFF)] for r in range(N_COEFF)],
    dtype=float,
)


def _basis(order: int, tau: np.ndarray) -> np.ndarray:
    """Row(s) of d^order/dtau^order [tau^0 .. tau^7] at tau, shape (len(tau), N_COEFF)."""
    k = np.arange(N_COEFF)
    powers = np.clip(k - order, 0, None)
    return FALLING[order] * np.asarray(tau, dtype=float)[:, None] ** powers


def snap_gram() -> np.ndarray:
    """Q[j, k] = int_0^1 (d^4 tau^j / dtau^4)(d^4 tau^k / dtau^4) dtau (8 x 8)."""
    q = np.zeros((N_COEFF, N_COEFF))
    for j in range(4, N_COEFF):
        for k in range(4, N_COEFF):
            q[j, k] = FALLING[4, j] * FALLING[4, k] / (j + k - 7)
    return q


def _waypoints(waypoints: ArrayLike) -> np.ndarray:
    w = np.asarray(waypoints, dtype=float)
    if w.ndim == 1:
        w = w[:, None]
    if w.ndim != 2 or w.shape[0] < 2:
        raise TrajectoryError(
            f"waypoints: expected shape (n >= 2, dim), got {np.asarray(waypoints).shape}"
        )
    if not np.all(np.isfinite(w)):
        raise TrajectoryError("waypoints: entries must be finite")
    return w.copy()


def allocate_segment_times(waypoints: ArrayLike, mean_speed: float) -> np.ndarray:
    """Segment durations T_i = L_i / mean_speed, L_i the straight distance between waypoints.

    Time is proportional to segment length, so the path is flown at mean_speed on average; the
    peak speed is higher (about 2.2 x mean_speed on a lone rest-to-rest segment).
    """
    w = _waypoints(waypoints)
    if not (math.isfinite(mean_speed) and mean_speed > 0.0):
        raise TrajectoryError(f"mean_speed: must be > 0, got {mean_speed}")
    lengths = np.linalg.norm(np.diff(w, axis=0), axis=1)
    if np.any(lengths <= 0.0):
        i = int(np.argmin(lengths))
        raise TrajectoryError(f"waypoints {i} and {i + 1} coincide: no time can be allocated")
    return np.asarray(lengths / mean_speed)


def _segment_times(segment_times: ArrayLike, n_segments: int) -> np.ndarray:
    times = np.atleast_1d(np.asarray(segment_times, dtype=float))
    if times.shape != (n_segments,):
        raise TrajectoryError(
            f"segment_times: expected {n_segments} durations, got shape {times.shape}"
        )
    if not np.all(np.isfinite(times) & (times > 0.0)):
        raise TrajectoryError(f"segment_times: must be finite and > 0, got {times.tolist()}")
    return times.copy()


def min_snap_coefficients(waypoints: ArrayLike, segment_times: ArrayLike) -> np.ndarray:
    """Solve the min-snap QP by its KKT system; coefficients of shape (n_seg, 8, dim).

    Coefficient [i, k, d] multiplies tau^k on segment i, dimension d. The cost is scaled by
    mean(T)^7 and each continuity row of order r by the mean of the two adjacent T^r so that the
    KKT matrix stays well conditioned; the scaling does not change the solution.
    """
    w = _waypoints(waypoints)
    n_seg = w.shape[0] - 1
    dim = w.shape[1]
    times = _segment_times(segment_times, n_seg)
    n_var = N_COEFF * n_seg
    t_mean = float(np.mean(times))

    hessian = np.zeros((n_var, n_var))
    gram = snap_gram()
    for i in range(n_seg):
        sl = slice(N_COEFF * i, N_COEFF * (i + 1))
        hessian[sl, sl] = gram * (t_mean / times[i]) ** 7

    zero = np.zeros(1)
    one = np.ones(1)
    rows: list[np.ndarray] = []
    rhs: list[np.ndarray] = []

    def add(entries: list[tuple[int, np.ndarray]], value: np.ndarray) -> None:
        row = np.zeros(n_var)
        for seg, coeffs in entries:
            row[N_COEFF * seg : N_COEFF * (seg + 1)] += coeffs
        rows.append(row)
        rhs.append(value)

    no_value = np.zeros(dim)
    for r in range(REST_ORDER + 1):
        add([(0, _basis(r, zero)[0])], w[0] if r == 0 else no_value)
        add([(n_seg - 1, _basis(r, one)[0])], w[-1] if r == 0 else no_value)
    for j in range(1, n_seg):
        add([(j - 1, _basis(0, one)[0])], w[j])
        add([(j, _basis(0, zero)[0])], w[j])
        t_left, t_right = times[j - 1], times[j]
        t_knot = 0.5 * (t_left + t_right)
        for r in range(1, CONTINUITY_ORDER + 1):
            left = _basis(r, one)[0] * (t_knot / t_left) ** r
            right = _basis(r, zero)[0] * (t_knot / t_right) ** r
            add([(j - 1, left), (j, -right)], no_value)

    a_mat = np.array(rows)
    b_mat = np.array(rhs)
    n_con = a_mat.shape[0]
    kkt = np.zeros((n_var + n_con, n_var + n_con))
    kkt[:n_var, :n_var] = hessian
    kkt[:n_var, n_var:] = a_mat.T
    kkt[n_var:, :n_var] = a_mat
    kkt_rhs = np.zeros((n_var + n_con, dim))
    kkt_rhs[n_var:] = b_mat
    try:
        solution = np.linalg.solve(kkt, kkt_rhs)
    except np.linalg.LinAlgError as exc:
        raise TrajectoryError(f"min-snap KKT system is singular: {exc}") from exc
    coeffs = solution[:n_var]
    scale = max(1.0, float(np.max(np.abs(w))))
    residual = float(np.max(np.abs(a_mat @ coeffs - b_mat)))
    if not np.all(np.isfinite(coeffs)) or residual > 1e-8 * scale:
        raise TrajectoryError(f"min-snap KKT solve is inaccurate (constraint residual {residual})")
    return np.asarray(coeffs.reshape(n_seg, N_COEFF, dim))


class MinSnapTrajectory:
    """Piecewise 7th-order minimum-snap curve through waypoints of shape (n >= 2, dim).

    Give either segment_times (one duration per segment, s) or mean_speed (m/s, see
    `allocate_segment_times`). The curve starts at time t0 (s).
    """

    def __init__(
        self,
        waypoints: ArrayLike,
        segment_times: ArrayLike | None = None,
        *,
        mean_speed: float | None = None,
        t0: float = 0.0,
    ) -> None:
        self.waypoints = _waypoints(waypoints)
        n_seg = self.waypoints.shape[0] - 1
        if segment_times is not None and mean_speed is None:
            times = _segment_times(segment_times, n_seg)
        elif mean_speed is not None and segment_times is None:
            times = allocate_segment_times(self.waypoints, mean_speed)
        else:
            raise TrajectoryError("give exactly one of segment_times and mean_speed")
        if not math.isfinite(t0):
            raise TrajectoryError(f"t0: must be finite, got {t0}")
        self.segment_times = times
        self.t0 = float(t0)
        self.knots = self.t0 + np.concatenate([[0.0], np.cumsum(times)])
        self.coefficients = min_snap_coefficients(self.waypoints, times)

    @property
    def dim(self) -> int:
        return int(self.waypoints.shape[1])

    @property
    def n_segments(self) -> int:
        return int(self.segment_times.size)

    @property
    def t_end(self) -> float:
        """Time the last waypoint is reached (and held from then on)."""
        return float(self.knots[-1])

    @property
    def initial(self) -> np.ndarray:
        """Position at t = 0."""
        return np.asarray(self.sample(np.zeros(1)).pos[0])

    @property
    def final(self) -> np.ndarray:
        """The last waypoint."""
        return np.asarray(self.waypoints[-1].copy())

    def segment_derivative(self, segment: int, t_local: ArrayLike, order: int) -> np.ndarray:
        """d^order p / dt^order of one segment's polynomial at local times t_local in [0, T_i].

        Not clipped to the segment, so both one-sided limits at a waypoint can be evaluated.
        """
        if not 0 <= segment < self.n_segments:
            raise TrajectoryError(f"segment: expected 0..{self.n_segments - 1}, got {segment}")
        if not 0 <= order < N_COEFF:
            raise TrajectoryError(f"order: expected 0..{N_COEFF - 1}, got {order}")
        duration = self.segment_times[segment]
        tau = as_time_array(t_local) / duration
        value = _basis(order, tau) @ self.coefficients[segment]
        return np.asarray(value / duration**order)

    def derivative(self, t: ArrayLike, order: int) -> np.ndarray:
        """d^order p / dt^order at times t, shape (len(t), dim); held at rest outside the curve."""
        if not 0 <= order < N_COEFF:
            raise TrajectoryError(f"order: expected 0..{N_COEFF - 1}, got {order}")
        t_arr = as_time_array(t)
        seg = np.clip(np.searchsorted(self.knots, t_arr, side="right") - 1, 0, self.n_segments - 1)
        duration = self.segment_times[seg]
        tau = np.clip((t_arr - self.knots[seg]) / duration, 0.0, 1.0)
        basis = _basis(order, tau)
        value = np.einsum("nk,nkd->nd", basis, self.coefficients[seg]) / duration[:, None] ** order
        before = t_arr < self.t0
        after = t_arr > self.t_end
        if order == 0:
            value[before] = self.waypoints[0]
            value[after] = self.waypoints[-1]
        else:
            value[before | after] = 0.0
        return np.asarray(value)

    def sample(self, t: ArrayLike) -> TrajectorySample:
        """Position and derivatives up to snap at times t, each of shape (len(t), dim)."""
        t_arr = as_time_array(t)
        pos, vel, acc, jerk, snap = (self.derivative(t_arr, r) for r in range(5))
        return TrajectorySample(pos=pos, vel=vel, acc=acc, jerk=jerk, snap=snap)

    def snap_cost(self) -> float:
        """The minimised cost, sum over segments and dimensions of int |p''''(t)|^2 dt."""
        gram = snap_gram()
        total = 0.0
        for i in range(self.n_segments):
            c = self.coefficients[i]
            total += float(np.einsum("kd,kj,jd->", c, gram, c)) / self.segment_times[i] ** 7
        return total

    def settle_time(self, tol: float) -> float:
        """Time after which the curve stays within tol of the last waypoint with speed below tol.

        Found on a grid of SETTLE_SAMPLES_PER_SEGMENT points per segment, then refined by
        bisection between the last grid point that fails and the next one.
        """
        if not tol > 0.0:
            raise TrajectoryError(f"settle_time: tol must be > 0, got {tol}")

        def fails(t: np.ndarray) -> np.ndarray:
            err = np.abs(self.derivative(t, 0) - self.final).max(axis=1)
            speed = np.abs(self.derivative(t, 1)).max(axis=1)
            return np.asarray((err > tol) | (speed > tol))

        grid = np.linspace(self.t0, self.t_end, SETTLE_SAMPLES_PER_SEGMENT * self.n_segments + 1)
        bad = np.flatnonzero(fails(grid))
        if bad.size == 0:
            return self.t0
        k = int(bad[-1])
        if k == grid.size - 1:
            return self.t_end
        lo, hi = float(grid[k]), float(grid[k + 1])
        for _ in range(100):
            mid = 0.5 * (lo + hi)
            if mid <= lo or mid >= hi:
                break
            if fails(np.array([mid]))[0]:
                lo = mid
            else:
                hi = mid
        return hi
