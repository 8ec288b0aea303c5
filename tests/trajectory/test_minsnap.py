"""Minimum-snap curves: waypoints, continuity, rest, optimality, time allocation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.trajectory import (
    MinSnapTrajectory,
    TrajectoryError,
    allocate_segment_times,
    min_snap_coefficients,
)

# Exp I-T2 x-y waypoints (Section IV-C).
WAYPOINTS = np.array([[0.0, 0.0], [1.0, 1.0], [0.5, 2.0], [1.0, 2.5]])
TIMES = np.array([4.0, 3.0, 2.5])

GAUSS_X, GAUSS_W = np.polynomial.legendre.leggauss(8)
TAU_Q, W_Q = 0.5 * (GAUSS_X + 1.0), 0.5 * GAUSS_W  # exact on [0, 1] up to degree 15


def random_curve() -> MinSnapTrajectory:
    rng = np.random.default_rng(7)
    waypoints = rng.uniform(-3.0, 3.0, size=(9, 3))
    times = rng.uniform(0.3, 6.0, size=8)
    return MinSnapTrajectory(waypoints, times, t0=-1.25)


CURVES = {
    "exp1_t2": lambda: MinSnapTrajectory(WAYPOINTS, TIMES),
    "offset": lambda: MinSnapTrajectory(WAYPOINTS, mean_speed=0.3, t0=2.5),
    "random_3d": random_curve,
}


@pytest.fixture(params=sorted(CURVES))
def curve(request: pytest.FixtureRequest) -> MinSnapTrajectory:
    return CURVES[request.param]()


def test_passes_through_every_waypoint_at_its_knot(curve: MinSnapTrajectory) -> None:
    np.testing.assert_allclose(curve.sample(curve.knots).pos, curve.waypoints, atol=1e-10)
    np.testing.assert_allclose(curve.final, curve.waypoints[-1])


def test_derivatives_0_to_6_are_continuous_at_interior_waypoints(
    curve: MinSnapTrajectory,
) -> None:
    jumps_7 = []
    for j in range(1, curve.n_segments):
        for order in range(8):
            left = curve.segment_derivative(j - 1, curve.segment_times[j - 1], order)[0]
            right = curve.segment_derivative(j, 0.0, order)[0]
            if order <= 6:
                scale = max(1.0, float(np.abs(left).max()))
                np.testing.assert_allclose(left, right, rtol=0, atol=1e-8 * scale)
            else:
                jumps_7.append(float(np.abs(left - right).max()))
    # Only the 7th derivative jumps: the check above is not vacuous.
    assert max(jumps_7) > 1e-3


def test_at_rest_at_both_ends_and_held_outside(curve: MinSnapTrajectory) -> None:
    for order in (1, 2, 3):
        ends = curve.derivative(np.array([curve.t0, curve.t_end]), order)
        np.testing.assert_allclose(ends, 0.0, atol=1e-10)
    outside = np.array([curve.t0 - 100.0, curve.t0 - 1e-9, curve.t_end + 1e-9, curve.t_end + 1e3])
    s = curve.sample(outside)
    np.testing.assert_array_equal(s.pos[:2], curve.waypoints[[0, 0]])
    np.testing.assert_array_equal(s.pos[2:], curve.waypoints[[-1, -1]])
    for values in (s.vel, s.acc, s.jerk, s.snap):
        np.testing.assert_array_equal(values, 0.0)


def test_derivatives_agree_with_finite_differences(curve: MinSnapTrajectory) -> None:
    frac = np.linspace(0.02, 0.98, 25)
    t = (curve.knots[:-1, None] + frac[None, :] * curve.segment_times[:, None]).ravel()
    h = 1e-5
    for order in range(6):
        fd = (curve.derivative(t + h, order) - curve.derivative(t - h, order)) / (2 * h)
        exact = curve.derivative(t, order + 1)
        scale = max(1.0, float(np.abs(exact).max()))
        np.testing.assert_allclose(fd, exact, rtol=0, atol=1e-7 * scale, err_msg=str(order))
    s = curve.sample(t)
    for name, order in (("pos", 0), ("vel", 1), ("acc", 2), ("jerk", 3), ("snap", 4)):
        np.testing.assert_array_equal(getattr(s, name), curve.derivative(t, order))


def test_single_segment_is_the_classic_rest_to_rest_polynomial() -> None:
    start, end = np.array([1.0, -2.0, 0.5]), np.array([3.0, 1.0, -0.5])
    curve = MinSnapTrajectory([start, end], [2.0])
    tau = np.linspace(0.0, 1.0, 51)
    shape = 35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7
    expected = start + shape[:, None] * (end - start)
    np.testing.assert_allclose(curve.sample(2.0 * tau).pos, expected, atol=1e-12)


def test_snap_cost_equals_quadrature_of_the_sampled_snap(curve: MinSnapTrajectory) -> None:
    total = 0.0
    for i in range(curve.n_segments):
        t = curve.knots[i] + TAU_Q * curve.segment_times[i]
        snap = curve.derivative(t, 4)
        total += curve.segment_times[i] * float(W_Q @ np.sum(snap**2, axis=1))
    np.testing.assert_allclose(curve.snap_cost(), total, rtol=1e-10)


def _hermite_cost(times: np.ndarray, knot_derivs: np.ndarray) -> float:
    """Integrated squared snap of the piecewise 7th-order Hermite curve that takes the given
    derivatives 0..3 (knot_derivs[r, knot, dim]) at every knot. Independent of the module."""
    n_coeff = 8

    def row(order: int, tau: float) -> list[float]:
        return [
            math.perm(k, order) * tau ** (k - order) if k >= order else 0.0 for k in range(n_coeff)
        ]

    rows = np.array([row(r, 0.0) for r in range(4)] + [row(r, 1.0) for r in range(4)])
    snap_rows = np.array([row(4, tau) for tau in TAU_Q])
    total = 0.0
    for i, duration in enumerate(times):
        scale = duration ** np.arange(4)[:, None]
        rhs = np.vstack([knot_derivs[:, i] * scale, knot_derivs[:, i + 1] * scale])
        coeffs = np.linalg.solve(rows, rhs)
        snap = snap_rows @ coeffs / duration**4
        total += duration * float(W_Q @ np.sum(snap**2, axis=1))
    return total


def test_lower_snap_than_alternatives_through_the_same_knots(curve: MinSnapTrajectory) -> None:
    derivs = np.stack([curve.derivative(curve.knots, r) for r in range(4)])
    cost_opt = _hermite_cost(curve.segment_times, derivs)
    # The optimum is itself the Hermite curve of its own knot derivatives.
    np.testing.assert_allclose(cost_opt, curve.snap_cost(), rtol=1e-9)
    rng = np.random.default_rng(3)
    for _ in range(5):
        direction = np.zeros_like(derivs)
        direction[1:, 1:-1] = rng.normal(size=direction[1:, 1:-1].shape)  # interior vel/acc/jerk
        eps = 0.05
        cost_plus = _hermite_cost(curve.segment_times, derivs + eps * direction)
        cost_minus = _hermite_cost(curve.segment_times, derivs - eps * direction)
        curvature = cost_plus + cost_minus - 2 * cost_opt
        assert cost_plus > cost_opt
        assert cost_minus > cost_opt
        # No first-order term: the gradient of the cost vanishes at the optimum.
        assert abs(cost_plus - cost_minus) <= 1e-6 * curvature


def test_mean_speed_allocation_is_proportional_to_segment_length() -> None:
    lengths = np.linalg.norm(np.diff(WAYPOINTS, axis=0), axis=1)
    times = allocate_segment_times(WAYPOINTS, 0.25)
    np.testing.assert_allclose(times, lengths / 0.25)
    curve = MinSnapTrajectory(WAYPOINTS, mean_speed=0.25, t0=1.0)
    np.testing.assert_allclose(curve.t_end, 1.0 + lengths.sum() / 0.25)
    np.testing.assert_allclose(curve.knots, 1.0 + np.concatenate([[0.0], np.cumsum(times)]))


def test_coefficients_do_not_depend_on_the_start_time() -> None:
    a = MinSnapTrajectory(WAYPOINTS, TIMES).coefficients
    b = MinSnapTrajectory(WAYPOINTS, TIMES, t0=5.0).coefficients
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(min_snap_coefficients(WAYPOINTS, TIMES), a)


def test_settle_time_is_where_the_curve_stays_near_the_end(curve: MinSnapTrajectory) -> None:
    tol = 1e-3
    t_settle = curve.settle_time(tol)
    assert curve.t0 < t_settle <= curve.t_end
    after = curve.sample(np.linspace(t_settle, curve.t_end + 1.0, 4001))
    assert np.all(np.abs(after.pos - curve.final) <= tol * (1 + 1e-9))
    assert np.all(np.abs(after.vel) <= tol * (1 + 1e-9))
    before = curve.sample(t_settle - 1e-6)
    assert max(np.abs(before.pos - curve.final).max(), np.abs(before.vel).max()) > tol


def test_bad_inputs_raise_a_value_error() -> None:
    with pytest.raises(TrajectoryError, match="exactly one"):
        MinSnapTrajectory(WAYPOINTS)
    with pytest.raises(TrajectoryError, match="exactly one"):
        MinSnapTrajectory(WAYPOINTS, TIMES, mean_speed=0.3)
    with pytest.raises(TrajectoryError, match="segment_times"):
        MinSnapTrajectory(WAYPOINTS, [1.0, 2.0])
    with pytest.raises(TrajectoryError, match="segment_times"):
        MinSnapTrajectory(WAYPOINTS, [1.0, 0.0, 2.0])
    with pytest.raises(ValueError, match="coincide"):
        MinSnapTrajectory([[0.0, 0.0], [1.0, 1.0], [1.0, 1.0]], mean_speed=0.3)
    with pytest.raises(TrajectoryError, match="waypoints"):
        MinSnapTrajectory([[0.0, 0.0]], [1.0])
