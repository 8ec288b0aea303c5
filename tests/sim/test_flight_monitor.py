"""hil.sim.flight.FlightMonitor's divergence rule (the emulator's stop decision): a tracking error
beyond DIVERGENCE_ERROR_M on any one axis ends the flight, one just inside it does not."""

from __future__ import annotations

import numpy as np
import pytest

from hil.model import dynamics as dyn
from hil.model.state import IX
from hil.scenario import load_scenario
from hil.sim.flight import DIVERGENCE_ERROR_M, FlightMonitor, RunStatus
from hil.sim.reference import reference_rows, start_state


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_divergence_on_one_axis(axis: int, sign: float) -> None:
    sc = load_scenario("exp1_t1")
    x = start_state(sc)
    alpha_d = reference_rows(sc.trajectory, np.array([0.0]))[0]
    td = np.zeros(dyn.TD_SIZE)
    for error, stops in ((0.999 * DIVERGENCE_ERROR_M, False), (1.001 * DIVERGENCE_ERROR_M, True)):
        moved = x.copy()
        moved[IX + axis] = alpha_d[axis] + sign * error
        _, stop = FlightMonitor().after_step(1.0, moved, 0, 5.0, td, alpha_d)
        assert (stop is not None) == stops, (axis, error)
        if stops:
            assert stop is not None and stop[0] is RunStatus.DIVERGED
