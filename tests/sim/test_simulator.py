"""Simulator mechanics: batch equals single flights, sensor model, Algorithm 1, statuses."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hil.scenario.loader import ReleaseSettings, idealised
from hil.sim import RunStatus, simulate
from hil.sim.batch import simulate_batch
from hil.sim.release import release_condition
from tests.conftest import scenario


def test_batch_matches_single_flights() -> None:
    """A batch flight equals the same flight run alone (same kernels), for varied plants."""
    sc = replace(scenario("exp1_t1"), duration_s=6.0)
    rng = np.random.default_rng(7)
    plants = [sc.plant.replace(d_p=float(rng.uniform(0.05, 0.3))) for _ in range(3)]
    batch = simulate_batch(sc, plants)
    for i, plant in enumerate(plants):
        single = simulate(replace(sc, plant=plant))
        np.testing.assert_allclose(batch.final_state[i], single.final_state, rtol=0, atol=1e-12)
        theta_max = np.degrees(np.nanmax(np.abs(single.columns["theta_x"])))
        assert batch.theta_max_deg[i, 0] == pytest.approx(theta_max, rel=1e-12)
        assert batch.status[i] is RunStatus.COMPLETE
    assert batch.plant_steps == 3 * 6000


def test_sensor_model_is_seeded_and_close() -> None:
    """Mocap noise: same seed, same flight; another seed differs; tracking still converges."""
    sc = scenario("exp1_t1")
    noisy = replace(sc, sensor=replace(sc.sensor, enabled=True))
    a = simulate(noisy, seed=1)
    b = simulate(noisy, seed=1)
    c = simulate(noisy, seed=2)
    np.testing.assert_array_equal(a.columns["x"], b.columns["x"])
    assert not np.array_equal(a.columns["x"], c.columns["x"])
    assert a.status is RunStatus.COMPLETE
    assert np.max(np.abs(a.final_error)) < 0.02
    assert "x_meas" in a.columns and np.nanstd(a.columns["x_meas"] - a.columns["x"]) < 0.002


def test_algorithm1_truth_table() -> None:
    """Algorithm 1: release only inside the footprint and within d_r above the platform."""
    lim = ReleaseSettings(enabled=True, d_r=0.1)
    plat = np.array([1.0, 2.0, 0.2])
    size = (0.4, 0.4)
    assert release_condition(np.array([1.05, 2.1, 0.25]), plat, size, lim)
    assert not release_condition(np.array([1.05, 2.1, 0.35]), plat, size, lim)  # too high
    assert not release_condition(np.array([1.05, 2.1, 0.19]), plat, size, lim)  # below the top
    assert not release_condition(np.array([1.25, 2.1, 0.25]), plat, size, lim)  # outside in x
    assert not release_condition(np.array([1.0, 1.75, 0.25]), plat, size, lim)  # outside in y
    picky = ReleaseSettings(enabled=True, d_r=0.1, max_swing_deg=2.0, max_relative_speed=0.3)
    p = np.array([1.0, 2.0, 0.25])
    assert not release_condition(p, plat, size, picky, np.radians([3.0, 0.0]), np.zeros(3))
    assert not release_condition(p, plat, size, picky, np.zeros(2), np.array([0.0, 0.0, -0.5]))
    assert release_condition(p, plat, size, picky, np.zeros(2), np.zeros(3))


def test_no_release_without_the_condition() -> None:
    """The payload never drops unless Algorithm 1 fires: a platform out of reach keeps it on."""
    sc = scenario("exp2_landing")
    far = replace(sc, platform=replace(sc.platform, follow_trajectory=False, position=(9.0, 9.0)))
    r = simulate(far)
    assert not any(e.kind == "release" for e in r.events)
    assert np.all(r.columns["payload_mode"] == 0.0)


def test_slack_cable_ends_the_run() -> None:
    """Reel-out faster than free fall needs a pushing cable: slack flagged, CABLE_SLACK (the
    idealised winch: the MX-64 model cannot pay out faster than 0.1 m/s and flies it through)."""
    from hil.trajectory import LogCoshTrajectory

    sc = idealised(scenario("exp1_t1"))
    fast = LogCoshTrajectory(
        sc.p0, sc.p0 + np.array([0.0, 0.0, 0.0, 0.6]), [1, 1, 1, 3.0], [1, 1, 1, 30.0], [1.2] * 4
    )
    r = simulate(replace(sc, trajectory=fast))
    assert r.status is RunStatus.CABLE_SLACK
    assert any(e.kind == "cable_slack" for e in r.events)
