"""hil.sim.reference.ReferenceTable: the rows computed at once for a flight are the bits a sample
of one time gives, on the grid and off it."""

from __future__ import annotations

import numpy as np
import pytest

from hil.scenario import load_scenario
from hil.sim.reference import NS_PER_S, ReferenceTable, reference_rows

STEP_NS = 1_000_000


@pytest.fixture(scope="module")
def table() -> ReferenceTable:
    return ReferenceTable(load_scenario("exp2_landing").trajectory, STEP_NS, 15.0)


def _one(traj: object, dt_ns: int) -> np.ndarray:
    return reference_rows(traj, np.array([dt_ns / NS_PER_S]))[0]


def test_rows_on_the_grid_are_the_bits_of_a_single_sample(table: ReferenceTable) -> None:
    n = table.rows.shape[0]
    assert n == 15_002  # 0 .. 15 s, and one step more
    rng = np.random.default_rng(0)
    ks = np.concatenate([[0, 1, 2, n - 2, n - 1], rng.integers(0, n, 400)])
    for k in ks:
        got = table.at(int(k) * STEP_NS)
        want = _one(table.traj, int(k) * STEP_NS)
        assert got.tobytes() == want.tobytes(), k


def test_times_off_the_grid_or_beyond_it_are_sampled(table: ReferenceTable) -> None:
    n = table.rows.shape[0]
    for dt_ns in (1, 2_500_000 + 7, n * STEP_NS, (n + 100) * STEP_NS, -STEP_NS):
        assert table.at(dt_ns).tobytes() == _one(table.traj, dt_ns).tobytes(), dt_ns
    # the trajectory moves: rows one step apart differ
    assert not np.array_equal(table.at(5_000 * STEP_NS), table.at(5_001 * STEP_NS))


def test_a_row_is_the_callers_own(table: ReferenceTable) -> None:
    row = table.at(3 * STEP_NS)
    row[:] = np.nan
    assert np.isfinite(table.at(3 * STEP_NS)).all()
