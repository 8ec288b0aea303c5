"""The platform the plant steps is where it is at the start of every integration call, also for
a call that starts between controller ticks (a motion-capture frame at 200 Hz against 100 Hz
ticks); it used to restart from its position at the tick, 1.75 mm behind at 0.35 m/s."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hil.model import dynamics as dyn
from hil.sim import kernel, simulate
from hil.sim.reference import platform_state, reference_rows
from tests.conftest import scenario


def test_each_integration_call_starts_with_the_platform_where_it_is(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    sc = scenario("exp2_landing")
    sc = dataclasses.replace(
        sc, sensor=dataclasses.replace(sc.sensor, enabled=True), duration_s=4.0
    )
    calls: list[tuple[float, np.ndarray]] = []
    advance = dyn.advance_rotors_using

    def recording_advance(x, cmd, p, env, h, n, t0, *rest):
        calls.append((float(t0), env[dyn.E_PLAT : dyn.E_PLAT + 2].copy()))
        return advance(x, cmd, p, env, h, n, t0, *rest)

    # the flight loop's Python form, which calls the plant through the patched module attribute
    monkeypatch.setattr(kernel, "fly", kernel.fly.py_func)
    monkeypatch.setattr(dyn, "advance_rotors_using", recording_advance)
    simulate(sc)
    between = [(t, xy) for t, xy in calls if round(t * 1000) % 10]  # calls at frames only
    assert len(between) > 300
    errors = []
    for t, xy in calls:
        truth = platform_state(sc, t, reference_rows(sc.trajectory, np.array([t]))[0])
        errors.append(np.abs(xy - truth[0:2]).max())
    # the follower's position over a frame is linear in time to ~0.5 a dt^2 (micrometres)
    assert max(errors) < 2e-5, max(errors)
