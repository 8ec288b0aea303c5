"""A real winch servo on the bench, as the hardware profile wires it: the winch driver talks to
the servo on its serial port, the emulator drives the emulated spool and cable with the torque
the servo reports. The "real" servo here is an MX-64 stand-in on a pseudo-terminal with its own
unloaded spool, outside the emulator, reached only through its serial port."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from hil.bench import BenchOptions, load_profile, run_bench
from hil.emulator.dynamixel import MeasuredWinch, WinchParams
from tests.support import until


@pytest.mark.wall_clock
def test_exp2_landing_with_a_real_winch_servo(tmp_path: Path) -> None:
    """The servo stand-in runs in a process of its own (``hil.emulator.servo_process``), as a
    real servo answers on its own: in the runner's process its answers waited for the
    recorder's threads, and the driver's reads timed out at start-up or went stale in flight."""
    ready, stats_file = tmp_path / "servo.json", tmp_path / "servo-stats.json"
    servo = subprocess.Popen(
        [sys.executable, "-m", "hil.emulator.servo_process", "--ready-file", str(ready),
         "--stats-file", str(stats_file)]
    )  # fmt: skip
    try:
        assert until(ready.exists, timeout_s=30.0), "the servo process did not come up"
        port = json.loads(ready.read_text())["port"]
        profile = tmp_path / "winch.toml"
        profile.write_text(f"[winch]\nport = '{port}'\nbaud = 57600\nid = 1\n")
        options = BenchOptions(
            lockstep=False, out=tmp_path / "winch.mcap", profile=load_profile(profile)
        )
        result = run_bench("exp2_landing", options)
    finally:
        servo.send_signal(signal.SIGTERM)
        servo.wait(timeout=10)
    packets = json.loads(stats_file.read_text())["packets"]
    assert result["status"] == "COMPLETE", (result["reason"], result["events"])
    kinds = [e["kind"] for e in result["events"]]
    assert "winch_fault" not in kinds
    assert packets > 1000  # every command went through the servo's link
    landing = result["landing"]
    assert landing["released"] and landing["landed_on_platform"], landing
    m = result["metrics"]
    print({k: m[k] for k in ("e_x_rms", "e_z_max", "e_l_max", "e_l_rms")}, landing)
    # twice the simulator's with the winch and rotor models (e_l max 58 mm, e_z max 40 mm,
    # e_x RMS 10.5 mm)
    assert m["e_l_max"] < 0.12 and m["e_z_max"] < 0.08 and m["e_x_rms"] < 0.021, m


def test_measured_winch_follows_the_torque_and_holds_without_it() -> None:
    """The coupling alone: the servo's torque balances the payload's weight on the emulated
    spool; without a torque the cable is held where it was, against the payload's pull."""
    now = [0.0]
    params = WinchParams()
    winch = MeasuredWinch(params, l0=1.0, clock=lambda: now[0])
    tension = 0.168 * 9.81
    l, l_dot, h = 1.0, 0.0, 0.001
    # hover: the torque that carries the tension plus nothing for friction (the spool sticks)
    winch.on_state(tension * params.spool_radius)
    for _ in range(200):
        winch.set_cable_state(l, l_dot)
        f_l = winch.step(h, tension).f_l
        assert f_l == pytest.approx(-tension, rel=1e-9)  # sticking: the cable stands still
        now[0] += h
        winch.on_state(tension * params.spool_radius)
    # the driver holds (no motor joint) while the cable pays out at 0.1 m/s: the emulated spool
    # stops it and holds, against the payload's pull
    winch.on_state(None)
    assert winch.holding
    m_payload = 0.168
    l_dot = 0.1
    for _ in range(2000):  # the payload pulls with its weight through the cable DOF
        winch.set_cable_state(l, l_dot)
        f_l = winch.step(h, tension).f_l
        l_ddot = (tension + f_l) / m_payload  # the cable's own equation at rest
        l_dot += h * l_ddot
        l += h * l_dot
    assert abs(l - 1.0) < 5e-3 and abs(l_dot) < 1e-3
    assert winch.holds == 1
    # and stale measurements hold too
    winch.on_state(0.01)
    assert not winch.holding
    now[0] += 1.0
    assert winch.holding
