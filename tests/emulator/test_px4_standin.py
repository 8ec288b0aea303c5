"""The PX4 stand-in against pymavlink (lockstep on a simulated clock), its inner-loop physics,
and MAVSDK 4.x connecting to it in real time. All traffic on 127.0.0.1, ports chosen free."""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from drivers.px4.mapping import Px4Mapping
from hil.emulator.px4 import (
    InnerLoop,
    Px4Standin,
    Px4StandinConfig,
    Px4StandinRunner,
    RateGains,
    custom_mode_word,
)
from hil.model import dynamics as dyn
from hil.model.disturbances import pack_gusts, pack_impulses
from hil.model.params import PlantParams
from hil.model.rotors import RotorParams
from hil.model.state import IOMEGA, IQDOT, IQW, initial_state

PARAMS = PlantParams()
G_S = (PARAMS.M + PARAMS.m) * PARAMS.g
HOVER = initial_state(np.array([0.0, 0.0, 5.0, 1.0]))
DT = 0.001

# custom_mode words exactly as PX4 packs them (main << 16 | sub << 24)
POSCTL_WORD = 0x00030000
OFFBOARD_WORD = 0x00060000
LOITER_WORD = 0x03040000
LAND_WORD = 0x06040000


class Gcs:
    """A pymavlink peer on its own UDP socket (sysid 255 / compid 190, like a GCS)."""

    def __init__(self, standin: Px4Standin) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.dest = ("127.0.0.1", standin.port)
        self.out = _Capture()
        self.mav = mavlink2.MAVLink(self.out, srcSystem=255, srcComponent=190)
        self.rx = mavlink2.MAVLink(None)
        self.rx.robust_parsing = True
        self.raw_in: list[bytes] = []

    def close(self) -> None:
        self.sock.close()

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.dest)

    def packet(self, build: Callable[[Any], None]) -> bytes:
        build(self.mav)
        return self.out.data

    def send(self, build: Callable[[Any], None]) -> None:
        self.send_raw(self.packet(build))

    def heartbeat(self) -> None:
        self.send(lambda m: m.heartbeat_send(6, 8, 0, 0, 4))

    def command(self, cmd: int, *params: float, target: tuple[int, int] = (1, 1)) -> None:
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.send(lambda m: m.command_long_send(target[0], target[1], cmd, 0, *p))

    def setpoint(self, rates: tuple[float, float, float], thrust: float, mask: int = 0x80) -> None:
        self.send(
            lambda m: m.set_attitude_target_send(
                0, 1, 1, mask, [1.0, 0.0, 0.0, 0.0], *rates, thrust
            )
        )

    def receive(self) -> list[Any]:
        msgs: list[Any] = []
        while True:
            try:
                data, _ = self.sock.recvfrom(65535)
            except BlockingIOError:
                return msgs
            self.raw_in.append(data)
            msgs.extend(self.rx.parse_buffer(data) or [])


class _Capture:
    def __init__(self) -> None:
        self.data = b""

    def write(self, data: bytes) -> None:
        self.data = bytes(data)


class Bench:
    """Lockstep: a stand-in, a GCS peer and a simulated clock (1 kHz)."""

    def __init__(self, config: Px4StandinConfig | None = None) -> None:
        cfg = config or Px4StandinConfig(attitude_hz=0.0, imu_hz=0.0, heartbeat_hz=2.0)
        self.px4 = Px4Standin(cfg, PARAMS)
        self.gcs = Gcs(self.px4)
        self.t = 0.0
        self.state = HOVER.copy()
        self.log: list[tuple[float, Any]] = []
        self.output: tuple[float, np.ndarray] = (0.0, np.zeros(3))
        self.gcs.heartbeat()
        self.step()

    def close(self) -> None:
        self.gcs.close()
        self.px4.close()

    def step(self) -> None:
        self.output = self.px4.step(self.t, self.state)
        self.log.extend((self.t, m) for m in self.gcs.receive())
        self.t = round(self.t + DT, 9)

    def run(self, duration: float, every: Callable[[float], None] | None = None) -> None:
        end = self.t + duration - 1e-9
        while self.t < end:
            if every is not None:
                every(self.t)
            self.step()

    def wait_for(
        self, kind: str, timeout: float = 0.05, start: int | None = None, **fields: Any
    ) -> Any:
        """The first such message logged from index ``start`` (default: from now) on."""
        start = len(self.log) if start is None else start
        end = self.t + timeout
        while True:
            for _, m in self.log[start:]:
                if m.get_type() == kind and all(getattr(m, k) == v for k, v in fields.items()):
                    return m
            if self.t >= end:
                raise AssertionError(f"no {kind} {fields} within {timeout} s")
            self.step()

    def ack(self, cmd: int, *params: float, target: tuple[int, int] = (1, 1)) -> int:
        start = len(self.log)
        self.gcs.command(cmd, *params, target=target)
        return int(self.wait_for("COMMAND_ACK", start=start, command=cmd).result)

    def heartbeats(self, since: float = 0.0) -> list[Any]:
        return [m for t, m in self.log if t >= since and m.get_type() == "HEARTBEAT"]

    def stream(self, rate_hz: float, rates=(0.0, 0.0, 0.0), thrust: float = 0.56):
        period = round(1000.0 / rate_hz)
        return lambda t: (
            self.gcs.setpoint(rates, thrust) if round(t * 1000.0) % period == 0 else None
        )

    def into_offboard(self, thrust: float = 0.56) -> None:
        assert self.ack(400, 1.0) == 0
        self.run(1.2, self.stream(20.0, thrust=thrust))
        assert self.ack(176, 1.0, 6.0, 0.0) == 0


@pytest.fixture
def bench():
    b = Bench()
    yield b
    b.close()


# --- HEARTBEAT, acks, modes ------------------------------------------------------------------


def test_heartbeat_fields_as_px4_packs_them(bench: Bench) -> None:
    bench.run(2.0)
    hb = bench.heartbeats()
    assert 4 <= len(hb) <= 5  # 2 Hz
    first = hb[0]
    assert (first.get_srcSystem(), first.get_srcComponent()) == (1, 1)
    assert (first.type, first.autopilot) == (2, 12)
    assert first.base_mode == 1 | 64 | 16  # custom mode, manual input + stabilize (POSCTL)
    assert first.custom_mode == POSCTL_WORD == custom_mode_word(3)
    assert first.system_status == 3  # STANDBY
    assert bench.gcs.raw_in[0][0] == 0xFD  # MAVLink 2

    assert bench.ack(400, 1.0) == 0
    bench.run(0.6)
    hb = bench.heartbeats()[-1]
    assert hb.base_mode == 1 | 64 | 16 | 128 and hb.system_status == 4  # armed, ACTIVE

    bench.run(1.2, bench.stream(20.0))
    assert bench.ack(176, 1.0, 6.0, 0.0) == 0
    bench.run(0.6, bench.stream(20.0))
    hb = bench.heartbeats()[-1]
    assert (hb.base_mode, hb.custom_mode, hb.system_status) == (1 | 128, OFFBOARD_WORD, 4)

    assert bench.ack(176, 1.0, 4.0, 3.0) == 0  # Hold, what MAVSDK's offboard.stop() sends
    bench.run(0.6)
    hb = bench.heartbeats()[-1]
    assert (hb.base_mode, hb.custom_mode) == (1 | 4 | 8 | 16 | 128, LOITER_WORD)


def test_commands_are_acknowledged_like_px4(bench: Bench) -> None:
    ack = bench.ack  # result codes: 0 ACCEPTED, 1 TEMPORARILY_REJECTED, 2 DENIED, 3 UNSUPPORTED
    assert ack(31000, 1.0) == 3  # MAV_CMD_USER_1: unknown
    assert ack(400, 0.5) == 2  # arm with a nonsense param1
    assert ack(400, 1.0) == 0 and bench.px4.armed
    last = [msg for _, msg in bench.log if msg.get_type() == "COMMAND_ACK"][-1]
    assert (last.target_system, last.target_component) == (255, 190)

    # REQUEST_MESSAGE(AUTOPILOT_VERSION): ack, then the message
    start = len(bench.log)
    assert ack(512, 148.0) == 0
    version = bench.wait_for("AUTOPILOT_VERSION", start=start)
    assert version.capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert ack(512, 9999.0) == 2

    # SET_MESSAGE_INTERVAL: ATTITUDE_QUATERNION at 10 Hz
    assert ack(511, 31.0, 100_000.0) == 0
    since = bench.t
    bench.run(1.0)
    n = sum(1 for t, m in bench.log if t >= since and m.get_type() == "ATTITUDE_QUATERNION")
    assert 9 <= n <= 11
    assert ack(511, 31.0, -1.0) == 0

    # Another vehicle's command is neither acked nor acted upon
    before = bench.px4.counters.wrong_target
    bench.gcs.command(400, 0.0, target=(7, 1))
    bench.run(0.05)
    assert bench.px4.counters.wrong_target == before + 1 and bench.px4.armed

    # The packed heartbeat word in param2 casts to main mode 0: acked, but nothing changes
    bench.run(1.2, bench.stream(20.0))
    assert ack(176, 1.0, float(OFFBOARD_WORD), 0.0) == 0
    bench.run(0.6, bench.stream(20.0))
    assert bench.heartbeats()[-1].custom_mode == POSCTL_WORD


def test_offboard_needs_setpoints_above_2hz_for_1s(bench: Bench) -> None:
    assert bench.ack(400, 1.0) == 0
    assert bench.ack(176, 1.0, 6.0, 0.0) == 1  # no setpoint yet
    bench.run(2.0, bench.stream(1.0))  # a stream below 2 Hz never counts
    assert bench.ack(176, 1.0, 6.0, 0.0) == 1
    bench.run(0.5, bench.stream(10.0))
    assert bench.ack(176, 1.0, 6.0, 0.0) == 1  # 0.5 s of 10 Hz: too early
    bench.run(0.6, bench.stream(10.0))
    assert bench.ack(176, 1.0, 6.0, 0.0) == 0  # > 1 s: accepted
    bench.run(0.6, bench.stream(10.0))
    assert bench.heartbeats()[-1].custom_mode == OFFBOARD_WORD
    # Through the whole stack: hover throttle, zero rates -> f = G_s, no torque
    f, tau = bench.output
    assert f == pytest.approx(G_S, rel=1e-6)
    np.testing.assert_allclose(tau, 0.0, atol=1e-9)


def test_offboard_loss_holds_then_lands() -> None:
    cfg = Px4StandinConfig(attitude_hz=0.0, imu_hz=0.0, heartbeat_hz=2.0, failsafe_hold_s=2.0)
    bench = Bench(cfg)
    try:
        bench.into_offboard()
        bench.run(0.5, bench.stream(20.0))
        t_stop = bench.t
        modes: list[tuple[float, int, int]] = []
        bench.run(4.0, lambda t: modes.append((t, bench.px4.custom_mode, bench.px4.system_status)))
        t_loiter = next(t for t, word, _ in modes if word == LOITER_WORD)
        t_land = next(t for t, word, _ in modes if word == LAND_WORD)
        assert t_loiter - t_stop == pytest.approx(1.0, abs=0.06)  # COM_OF_LOSS_T
        assert t_land - t_loiter == pytest.approx(2.0, abs=0.01)  # failsafe_hold_s
        seen = [(m.custom_mode, m.system_status) for m in bench.heartbeats(since=t_stop)]
        assert (OFFBOARD_WORD, 4) in seen
        assert (LOITER_WORD, 5) in seen  # CRITICAL: armed in failsafe
        assert (LAND_WORD, 5) in seen
        # a mode switch by the operator ends the failsafe
        assert bench.ack(176, 1.0, 4.0, 3.0) == 0
        assert (bench.px4.custom_mode, bench.px4.system_status) == (LOITER_WORD, 4)
    finally:
        bench.close()


def test_malformed_input_is_ignored_and_counted(bench: Bench) -> None:
    px4, gcs = bench.px4, bench.gcs
    arm = gcs.packet(lambda m: m.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    c = px4.counters

    rng = np.random.default_rng(7)
    for _ in range(30):
        gcs.send_raw(rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8).tobytes())
    bench.run(0.02)
    assert c.rejected >= 30 and c.commands == {}

    before = c.bad_data
    bad_crc = bytearray(arm)
    bad_crc[-1] ^= 0xFF
    gcs.send_raw(bytes(bad_crc))
    bench.run(0.01)
    assert c.bad_data == before + 1

    before = c.truncated
    gcs.send_raw(arm[: len(arm) // 2])  # the rest never comes; must not eat the next packet
    bench.run(0.01)
    assert c.truncated == before + 1

    before = c.unknown_id
    payload = b"\x01\x02\x03"
    unknown = bytes([0xFD, len(payload), 0, 0, 0, 255, 190, 0x39, 0x30, 0x00]) + payload + b"\0\0"
    gcs.send_raw(unknown)  # message id 12345
    bench.run(0.01)
    assert c.unknown_id == before + 1

    before = c.nonfinite
    gcs.setpoint((math.nan, 0.0, 0.0), 0.5)
    gcs.setpoint((0.0, 0.0, 0.0), math.inf)
    gcs.command(176, 1.0, math.nan, 0.0)
    bench.run(0.02)
    assert c.nonfinite == before + 3
    before = c.unsupported_setpoint
    gcs.setpoint((0.0, 0.0, 0.0), 0.5, mask=0x07)  # an attitude setpoint: not emulated
    bench.run(0.01)
    assert c.unsupported_setpoint == before + 1
    assert c.setpoints == 0 and not px4.proof_of_life()  # none of it counted as a setpoint
    assert not px4.armed and px4.custom_mode == POSCTL_WORD

    # still working: a valid command right after the garbage
    assert bench.ack(400, 1.0) == 0 and px4.armed


# --- telemetry from the plant state ---------------------------------------------------------


def test_attitude_and_imu_streams_from_plant_state() -> None:
    cfg = Px4StandinConfig(attitude_hz=50.0, imu_hz=25.0, heartbeat_hz=1.0)
    bench = Bench(cfg)
    try:
        x = HOVER.copy()
        yaw = math.pi / 2  # body x along world y = north: NED heading 0
        x[IQW : IQW + 4] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        x[IOMEGA : IOMEGA + 3] = [0.1, 0.2, 0.3]
        bench.state = x
        since = bench.t
        bench.run(1.0)
        att = [m for t, m in bench.log if t >= since and m.get_type() == "ATTITUDE_QUATERNION"]
        imu = [m for t, m in bench.log if t >= since and m.get_type() == "HIGHRES_IMU"]
        assert 49 <= len(att) <= 51 and 24 <= len(imu) <= 26
        a = att[-1]
        np.testing.assert_allclose([a.q1, a.q2, a.q3, a.q4], [1, 0, 0, 0], atol=1e-6)
        np.testing.assert_allclose([a.rollspeed, a.pitchspeed, a.yawspeed], [0.1, -0.2, -0.3], 1e-6)
        i = imu[-1]
        np.testing.assert_allclose([i.xacc, i.yacc, i.zacc], [0, 0, -PARAMS.g], atol=1e-5)
        np.testing.assert_allclose([i.xgyro, i.ygyro, i.zgyro], [0.1, -0.2, -0.3], atol=1e-6)
        np.testing.assert_allclose([i.xmag, i.ymag, i.zmag], [0.21, 0.01, 0.42], atol=1e-6)
        assert i.pressure_alt == pytest.approx(5.0)
        assert i.abs_pressure == pytest.approx(1012.66, abs=0.05)
    finally:
        bench.close()


# --- faults ------------------------------------------------------------------------------


def test_fault_options(bench: Bench) -> None:
    bench.px4.faults.drop_heartbeats = True
    since = bench.t
    bench.run(1.5)
    assert bench.heartbeats(since) == []
    bench.px4.faults.drop_heartbeats = False

    bench.px4.faults.stop_answering = True
    bench.gcs.command(400, 1.0)
    bench.run(0.5)
    assert not bench.px4.armed
    assert not [m for t, m in bench.log if m.get_type() == "COMMAND_ACK"]
    bench.px4.faults.stop_answering = False

    bench.px4.faults.latency_s = 0.2
    sent = bench.t
    bench.gcs.command(400, 1.0)
    bench.wait_for("COMMAND_ACK", timeout=1.0, start=0, command=400)
    received = next(t for t, m in bench.log if m.get_type() == "COMMAND_ACK")
    assert received - sent == pytest.approx(0.4, abs=0.005)  # 0.2 s each way


# --- inner-loop physics ------------------------------------------------------------------------


def make_inner(tau_s: float = 0.03) -> InnerLoop:
    mapping = Px4Mapping(G_S)
    return InnerLoop(mapping, RotorParams(motor_tau_s=tau_s), RateGains(), PARAMS.J)


def run_inner(inner: InnerLoop, seconds: float, throttle: float, rates=(0.0, 0.0, 0.0)):
    out = []
    for _ in range(round(seconds / DT)):
        out.append(inner.update(DT, throttle, np.array(rates), np.zeros(3), True))
    return out


def test_the_compiled_update_is_the_inner_loop_built_of_its_python_parts() -> None:
    """InnerLoop.update (one compiled call) against the same loop composed of RateController,
    QuadXMixer, the motors' curve and MotorLag in Python: equal to the bit, with and without
    the rotor model, through saturation and a disarm."""
    from hil.frames import flu_from_frd
    from hil.model import rotors

    for ro in (RotorParams(motor_tau_s=0.03), RotorParams(enabled=True, thrust_curve=0.6)):
        mapping = Px4Mapping(G_S)
        inner = InnerLoop(mapping, ro, RateGains(), PARAMS.J)
        parts = InnerLoop(mapping, ro, RateGains(), PARAMS.J)  # its parts only, in Python
        saturations = 0
        for k in range(3000):
            u = 0.55 + 0.6 * math.sin(k / 50.0)
            rate_sp = np.array([4.0 * math.sin(k / 30.0), 0.5, -0.2])
            omega = np.array([0.01, 0.2 * math.cos(k / 40.0), 0.0])
            armed = not 1000 <= k < 1050
            f, tau = inner.update(DT, u, rate_sp, omega, armed)
            if not armed:
                parts.reset()
                assert (f, tau.tolist()) == (0.0, [0.0, 0.0, 0.0])
                continue
            uc = float(np.clip(u, 0.0, 1.0))
            thrust_max = parts.mixer.thrust_max
            f_demand = 4 * thrust_max * uc if ro.enabled else max(0.0, mapping.thrust(uc))
            command = parts.mixer.allocate(f_demand, parts.rate.update(DT, rate_sp, omega))
            saturations += int(parts.mixer.saturated)
            target = command
            if ro.enabled:
                target = np.empty(4)
                rotors.real_thrusts(
                    command, thrust_max, ro.thrust_curve, ro.px4_thrust_model, target
                )
            f_parts, tau_frd = parts.mixer.wrench(parts.motors.update(DT, target))
            assert f == f_parts
            assert tau.tolist() == np.asarray(flu_from_frd(tau_frd)).tolist()
            assert inner.motor_command.tolist() == command.tolist()
        assert inner.saturations == saturations > 0


def test_hover_throttle_gives_weight_and_no_torque() -> None:
    inner = make_inner()
    f, tau = run_inner(inner, 1.0, 0.56)[-1]
    assert f == pytest.approx(G_S, rel=1e-9)
    np.testing.assert_allclose(tau, 0.0, atol=1e-12)
    np.testing.assert_allclose(inner.motors.thrust, G_S / 4.0, rtol=1e-9)
    # the mapping is the inverse of the paper's: u = k_f (f - G_s) + u_h
    mapping = Px4Mapping(G_S)
    for f_n in (0.5 * G_S, G_S, 1.7 * G_S):
        assert mapping.thrust(mapping.throttle(f_n)) == pytest.approx(f_n)
    assert mapping.thrust(0.76) == pytest.approx(2.0 * G_S)  # +0.2 throttle: k_f = 0.2 / G_s


def test_rate_steps_give_torques_of_the_right_sign() -> None:
    # FRD roll = FLU x; FRD pitch and yaw are -FLU y and -FLU z
    for axis, sign_flu in ((0, 1.0), (1, -1.0), (2, -1.0)):
        inner = make_inner()
        run_inner(inner, 1.0, 0.56)
        rates = [0.0, 0.0, 0.0]
        rates[axis] = 1.0
        f, tau = run_inner(inner, 0.05, 0.56, tuple(rates))[-1]
        assert sign_flu * tau[axis] > 1e-3
        others = [i for i in range(3) if i != axis]
        np.testing.assert_allclose(tau[others], 0.0, atol=1e-9)
        assert f == pytest.approx(G_S, rel=1e-9)  # torque does not change the collective
        T = inner.motors.thrust  # motor order 1 FR, 2 RL, 3 FL, 4 RR
        if axis == 0:  # roll right: left motors push harder
            assert min(T[1], T[2]) > max(T[0], T[3])
        elif axis == 1:  # nose up: front motors push harder
            assert min(T[0], T[2]) > max(T[1], T[3])
        else:  # yaw right: the CCW rotors (1, 2) spin up
            assert min(T[0], T[1]) > max(T[2], T[3])


@pytest.mark.parametrize("tau_s", [0.03, 0.05])
def test_motor_lag_time_constant_from_step_response(tau_s: float) -> None:
    inner = make_inner(tau_s)
    run_inner(inner, 0.5, 0.56)
    out = [(0.0, G_S)] + [((k + 1) * DT, f) for k, (f, _) in enumerate(run_inner(inner, 0.3, 0.66))]
    f_final = Px4Mapping(G_S).thrust(0.66)
    target = G_S + (1.0 - math.exp(-1.0)) * (f_final - G_S)
    k = next(i for i, (_, f) in enumerate(out) if f >= target)
    (t0, f0), (t1, f1) = out[k - 1], out[k]
    t63 = t0 + (target - f0) / (f1 - f0) * (t1 - t0)
    assert t63 == pytest.approx(tau_s, rel=0.02)
    assert out[-1][1] == pytest.approx(f_final, rel=1e-3)


def test_motor_saturation() -> None:
    inner = make_inner()
    f, _ = run_inner(inner, 0.5, 1.0)[-1]
    assert f == pytest.approx(Px4Mapping(G_S).thrust(1.0), rel=1e-6)  # 3.2 G_s
    run_inner(inner, 0.5, 1.0, (30.0, 0.0, 0.0))
    assert np.all(inner.motors.thrust <= inner.mixer.thrust_max + 1e-9)
    run_inner(inner, 0.5, 0.0, (-30.0, 0.0, 0.0))
    assert np.all(inner.motors.thrust >= 0.0)  # rotors cannot push down
    f, _ = run_inner(make_inner(), 0.5, 0.0)[-1]
    assert f == 0.0  # zero throttle maps below zero thrust: clipped, never negative


def fly(px4: Px4Standin, x: np.ndarray, t0: float, seconds: float, every=None) -> float:
    """Lockstep with the real plant: stand-in output -> plant (1 kHz RK4), winch holding."""
    p = PARAMS.to_array()
    env = np.zeros(dyn.E_SIZE)
    env[dyn.E_GROUND_Z] = -np.inf
    imp, gusts, wind = pack_impulses([]), pack_gusts([]), np.zeros(3)
    t = t0
    for _ in range(round(seconds / DT)):
        if every is not None:
            every(t)
        f, tau = px4.step(t, x)
        cmd = np.array([f, tau[0], tau[1], tau[2], -PARAMS.m * PARAMS.g])
        dyn.advance(x, cmd, p, env, DT, 1, t, imp, gusts, wind)
        t = round(t + DT, 9)
    return t


def test_closed_loop_with_the_plant_rates_hold_and_land() -> None:
    bench = Bench(Px4StandinConfig(attitude_hz=0.0, imu_hz=0.0, failsafe_hold_s=3.0))
    try:
        bench.into_offboard()
        x = HOVER.copy()
        stream = bench.stream(50.0, rates=(0.5, 0.0, 0.0))
        t = fly(bench.px4, x, bench.t, 0.3, stream)
        assert x[IOMEGA] == pytest.approx(0.5, rel=0.1)  # FRD roll rate = FLU x rate
        stream = bench.stream(50.0, rates=(0.0, 0.5, 0.0))
        t = fly(bench.px4, x, t, 0.3, stream)
        assert x[IOMEGA + 1] == pytest.approx(-0.5, rel=0.1)  # FRD pitch = -FLU y
        # stop streaming: failsafe hold levels the vehicle and stops it, then it lands
        t = fly(bench.px4, x, t, 2.9)
        assert bench.px4.custom_mode == LOITER_WORD
        tilt = math.degrees(math.acos(min(1.0, 1.0 - 2.0 * (x[IQW + 1] ** 2 + x[IQW + 2] ** 2))))
        assert tilt < 3.0 and abs(x[IQDOT + 2]) < 0.2
        fly(bench.px4, x, t, 3.0)
        assert bench.px4.custom_mode == LAND_WORD
        assert -0.8 < x[IQDOT + 2] < -0.5  # descending at about the land speed
    finally:
        bench.close()


# --- MAVSDK 4.x against the stand-in, in real time ------------------------------------------------


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_mavsdk_connects_arms_and_flies_offboard_rates() -> None:
    mavsdk = pytest.importorskip("mavsdk")
    if not hasattr(mavsdk, "Mavsdk"):
        pytest.skip("needs the native MAVSDK binding (mavsdk >= 4); this is the gRPC package")
    from mavsdk.plugins.action import Action, ActionError, ActionResult
    from mavsdk.plugins.offboard import AttitudeRate, Offboard, OffboardError, OffboardResult

    port = free_udp_port()
    cfg = Px4StandinConfig(heartbeat_hz=2.0, remote=("127.0.0.1", port))
    px4 = Px4Standin(cfg, PARAMS)
    config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    sdk = mavsdk.Mavsdk(config)
    try:
        with Px4StandinRunner(px4) as runner:
            assert (
                sdk.add_any_connection(f"udpin://0.0.0.0:{port}") == mavsdk.ConnectionResult.SUCCESS
            )
            system = sdk.first_autopilot(5.0)
            assert system is not None and system.autopilot_type() == mavsdk.Autopilot.PX4
            action, offboard = Action(system), Offboard(system)
            action.arm()
            assert px4.armed
            offboard.set_attitude_rate(AttitudeRate(10.0, -5.0, 2.0, 0.6))
            with pytest.raises(OffboardError) as early:
                offboard.start()  # the stream is younger than 1 s
            assert early.value.args[0] == OffboardResult.COMMAND_DENIED
            time.sleep(1.2)
            offboard.start()
            assert px4.custom_mode == OFFBOARD_WORD
            time.sleep(0.5)
            sp = px4.setpoints()
            assert {s.type_mask for s in sp} == {0x80} and sp[-1].source == (245, 190)
            np.testing.assert_allclose(sp[-1].rates_frd, np.radians([10.0, -5.0, 2.0]), rtol=1e-6)
            assert sp[-1].thrust == pytest.approx(0.6, abs=1e-6)
            recent = [s.t for s in sp if s.t >= sp[-1].t - 1.0]
            assert (len(recent) - 1) / (recent[-1] - recent[0]) > 15.0  # MAVSDK's ~20 Hz
            offboard.stop()
            assert px4.custom_mode == LOITER_WORD
            with pytest.raises(ActionError) as denied:  # hovering at 1 m: not landed
                action.disarm()
            assert denied.value.args[0] == ActionResult.COMMAND_DENIED and px4.armed
            action.kill()  # the force magic (param2 21196) disarms even in the air
            assert not px4.armed
            assert px4.counters.autopilot_version_sent >= 1  # MAVSDK asked (512) and got it
            assert 520 not in px4.counters.commands  # so it never fell back to capabilities
            assert px4.counters.rejected == 0
        assert runner.error is None
    finally:
        sdk.destroy()
        px4.close()
