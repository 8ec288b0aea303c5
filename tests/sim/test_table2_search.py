"""What benchmarks/table2_search.py relies on: a sample's values land in the scenario's tables,
and its batch of flights is scored as the same flights flown one by one by ``simulate``."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import polars as pl
import pytest

from analysis.metrics import flight_metrics
from hil.scenario import load_scenario
from hil.sim import RunStatus, simulate

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "table2_search.py"


@pytest.fixture(scope="module")
def search() -> ModuleType:
    spec = importlib.util.spec_from_file_location("table2_search", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["table2_search"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def _point(search: ModuleType) -> tuple[tuple, np.ndarray]:
    """A point of the search space whose flights complete (rate loop on, 0.145 mm of noise,
    5 ms of latency: every flight with noise seeds 0-3 completes)."""
    space = search.search_space()
    names = [p.name for p in space]
    u = np.full(len(space), 0.3)
    u[names.index("rate_loop")] = 0.9
    u[names.index("noise_std_m")] = 0.1
    u[names.index("latency_s")] = 0.0
    return space, u


def test_values_land_in_their_tables(search: ModuleType) -> None:
    space, u = _point(search)
    v = search.values_of(space, u)
    sc = search.scenario_of(load_scenario("exp1_t1").raw, v)
    assert sc.plant.d_p == pytest.approx(0.09)
    assert sc.plant.d_alpha == pytest.approx((0.215, 0.215, 0.215, 0.2))
    assert sc.plant.winch.enabled and sc.plant.winch.inertia == pytest.approx(2.15e-3)
    assert sc.rotors.enabled and sc.rotors.rate_loop
    assert sc.rotors.thrust_curve == pytest.approx(0.3)
    assert sc.rotors.motor_tau_s == pytest.approx(0.0345)
    assert sc.sensor.enabled and sc.sensor.latency_s == pytest.approx(0.005)
    assert sc.sensor.noise_std_m == pytest.approx(0.145e-3)
    assert sc.sensor.rate_filter_s == pytest.approx(0.0185)
    assert sc.sensor.rate_hz == 100.0


def test_batch_score_is_the_worst_over_seeds_of_single_flights(search: ModuleType) -> None:
    """fly() with noise seeds (0, 1): each entry is the seed's farther from the paper, as
    simulate() flies them; the score is the worst |ratio - 1| of both seeds' flights."""
    space, u = _point(search)
    base = load_scenario("exp1_t1").raw
    ratios, ends = search.fly(base, space, u[None], (0, 1))
    assert ends[0] == ["COMPLETE"] * 6
    sc = search.scenario_of(base, search.values_of(space, u))
    single = np.empty((2, 3, 4))
    for s in (0, 1):
        for i, c in enumerate(search.CONTROLLERS):
            r = simulate(sc, c, seed=s)
            assert r.status is RunStatus.COMPLETE
            m = flight_metrics(pl.DataFrame(r.columns))
            single[s, i] = [m[k] for k in search.SWING_KEYS]
    single /= search.PAPER
    farther = np.where(np.abs(single[0] - 1) >= np.abs(single[1] - 1), single[0], single[1])
    np.testing.assert_allclose(ratios[0], farther, rtol=1e-9)
    assert search.score(ratios[0]) == pytest.approx(float(np.max(np.abs(single - 1))))


def test_a_failed_flight_scores_infinity(search: ModuleType) -> None:
    r = np.ones((3, 4))
    assert search.score(r) == 0.0
    r[2, 1] = np.nan  # the PD flight did not complete
    assert math.isinf(search.score(r))
    assert search.score(r, (0, 1)) == 0.0  # the group without PD
