"""A real PX4 on the bench, as the hardware profile wires it: the emulator serves PX4's simulator
link, the PX4 driver talks to the autopilot's own MAVLink port. The autopilot here is the HITL
stand-in (``python -m hil.emulator.px4_hitl``), a separate process reached only through those
two links, as a Pixhawk on USB and TELEM2 would be."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from hil.bench import BenchOptions, load_profile, run_bench
from hil.bench.realtime import RT_PRIORITY
from hil.bus.config import free_tcp_port
from tests.support import free_udp_port


def _as_flight_controller() -> None:
    """The autopilot stand-in runs as a Pixhawk's firmware does, on its own clock: at the bench
    PX4 driver's SCHED_FIFO priority where the OS allows it. At SCHED_OTHER its attitude and
    rate loops waited behind the bench's SCHED_FIFO processes (2 of 3 runs ended on a slack
    cable or on the ground)."""
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(RT_PRIORITY["px4"]))


@pytest.mark.wall_clock
def test_exp2_landing_with_a_pixhawk_in_hitl(tmp_path: Path) -> None:
    sim_port, offboard_port = free_tcp_port(), free_udp_port()
    profile = tmp_path / "hitl.toml"
    profile.write_text(
        "[px4]\n"
        f"url = 'udpout:127.0.0.1:{offboard_port}'\n"
        f"sim_link = 'tcpin:127.0.0.1:{sim_port}'\n"
    )
    log = (tmp_path / "autopilot.log").open("wb")
    autopilot = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil.emulator.px4_hitl",
            "--sim",
            f"tcp:127.0.0.1:{sim_port}",
            "--port",
            str(offboard_port),
            "--scenario",  # the firmware's vehicle: its rotors are the plant's
            "exp2_landing",
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
        preexec_fn=_as_flight_controller,
    )
    try:
        options = BenchOptions(
            lockstep=False, out=tmp_path / "hitl.mcap", profile=load_profile(profile)
        )
        result = run_bench("exp2_landing", options)
    finally:
        autopilot.send_signal(signal.SIGTERM)
        autopilot.wait(10)
        log.close()
    output = (tmp_path / "autopilot.log").read_text()
    assert result["status"] == "COMPLETE", (result["reason"], result["events"], output)
    kinds = [e["kind"] for e in result["events"]]
    assert "sim_link_connected" in kinds and "sim_link_timeout" not in kinds
    landing = result["landing"]
    assert landing["released"] and landing["landed_on_platform"], landing
    m = result["metrics"]
    print({k: m[k] for k in ("e_x_rms", "e_z_max", "e_l_max")}, landing)
    # within twice the simulator's (e_z max 40 mm with the rotor model, e_x RMS 10.5 mm on
    # exp2_landing): the rate loop runs at the HIL_SENSOR rate (250 Hz) instead of the plant's
    assert m["e_z_max"] < 0.08 and m["e_x_rms"] < 0.021
    assert result["timing"]["latency_p50_ms"] is None  # the setpoints go to the real PX4
    assert autopilot.returncode == 0, output
