"""The log-cosh smooth step of Section IV-A, one independent step per axis.

Reading of the printed formulas. The paper prints x_d, y_d, l_d as

    k_d(t) = (p_dk + k_0)/2 + 1/(2 rho) ln[cosh(sigma t - zeta) / cosh(sigma t - zeta - D rho)]

(written for an increasing axis, D = p_dk - k_0 > 0) and z_d, which decreases, as

    z_d(t) = (p_dz + z_0)/2 + 1/(2 rho) ln[cosh(sigma t - zeta - |D| rho) / cosh(sigma t - zeta)].

Both are the one unified form used here, for every axis and either direction:

    s(t) = 1/(2 rho) [lncosh(sigma t - zeta) - lncosh(sigma t - zeta - |D| rho)]
    k_d(t) = (p_dk + k_0)/2 + sign(D) s(t),   rho = 2 a_bar / v_bar^2,  sigma = 2 a_bar / v_bar.

(The x form with D < 0 would also move from k_0 to p_dk, but centred |D| rho / sigma earlier, so
that k_d(0) is far from k_0; the unified form keeps the step centred at time
(zeta + |D| rho / 2) / sigma.)

With a = sigma t - zeta and b = a - |D| rho the derivatives are

    vel  = sign(D) v_bar / 2 [tanh(a) - tanh(b)]                so |vel| <= v_bar
    acc  = sign(D) a_bar [sech^2(a) - sech^2(b)]                so |acc| <= a_bar
    jerk = sign(D) a_bar sigma [h(b) - h(a)],  h = 2 sech^2 tanh
                                                 so |jerk| <= 8/(3 sqrt 3) a_bar sigma
    snap = sign(D) a_bar sigma^2 [k(b) - k(a)],  k = h' = 2 sech^2 (3 sech^2 - 2).

Everything is evaluated without cosh or exp of a large argument, so any finite t and zeta work.
k_d(0) is only approximately k_0 (the gap shrinks like exp(-2 zeta)); `initial` gives k_d(0).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from hil.trajectory.base import TrajectoryError, TrajectorySample, as_time_array, as_vector

LN2 = math.log(2.0)
JERK_FACTOR = 8.0 / (3.0 * math.sqrt(3.0))  # 2 * max |2 sech^2(u) tanh(u)|
_MAX_BRACKET_DOUBLINGS = 200
_MAX_BISECTIONS = 200


def log_cosh(u: ArrayLike) -> np.ndarray:
    """ln cosh(u) = |u| + log1p(exp(-2|u|)) - ln 2, finite for every finite u."""
    au = np.abs(np.asarray(u, dtype=float))
    return au + np.log1p(np.exp(-2.0 * au)) - LN2


def _log1p_exp2(u: np.ndarray) -> np.ndarray:
    """log1p(exp(-2|u|)): the part of ln cosh(u) that is not |u| - ln 2."""
    return np.log1p(np.exp(-2.0 * np.abs(u)))


def _sech2(u: np.ndarray) -> np.ndarray:
    """sech^2(u) = 4 e / (1 + e)^2 with e = exp(-2|u|)."""
    e = np.exp(-2.0 * np.abs(u))
    return 4.0 * e / (1.0 + e) ** 2


class LogCoshTrajectory:
    """Log-cosh smooth steps from p0 to pd, one per axis (Section IV-A, unified form above).

    p0, pd, v_bar, a_bar, zeta have one entry per axis (4 for alpha = [x, y, z, l]); v_bar, a_bar
    and zeta may also be scalars shared by all axes. An axis with pd == p0 stays constant.
    """

    def __init__(
        self,
        p0: ArrayLike,
        pd: ArrayLike,
        v_bar: ArrayLike,
        a_bar: ArrayLike,
        zeta: ArrayLike,
    ) -> None:
        self.p0 = as_vector(p0, "p0")
        n = self.p0.size
        self.pd = as_vector(pd, "pd", n)
        self.v_bar = as_vector(v_bar, "v_bar", n)
        self.a_bar = as_vector(a_bar, "a_bar", n)
        self.zeta = as_vector(zeta, "zeta", n)
        for name in ("v_bar", "a_bar", "zeta"):
            values = getattr(self, name)
            if np.any(values <= 0.0):
                raise TrajectoryError(f"{name}: must be > 0 (Section IV-A), got {values.tolist()}")
        self.delta = self.pd - self.p0
        self.direction = np.sign(self.delta)
        self.rho = 2.0 * self.a_bar / self.v_bar**2
        self.sigma = 2.0 * self.a_bar / self.v_bar
        self.width = np.abs(self.delta) * self.rho  # |D| rho, the shift between the two ln cosh

    @property
    def n_axes(self) -> int:
        return int(self.p0.size)

    @property
    def final(self) -> np.ndarray:
        """p_d."""
        return self.pd.copy()

    @property
    def initial(self) -> np.ndarray:
        """alpha_d(0), close to p0 but not equal to it for finite zeta."""
        return np.asarray(self.sample(np.zeros(1)).pos[0])

    @property
    def center_time(self) -> np.ndarray:
        """Time of peak speed per axis, (zeta + |D| rho / 2) / sigma."""
        return (self.zeta + 0.5 * self.width) / self.sigma

    @property
    def jerk_bound(self) -> np.ndarray:
        """Analytic bound j_bar = 8/(3 sqrt 3) a_bar sigma on |jerk| per axis."""
        return JERK_FACTOR * self.a_bar * self.sigma

    def _arguments(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = self.sigma * t[:, None] - self.zeta
        return a, a - self.width

    def distance_to_go(self, t: ArrayLike) -> np.ndarray:
        """|p_d - alpha_d(t)| per axis, accurate to relative precision however small it is.

        |D|/2 - s(t) rearranged exactly as [2 clip(-b, 0, |D| rho) + L(b) - L(a)] / (2 rho) with
        L(u) = log1p(exp(-2|u|)), so no two large numbers are subtracted.
        """
        a, b = self._arguments(as_time_array(t))
        linear = 2.0 * np.clip(-b, 0.0, self.width)
        return (linear + _log1p_exp2(b) - _log1p_exp2(a)) / (2.0 * self.rho)

    def sample(self, t: ArrayLike) -> TrajectorySample:
        """Position and derivatives up to snap at times t, each of shape (len(t), n_axes)."""
        t_arr = as_time_array(t)
        a, b = self._arguments(t_arr)
        sgn = self.direction
        pos = self.pd - sgn * self.distance_to_go(t_arr)
        ta, tb = np.tanh(a), np.tanh(b)
        sa, sb = _sech2(a), _sech2(b)
        vel = sgn * 0.5 * self.v_bar * (ta - tb)
        acc = sgn * self.a_bar * (sa - sb)
        jerk = sgn * self.a_bar * self.sigma * (2.0 * sb * tb - 2.0 * sa * ta)
        snap = (
            sgn
            * self.a_bar
            * self.sigma**2
            * (2.0 * sb * (3.0 * sb - 2.0) - 2.0 * sa * (3.0 * sa - 2.0))
        )
        return TrajectorySample(pos=pos, vel=vel, acc=acc, jerk=jerk, snap=snap)

    def settle_time(self, tol: float) -> float:
        """Time after which every axis is within tol of p_d and its speed is below tol.

        Per axis the speed peaks at `center_time` and the distance to go decreases throughout,
        so the answer is found by bisection on a monotone predicate; the slowest axis wins.
        """
        if not tol > 0.0:
            raise TrajectoryError(f"settle_time: tol must be > 0, got {tol}")
        return max(self._settle_axis(i, tol) for i in range(self.n_axes))

    def _settled(self, i: int, t: float, tol: float) -> tuple[bool, bool]:
        """(distance to go <= tol, speed <= tol) for axis i at time t."""
        t_arr = np.array([t])
        near = float(self.distance_to_go(t_arr)[0, i]) <= tol
        slow = abs(float(self.sample(t_arr).vel[0, i])) <= tol
        return near, slow

    def _settle_axis(self, i: int, tol: float) -> float:
        if self.delta[i] == 0.0:
            return 0.0
        t_peak = max(float(self.center_time[i]), 0.0)
        near, slow = self._settled(i, t_peak, tol)
        if near and slow:
            # Before the peak the speed is lower still: only the distance to go matters.
            if self._settled(i, 0.0, tol)[0]:
                return 0.0
            lo, hi = 0.0, t_peak

            def done(t: float) -> bool:
                return self._settled(i, t, tol)[0]

        else:
            step = 1.0 / float(self.sigma[i])
            lo, hi = t_peak, t_peak + step

            def done(t: float) -> bool:
                return all(self._settled(i, t, tol))

            for _ in range(_MAX_BRACKET_DOUBLINGS):
                if done(hi):
                    break
                lo, step = hi, 2.0 * step
                hi = t_peak + step
            else:
                raise TrajectoryError(f"settle_time: tol = {tol} is not reached on axis {i}")
        for _ in range(_MAX_BISECTIONS):
            mid = 0.5 * (lo + hi)
            if mid <= lo or mid >= hi:
                break
            if done(mid):
                hi = mid
            else:
                lo = mid
        return hi
