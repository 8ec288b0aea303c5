"""hil.sim.reference.ReferenceTable: the rows computed a block at a time are the bits a sample of
one time gives, on the grid and off it, in any block."""

from __future__ import annotations

import numpy as np

from hil.recording.cdr import NS_PER_S
from hil.scenario import load_scenario
from hil.sim.reference import ReferenceTable, reference_rows

STEP_NS = 1_000_000
B = ReferenceTable.BLOCK_STEPS


def _table() -> ReferenceTable:
    return ReferenceTable(load_scenario("exp2_landing").trajectory, STEP_NS)


def _one(traj: object, dt_ns: int) -> np.ndarray:
    return reference_rows(traj, np.array([dt_ns / NS_PER_S]))[0]


def test_rows_on_the_grid_are_the_bits_of_a_single_sample() -> None:
    table = _table()
    rng = np.random.default_rng(0)
    edges = [0, 1, B - 1, B, B + 1, 7 * B - 1, 14_999, 15_000, 15_001, 3_600_000]
    steps = sorted({*edges, *rng.integers(0, 16 * B, 300).tolist()})
    for k in steps:
        got = table.at(k * STEP_NS)
        assert got.tobytes() == _one(table.traj, k * STEP_NS).tobytes(), k
    assert table.rows.shape == (B, 12)  # one block held, the last one asked for
    # and back to an earlier block: computed again, the same bits
    assert table.at(5 * STEP_NS).tobytes() == _one(table.traj, 5 * STEP_NS).tobytes()


def test_times_off_the_grid_or_before_it_are_sampled() -> None:
    table = _table()
    for dt_ns in (1, 2_500_007, 14_999_999_999, -STEP_NS):
        assert table.at(dt_ns).tobytes() == _one(table.traj, dt_ns).tobytes(), dt_ns
    # the trajectory moves: rows one step apart differ
    assert not np.array_equal(table.at(5_000 * STEP_NS), table.at(5_001 * STEP_NS))


def test_a_row_is_the_callers_own() -> None:
    table = _table()
    row = table.at(3 * STEP_NS)
    row[:] = np.nan
    assert np.isfinite(table.at(3 * STEP_NS)).all()
