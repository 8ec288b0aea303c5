"""The batch kernel flies every feature of a scenario exactly as ``hil sim`` does (to the bit).

Each case is one flight of :func:`hil.sim.simulate` and the same flight in one call of
:func:`hil.sim.batch.fly_batch` together with every other case (so no per-flight value leaks
between flights of a batch): final state, status, reason, end time, every Table II/III metric,
the landing fields and the first event of each kind must be equal, not close.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import polars as pl
import pytest

from analysis.metrics import flight_metrics
from hil.scenario import Scenario
from hil.scenario.loader import scenario_from_dict
from hil.sim import RunStatus, simulate
from hil.sim.batch import FlightOutcome, fly_batch, simulate_batch
from tests.conftest import scenario


def variant(name: str, **tables: dict[str, Any]) -> Scenario:
    """The bundled scenario ``name`` with the given TOML tables updated (the winch model off
    unless a [winch] table is given, so that each case shows its own feature)."""
    raw = copy.deepcopy(scenario(name).raw)
    tables.setdefault("winch", {"enabled": False})
    for table, values in tables.items():
        section = raw.setdefault(table, {})
        for key, value in values.items():
            if isinstance(value, dict) and isinstance(section.get(key), dict):
                section[key].update(value)
            else:
                section[key] = value
    return scenario_from_dict(raw, f"{name}-variant")


def past_the_end_stop(sc: Scenario, l_max: float) -> Scenario:
    """``sc`` with its spool travel ending at ``l_max``, short of the reference's cable length
    (which the loader refuses in a scenario file, as a mistake)."""
    return dataclasses.replace(
        sc, plant=sc.plant.replace(l_max=l_max), model=sc.model.replace(l_max=l_max)
    )


SENSOR = {"enabled": True, "latency_s": 0.008, "noise_std_m": 0.001, "rate_filter_s": 0.02}
EXACT_SENSOR = {"enabled": True, "latency_s": 0.0, "noise_std_m": 0.0, "rate_hz": 500.0}
# the feed's way to the onboard computer: per-frame jitter, lost frames, the network hop
FEED = {"jitter_s": 0.004, "dropout": 0.2, "network_latency_s": 0.003, "network_jitter_s": 0.006}
WIND = {
    "velocity": [0.6, -0.4, 0.0],
    "gust": [{"peak": [1.0, 0.5, 0.0], "start_s": 2.0, "duration_s": 1.5}],
}
IMPULSES = {
    "impulse": [
        {"target": "quadrotor", "force": [2.0, 0.0, 0.0], "start_s": 3.0, "duration_s": 0.3},
        {"target": "payload", "force": [0.0, -1.0, 0.0], "start_s": 4.0, "duration_s": 0.2},
    ]
}
REFUSALS = {"max_swing_deg": 1.0, "max_relative_speed": 0.2, "earliest_s": 8.0}
SHORT = {"duration_s": 6.0}

# id -> (scenario, controller, seed)
CASES: dict[str, tuple[Callable[[], Scenario], str | None, int]] = {
    "landing": (lambda: variant("exp2_landing"), None, 0),
    "landing-as-bundled": (lambda: scenario("exp2_landing"), None, 0),
    "sensor-latency-noise": (lambda: variant("exp2_landing", sensor=SENSOR), None, 11),
    "sensor-exact": (lambda: variant("exp2_landing", sensor=EXACT_SENSOR), None, 0),
    "mocap-feed": (  # with the winch model: without it these delays slacken the cable
        lambda: variant("exp2_landing", sensor=SENSOR | FEED, winch={"enabled": True}),
        None,
        3,
    ),
    "mocap-feed-no-noise": (
        lambda: variant("sim1_group1", sensor=SENSOR | FEED | {"noise_std_m": 0.0}),
        None,
        8,
    ),
    "mocap-half-lost": (
        lambda: variant("exp2_landing", sensor={"enabled": True, "dropout": 0.5}),
        None,
        0,
    ),
    "sensor-too-late": (
        lambda: variant("exp2_landing", sensor={"enabled": True, "latency_s": 0.03}),
        None,
        5,
    ),
    "wind-gust-impulses": (
        lambda: variant("exp2_landing", wind=WIND, disturbance=IMPULSES),
        None,
        0,
    ),
    "fixed-platform": (
        lambda: variant(
            "exp2_landing", platform={"follow_trajectory": False, "position": [1.8, 3.0]}
        ),
        None,
        0,
    ),
    "release-refusals": (lambda: variant("exp2_landing", release=REFUSALS), None, 0),
    "end-stop": (  # a reference beyond the travel is refused in a file: built in Python
        lambda: past_the_end_stop(variant("exp2_landing", release={"enabled": False}), 0.85),
        None,
        0,
    ),
    "pd": (lambda: variant("exp2_landing"), "pd", 0),
    "winch": (lambda: variant("exp2_landing", winch={"enabled": True}), None, 0),
    "winch-at-its-limits": (
        lambda: variant(
            "exp2_landing",
            winch={"enabled": True, "stall_current": 0.6, "no_load_speed": 2.0},
            sensor=SENSOR,
        ),
        None,
        2,
    ),
    "rotors": (lambda: variant("exp2_landing", rotors={"enabled": True}), None, 0),
    "rotors-saturated-with-sensor": (  # hover at 0.9 throttle: the motors saturate climbing
        lambda: variant(
            "exp1_t1",
            rotors={"enabled": True, "thrust_curve": 0.3},
            px4={"u_h": 0.9},
            sensor=SENSOR,
            scenario=SHORT,
        ),
        "pd",
        3,
    ),
    "lqr-record-50hz": (
        lambda: variant("exp1_t1", sim={"record_hz": 50.0}, scenario=SHORT),
        "lqr",
        0,
    ),
    "gale": (
        lambda: variant("exp1_t1", wind={"velocity": [14.0, 0.0, 0.0]}, scenario=SHORT),
        None,
        0,
    ),
}
IDS = list(CASES)


@pytest.fixture(scope="module")
def flown() -> dict[str, tuple[Scenario, FlightOutcome]]:
    scenarios = [make() for make, _, _ in CASES.values()]
    batch = fly_batch(scenarios, [c for _, c, _ in CASES.values()], [s for *_, s in CASES.values()])
    return {k: (sc, b) for k, sc, b in zip(IDS, scenarios, batch, strict=True)}


@pytest.mark.parametrize("case", IDS)
def test_batch_flight_is_the_sim_flight(
    flown: dict[str, tuple[Scenario, FlightOutcome]], case: str
) -> None:
    _, controller, seed = CASES[case]
    sc, b = flown[case]
    single = simulate(sc, controller, seed=seed)
    assert b.status is single.status
    assert b.reason == single.reason
    assert b.controller == single.controller
    np.testing.assert_array_equal(b.final_state, single.final_state)
    assert b.t_end == single.t_end
    assert b.metrics == flight_metrics(pl.DataFrame(single.columns))
    assert b.metrics == flight_metrics(single.columns)  # the arrays themselves, as `hil sim`
    assert b.landing == single.landing()
    firsts: dict[str, Any] = {}
    for e in single.events:
        firsts.setdefault(e.kind, e)
    assert {e.kind: (e.t, e.detail, e.values) for e in b.events} == {
        k: (e.t, e.detail, e.values) for k, e in firsts.items()
    }
    assert {k: n for k, n in b.counts.items() if k != "release"} == single.counts
    assert b.counts.get("release", 0) == sum(e.kind == "release" for e in single.events)


def test_cases_cover_every_feature(flown: dict[str, tuple[Scenario, FlightOutcome]]) -> None:
    """The cases above reach what they are there for (else the equality proves little)."""
    by_id = {k: b for k, (_, b) in flown.items()}
    assert by_id["landing"].landing["landed_on_platform"]
    assert by_id["sensor-latency-noise"].landing["landed_on_platform"]
    assert by_id["sensor-too-late"].status is RunStatus.CABLE_SLACK
    assert by_id["sensor-too-late"].counts.get("cable_slack", 0) >= 1
    assert by_id["fixed-platform"].landing["released"]
    assert by_id["end-stop"].counts.get("end_stop") == 1
    assert by_id["release-refusals"].landing != by_id["landing"].landing
    assert by_id["gale"].status is RunStatus.LIMIT
    assert by_id["winch"].final_state[9] != by_id["landing"].final_state[9]
    assert by_id["winch-at-its-limits"].counts.get("winch_limit", 0) > 1
    for case in ("mocap-feed", "mocap-feed-no-noise", "mocap-half-lost"):
        assert by_id[case].status is RunStatus.COMPLETE, case
        assert by_id[case].counts.get("frame_dropped", 0) > 1, case
    assert by_id["mocap-feed"].landing["landed_on_platform"]
    assert by_id["mocap-half-lost"].landing["landed_on_platform"]


def test_simulate_batch_matches_single_flights() -> None:
    """The plant-list front end: a batch flight equals the same flight run alone."""
    from dataclasses import replace

    sc = replace(scenario("exp1_t1"), duration_s=6.0)
    rng = np.random.default_rng(7)
    plants = [sc.plant.replace(d_p=float(rng.uniform(0.05, 0.3))) for _ in range(3)]
    batch = simulate_batch(sc, plants)
    for i, plant in enumerate(plants):
        single = simulate(replace(sc, plant=plant))
        np.testing.assert_array_equal(batch.final_state[i], single.final_state)
        theta_max = np.degrees(np.nanmax(np.abs(single.columns["theta_x"])))
        assert batch.theta_max_deg[i, 0] == theta_max
        assert batch.status[i] is RunStatus.COMPLETE
    assert batch.plant_steps == 3 * 6000
