"""PX4's simulator link (HIL_SENSOR / HIL_GPS / HIL_STATE_QUATERNION out, HIL_ACTUATOR_CONTROLS
in) over real TCP with pymavlink on the other side, and the HITL autopilot stand-in closing the
loop through it with the PX4 driver on its offboard link."""

from __future__ import annotations

import math
import os
import select
import socket
import threading
import time
import tty
from collections.abc import Iterator

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from drivers.base import DriverState
from drivers.px4 import Px4Command, Px4Driver, Px4DriverConfig, Px4Mapping
from hil.emulator.px4 import Px4StandinConfig
from hil.emulator.px4_hitl import (
    MSG_HIL_STATE_QUATERNION,
    SENSOR_FIELDS_ALL,
    HitlAutopilot,
    Px4SimLink,
    SimLinkConfig,
    parse_sim_url,
)
from hil.frames import q_wxyz_from_euler_zyx, world_from_geodetic
from hil.model.params import PlantParams
from hil.model.state import IOMEGA, IQW, initial_state

PARAMS = PlantParams()
G_S = (PARAMS.M + PARAMS.m) * PARAMS.g
H = 0.001


class Px4Side:
    """What PX4 is on the simulator link: a TCP client speaking MAVLink 2 (pymavlink)."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(
            f"tcp:127.0.0.1:{port}", source_system=1, source_component=1
        )
        self.conn.mav = mavlink2.MAVLink(self.conn, srcSystem=1, srcComponent=1)
        self.conn.mav.robust_parsing = True
        self.inbox: list[object] = []

    def take(self, kind: str) -> list[object]:
        """The messages of one type received so far (others stay for later)."""
        while (msg := self.conn.recv_match(blocking=False)) is not None:
            self.inbox.append(msg)
        out = [m for m in self.inbox if m.get_type() == kind]  # type: ignore[attr-defined]
        self.inbox = [m for m in self.inbox if m.get_type() != kind]  # type: ignore[attr-defined]
        return out

    def controls(self, u: tuple[float, float, float, float], armed: bool = True) -> None:
        controls = [*u, *([0.0] * 12)]
        self.conn.mav.hil_actuator_controls_send(0, controls, 1 | (128 if armed else 0), 0)

    def close(self) -> None:
        self.conn.close()


@pytest.fixture
def link() -> Iterator[Px4SimLink]:
    sim = Px4SimLink(SimLinkConfig(url="tcpin:127.0.0.1:0"), PARAMS)
    yield sim
    sim.close()


@pytest.fixture
def px4(link: Px4SimLink) -> Iterator[Px4Side]:
    side = Px4Side(link.port)
    deadline = time.monotonic() + 2.0
    while not link.connected and time.monotonic() < deadline:
        link.poll()
        time.sleep(0.005)
    assert link.connected
    yield side
    side.close()


def run(link: Px4SimLink, x: np.ndarray, t0: float, seconds: float) -> tuple[float, np.ndarray]:
    """Step the link on a simulated 1 kHz clock; the last (f, tau_flu)."""
    out: tuple[float, np.ndarray] = (0.0, np.zeros(3))
    for k in range(round(seconds / H)):
        out = link.step(t0 + k * H, x)
    return out


def received(px4: Px4Side, kind: str, wait_s: float = 0.3) -> list[object]:
    time.sleep(wait_s)  # loopback TCP: everything sent is there by then
    return px4.take(kind)


def test_sim_urls_are_parsed_and_bad_ones_named() -> None:
    assert parse_sim_url("tcpin:0.0.0.0:4560") == ("tcpin", "0.0.0.0", 4560)
    assert parse_sim_url("serial:/dev/ttyACM0:921600") == ("serial", "/dev/ttyACM0", 921600)
    for bad in ("tcp:1.2.3.4:4560", "tcpin:4560", "serial:/dev/ttyACM0", "udp:x:1"):
        with pytest.raises(ValueError, match="simulator link"):
            parse_sim_url(bad)
    with pytest.raises(ValueError, match="cannot open"):
        Px4SimLink(SimLinkConfig(url="serial:/dev/does-not-exist:921600"))


def test_sensors_of_a_vehicle_at_rest(link: Px4SimLink, px4: Px4Side) -> None:
    x = initial_state(np.array([1.0, -2.0, 1.5, 1.0]))
    run(link, x, 10.0, 0.2)
    sensors = received(px4, "HIL_SENSOR")
    assert 49 <= len(sensors) <= 51  # 250 Hz for 0.2 s
    stamps = np.array([m.time_usec for m in sensors])
    assert np.all(np.diff(stamps) == 4000)
    for m in sensors[1:]:
        assert m.fields_updated == SENSOR_FIELDS_ALL
        np.testing.assert_allclose([m.xacc, m.yacc, m.zacc], [0.0, 0.0, -PARAMS.g], atol=1e-5)
        np.testing.assert_allclose([m.xgyro, m.ygyro, m.zgyro], 0.0, atol=1e-7)
        assert m.pressure_alt == pytest.approx(1.5, abs=1e-4)
        assert m.abs_pressure == pytest.approx(1013.07, abs=0.01)  # 1.5 m up, standard air
    gps = received(px4, "HIL_GPS", 0.0)
    assert len(gps) in (2, 3)  # 10 Hz
    g = gps[-1]
    assert g.fix_type == 3
    p_world = world_from_geodetic(g.lat * 1e-7, g.lon * 1e-7, g.alt * 1e-3, link.config.origin)
    np.testing.assert_allclose(p_world, [1.0, -2.0, 1.5], atol=0.02)  # degE7 ~ 1 cm


def test_a_rolled_vehicle_feels_gravity_sideways(link: Px4SimLink, px4: Px4Side) -> None:
    roll = math.radians(30.0)
    x = initial_state(np.array([0.0, 0.0, 1.0, 1.0]))
    x[IQW : IQW + 4] = q_wxyz_from_euler_zyx(np.array(roll), np.array(0.0), np.array(0.0))
    x[IOMEGA] = 0.4  # rolling about the forward axis (the same x in FLU and FRD)
    run(link, x, 0.0, 0.05)
    m = received(px4, "HIL_SENSOR")[-1]
    # FLU specific force R^T (0, 0, g) = (0, g sin(roll), g cos(roll)); FRD flips y and z
    g = PARAMS.g
    np.testing.assert_allclose(
        [m.xacc, m.yacc, m.zacc], [0.0, -g * math.sin(roll), -g * math.cos(roll)], atol=1e-5
    )
    np.testing.assert_allclose([m.xgyro, m.ygyro, m.zgyro], [0.4, 0.0, 0.0], atol=1e-6)


def test_ground_truth_at_the_interval_px4_asks_for(link: Px4SimLink, px4: Px4Side) -> None:
    x = initial_state(np.array([0.5, 0.25, 2.0, 1.0]))
    run(link, x, 0.0, 0.05)
    assert received(px4, "HIL_STATE_QUATERNION", 0.05) == []  # nobody asked yet
    px4.conn.mav.command_long_send(
        1, 51, 511, 0, MSG_HIL_STATE_QUATERNION, 5000, 0, 0, 0, 0, 0
    )  # what PX4 sends right after connecting
    time.sleep(0.05)
    run(link, x, 0.05, 0.1)
    acks = received(px4, "COMMAND_ACK", 0.05)
    assert [(a.command, a.result) for a in acks] == [(511, 0)]
    states = received(px4, "HIL_STATE_QUATERNION", 0.0)
    assert 19 <= len(states) <= 21  # every 5 ms for 0.1 s
    s = states[-1]
    # level, heading east (world x): PX4's NED-from-FRD quaternion is a yaw of +90 deg
    np.testing.assert_allclose(
        s.attitude_quaternion, [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)], atol=1e-6
    )
    p_world = world_from_geodetic(s.lat * 1e-7, s.lon * 1e-7, s.alt * 1e-3, link.config.origin)
    np.testing.assert_allclose(p_world, [0.5, 0.25, 2.0], atol=0.02)


def test_actuator_controls_drive_the_motors(link: Px4SimLink, px4: Px4Side) -> None:
    x = initial_state(np.array([0.0, 0.0, 1.0, 1.0]))
    u_hover = G_S / 4.0 / link.mixer.thrust_max
    px4.controls((u_hover,) * 4)
    time.sleep(0.05)
    f, tau = run(link, x, 0.0, 0.5)  # 0.5 s = 16 motor time constants
    assert link.counters.actuator_controls == 1
    assert f == pytest.approx(G_S, rel=1e-6)
    np.testing.assert_allclose(tau, 0.0, atol=1e-9)

    # PX4's motor order: 1 front-right, 2 rear-left, 3 front-left, 4 rear-right
    d = 0.05
    px4.controls((u_hover + d, u_hover, u_hover + d, u_hover))  # front up: nose-up pitch
    time.sleep(0.05)
    f, tau = run(link, x, 0.5, 0.5)
    assert tau[1] < 0.0 and abs(tau[0]) < 1e-6  # FLU y points left: nose up is negative
    px4.controls((u_hover + d, u_hover, u_hover, u_hover + d))  # right side up: roll left
    time.sleep(0.05)
    f, tau = run(link, x, 1.0, 0.5)
    assert tau[0] < 0.0 and abs(tau[1]) < 1e-6  # the pitch step has settled
    arm = link.rotors.arm_length / math.sqrt(2.0)
    assert tau[0] == pytest.approx(-2 * d * link.mixer.thrust_max * arm, rel=1e-6)
    assert f == pytest.approx(G_S + 2 * d * link.mixer.thrust_max, rel=1e-6)


def test_disarmed_malformed_and_out_of_range_outputs_are_not_flown(
    link: Px4SimLink, px4: Px4Side
) -> None:
    x = initial_state(np.array([0.0, 0.0, 1.0, 1.0]))
    px4.controls((0.5,) * 4, armed=False)
    time.sleep(0.05)
    f, _ = run(link, x, 0.0, 0.2)
    assert f == 0.0
    px4.controls((0.5,) * 4)
    time.sleep(0.05)
    f_ok, _ = run(link, x, 0.2, 0.3)
    f_expected = 0.5 * 4 * link.mixer.thrust_max
    assert f_ok == pytest.approx(f_expected, rel=1e-3)  # 10 motor time constants
    before = link.counters.rejected
    px4.controls((math.nan, 0.5, 0.5, 0.5))
    px4.controls((1.5, 0.5, 0.5, 0.5))
    sock = px4.conn.port
    sock.sendall(os.urandom(300))
    good = mavlink2.MAVLink_hil_actuator_controls_message(0, [0.0] * 16, 129, 0)
    packet = bytearray(good.pack(mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)))
    packet[-1] ^= 0xFF  # bad CRC
    sock.sendall(bytes(packet))
    time.sleep(0.1)
    f_after, _ = run(link, x, 0.5, 0.2)
    assert f_after == pytest.approx(f_expected, rel=1e-6)  # nothing of that was acted upon
    assert link.counters.rejected_controls == 2
    assert link.counters.rejected > before + 2
    # and the link still works
    px4.controls((0.0,) * 4)
    time.sleep(0.05)
    f_zero, _ = run(link, x, 0.7, 0.5)
    assert f_zero < 0.01


def test_silent_autopilot_stops_the_motors(link: Px4SimLink, px4: Px4Side) -> None:
    events: list[tuple[str, str]] = []
    link.on_event = lambda kind, detail: events.append((kind, detail))
    x = initial_state(np.array([0.0, 0.0, 1.0, 1.0]))
    px4.controls((0.5,) * 4)
    time.sleep(0.05)
    f, _ = run(link, x, 0.0, 0.4)
    assert f > 1.0 and link.armed
    f, _ = run(link, x, 0.4, 0.4)  # 0.8 s since the only output: past the 0.5 s timeout
    assert not link.armed and link.counters.actuator_timeouts == 1
    assert f < 0.01
    assert [k for k, _ in events] == ["sim_link_timeout"]


def test_the_peer_going_away_is_reported_and_a_new_one_accepted(link: Px4SimLink) -> None:
    events: list[str] = []
    link.on_event = lambda kind, _detail: events.append(kind)
    first = Px4Side(link.port)
    x = initial_state(np.array([0.0, 0.0, 1.0, 1.0]))
    run(link, x, 0.0, 0.05)
    first.close()
    time.sleep(0.05)
    run(link, x, 0.05, 0.05)
    assert not link.connected
    second = Px4Side(link.port)
    time.sleep(0.05)
    run(link, x, 0.1, 0.1)
    assert link.connected and len(received(second, "HIL_SENSOR")) >= 20
    second.close()
    assert events == ["sim_link_connected", "sim_link_lost", "sim_link_connected"]


def test_hitl_autopilot_closes_the_loop_through_the_link(link: Px4SimLink) -> None:
    """Driver -> offboard link -> emulated Pixhawk -> HIL_ACTUATOR_CONTROLS -> motors, with the
    gyro and attitude of the plant coming back over HIL_SENSOR / HIL_STATE_QUATERNION."""
    autopilot = HitlAutopilot(
        "127.0.0.1", link.port, Px4StandinConfig(heartbeat_hz=2.0), PARAMS, link.config.origin
    )
    stop = threading.Event()
    thread = threading.Thread(target=autopilot.run, args=(stop,), daemon=True)
    thread.start()
    driver = Px4Driver(
        Px4DriverConfig(
            url=f"udpout:127.0.0.1:{autopilot.port}",
            mapping=Px4Mapping.from_params(PARAMS),
            heartbeat_wait_s=5.0,
        )
    )
    x = initial_state(np.array([0.0, 0.0, 1.0, 1.0]))
    out: dict[str, tuple[float, np.ndarray]] = {}

    def plant() -> None:  # the emulator's real-time loop, plant held still
        t0 = time.monotonic()
        while not stop.is_set():
            out["last"] = link.step(time.monotonic() - t0, x)
            time.sleep(0.001)

    plant_thread = threading.Thread(target=plant, daemon=True)
    plant_thread.start()
    try:
        driver.configure()
        driver.write(Px4Command(G_S, np.zeros(3)))
        driver.activate()
        assert driver.state is DriverState.ACTIVE
        assert driver.vehicle.armed and driver.vehicle.in_offboard
        for _ in range(50):  # hover command, plant level and still
            driver.write(Px4Command(G_S, np.zeros(3)))
            time.sleep(0.01)
        f, tau = out["last"]
        assert f == pytest.approx(G_S, rel=0.02)
        np.testing.assert_allclose(tau, 0.0, atol=1e-3)
        x[IOMEGA] = 0.5  # the plant rolls (FLU x) against a zero rate setpoint
        for _ in range(30):
            driver.write(Px4Command(G_S, np.zeros(3)))
            time.sleep(0.01)
        f, tau = out["last"]
        assert tau[0] < -0.01  # the rate loop, fed by HIL_SENSOR's gyro, pushes back
        assert autopilot.sensors > 100
        assert link.counters.states_sent > 100  # it asked for ground truth, as PX4 does
        driver.deactivate()
    finally:
        driver.close()
        stop.set()
        thread.join(2.0)
        plant_thread.join(2.0)
        autopilot.close()
    assert autopilot.outputs_sent == autopilot.sensors  # one output per HIL_SENSOR
    assert link.counters.rejected == 0


def test_autopilot_without_a_simulator_fails_clearly() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    autopilot = HitlAutopilot("127.0.0.1", port, connect_timeout_s=0.3)
    with pytest.raises(ConnectionError, match="no simulator accepted"):
        autopilot.run(threading.Event())
    autopilot.close()


def test_serial_link_of_a_pixhawk_on_usb() -> None:
    """``serial:DEVICE:BAUD`` (HITL over a Pixhawk's USB port) on a pseudo-terminal."""
    master, slave = os.openpty()
    tty.setraw(slave)
    link = Px4SimLink(SimLinkConfig(url=f"serial:{os.ttyname(slave)}:921600"), PARAMS)
    try:
        assert link.connected and link.port == 0
        x = initial_state(np.array([0.0, 0.0, 1.0, 1.0]))
        run(link, x, 0.0, 0.1)
        parser = mavlink2.MAVLink(None)
        data = b""
        while select.select([master], [], [], 0.1)[0]:  # a pty hands its bytes out in chunks
            data += os.read(master, 65536)
        got = parser.parse_buffer(data) or []
        sensors = [m for m in got if m.get_type() == "HIL_SENSOR"]
        assert len(sensors) >= 20 and sensors[-1].zacc == pytest.approx(-PARAMS.g, abs=1e-5)
        px4 = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        msg = px4.hil_actuator_controls_encode(0, [0.5] * 4 + [0.0] * 12, 129, 0)
        os.write(master, bytes(msg.pack(px4)))
        time.sleep(0.05)
        f, _ = run(link, x, 0.1, 0.5)
        assert f == pytest.approx(2.0 * link.mixer.thrust_max, rel=1e-6)
    finally:
        link.close()
        os.close(master)
        os.close(slave)
