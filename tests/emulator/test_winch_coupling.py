"""The emulated MX-64 coupled to the plant's cable axis, stepped as the emulator steps it
(1 ms plant steps in current mode): at the full Goal Current either way the cable runs at the
servo's speed limit and no faster, every value stays finite, and the supply limit is reported.
The explicit coupling of the same servo blows up within a fraction of a second, which is what
the implicit one is for.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np
import pytest

from hil.emulator.dynamixel import MODE_CURRENT, EmulatedMX64
from hil.emulator.plant import BENCH_WINCH
from hil.emulator.winch_coupling import coupled_winch_force
from hil.model import dynamics as dyn
from hil.model.disturbances import pack_gusts, pack_impulses
from hil.scenario import idealised, load_scenario
from hil.sim.simulator import start_state

H_S = 0.001  # the emulator's plant step


@pytest.fixture
def servo() -> Iterator[EmulatedMX64]:
    scenario = idealised(load_scenario("exp1_t1"))
    with EmulatedMX64(params=BENCH_WINCH, l0=float(start_state(scenario)[3])) as s:
        s.set_register("Operating Mode", MODE_CURRENT)
        s.set_register("Torque Enable", 1)
        yield s


def fly_cable(
    servo: EmulatedMX64,
    goal_current: int,
    seconds: float,
    force: Callable[[EmulatedMX64, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float], float],
) -> dict[str, np.ndarray]:
    """The exp1_t1 vehicle held at hover thrust, the servo at ``goal_current`` (LSB)."""
    scenario = idealised(load_scenario("exp1_t1"))
    plant = scenario.plant
    x = start_state(scenario)
    p = plant.to_array()
    env = np.zeros(dyn.E_SIZE)
    env[dyn.E_GROUND_Z] = -np.inf
    impulses, gusts = pack_impulses(()), pack_gusts(())
    wind = np.zeros(3)
    cmd = np.array([(plant.M + plant.m) * plant.g, 0.0, 0.0, 0.0, -plant.m * plant.g])
    servo.set_register("Goal Current", goal_current)
    tension = plant.m * plant.g
    rows: dict[str, list[float]] = {"l": [], "l_dot": [], "tension": [], "saturated": []}
    for k in range(round(seconds / H_S)):
        servo.set_cable_state(float(x[3]), float(x[9]))
        cmd[4] = force(servo, x, cmd, p, env, max(0.0, tension))
        rows["saturated"].append(float(servo.motor.saturated))
        flags, tension, _ = dyn.advance(x, cmd, p, env, H_S, 1, k * H_S, impulses, gusts, wind)
        rows["l"].append(float(x[3]))
        rows["l_dot"].append(float(x[9]))
        rows["tension"].append(float(tension))
        if flags & dyn.FLAG_NONFINITE or abs(tension) > 1e4:
            break
    return {k: np.asarray(v) for k, v in rows.items()}


def implicit(servo, x, cmd, p, env, tension):  # type: ignore[no-untyped-def]
    return coupled_winch_force(servo, x, cmd, p, env, H_S, tension).f_l


def explicit(servo, x, cmd, p, env, tension):  # type: ignore[no-untyped-def]
    return servo.step(H_S, tension, max_substep_s=H_S).f_l


def no_load_cable_speed(servo: EmulatedMX64) -> float:
    return servo.params.no_load_speed * servo.params.spool_radius


@pytest.mark.parametrize("direction", [-1, +1], ids=["pay_out", "reel_in"])
def test_full_current_runs_the_cable_at_the_speed_limit(
    servo: EmulatedMX64, direction: int
) -> None:
    limit = servo.register("Current Limit")
    rows = fly_cable(servo, direction * limit, 1.0, implicit)
    assert rows["l"].size == 1000 and np.all(np.isfinite(rows["tension"]))
    v_max = no_load_cable_speed(servo)
    speed = -direction * rows["l_dot"]  # positive in the commanded direction
    # the back-EMF holds the spool within a few per cent of its no-load speed, never beyond
    assert speed.max() <= 1.05 * v_max, (speed.max(), v_max)
    assert speed[500:].min() >= 0.8 * v_max  # it does run at the limit
    assert rows["saturated"][500:].all()  # and says so
    # the payload hangs on a taut cable: tension near its weight (m g = 1.65 N)
    assert np.all(rows["tension"][200:] > 0.0)
    assert np.all(rows["tension"][200:] < 10.0)


def test_the_explicit_coupling_of_the_same_servo_blows_up(servo: EmulatedMX64) -> None:
    rows = fly_cable(servo, -servo.register("Current Limit"), 1.0, explicit)
    blew_up = rows["l"].size < 1000 or np.abs(rows["tension"]).max() > 100.0
    assert blew_up, np.abs(rows["tension"]).max()


def test_holding_current_keeps_the_payload_still(servo: EmulatedMX64) -> None:
    """The current that balances the payload's weight through the spool: the cable stays put
    (within the gear's Coulomb friction and the Goal Current's 3.36 mA steps)."""
    from hil.emulator.dynamixel import CURRENT_UNIT_A

    scenario = idealised(load_scenario("exp1_t1"))
    weight = scenario.plant.m * scenario.plant.g
    hold = round(weight * servo.params.spool_radius / servo.params.torque_constant / CURRENT_UNIT_A)
    rows = fly_cable(servo, hold, 1.0, implicit)
    assert np.abs(rows["l"] - rows["l"][0]).max() < 0.01
    assert not rows["saturated"].any()
