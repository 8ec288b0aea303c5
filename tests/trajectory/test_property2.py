"""Property 2 check and the Exp I-T2 composite trajectory."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import ArrayLike

from hil.trajectory import (
    CompositeTrajectory,
    LogCoshTrajectory,
    MinSnapTrajectory,
    TrajectoryError,
    check_property2,
    exp1_t2_trajectory,
)
from hil.trajectory.composite import (
    EXP1_T2_A_BAR_ZL,
    EXP1_T2_P0,
    EXP1_T2_PD,
    EXP1_T2_V_BAR_ZL,
    EXP1_T2_WAYPOINTS_XY,
)

# Simulation I (Section IV-A).
P0 = np.array([0.0, 0.0, 4.0, 0.7])
PD = np.array([2.0, 3.0, 2.0, 1.8])
V_BAR = np.array([0.6, 0.7, 0.6, 0.3])
A_BAR = np.array([0.55, 0.65, 0.55, 0.25])
# Exp I-T2 bounds: x-y from Exp I-T1 (the paper gives none for the min-snap curve), z-l printed.
V_BAR_T2 = np.array([0.65, 0.90, *EXP1_T2_V_BAR_ZL])
A_BAR_T2 = np.array([0.60, 0.85, *EXP1_T2_A_BAR_ZL])


def sim1() -> LogCoshTrajectory:
    return LogCoshTrajectory(P0, PD, V_BAR, A_BAR, 2.0)


def test_simulation_i_satisfies_property_2() -> None:
    traj = sim1()
    report = check_property2(traj, 20.0, V_BAR, A_BAR, j_bar=traj.jerk_bound)
    assert np.all(report.max_abs_vel <= V_BAR)
    assert np.all(report.max_abs_acc <= A_BAR)
    assert np.all(report.max_abs_jerk <= traj.jerk_bound)
    np.testing.assert_allclose(report.max_abs_vel, V_BAR * np.tanh(0.5 * traj.width), rtol=1e-6)
    assert report.min_l_dot >= 0.0
    assert np.all(report.final_error < 1e-3)


def test_reel_in_cable_is_rejected() -> None:
    pd = PD.copy()
    pd[3] = 0.4  # below l_0 = 0.7: the cable is wound in
    traj = LogCoshTrajectory(P0, pd, V_BAR, A_BAR, 2.0)
    with pytest.raises(TrajectoryError, match=r"l_d_dot < 0 \(reel-in\) reaches -0\.\d+ m/s at t="):
        check_property2(traj, 20.0, V_BAR, A_BAR)


def test_a_bound_tighter_than_the_trajectory_is_reported_with_axis_value_and_time() -> None:
    a_bar = A_BAR.copy()
    a_bar[2] = 0.5  # z was designed for 0.55
    with pytest.raises(TrajectoryError) as info:
        check_property2(sim1(), 20.0, V_BAR, a_bar)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("Property 2 broken: |z_d_ddot| reaches 0.55 m/s^2 at t=")
    assert message.endswith("above a_bar_z = 0.5 m/s^2")


def test_jerk_bound_is_checked_when_given() -> None:
    traj = sim1()
    with pytest.raises(TrajectoryError, match=r"\|y_d\^\(3\)\| reaches .* above j_bar_y"):
        check_property2(traj, 20.0, V_BAR, A_BAR, j_bar=[10.0, 0.5, 10.0, 10.0])


def test_not_converged_by_t_end_is_rejected() -> None:
    with pytest.raises(
        TrajectoryError, match=r"y_d does not converge to p_d_y = 3 m by t_end = 3.000 s"
    ):
        check_property2(sim1(), 3.0, V_BAR, A_BAR)
    with pytest.raises(TrajectoryError, match="does not converge"):
        check_property2(sim1(), 20.0, V_BAR, A_BAR, p_d=[2.0, 3.0, 2.0, 1.9])


@pytest.mark.parametrize(
    ("v_bar", "a_bar", "match"),
    [
        ([0.6, 0.0, 0.6, 0.3], A_BAR, "v_bar_y must be > 0"),
        (V_BAR, [0.55, 0.65, 0.55, -0.25], "a_bar_l must be > 0"),
        (V_BAR[:3], A_BAR, "v_bar: expected 4"),
    ],
)
def test_bounds_must_be_positive(v_bar: ArrayLike, a_bar: ArrayLike, match: str) -> None:
    with pytest.raises(TrajectoryError, match=match):
        check_property2(sim1(), 20.0, v_bar, a_bar)


def test_exp1_t2_composite_stacks_min_snap_xy_and_log_cosh_zl() -> None:
    traj = exp1_t2_trajectory()
    np.testing.assert_allclose(traj.final, EXP1_T2_PD)
    np.testing.assert_allclose(traj.initial[:2], EXP1_T2_P0[:2], atol=1e-12)
    np.testing.assert_allclose(traj.initial[2:], EXP1_T2_P0[2:], atol=5e-3)
    t = np.linspace(-1.0, 20.0, 2101)
    s = traj.sample(t)
    xy, zl = traj.xy.sample(t), traj.zl.sample(t)
    for name in ("pos", "vel", "acc", "jerk", "snap"):
        np.testing.assert_array_equal(getattr(s, name)[:, :2], getattr(xy, name))
        np.testing.assert_array_equal(getattr(s, name)[:, 2:], getattr(zl, name))
    assert traj.settle_time(1e-3) == max(traj.xy.settle_time(1e-3), traj.zl.settle_time(1e-3))
    assert isinstance(traj.xy, MinSnapTrajectory)
    np.testing.assert_allclose(traj.xy.sample(traj.xy.knots).pos, EXP1_T2_WAYPOINTS_XY, atol=1e-10)


def test_exp1_t2_satisfies_property_2_at_the_default_timing() -> None:
    traj = exp1_t2_trajectory()
    report = check_property2(traj, 20.0, V_BAR_T2, A_BAR_T2)
    assert np.all(report.max_abs_vel[2:] <= EXP1_T2_V_BAR_ZL)


def test_too_fast_min_snap_allocation_breaks_property_2() -> None:
    traj = exp1_t2_trajectory(mean_speed=0.6)  # peaks near 1.1 m/s
    with pytest.raises(TrajectoryError, match=r"Property 2 broken: \|[xy]_d_dot\| reaches"):
        check_property2(traj, 20.0, V_BAR_T2, A_BAR_T2)
    # Slowed down, the same waypoints pass.
    check_property2(exp1_t2_trajectory(mean_speed=0.3), 20.0, V_BAR_T2, A_BAR_T2)


def test_composite_rejects_parts_of_the_wrong_size() -> None:
    xy = MinSnapTrajectory(EXP1_T2_WAYPOINTS_XY, mean_speed=0.25)
    with pytest.raises(TrajectoryError, match="zl: expected a 2-axis"):
        CompositeTrajectory(xy, sim1())
