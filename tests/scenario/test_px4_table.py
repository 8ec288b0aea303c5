"""The scenario's [px4] table (the paper's thrust mapping u = k_f (f - G_s) + u_h, Section IV-B)
reaches the PX4 driver's mapping and the emulator's PX4 stand-ins; bad values are refused with
one line naming the file, the table and the key."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import pytest

from hil.bench.driver_node import Px4Adapter
from hil.emulator.plant import PlantEmulator
from hil.emulator.px4 import Px4Standin
from hil.emulator.px4_hitl import Px4SimLink
from hil.model.params import Px4Params
from hil.scenario import ScenarioError, idealised, load_scenario
from hil.scenario.loader import SCENARIO_DIR

BASE = (SCENARIO_DIR / "exp2_landing.toml").read_text()
PX4_TABLE = "\n[px4]\nu_h = 0.62\nk_f_gain = 0.25\n"


class _NoBus:
    """Enough of a bus session for the constructors of the emulator and the PX4 node (the one
    subscribes, the other keeps it)."""

    def subscribe(self, *args: Any, **kwargs: Any) -> None:
        return None


NO_BUS: Any = _NoBus()


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "px4.toml"
    path.write_text(text)
    return path


def test_without_a_px4_table_the_papers_values_apply() -> None:
    assert load_scenario("exp2_landing").px4 == Px4Params(u_h=0.56, k_f_gain=0.2)


def test_the_px4_table_reaches_the_driver_and_the_standins(tmp_path: Path) -> None:
    path = _write(tmp_path, BASE + PX4_TABLE)
    scenario = load_scenario(path)
    assert scenario.px4 == Px4Params(u_h=0.62, k_f_gain=0.25)
    G_s = (scenario.plant.M + scenario.plant.m) * scenario.plant.g

    # the PX4 driver, as its bench node builds it from the scenario file
    args = argparse.Namespace(
        scenario=str(path), url="udpin:127.0.0.1:0", px4_baud=921600, lockstep=True, keys=None
    )
    driver_mapping = Px4Adapter.from_args(args, NO_BUS).px4.config.mapping
    assert (driver_mapping.u_h, driver_mapping.k_f) == (0.62, pytest.approx(0.25 / G_s))
    assert driver_mapping.throttle(G_s) == pytest.approx(0.62)
    assert driver_mapping.throttle(G_s + 3.0) == pytest.approx(0.62 + 0.25 * 3.0 / G_s)

    # the emulator's PX4 stand-in: the thrust of the driver's throttle is the driver's thrust
    emulator = PlantEmulator(scenario, NO_BUS)
    try:
        assert isinstance(emulator.px4, Px4Standin)
        standin_mapping = emulator.px4.mapping
        assert standin_mapping == driver_mapping
        for f in (0.5 * G_s, G_s, G_s + 3.0):
            assert standin_mapping.thrust(driver_mapping.throttle(f)) == pytest.approx(f)
        # with the rotor model (as bundled) the motors' maximum holds hover at the table's u_h
        assert scenario.rotors.enabled
        thrust_max = emulator.px4.inner.mixer.thrust_max
        assert thrust_max == pytest.approx(scenario.rotors.motor_thrust_max(G_s, 0.62))
    finally:
        emulator.close()
    ideal = PlantEmulator(idealised(scenario), NO_BUS)
    try:  # without it, throttle 1 is all four motors at their maximum thrust
        assert isinstance(ideal.px4, Px4Standin)
        ideal_max = ideal.px4.inner.mixer.thrust_max
        assert ideal_max == pytest.approx((G_s + (1.0 - 0.62) * G_s / 0.25) / 4.0)
    finally:
        ideal.close()

    # the simulator link a real PX4 flies the plant through sizes its motors the same way
    link_emulator = PlantEmulator(
        scenario, NO_BUS, lockstep=False, px4_sim_link="tcpin:127.0.0.1:0"
    )
    try:
        assert isinstance(link_emulator.px4, Px4SimLink)
        assert link_emulator.px4.mixer.thrust_max == pytest.approx(thrust_max)
    finally:
        link_emulator.close()


@pytest.mark.parametrize(
    ("table", "expected"),
    [
        ("[px4]\nu_h = 1.5\n", "px4.u_h: must be in (0, 1), got 1.5"),
        ("[px4]\nu_h = true\n", "px4.u_h: expected a number, got true"),
        ("[px4]\nk_f_gain = 0.0\n", "px4.k_f_gain: must be > 0, got 0.0"),
        ("[px4]\nhover = 0.5\n", "px4: unknown key 'hover' (known: k_f_gain, u_h)"),
    ],
)
def test_bad_px4_values_name_the_file_table_and_key(
    tmp_path: Path, table: str, expected: str
) -> None:
    path = _write(tmp_path, BASE + "\n" + table)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "\n" not in message
    assert message == f"{path}: {expected}", message
