"""The rotor model (hil.model.rotors): allocation against an independent moment sum, the hover
calibration, the thrust-change ratio of the paper's mapping on the real curve, the exact lag,
and the same rotors in the simulator and in the bench's PX4 stand-in."""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import numpy as np
import pytest

from drivers.px4.mapping import Px4Mapping
from hil.emulator.px4 import InnerLoop, RateGains
from hil.model import rotors
from hil.model.params import ParamError
from hil.model.rotors import RotorParams
from hil.model.state import IX
from hil.scenario import Scenario
from hil.scenario.loader import scenario_from_dict
from hil.sim import RunStatus, simulate
from tests.conftest import scenario

G_S = (1.74 + 0.103) * 9.8


def test_allocation_is_the_moment_sum_of_the_four_thrusts() -> None:
    """B from r x F of thrust along -z at each motor (FRD) plus the rotors' drag torque."""
    ro = RotorParams()
    rng = np.random.default_rng(4)
    T = rng.uniform(1.0, 8.0, 4)
    expected = np.zeros(4)
    for (x, y), t_i, spin in zip(ro.positions_frd(), T, (1.0, 1.0, -1.0, -1.0), strict=True):
        force = np.array([0.0, 0.0, -t_i])
        moment = np.cross(np.array([x, y, 0.0]), force)
        expected += np.array([t_i, moment[0], moment[1], spin * ro.km * t_i])
    w = np.empty(4)
    rotors.wrench(T, ro.allocation(), w)
    np.testing.assert_allclose(w, expected, rtol=1e-12, atol=1e-12)


def test_allocate_then_wrench_gives_the_demand_back_unless_a_motor_saturates() -> None:
    ro = RotorParams()
    B = ro.allocation()
    B_inv = np.linalg.inv(B)
    T_max = ro.motor_thrust_max(G_S, 0.56)
    rng = np.random.default_rng(0)
    out, w = np.empty(4), np.empty(4)
    for _ in range(200):
        f = rng.uniform(0.5, 1.5) * G_S
        tau = rng.normal(0.0, 0.2, 3) * np.array([1.0, 1.0, 0.05])
        saturated = rotors.allocate(f, tau[0], tau[1], tau[2], B_inv, T_max, out)
        assert np.all(out >= 0.0) and np.all(out <= T_max)
        rotors.wrench(out, B, w)
        if not saturated:
            np.testing.assert_allclose(w, [f, *tau], rtol=1e-10, atol=1e-12)
    assert rotors.allocate(4.5 * T_max, 0.0, 0.0, 0.0, B_inv, T_max, out)  # beyond full
    assert np.all(out == T_max)


@pytest.mark.parametrize("a", [0.0, 0.3, 1.0])
def test_the_real_curve_holds_the_vehicle_at_the_hover_throttle(a: float) -> None:
    ro = RotorParams(thrust_curve=a)
    T_max = ro.motor_thrust_max(G_S, 0.56)
    target = np.empty(4)
    rotors.real_thrusts(np.full(4, 0.56 * T_max), T_max, a, 0.0, target)
    assert target.sum() == pytest.approx(G_S, rel=1e-12)
    assert rotors.thrust_of_output(1.0, a) == 1.0 and rotors.thrust_of_output(0.0, a) == 0.0


@pytest.mark.parametrize("a", [0.0, 0.5, 1.0])
def test_a_thrust_change_asked_by_the_papers_mapping_comes_out_scaled(a: float) -> None:
    """df_real / df_asked = 0.2 c'(u_h) / c(u_h), by a finite difference of the whole chain
    (mapping, collective, allocation, curve) against the derivative of c."""
    mapping = Px4Mapping(G_S)
    ro = RotorParams(thrust_curve=a)
    T_max = ro.motor_thrust_max(G_S, mapping.u_h)
    B_inv = np.linalg.inv(ro.allocation())
    demand, target = np.empty(4), np.empty(4)

    def real_f(f_asked: float) -> float:
        u = mapping.throttle(f_asked)
        rotors.allocate(4.0 * T_max * u, 0.0, 0.0, 0.0, B_inv, T_max, demand)
        rotors.real_thrusts(demand, T_max, a, 0.0, target)
        return float(target.sum())

    df = 1e-4 * G_S
    ratio = (real_f(G_S + df) - real_f(G_S - df)) / (2 * df)
    u_h = mapping.u_h
    c = (1 - a) * u_h + a * u_h**2
    dc = (1 - a) + 2 * a * u_h
    assert ratio == pytest.approx(0.2 * dc / c, rel=1e-6)
    assert ratio < 1.0  # the paper's k_f asks for more than any curve through zero gives


def test_lag_is_the_exact_first_order_response() -> None:
    T = np.zeros(4)
    target = np.array([1.0, 2.0, 3.0, 4.0])
    dt, tau = 0.001, 0.03
    for _ in range(50):
        rotors.lag_step(T, target, dt, tau)
    np.testing.assert_allclose(T, target * (1.0 - math.exp(-0.05 / tau)), rtol=1e-12)
    rotors.lag_step(T, target, dt, 0.0)
    np.testing.assert_array_equal(T, target)


def test_bad_rotor_values_name_the_key() -> None:
    raw = copy.deepcopy(scenario("exp1_t1").raw)
    raw["rotors"] = {"enabled": True, "thrust_curve": 1.5}
    with pytest.raises(ParamError, match=r"rotors.*thrust_curve.*\[0, 1\]"):
        scenario_from_dict(raw, "bad")
    raw["rotors"] = {"enabled": True, "motor_lag": 0.02}
    with pytest.raises(ParamError, match="rotors: unknown key 'motor_lag'"):
        scenario_from_dict(raw, "bad")


def with_rotors(name: str, **rotor_values: object) -> Scenario:
    """The bundled scenario with only the rotor model (these values) on: no winch model."""
    raw = copy.deepcopy(scenario(name).raw)
    raw["rotors"] = {"enabled": True, **rotor_values}
    raw["winch"] = {"enabled": False}
    return scenario_from_dict(raw, f"{name}-rotors")


def test_a_hover_with_the_rotor_model_stays_in_equilibrium() -> None:
    """The reference held at its start: the calibrated curve and spun-up motors hold the
    vehicle where it is (the rotor model adds no force of its own at hover)."""
    raw = copy.deepcopy(scenario("exp1_t1").raw)
    raw["trajectory"]["pd"] = raw["trajectory"]["p0"]
    raw["rotors"] = {"enabled": True, "thrust_curve": 0.4}
    raw["winch"] = {"enabled": False}  # its Goal Current steps move the cable a little
    raw["scenario"]["duration_s"] = 3.0
    result = simulate(scenario_from_dict(raw, "hover"), "pd")
    assert result.status is RunStatus.COMPLETE
    drift = result.final_state[IX : IX + 3] - np.asarray(raw["trajectory"]["p0"][0:3])
    assert np.max(np.abs(drift)) < 1e-9


def test_the_rotor_model_changes_the_flight_and_counts_saturations() -> None:
    plain = simulate(scenario("exp1_t1"), "pd")
    real = simulate(with_rotors("exp1_t1"), "pd")
    assert real.status is RunStatus.COMPLETE
    e_z_plain = np.max(np.abs(plain.columns["z"] - plain.columns["z_d"]))
    e_z_real = np.max(np.abs(real.columns["z"] - real.columns["z_d"]))
    assert e_z_real > 1.3 * e_z_plain  # a weaker, slower thrust response
    raw = copy.deepcopy(scenario("exp1_t1").raw)
    raw["rotors"] = {"enabled": True, "thrust_curve": 0.3}
    raw["winch"] = {"enabled": False}
    raw["px4"] = {"u_h": 0.9}
    starved = simulate(scenario_from_dict(raw, "starved"), "pd")
    assert starved.counts.get("rotor_saturation", 0) > 0
    first = next(e for e in starved.events if e.kind == "rotor_saturation")
    assert "full thrust" in first.detail


def test_the_stand_in_settles_to_the_curve_the_simulator_flies() -> None:
    """The bench's PX4 inner loop with the rotor model: a held throttle settles to the thrust
    of the curve, 4 T_max c(u) (hover exact at u_h), as the simulator's kernel computes it."""
    mapping = Px4Mapping(G_S)
    ro = RotorParams(enabled=True, thrust_curve=0.6, motor_tau_s=0.02)
    inner = InnerLoop(mapping, ro, RateGains(), (0.0123, 0.0123, 0.0224))
    T_max = ro.motor_thrust_max(G_S, mapping.u_h)
    for u in (mapping.u_h, 0.7):
        f = 0.0
        for _ in range(1000):
            f, _tau = inner.update(0.001, u, np.zeros(3), np.zeros(3), True)
        assert f == pytest.approx(4 * T_max * rotors.thrust_of_output(u, 0.6), rel=1e-9)
    assert f < mapping.thrust(0.7)  # the paper's mapping, which the stand-in flies without it


def test_px4_inverting_the_motors_curve_flies_as_linear_motors() -> None:
    """PX4's THR_MDL_FAC equal to the motors' curve linearises them: the flight is the one of
    linear motors (a = 0) to rounding, by a different path (curve, inverse, T_max)."""
    linear = simulate(with_rotors("exp1_t1", thrust_curve=0.0, px4_thrust_model=0.0), "pd")
    matched = simulate(with_rotors("exp1_t1", thrust_curve=0.8, px4_thrust_model=0.8), "pd")
    for name in ("x", "z", "theta_x", "f"):
        np.testing.assert_allclose(matched.columns[name], linear.columns[name], atol=1e-7)
    unmatched = simulate(with_rotors("exp1_t1", thrust_curve=0.8), "pd")
    assert np.max(np.abs(unmatched.columns["z"] - linear.columns["z"])) > 1e-3


def test_the_rate_loop_carries_the_baselines_that_raw_torques_saturate() -> None:
    """Quadratic motors under PX4's default thrust model, (19) with its rate feed-forward: the
    LQR baseline's start-up torques (up to 3 N m) sent straight to the allocation saturate the
    motors and end the flight at the swing limit; through the paper's rate mapping and PX4's
    rate loop it completes."""

    def quadratic(rate_loop: bool) -> Scenario:
        sc = with_rotors("exp1_t1", thrust_curve=1.0, rate_loop=rate_loop)
        return replace(sc, attitude=replace(sc.attitude, rate_feedforward=True))

    raw_torque = simulate(quadratic(False), "lqr")
    assert raw_torque.status is RunStatus.LIMIT and raw_torque.t_end < 1.0
    assert raw_torque.counts["rotor_saturation"] > 20  # plant intervals with a motor clipped
    through_rates = simulate(quadratic(True), "lqr")
    assert through_rates.status is RunStatus.COMPLETE
