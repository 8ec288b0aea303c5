"""Log-cosh smooth step of Section IV-A: derivatives, bounds, printed forms, numerics."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import simpson

from hil.trajectory import LogCoshTrajectory, TrajectoryError, log_cosh

# Simulation I (Section IV-A).
P0 = np.array([0.0, 0.0, 4.0, 0.7])
PD = np.array([2.0, 3.0, 2.0, 1.8])
V_BAR = np.array([0.6, 0.7, 0.6, 0.3])
A_BAR = np.array([0.55, 0.65, 0.55, 0.25])
ZETA = 2.0


def sim1() -> LogCoshTrajectory:
    return LogCoshTrajectory(P0, PD, V_BAR, A_BAR, ZETA)


def printed_x_form(t: np.ndarray, k0: float, pdk: float, v: float, a: float, zeta: float):
    """x_d, y_d, l_d exactly as printed in Section IV-A (naive cosh)."""
    rho, sigma = 2 * a / v**2, 2 * a / v
    num = np.cosh(sigma * t - zeta)
    den = np.cosh(sigma * t - zeta - (pdk - k0) * rho)
    return (pdk + k0) / 2 + np.log(num / den) / (2 * rho)


def printed_z_form(t: np.ndarray, k0: float, pdk: float, v: float, a: float, zeta: float):
    """z_d exactly as printed in Section IV-A (naive cosh)."""
    rho, sigma = 2 * a / v**2, 2 * a / v
    num = np.cosh(sigma * t - zeta - abs(pdk - k0) * rho)
    den = np.cosh(sigma * t - zeta)
    return (pdk + k0) / 2 + np.log(num / den) / (2 * rho)


def test_log_cosh_matches_naive_form_and_stays_finite_for_huge_arguments() -> None:
    u = np.linspace(-40.0, 40.0, 801)
    np.testing.assert_allclose(log_cosh(u), np.log(np.cosh(u)), rtol=1e-14, atol=1e-15)
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        big = np.array([-1e300, -1e6, 1e6, 1e300])
        np.testing.assert_array_equal(log_cosh(big), np.abs(big) - np.log(2.0))


@pytest.mark.parametrize(
    ("p0", "pd"),
    [
        (P0, PD),  # Simulation I, with z decreasing
        (np.array([1.0, -0.5, 1.2, 0.9]), np.array([-1.0, -0.5, 1.8, 0.3])),  # y constant
    ],
)
def test_derivatives_agree_with_finite_differences(p0: np.ndarray, pd: np.ndarray) -> None:
    traj = LogCoshTrajectory(p0, pd, V_BAR, A_BAR, ZETA)
    t = np.linspace(0.0, 15.0, 601)
    h = 1e-5
    plus, minus, mid = traj.sample(t + h), traj.sample(t - h), traj.sample(t)
    for lower, upper in (("pos", "vel"), ("vel", "acc"), ("acc", "jerk"), ("jerk", "snap")):
        fd = (getattr(plus, lower) - getattr(minus, lower)) / (2 * h)
        exact = getattr(mid, upper)
        scale = max(1.0, float(np.abs(exact).max()))
        np.testing.assert_allclose(fd, exact, rtol=0, atol=2e-8 * scale, err_msg=upper)


def test_velocity_integrates_to_the_displacement() -> None:
    traj = sim1()
    t = np.linspace(0.0, 40.0, 20001)
    moved = simpson(traj.sample(t).vel, x=t, axis=0)
    s = traj.sample(np.array([0.0, 40.0])).pos
    np.testing.assert_allclose(moved, s[1] - s[0], atol=1e-9)


def test_bounds_hold_for_simulation_i() -> None:
    traj = sim1()
    s = traj.sample(np.linspace(0.0, 30.0, 30001))
    assert np.all(np.abs(s.vel).max(axis=0) <= V_BAR)
    assert np.all(np.abs(s.acc).max(axis=0) <= A_BAR)
    assert np.all(np.abs(s.jerk).max(axis=0) <= traj.jerk_bound)
    # Peak speed is v_bar * tanh(|D| rho / 2), reached at center_time.
    peak = traj.sample(traj.center_time).vel
    expected = V_BAR * np.tanh(0.5 * traj.width)
    np.testing.assert_allclose(np.abs(np.diag(peak)), expected, rtol=1e-12)


def test_bounds_are_nearly_reached_on_a_long_move() -> None:
    p0 = np.zeros(4)
    pd = np.array([20.0, -30.0, 15.0, 9.0])
    traj = LogCoshTrajectory(p0, pd, V_BAR, A_BAR, ZETA)
    s = traj.sample(np.linspace(0.0, 80.0, 80001))
    max_vel, max_acc = np.abs(s.vel).max(axis=0), np.abs(s.acc).max(axis=0)
    assert np.all(max_vel <= V_BAR)
    assert np.all(max_acc <= A_BAR)
    assert np.all(max_vel >= 0.999 * V_BAR)
    assert np.all(max_acc >= 0.999 * A_BAR)
    assert np.all(np.abs(s.jerk).max(axis=0) <= traj.jerk_bound)


def test_jerk_bound_is_reached_for_the_worst_step_width() -> None:
    # |h(b) - h(a)| peaks at 8/(3 sqrt 3) when |D| rho = 2 atanh(1/sqrt 3).
    width = 2 * np.arctanh(1 / np.sqrt(3))
    rho = 2 * A_BAR[0] / V_BAR[0] ** 2
    traj = LogCoshTrajectory([0.0], [width / rho], V_BAR[0], A_BAR[0], ZETA)
    s = traj.sample(np.linspace(0.0, 10.0, 100001))
    np.testing.assert_allclose(np.abs(s.jerk).max(), traj.jerk_bound[0], rtol=1e-6)


def test_no_overflow_or_nan_for_huge_times_and_zeta() -> None:
    t = np.array([-1e6, -1e3, 0.0, 1.0, 1e3, 1e6])
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        for zeta in (2.0, 1e3, 1e6):
            s = LogCoshTrajectory(P0, PD, V_BAR, A_BAR, zeta).sample(t)
            for values in (s.pos, s.vel, s.acc, s.jerk, s.snap):
                assert np.all(np.isfinite(values))
        s = LogCoshTrajectory(P0, PD, V_BAR, A_BAR, 1e6).sample(np.array([0.0]))
    np.testing.assert_allclose(s.pos[0], P0, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(s.vel[0], 0.0)


def test_endpoints_p0_long_before_and_pd_long_after() -> None:
    traj = sim1()
    s = traj.sample(np.array([-1e6, 1e6]))
    np.testing.assert_allclose(s.pos[0], P0, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(s.pos[1], PD)
    for values in (s.vel, s.acc, s.jerk, s.snap):
        np.testing.assert_array_equal(values, 0.0)
    np.testing.assert_array_equal(traj.final, PD)


def test_initial_value_is_close_to_p0_and_predicted_by_zeta() -> None:
    traj = sim1()
    initial = traj.initial
    np.testing.assert_array_equal(initial, traj.sample(0.0).pos[0])
    # alpha_d(0) - p0 = sign(D) [L(zeta) - L(zeta + |D| rho)] / (2 rho), L(u) = log1p(exp(-2u)).
    gap = (np.log1p(np.exp(-2 * ZETA)) - np.log1p(np.exp(-2 * (ZETA + traj.width)))) / (
        2 * traj.rho
    )
    np.testing.assert_allclose(initial - P0, np.sign(PD - P0) * gap, rtol=1e-10)
    assert np.all(np.abs(initial - P0) > 1e-3)  # zeta = 2 leaves a few mm
    far = LogCoshTrajectory(P0, PD, V_BAR, A_BAR, 20.0).initial
    np.testing.assert_allclose(far, P0, rtol=0, atol=1e-12)


def test_increasing_axes_equal_the_printed_x_form() -> None:
    traj = sim1()
    t = np.linspace(0.0, 20.0, 2001)
    pos = traj.sample(t).pos
    for i in (0, 1, 3):  # x, y, l increase in Simulation I
        printed = printed_x_form(t, P0[i], PD[i], V_BAR[i], A_BAR[i], ZETA)
        np.testing.assert_allclose(pos[:, i], printed, rtol=0, atol=1e-12)


def test_decreasing_z_equals_the_printed_z_form() -> None:
    traj = sim1()
    t = np.linspace(0.0, 20.0, 2001)
    printed = printed_z_form(t, P0[2], PD[2], V_BAR[2], A_BAR[2], ZETA)
    np.testing.assert_allclose(traj.sample(t).pos[:, 2], printed, rtol=0, atol=1e-12)


def test_zero_length_axis_is_constant() -> None:
    traj = LogCoshTrajectory([1.5, 0.0], [1.5, 1.0], 0.5, 0.5, 2.0)
    s = traj.sample(np.linspace(-5.0, 50.0, 101))
    np.testing.assert_array_equal(s.pos[:, 0], 1.5)
    for values in (s.vel, s.acc, s.jerk, s.snap):
        np.testing.assert_array_equal(values[:, 0], 0.0)


def _assert_settled_from(traj: LogCoshTrajectory, t_settle: float, tol: float) -> None:
    after = traj.sample(np.linspace(t_settle, t_settle + 60.0, 6001))
    assert np.all(np.abs(after.pos - traj.pd) <= tol * (1 + 1e-9))
    assert np.all(np.abs(after.vel) <= tol * (1 + 1e-9))
    if t_settle > 0.0:
        before = traj.sample(t_settle - 1e-6)
        worst = max(np.abs(before.pos - traj.pd).max(), np.abs(before.vel).max())
        assert worst > tol


@pytest.mark.parametrize("tol", [1e-2, 1e-3, 1e-9])
def test_settle_time_is_the_first_time_from_which_all_axes_stay_settled(tol: float) -> None:
    traj = sim1()
    t_settle = traj.settle_time(tol)
    _assert_settled_from(traj, t_settle, tol)


def test_settle_time_when_the_speed_never_exceeds_tol() -> None:
    traj = LogCoshTrajectory([0.0], [1.5e-3], 5e-4, 1e-4, 2.0)
    t_settle = traj.settle_time(1e-3)
    assert t_settle < traj.center_time[0]
    _assert_settled_from(traj, t_settle, 1e-3)
    assert LogCoshTrajectory([0.0], [1e-4], 0.5, 0.5, 2.0).settle_time(1e-3) == 0.0


def test_bad_parameters_raise_a_value_error() -> None:
    with pytest.raises(TrajectoryError, match="v_bar"):
        LogCoshTrajectory(P0, PD, [0.6, 0.0, 0.6, 0.3], A_BAR, ZETA)
    with pytest.raises(ValueError, match="pd: expected 4"):
        LogCoshTrajectory(P0, PD[:3], V_BAR, A_BAR, ZETA)
    with pytest.raises(TrajectoryError, match="tol"):
        sim1().settle_time(0.0)
