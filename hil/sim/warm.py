"""Compile the numba kernels into their on-disk cache before the first flight needs them
(``hil warm-up``, run once after installing).

The plant step and the flight loop are compiled with ``cache=True``: the first process that
calls one compiles it (tens of seconds on a small machine), every later one loads it from
``__pycache__`` (or ``NUMBA_CACHE_DIR``). Without this step the first ``hil sim`` pays for the
compilation, and so does the first bench run's emulator, inside the runner's 60 s limit for
the emulator's start.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from hil import pystack


def _plant_step() -> None:
    """The emulator's plant step: one RK4 step with the winch force given (hil.emulator.plant),
    and one update of its PX4 stand-in's inner loop (hil.emulator.px4.coupling)."""
    from drivers.px4.mapping import Px4Mapping
    from hil.emulator.px4.coupling import InnerLoop
    from hil.model import dynamics as dyn
    from hil.model.disturbances import pack_gusts, pack_impulses
    from hil.model.rotors import RateGains
    from hil.model.state import COMMAND_SIZE
    from hil.scenario import load_scenario
    from hil.sim.reference import start_state

    scenario = load_scenario("exp2_landing")
    env = np.zeros(dyn.E_SIZE)
    env[dyn.E_WINCH_SOURCE] = dyn.WINCH_FORCE_GIVEN
    dyn.advance(
        start_state(scenario),
        np.zeros(COMMAND_SIZE),
        scenario.plant.to_array(),
        env,
        1e-3,
        1,
        0.0,
        pack_impulses(scenario.impulses),
        pack_gusts(scenario.gusts),
        np.asarray(scenario.wind, dtype=float),
    )
    mapping = Px4Mapping.from_params(scenario.plant, scenario.px4)
    inner = InnerLoop(mapping, scenario.rotors, RateGains(), scenario.plant.J)
    inner.update(1e-3, mapping.u_h, np.zeros(3), np.zeros(3), True)


def _flights() -> None:
    """``hil sim``'s loop: a flight without and with the motion-capture model, and a landing."""
    from hil.scenario import load_scenario
    from hil.sim import simulate

    exp1 = load_scenario("exp1_t1")
    simulate(exp1)
    simulate(dataclasses.replace(exp1, sensor=dataclasses.replace(exp1.sensor, enabled=True)))
    simulate(load_scenario("exp2_landing"))


def _batch() -> None:
    """The campaigns' parallel batch of flights."""
    from hil.scenario import load_scenario
    from hil.sim.batch import simulate_batch

    scenario = load_scenario("exp1_t1")
    simulate_batch(scenario, [scenario.plant, scenario.plant])


STEPS: tuple[tuple[str, Callable[[], None]], ...] = (
    ("the plant step (the bench's emulator)", _plant_step),
    ("the flight loop (hil sim)", _flights),
    ("the batch of flights (campaigns)", _batch),
)


def warm_up(progress: Callable[[str, float], None] | None = None) -> list[tuple[str, float]]:
    """Compile (or load) every kernel; returns (what, seconds) per step, each also passed to
    ``progress`` as it ends."""
    done = []
    for what, step in STEPS:
        t0 = time.perf_counter()
        pystack.call_in_roomy_chunk(step)  # compile times as from any caller (hil.pystack)
        took = time.perf_counter() - t0
        done.append((what, took))
        if progress is not None:
            progress(what, took)
    return done
