"""Offline resistance fit (analysis.fit): the vectorised model against the per-sample API, the
recovered coefficients of simulated flights against the scenario's plant, identifiability.

Flights: sim1_group2 and sim1_group3 with the motion-capture model on (0.5 mm per marker) and
recorded at 1 kHz. On both, all five coefficients are excited (RMS speeds 0.09 to 0.4 m/s, over
MIN_EXCITATION_SPEED); a hover flight (p0 == pd) excites none.
"""

from __future__ import annotations

import copy
from dataclasses import replace
from functools import cache

import numpy as np
import polars as pl
import pytest

from analysis.fit import (
    COEFFICIENTS,
    MIN_EXCITATION_SPEED,
    FitError,
    FitResult,
    applied_force,
    fit_resistance,
    generalized_coordinates,
    inertial_terms,
    regressor_batch,
    resistance_samples,
)
from hil.frames import q_from_markers, rotation_from_quat
from hil.model import dynamics as dyn
from hil.model.params import PlantParams
from hil.recording.schema import MEASUREMENT_COLUMNS
from hil.scenario import Scenario, idealised, load_scenario
from hil.scenario.loader import scenario_from_dict
from hil.sim import RunStatus, simulate

FLIGHTS = ("sim1_group2", "sim1_group3")
ACCURACY = 0.05  # relative error allowed on excited coefficients (noisy markers)
EXACT = 0.005  # relative error allowed on a noise-free recording


def _recorded(sc: Scenario) -> Scenario:
    """The scenario with the motion-capture noise model on, recorded at 1 kHz."""
    return replace(
        sc, sensor=replace(sc.sensor, enabled=True), sim=replace(sc.sim, record_hz=1000.0)
    )


def _truth(plant: PlantParams) -> dict[str, float]:
    return dict(zip(COEFFICIENTS, (*plant.d_alpha, plant.d_p), strict=True))


@cache
def _flight(name: str) -> tuple[Scenario, pl.DataFrame]:
    sc = _recorded(load_scenario(name))
    res = simulate(sc)
    assert res.status is RunStatus.COMPLETE, res.reason
    return sc, pl.DataFrame(res.columns)


@cache
def _fit(name: str) -> FitResult:
    sc, frame = _flight(name)
    return fit_resistance(frame, sc.model, rng=np.random.default_rng(1))


@cache
def _hover() -> tuple[Scenario, pl.DataFrame]:
    """sim1_group2 with p_d = p_0 (nothing to track), 10 s, markers on, 1 kHz."""
    raw = copy.deepcopy(load_scenario("sim1_group2").raw)
    raw["trajectory"]["pd"] = list(raw["trajectory"]["p0"])
    raw["scenario"]["duration_s"] = 10.0
    sc = _recorded(scenario_from_dict(raw))
    res = simulate(sc)
    assert res.status is RunStatus.COMPLETE, res.reason
    return sc, pl.DataFrame(res.columns)


def _random_states(n: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    q = np.column_stack(
        [
            rng.uniform(-3.0, 3.0, (n, 3)),
            rng.uniform(0.2, 4.0, n),
            rng.uniform(-1.3, 1.3, (n, 2)),
        ]
    )
    qdot = rng.normal(0.0, 1.0, (n, 6))
    force = np.column_stack(
        [rng.normal(0.0, 3.0, (n, 2)), rng.uniform(10, 40, n), -rng.uniform(1, 8, n)]
    )
    return q, qdot, force


# --- the vectorised model against hil.model.dynamics ------------------------------------------


def test_vectorised_terms_match_the_per_sample_api() -> None:
    rng = np.random.default_rng(11)
    params = PlantParams(M=1.7, m=0.55, d_alpha=(0.8, 0.9, 1.5, 0.6), d_p=0.4)
    q, qdot, _ = _random_states(200, rng)
    qddot = rng.normal(0.0, 2.0, (200, 6))
    wind = np.array([0.7, -0.4, 0.2])
    theta = np.array([*params.d_alpha, params.d_p])
    inertial = inertial_terms(q, qdot, qddot, params)
    Y = regressor_batch(q, qdot)
    Yw = regressor_batch(q, qdot, wind)
    for i in range(q.shape[0]):
        ref = (
            dyn.mass_matrix(q[i], params) @ qddot[i]
            + dyn.coriolis_matrix(q[i], qdot[i], params) @ qdot[i]
            + dyn.gravity_vector(q[i], params)
        )
        np.testing.assert_allclose(inertial[i], ref, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(Y[i], dyn.regressor(q[i], qdot[i]), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(Yw[i], dyn.regressor(q[i], qdot[i], wind), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(
            Yw[i] @ theta, dyn.resistance_force(q[i], qdot[i], params, wind), rtol=1e-9, atol=1e-9
        )


def test_resistance_samples_invert_the_outer_loop() -> None:
    """F_r from q_ddot = outer_loop_accel(q, q_dot, F) is resistance_force(q, q_dot)."""
    rng = np.random.default_rng(12)
    params = PlantParams(d_alpha=(0.8, 0.9, 1.5, 0.6), d_p=0.4)
    q, qdot, force = _random_states(200, rng)
    qddot = np.array([dyn.outer_loop_accel(q[i], qdot[i], force[i], params) for i in range(200)])
    Fr = resistance_samples(q, qdot, qddot, force, params)
    ref = np.array([dyn.resistance_force(q[i], qdot[i], params) for i in range(200)])
    np.testing.assert_allclose(Fr, ref, rtol=1e-9, atol=1e-9)


def test_coordinates_and_thrust_match_the_sensor_and_frames_modules() -> None:
    rng = np.random.default_rng(13)
    quad = rng.normal(0.0, 2.0, (50, 3))
    q_true, _, _ = _random_states(50, rng)
    pay = quad + q_true[:, 3:4] * np.column_stack(
        [
            np.sin(q_true[:, 4]) * np.cos(q_true[:, 5]),
            np.sin(q_true[:, 5]),
            -np.cos(q_true[:, 4]) * np.cos(q_true[:, 5]),
        ]
    )
    q = generalized_coordinates(quad, pay)
    for i in range(50):
        np.testing.assert_allclose(q[i], q_from_markers(quad[i], pay[i]), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(q[:, 3:6], q_true[:, 3:6], rtol=1e-9, atol=1e-9)
    quat = rng.normal(0.0, 1.0, (50, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    f, f_l = rng.uniform(5, 30, 50), rng.uniform(-5, 0, 50)
    F = applied_force(f, quat, f_l)
    for i in range(50):
        np.testing.assert_allclose(F[i, 0:3], f[i] * rotation_from_quat(quat[i])[:, 2], atol=1e-12)
    np.testing.assert_array_equal(F[:, 3], f_l)


# --- simulated flights -------------------------------------------------------------------------


@pytest.mark.parametrize("name", FLIGHTS)
def test_noisy_flight_recovers_the_excited_coefficients(name: str) -> None:
    sc, _ = _flight(name)
    res = _fit(name)
    truth = _truth(sc.plant)
    assert res.settings["position_source"] == "markers"
    # new marker frames only, at the sensor rate
    assert res.settings["sample_interval_s"] == pytest.approx(1.0 / sc.sensor.rate_hz)
    assert res.not_excited == []  # every axis moves on these flights
    errors = {k: res.coefficients[k] / truth[k] - 1.0 for k in COEFFICIENTS}
    print(name, {k: f"{100 * e:+.2f}%" for k, e in errors.items()})
    for k in COEFFICIENTS:
        if res.excited[k]:
            assert abs(errors[k]) < ACCURACY, (k, res.coefficients[k], truth[k])
    assert res.condition_number < 10.0
    for k in COEFFICIENTS:
        lo, hi = res.ci95[k]
        assert lo <= res.coefficients[k] <= hi


def test_least_squares_option_is_within_accuracy_too() -> None:
    """Without instruments the closed-loop noise biases the fit (module docstring), by less than
    the accuracy bound on this flight."""
    sc, frame = _flight("sim1_group2")
    res = fit_resistance(frame, sc.model, instrumental=False, bootstrap=0)
    assert res.settings["estimator"] == "least squares"
    truth = _truth(sc.plant)
    for k in COEFFICIENTS:
        assert res.coefficients[k] == pytest.approx(truth[k], rel=ACCURACY), k


def test_confidence_intervals_cover_the_truth_for_most_coefficients() -> None:
    hits = []
    for name in FLIGHTS:
        sc, _ = _flight(name)
        res = _fit(name)
        truth = _truth(sc.plant)
        hits += [res.ci95[k][0] <= truth[k] <= res.ci95[k][1] for k in COEFFICIENTS]
    coverage = sum(hits) / len(hits)
    print(f"CI coverage {sum(hits)}/{len(hits)}")
    assert coverage > 0.5


def test_noise_free_recording_is_fitted_near_exactly() -> None:
    sc, frame = _flight("sim1_group2")
    clean = frame.drop(list(MEASUREMENT_COLUMNS))
    res = fit_resistance(clean, sc.model, bootstrap=0)
    assert res.settings["position_source"] == "state"
    assert res.settings["held_rows_dropped"] == 0
    truth = _truth(sc.plant)
    for k in COEFFICIENTS:
        assert res.excited[k]
        assert res.coefficients[k] == pytest.approx(truth[k], rel=EXACT), k


def test_hover_flight_reports_nothing_excited() -> None:
    sc, frame = _hover()
    res = fit_resistance(frame, sc.model, bootstrap=50)
    assert res.not_excited == list(COEFFICIENTS)
    for k in COEFFICIENTS:
        assert res.excitation[k] < MIN_EXCITATION_SPEED
    # unexcited coefficients keep the model's values in the returned record
    assert res.params.d_alpha == sc.model.d_alpha
    assert res.params.d_p == sc.model.d_p


def test_fitted_params_fly_again() -> None:
    base = load_scenario("sim1_group2")
    res = _fit("sim1_group2")
    assert res.params.M == base.model.M and res.params.l_max == base.model.l_max
    assert res.params.d_alpha == tuple(res.coefficients[k] for k in COEFFICIENTS[:4])
    again = simulate(replace(base, plant=res.params))
    assert again.status is RunStatus.COMPLETE, again.reason


def test_online_estimates_are_compared_with_the_fit() -> None:
    _, frame = _flight("sim1_group2")
    res = _fit("sim1_group2")
    assert res.online is not None and set(res.online) == {"x", "y", "z", "l"}
    c = res.coefficients
    for axis, row in res.online.items():
        assert row["omega_hat_1"] == frame[f"omega_hat_{axis}1"][-1]
        assert row["omega_hat_2"] == frame[f"omega_hat_{axis}2"][-1]
        assert row["fit_d_k_plus_d_p"] == pytest.approx(c[f"d_{axis}"] + c["d_p"])
        assert row["fit_d_p"] == c["d_p"]
    assert (
        fit_resistance(
            frame.drop([c for c in frame.columns if "omega_hat" in c]), res.params, bootstrap=0
        ).online
        is None
    )


def test_result_dict_and_reproducible_bootstrap() -> None:
    sc, frame = _flight("sim1_group3")
    a = fit_resistance(frame, sc.model, bootstrap=100, rng=np.random.default_rng(5))
    b = fit_resistance(frame, sc.model, bootstrap=100, rng=np.random.default_rng(5))
    assert a.ci95 == b.ci95
    d = a.to_dict()
    for k in COEFFICIENTS:
        assert d[k] == a.coefficients[k]
        assert d["ci95"][k] == list(a.ci95[k])
    assert {"window_s", "polyorder", "window_samples", "estimator"} <= set(d["settings"])
    cov = fit_resistance(frame, sc.model, bootstrap=0)
    assert cov.ci_method.startswith("block sandwich")
    for k in COEFFICIENTS:
        assert cov.ci95[k][0] <= cov.coefficients[k] <= cov.ci95[k][1]


def test_payload_free_flight_rows_are_not_used() -> None:
    sc, frame = _flight("sim1_group2")
    full = fit_resistance(frame, sc.model, bootstrap=0)
    n = frame.height
    marked = frame.with_columns(
        pl.when(pl.int_range(n) >= n // 2)
        .then(1.0)
        .otherwise(pl.col("payload_mode"))
        .alias("payload_mode")
    )
    half = fit_resistance(marked, sc.model, bootstrap=0)
    assert half.n_samples < 0.55 * full.n_samples


def test_missing_columns_are_named() -> None:
    sc, frame = _flight("sim1_group2")
    with pytest.raises(FitError, match="f_l"):
        fit_resistance(frame.drop("f_l"), sc.model)
    with pytest.raises(FitError, match="x_p"):
        fit_resistance(frame.drop([*MEASUREMENT_COLUMNS, "x_p"]), sc.model)


def test_fragmented_short_record_calls_nothing_excited() -> None:
    """100 Hz rows of a noisy flight (``hil sim --sensor``) leave few usable samples: nothing may
    be reported as excited from them, however fast the axes move."""
    sc = idealised(load_scenario("exp1_t1"))  # its slack events fragment the record
    sc = replace(sc, sensor=replace(sc.sensor, enabled=True))
    result = simulate(sc)
    frame = pl.DataFrame(result.columns)
    res = fit_resistance(frame, sc.plant)
    assert res.n_samples < res.settings["min_samples_for_excitation"]
    assert res.not_excited == list(COEFFICIENTS)
    assert res.params.d_alpha == sc.plant.d_alpha  # the model's values are kept


def test_the_fit_of_its_own_columns_is_the_fit_of_every_column() -> None:
    """``hil fit`` decodes only FIT_COLUMNS of a recording: the fit of those columns alone (with
    the online estimates, the payload mode and the tension among them) is the fit of the whole
    frame, to the bit."""
    from analysis.fit import FIT_COLUMNS

    sc, frame = _flight("sim1_group2")
    assert {"tension", "payload_mode", "omega_hat_l2"} <= set(frame.columns)
    some = frame.select(["t", *(c for c in FIT_COLUMNS if c in frame.columns)])
    assert some.width < frame.width
    whole = _fit("sim1_group2").to_dict()
    assert fit_resistance(some, sc.model, rng=np.random.default_rng(1)).to_dict() == whole
