"""Check a desired trajectory against Property 2 (Section II-B) on a dense time grid.

Property 2: alpha_d converges from p0 to p_d, |alpha_d_dot| <= v_bar, |alpha_d_ddot| <= a_bar,
|alpha_d^(3)| <= j_bar (element-wise), and the cable is only paid out, l_d_dot >= 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from hil.trajectory.base import AXES, Trajectory, TrajectoryError, as_vector

BOUND_RTOL = 1e-9  # relative slack on v_bar, a_bar, j_bar for rounding
L_DOT_ATOL = 1e-12  # m/s, slack on l_dot_min for rounding
_L = AXES.index("l")


@dataclass(frozen=True, eq=False)
class Property2Report:
    """Worst values seen on the grid, per axis [x, y, z, l]."""

    t_end: float
    max_abs_vel: np.ndarray
    max_abs_acc: np.ndarray
    max_abs_jerk: np.ndarray
    min_l_dot: float
    final_error: np.ndarray  # |alpha_d(t_end) - p_d|


def _positive(value: ArrayLike, name: str) -> np.ndarray:
    try:
        vec = as_vector(value, name, 4)
    except TrajectoryError as exc:
        raise TrajectoryError(f"Property 2 bounds: {exc}") from exc
    if np.any(vec <= 0.0):
        i = int(np.argmin(vec))
        raise TrajectoryError(f"Property 2 bounds: {name}_{AXES[i]} must be > 0, got {vec[i]:g}")
    return vec


def _check_bound(
    t: np.ndarray, values: np.ndarray, bound: np.ndarray, symbol: str, bound_name: str, unit: str
) -> None:
    ratio = np.abs(values) / bound
    worst = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    k, i = int(worst[0]), int(worst[1])
    if ratio[k, i] > 1.0 + BOUND_RTOL:
        raise TrajectoryError(
            f"Property 2 broken: |{AXES[i]}_d{symbol}| reaches {abs(values[k, i]):.4g} {unit} "
            f"at t={t[k]:.3f} s, above {bound_name}_{AXES[i]} = {bound[i]:.4g} {unit}"
        )


def check_property2(
    traj: Trajectory,
    t_end: float,
    v_bar: ArrayLike,
    a_bar: ArrayLike,
    l_dot_min: float = 0.0,
    dt: float = 1e-3,
    tol: float = 1e-3,
    *,
    j_bar: ArrayLike | None = None,
    p_d: ArrayLike | None = None,
) -> Property2Report:
    """Sample traj on [0, t_end] every dt and raise TrajectoryError if Property 2 fails.

    Checks |vel| <= v_bar, |acc| <= a_bar, |jerk| <= j_bar (when given), l_dot >= l_dot_min, and
    convergence: |alpha_d(t_end) - p_d| <= tol (m) and |alpha_d_dot(t_end)| <= tol (m/s), with
    p_d = traj.final unless given. Returns the worst values seen when all hold.
    """
    v = _positive(v_bar, "v_bar")
    a = _positive(a_bar, "a_bar")
    j = None if j_bar is None else _positive(j_bar, "j_bar")
    if not (math.isfinite(t_end) and t_end > 0.0):
        raise TrajectoryError(f"Property 2 check: t_end must be > 0, got {t_end}")
    if not (math.isfinite(dt) and 0.0 < dt <= t_end):
        raise TrajectoryError(f"Property 2 check: dt must be in (0, t_end], got {dt}")
    if not (math.isfinite(tol) and tol > 0.0):
        raise TrajectoryError(f"Property 2 check: tol must be > 0, got {tol}")
    target = np.asarray(traj.final, dtype=float) if p_d is None else as_vector(p_d, "p_d", 4)
    if target.shape != (4,):
        raise TrajectoryError(f"Property 2 check: expected 4 axes [x, y, z, l], got {target.size}")

    t = np.linspace(0.0, t_end, math.ceil(t_end / dt) + 1)
    s = traj.sample(t)
    for name, values in (("", s.pos), ("_dot", s.vel), ("_ddot", s.acc), ("^(3)", s.jerk)):
        if values.shape != (t.size, 4):
            raise TrajectoryError(
                f"Property 2 check: expected samples of shape ({t.size}, 4), got {values.shape}"
            )
        bad = ~np.isfinite(values)
        if np.any(bad):
            k, i = (int(x) for x in np.argwhere(bad)[0])
            raise TrajectoryError(
                f"Property 2 broken: {AXES[i]}_d{name} is not finite at t={t[k]:.3f} s"
            )

    _check_bound(t, s.vel, v, "_dot", "v_bar", "m/s")
    _check_bound(t, s.acc, a, "_ddot", "a_bar", "m/s^2")
    if j is not None:
        _check_bound(t, s.jerk, j, "^(3)", "j_bar", "m/s^3")

    l_dot = s.vel[:, _L]
    k = int(np.argmin(l_dot))
    if l_dot[k] < l_dot_min - L_DOT_ATOL:
        raise TrajectoryError(
            f"Property 2 broken: l_d_dot < {l_dot_min:g} (reel-in) reaches {l_dot[k]:.4g} m/s "
            f"at t={t[k]:.3f} s"
        )

    final_error = np.abs(s.pos[-1] - target)
    i = int(np.argmax(final_error))
    if final_error[i] > tol:
        raise TrajectoryError(
            f"Property 2 broken: {AXES[i]}_d does not converge to "
            f"p_d_{AXES[i]} = {target[i]:.4g} m by t_end = {t_end:.3f} s "
            f"(still {final_error[i]:.3g} m away, tol {tol:g} m)"
        )
    final_speed = np.abs(s.vel[-1])
    i = int(np.argmax(final_speed))
    if final_speed[i] > tol:
        raise TrajectoryError(
            f"Property 2 broken: {AXES[i]}_d is not at rest by t_end = {t_end:.3f} s "
            f"(|{AXES[i]}_d_dot| = {final_speed[i]:.3g} m/s, tol {tol:g} m/s)"
        )
    return Property2Report(
        t_end=float(t_end),
        max_abs_vel=np.abs(s.vel).max(axis=0),
        max_abs_acc=np.abs(s.acc).max(axis=0),
        max_abs_jerk=np.abs(s.jerk).max(axis=0),
        min_l_dot=float(l_dot[k]),
        final_error=final_error,
    )
