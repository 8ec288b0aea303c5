"""The PX4 driver against the emulator's PX4 stand-in (real time, 127.0.0.1, free ports), and the
paper's (f, tau) -> (throttle, body rate) mapping."""

from __future__ import annotations

import math
import os
import select
import socket
import threading
import time
import tty
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from drivers.base import CycleStatus, DriverError, DriverState
from drivers.px4 import Px4Command, Px4Driver, Px4DriverConfig, Px4Mapping, px4_mode_name
from drivers.px4.spec import MAIN_OFFBOARD
from hil.emulator.px4 import Px4Standin, Px4StandinConfig, Px4StandinRunner
from hil.model.params import PlantParams
from tests.support import free_udp_port

PARAMS = PlantParams()
G_S = (PARAMS.M + PARAMS.m) * PARAMS.g
OFFBOARD, LOITER, LAND = (6, 0), (4, 3), (4, 6)


def wait_until(predicate: Callable[[], bool], timeout: float, poll: float = 0.02) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(poll)
    return predicate()


def driver_config(url: str, **changes: object) -> Px4DriverConfig:
    base: dict[str, object] = dict(
        url=url,
        mapping=Px4Mapping.from_params(PARAMS),
        heartbeat_wait_s=3.0,
        link_timeout_s=1.5,
        setpoint_timeout_s=0.3,
        ack_timeout_s=0.3,
        command_attempts=3,
        confirm_timeout_s=2.0,
    )
    base.update(changes)
    return Px4DriverConfig(**base)  # type: ignore[arg-type]


@pytest.fixture
def px4() -> Iterator[Px4Standin]:
    cfg = Px4StandinConfig(heartbeat_hz=2.0, failsafe_hold_s=0.8, land_detect_s=60.0)
    standin = Px4Standin(cfg, PARAMS)
    with Px4StandinRunner(standin) as runner:
        yield standin
    standin.close()
    assert runner.error is None


@pytest.fixture
def driver(px4: Px4Standin) -> Iterator[Px4Driver]:
    d = Px4Driver(driver_config(f"udpout:127.0.0.1:{px4.port}"))
    yield d
    d.close()


def fly(
    driver: Px4Driver, seconds: float, f: float, tau: np.ndarray, until: CycleStatus | None = None
) -> list[CycleStatus]:
    """The controller side: write at 100 Hz and read, for ``seconds`` or until ``until``."""
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end and until not in out:
        out.append(driver.write(Px4Command(f, tau)))
        out.append(driver.read())
        time.sleep(0.01)
    return out


# --- mapping --------------------------------------------------------------------------------


def test_mapping_uses_the_papers_constants() -> None:
    m = Px4Mapping.from_params(PARAMS)
    assert m.G_s == pytest.approx(23.52)
    assert (m.u_h, m.k_f, m.k_o, m.fre) == (0.56, pytest.approx(0.2 / 23.52), 250.0, 100.0)
    assert m.throttle(G_S) == pytest.approx(0.56)
    assert m.throttle(G_S + 2.0) == pytest.approx(0.56 + 0.2 * 2.0 / G_S)
    assert m.throttle(10 * G_S) == 1.0 and m.throttle(0.0) == pytest.approx(0.36)
    assert m.throttle(-100.0) == 0.0
    # rate = k_o * tau / fre = 2.5 tau, FLU torque -> FRD rate: (x, -y, -z)
    np.testing.assert_allclose(m.body_rates_frd(np.array([0.1, -0.2, 0.05])), [0.25, 0.5, -0.125])
    assert m.body_rates_frd(np.array([100.0, 0.0, 0.0]))[0] == pytest.approx(math.radians(220))
    # the stand-in's throttle -> thrust is the exact inverse (inside the throttle's range)
    for f in (10.0, G_S, 40.0, 70.0):
        assert m.thrust(m.throttle(f)) == pytest.approx(f)


def test_config_is_validated() -> None:
    with pytest.raises(ValueError, match="stream_rate_hz"):
        Px4DriverConfig(stream_rate_hz=20.0)
    with pytest.raises(ValueError, match="offboard_warmup_s"):
        Px4DriverConfig(offboard_warmup_s=0.5)
    with pytest.raises(ValueError, match="G_s"):
        Px4Mapping(G_s=-1.0)
    assert px4_mode_name(4, 3) == "AUTO.LOITER" and px4_mode_name(6, 0) == "OFFBOARD"


# --- configure ----------------------------------------------------------------------------


def test_configure_fails_clearly_without_a_vehicle() -> None:
    d = Px4Driver(driver_config(f"udpout:127.0.0.1:{free_udp_port()}", heartbeat_wait_s=0.3))
    try:
        with pytest.raises(DriverError, match="no HEARTBEAT"):
            d.configure()
        assert d.state is DriverState.ERROR
    finally:
        d.close()


def test_configure_refuses_a_non_px4_autopilot() -> None:
    from pymavlink.dialects.v20 import common as mavlink2

    port = free_udp_port()
    d = Px4Driver(driver_config(f"udpin:127.0.0.1:{port}", heartbeat_wait_s=2.0))

    class Sink:
        data = b""

        def write(self, b: bytes) -> None:
            self.data = bytes(b)

    sink = Sink()
    mav = mavlink2.MAVLink(sink, srcSystem=1, srcComponent=1)
    mav.heartbeat_send(2, 3, 0, 0, 3)  # autopilot 3: ArduPilot
    stop = threading.Event()

    def ardupilot() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            while not stop.wait(0.1):
                s.sendto(sink.data, ("127.0.0.1", port))

    sender = threading.Thread(target=ardupilot, daemon=True)
    sender.start()
    try:
        with pytest.raises(DriverError, match="not a PX4"):
            d.configure()
    finally:
        stop.set()
        sender.join(1.0)
        d.close()


def test_udpin_link_to_a_vehicle_that_sends_to_us() -> None:
    port = free_udp_port()
    standin = Px4Standin(Px4StandinConfig(heartbeat_hz=2.0, remote=("127.0.0.1", port)), PARAMS)
    d = Px4Driver(driver_config(f"udpin:127.0.0.1:{port}"))
    try:
        with Px4StandinRunner(standin):
            d.configure()
            assert d.state is DriverState.INACTIVE
            assert d.vehicle.autopilot == 12 and d.vehicle.mode == "POSCTL"
            assert d.read() is CycleStatus.OK
    finally:
        d.close()
        standin.close()


def test_serial_link_through_a_pty(px4: Px4Standin) -> None:
    """The Pixhawk path (a serial device + baud) on a pseudo-terminal bridged to the stand-in."""
    from pymavlink.dialects.v20 import common as mavlink2

    master, slave = os.openpty()
    tty.setraw(slave)
    stop = threading.Event()

    def bridge() -> None:  # serial bytes -> whole packets as datagrams, and back
        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = True
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.bind(("127.0.0.1", 0))
            while not stop.is_set():
                ready, _, _ = select.select([master, sock.fileno()], [], [], 0.05)
                if master in ready:
                    for msg in parser.parse_buffer(os.read(master, 4096)) or []:
                        if msg.get_type() != "BAD_DATA":
                            sock.sendto(bytes(msg.get_msgbuf()), ("127.0.0.1", px4.port))
                if sock.fileno() in ready:
                    os.write(master, sock.recv(65535))

    thread = threading.Thread(target=bridge, daemon=True)
    thread.start()
    d = Px4Driver(driver_config(os.ttyname(slave), baud=921600))
    try:
        d.configure()
        assert d.vehicle.autopilot == 12 and d.read() is CycleStatus.OK
        d.arm()
        assert px4.armed and d.vehicle.armed
        with pytest.raises(DriverError, match="disarm refused"):  # hovering: not landed
            d.disarm()
        d.disarm(force=True)
        assert not px4.armed
    finally:
        d.close()
        stop.set()
        thread.join(1.0)
        os.close(master)
        os.close(slave)


def test_serial_device_missing_is_a_clear_error() -> None:
    d = Px4Driver(driver_config("/dev/ttyACM-missing-px4"))
    with pytest.raises(DriverError, match="cannot open /dev/ttyACM-missing-px4"):
        d.configure()
    d.close()


# --- flight ---------------------------------------------------------------------------------


def test_activate_arm_offboard_stream_and_deactivate(driver: Px4Driver, px4: Px4Standin) -> None:
    driver.configure()
    assert driver.state is DriverState.INACTIVE and not px4.armed
    assert driver.write(Px4Command(G_S, np.zeros(3))) is CycleStatus.REJECTED  # not active yet

    t0 = time.monotonic()
    driver.activate()
    assert driver.state is DriverState.ACTIVE
    assert px4.armed and (px4.main_mode, px4.sub_mode) == OFFBOARD
    v = driver.vehicle
    assert v.armed and v.in_offboard and v.mode == "OFFBOARD" and not v.failsafe
    # PX4's rule was followed: > 1 s of setpoints before DO_SET_MODE
    first_sp = px4.setpoints()[0].t
    assert time.monotonic() - t0 >= 1.0 and px4.proof_of_life()
    assert first_sp < px4.t - 1.0

    # non-finite controller output is refused, never sent
    assert driver.write(Px4Command(math.nan, np.zeros(3))) is CycleStatus.REJECTED
    assert driver.write(Px4Command(G_S, np.array([0.0, math.inf, 0.0]))) is CycleStatus.REJECTED
    assert driver.state is DriverState.ACTIVE

    # a known (f, tau) through the paper's mapping, past the HEARTBEAT's confirmation deadline
    f, tau = G_S + 2.0, np.array([0.1, -0.2, 0.05])
    statuses = fly(driver, 2.2, f, tau)  # confirm_timeout_s = 2 s after the ack
    assert set(statuses) == {CycleStatus.OK}
    sp = px4.setpoints()
    last = sp[-1]
    assert last.type_mask == 0x80 and last.source == (1, 191)
    assert last.thrust == pytest.approx(0.56 + 0.2 / G_S * 2.0, abs=1e-6)
    np.testing.assert_allclose(last.rates_frd, [0.25, 0.5, -0.125], rtol=1e-6)
    assert all(math.isfinite(v) for s in sp for v in (*s.rates_frd, s.thrust))
    assert px4.counters.nonfinite == 0 and px4.counters.rejected == 0

    # stream rate, measured at the vehicle over the last second
    recent = [s.t for s in sp if s.t >= last.t - 1.0]
    rate = (len(recent) - 1) / (recent[-1] - recent[0])
    assert rate >= 50.0
    assert driver.vehicle.stream_rate_hz >= 50.0

    # and the stand-in flies it: hover + 2 N, the rate loop pushing towards the setpoint
    thrust, _ = px4.last_output
    assert thrust == pytest.approx(f, rel=1e-3)

    driver.deactivate()
    assert driver.state is DriverState.INACTIVE
    assert (px4.main_mode, px4.sub_mode) == LOITER and px4.armed and not px4.failsafe
    n = len(px4.setpoints())
    time.sleep(0.3)
    assert len(px4.setpoints()) == n  # the stream stopped
    assert driver.vehicle.mode == "AUTO.LOITER" and not driver.vehicle.streaming


def test_offboard_loss_and_the_vehicles_failsafe_are_reported(
    driver: Px4Driver, px4: Px4Standin
) -> None:
    driver.configure()
    driver.activate()
    fly(driver, 0.3, G_S, np.zeros(3))
    # the controller pauses: no write() -> the driver stops streaming -> PX4's failsafe
    paused = time.monotonic()
    assert wait_until(lambda: driver.read() is CycleStatus.FAULT, 3.0)
    assert time.monotonic() - paused >= 1.0  # setpoint timeout + COM_OF_LOSS_T
    assert driver.state is DriverState.ERROR
    assert any("offboard lost" in f and "AUTO.LOITER" in f for f in driver.status.faults)
    v = driver.vehicle
    assert v.offboard_lost and v.failsafe and v.mode == "AUTO.LOITER"
    assert not v.streaming
    # the vehicle's own escalation shows up too: hold, then land
    assert wait_until(lambda: driver.vehicle.mode == "AUTO.LAND", 2.0)
    assert driver.read() is CycleStatus.FAULT and "AUTO.LAND" in driver.status.detail
    # deactivate does not override the vehicle's failsafe
    driver.deactivate()
    assert (px4.main_mode, px4.sub_mode) == LAND and px4.failsafe


def test_offboard_acked_but_never_shown_is_a_fault(driver: Px4Driver, px4: Px4Standin) -> None:
    """PX4 acks a DO_SET_MODE it does not carry out (as for a main mode it does not know): the
    driver is active from the ack, and faults once no HEARTBEAT has shown OFFBOARD within
    confirm_timeout_s; the stream stops, which leaves the vehicle to its own failsafe."""
    driver.configure()
    px4.faults.ignore_mode_changes = True
    driver.activate()
    acked = time.monotonic()
    assert driver.state is DriverState.ACTIVE and px4.main_mode != MAIN_OFFBOARD
    statuses = fly(driver, 4.0, G_S, np.zeros(3), until=CycleStatus.FAULT)
    assert CycleStatus.FAULT in statuses
    assert time.monotonic() - acked >= 1.9  # confirm_timeout_s = 2 s
    assert driver.state is DriverState.ERROR
    expected = "offboard acknowledged but no HEARTBEAT showed OFFBOARD within 2 s (it shows POSCTL)"
    assert expected in driver.status.faults
    assert not driver.vehicle.streaming


def test_link_loss_is_a_fault(driver: Px4Driver, px4: Px4Standin) -> None:
    driver.configure()
    driver.activate()
    fly(driver, 0.2, G_S, np.zeros(3))
    px4.faults.drop_heartbeats = True
    lost = time.monotonic()
    statuses = fly(driver, 3.0, G_S, np.zeros(3), until=CycleStatus.TIMEOUT)
    assert CycleStatus.TIMEOUT in statuses
    assert time.monotonic() - lost >= 1.0  # link_timeout_s = 1.5 s after the last heartbeat
    assert driver.state is DriverState.ERROR
    assert any("link lost" in f for f in driver.status.faults)
    assert not driver.vehicle.streaming  # so PX4 falls back on its own failsafe
    assert wait_until(lambda: (px4.main_mode, px4.sub_mode) == LOITER, 2.0)


def test_activate_fails_safe_when_the_vehicle_stops_answering(
    driver: Px4Driver, px4: Px4Standin
) -> None:
    driver.configure()
    px4.faults.stop_answering = True
    with pytest.raises(DriverError, match="arm refused \\(no ack\\)"):
        driver.activate()
    assert driver.state is DriverState.ERROR and not driver.vehicle.streaming
    assert not px4.armed
