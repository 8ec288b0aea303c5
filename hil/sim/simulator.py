"""Lockstep simulator: scenario -> trajectory -> controller -> plant, fixed step, deterministic.

The plant (RK4, default 1 kHz) and the controller (default 100 Hz, zero-order hold) run in one
process as fast as the CPU allows. Drake's split: the plant is a pure derivative
(:mod:`hil.model.dynamics`), integration and scheduling live in the compiled loop
:func:`hil.sim.kernel.fly` (the batch mode's too); this module sets it up and names its output.
A run ends with a :class:`RunStatus` whose thresholds are in :mod:`hil.sim.flight`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hil.control import Controller
from hil.model.disturbances import pack_gusts, pack_impulses
from hil.model.state import ALPHA, STATE_SIZE
from hil.recording.messages import Event
from hil.recording.schema import (
    CONTROL_COLUMNS,
    ESTIMATE_COLUMNS,
    MEASUREMENT_COLUMNS,
    PLATFORM_COLUMNS,
    REFERENCE_COLUMNS,
    STATE_COLUMNS,
)
from hil.scenario.loader import Scenario
from hil.sim import kernel
from hil.sim.flight import RunStatus, landing_summary
from hil.sim.reference import platform_state, reference_rows, start_state

__all__ = [
    "Event",
    "RunStatus",
    "SimResult",
    "make_controller",
    "platform_state",
    "simulate",
    "start_state",
]

# A sink (``simulate(sink=...)``) receives the new rows and events at least this often in flight
# time, so a streaming recording of a killed run loses at most this much.
SINK_INTERVAL_S = 0.05
# Events the compiled loop logs before it hands them over (it returns when its log is nearly full).
EVENT_LOG_ROWS = 64


@dataclass
class SimResult:
    """A finished run: status, the canonical columns, events and where it came from."""

    status: RunStatus
    reason: str
    scenario: Scenario
    controller: str
    seed: int
    columns: dict[str, np.ndarray]
    events: list[Event] = field(default_factory=list)
    final_state: np.ndarray = field(default_factory=lambda: np.zeros(STATE_SIZE))
    counts: dict[str, int] = field(default_factory=dict)  # events by kind (FlightMonitor)

    @property
    def t_end(self) -> float:
        return float(self.columns["t"][-1])

    @property
    def final_error(self) -> np.ndarray:
        """alpha - p_d at the end of the run (4 numbers)."""
        return self.final_state[ALPHA] - self.scenario.p_d

    def landing(self) -> dict[str, object]:
        """Release and touchdown summary (for landing missions)."""
        return landing_summary(self.events)


def make_controller(scenario: Scenario, name: str | None = None) -> Controller:
    """The scenario's controller ``name`` (default: the scenario's default) ready to run."""
    name = name or scenario.default_controller
    if name not in scenario.controllers:
        raise KeyError(
            f"controller {name!r} not in scenario {scenario.name!r} "
            f"(it has: {', '.join(scenario.controllers)})"
        )
    return Controller(
        scenario.controllers[name],
        scenario.model,
        1.0 / scenario.sim.control_hz,
        scenario.p_d,
        scenario.attitude,
        scenario.limits,
    )


def _row_columns(
    sensor: bool, platform: bool
) -> tuple[list[tuple[str, int]], list[tuple[str, int]]]:
    """(name, index in the kernel's row) of the recorded columns before the reference (t, the
    truth) and after it (control, estimates, measurement with a sensor, platform with one)."""
    index = {name: i for i, name in enumerate(kernel.ROW_COLUMNS)}
    after = [*CONTROL_COLUMNS, *ESTIMATE_COLUMNS]
    after += [*MEASUREMENT_COLUMNS] if sensor else []
    after += [*PLATFORM_COLUMNS] if platform else []
    return [(n, index[n]) for n in ("t", *STATE_COLUMNS)], [(n, index[n]) for n in after]


def simulate(
    scenario: Scenario,
    controller: str | None = None,
    seed: int | None = None,
    progress: Callable[[float], None] | None = None,
    sink: Callable[[dict[str, np.ndarray], list[Event]], None] | None = None,
) -> SimResult:
    """Fly one scenario with one controller; returns the status, the columns and the events.

    The flight is the compiled loop :func:`hil.sim.kernel.fly` (the batch mode's kernel), in
    one call, or in blocks between the calls of ``sink`` (a streaming recording's ``append``:
    the rows recorded and the events seen since its last call, at least every
    ``SINK_INTERVAL_S`` of flight time and at the end) and of ``progress`` (every 1 %).
    """
    sim = scenario.sim
    seed = sim.seed if seed is None else seed
    ctrl = make_controller(scenario, controller)
    h = 1.0 / sim.plant_hz
    spt = round(sim.plant_hz / sim.control_hz)
    spr = round(sim.plant_hz / sim.record_hz)
    n_steps = round(scenario.duration_s * sim.plant_hz)
    sensor = scenario.sensor.enabled
    spf = round(sim.plant_hz / scenario.sensor.rate_hz) if sensor else 0
    n_frames = n_steps // spf + 1 if sensor else 1
    n_rec = n_steps // spr + 1
    ref_rec = reference_rows(scenario.trajectory, np.arange(n_rec) * (spr * h))
    ref_ctrl = ref_rec  # the controller's ticks are the record instants when their rates agree
    if spt != spr:
        ref_ctrl = reference_rows(scenario.trajectory, np.arange(n_steps // spt + 1) * (spt * h))
    x = start_state(scenario)
    noise = np.zeros((n_frames, 6))
    if sensor and scenario.sensor.noise_std_m:  # the generator's draws in the sensor's order
        noise = np.random.default_rng(seed).standard_normal((n_frames, 6))
    f_delay = kernel.frame_delays(scenario, n_frames, seed)  # their own generator
    rows = np.full((n_rec, kernel.ROW_SIZE), np.nan)
    loop_i = np.zeros(kernel.LI_SIZE, dtype=np.int64)
    loop_f = np.zeros(kernel.LF_SIZE)
    evlog = np.full((EVENT_LOG_ROWS, kernel.EV_WIDTH), np.nan)
    counts = np.zeros(kernel.K_SIZE, dtype=np.int64)
    args = (
        x, scenario.plant.to_array(), ctrl.gains, ctrl.state, ref_ctrl, ref_rec,
        kernel.flight_env(scenario), pack_impulses(scenario.impulses), pack_gusts(scenario.gusts),
        np.asarray(scenario.wind, dtype=float), kernel.flight_config(scenario), noise, f_delay,
        h, n_steps, spt, spr, spf,
    )  # fmt: skip
    every_column = np.arange(kernel.ROW_SIZE)
    state = (every_column, rows, np.empty((n_frames, 6)), np.empty(n_frames), loop_i, loop_f)
    head, tail = _row_columns(sensor, scenario.platform.enabled)
    complete = f"ran {scenario.duration_s:g} s"
    events: list[Event] = []
    steps_per_sink = max(1, round(SINK_INTERVAL_S * sim.plant_hz))
    no_block = n_steps + 1  # a step no plant interval ends on: fly to the end
    next_sink = steps_per_sink if sink is not None else no_block
    last_progress = -1.0
    sunk_rows = sunk_events = 0

    def columns_of(lo: int, hi: int) -> dict[str, np.ndarray]:
        """The rows lo..hi as named columns, in the recording's order."""
        out = {name: rows[lo:hi, i].copy() for name, i in head}
        out |= {name: ref_rec[lo:hi, i].copy() for i, name in enumerate(REFERENCE_COLUMNS)}
        out |= {name: rows[lo:hi, i].copy() for name, i in tail}
        return out

    while True:
        next_progress = no_block
        if progress is not None:
            next_progress = min(n_steps, math.ceil((last_progress + 0.01) * n_steps))
        stop_at = min(next_sink, next_progress)
        done = kernel.fly(*args, stop_at, False, *state, evlog, counts)
        n_ev = int(loop_i[kernel.LI_NEV])
        code = int(loop_i[kernel.LI_CODE])
        events.extend(kernel.event_of(evlog[i]) for i in range(n_ev))
        loop_i[kernel.LI_NEV] = 0
        if done:
            break
        step = int(loop_i[kernel.LI_STEP])
        n_recorded = int(loop_i[kernel.LI_NREC])
        if sink is not None and step >= next_sink:
            sink(columns_of(sunk_rows, n_recorded), events[sunk_events:])
            sunk_rows, sunk_events = n_recorded, len(events)
            next_sink = step + steps_per_sink
        if progress is not None and step / n_steps - last_progress >= 0.01:
            last_progress = step / n_steps
            progress(last_progress)

    n_recorded = int(loop_i[kernel.LI_NREC])
    if sink is not None:
        sink(columns_of(sunk_rows, n_recorded), events[sunk_events:])
    if progress is not None:
        progress(1.0)
    status, reason = kernel.STOPS[code]
    # events by kind (FlightMonitor's counts, in the order of their first event; not releases)
    kinds = dict.fromkeys(e.kind for e in events if e.kind != "release")
    counts_by_kind = {kind: int(counts[kernel.K_KINDS.index(kind)]) for kind in kinds}
    return SimResult(
        status=status,
        reason=reason or complete,
        scenario=scenario,
        controller=ctrl.name,
        seed=seed,
        columns=columns_of(0, n_recorded),
        events=events,
        final_state=x.copy(),
        counts=counts_by_kind,
    )
