"""PX4's simulator link: the plant emulator as the simulator of a real PX4 (DESIGN.md §6).

A Pixhawk in HITL (over its USB serial port) or PX4 SITL (PX4 connects to TCP 4560) flies the
emulated plant through PX4's ``simulator_mavlink`` interface (facts and sources in
``shared/notes/protocols.md`` §3):

* :class:`Px4SimLink`, the emulator's side: it listens (``tcpin:HOST:PORT``; PX4 is the TCP
  client) or opens the serial port (``serial:DEVICE:BAUD``), sends HIL_SENSOR (accel, gyro, mag,
  baro of the plant state, ``fields_updated`` 0x1BFF, ``id`` 0) at ``sensor_hz``, HIL_GPS at
  ``gps_hz`` (world ENU -> WGS84 about ``origin``) and HIL_STATE_QUATERNION at the interval
  PX4 asks for with SET_MESSAGE_INTERVAL (ground truth). It consumes HIL_ACTUATOR_CONTROLS:
  ``controls[0..3]`` are PX4's quad-X motors 1-4 in 0..1 (all zero and ``mode`` without bit 128
  while disarmed), taken as rotor thrust ``controls * thrust_max`` (THR_MDL_FAC = 0), or with
  the scenario's rotor model by the motors' thrust curve (:mod:`hil.model.rotors`), through
  the first-order motor lag and the quad-X mixer to the collective
  thrust and body torque on the plant. Outputs not heard for ``actuator_timeout_s`` stop the
  motors (an autopilot that died). Malformed input (garbage, bad CRC, unknown ids, non-finite or
  out-of-range controls) is counted in :class:`SimLinkCounters` and never acted upon.
* :class:`HitlAutopilot`, a Pixhawk in HITL for tests and dry runs of a lab profile: the PX4
  stand-in's offboard link, modes and rate loop (:class:`hil.emulator.px4.Px4Standin`) with
  its state taken from the simulator link (HIL_SENSOR gyro, HIL_STATE_QUATERNION attitude,
  velocity and position, as PX4's estimator would give them) and its mixer output sent back as
  HIL_ACTUATOR_CONTROLS, one per HIL_SENSOR. It connects as PX4 does (TCP client, retrying),
  sends its HEARTBEAT on the link and asks for HIL_STATE_QUATERNION every 5 ms.
  ``python -m hil.emulator.px4_hitl --sim tcp:HOST:PORT --port N`` runs one.

The link runs in real time only: PX4's lockstep (the sim waits for HIL_ACTUATOR_CONTROLS after
each HIL_SENSOR) is not implemented.
"""

from __future__ import annotations

import argparse
import math
import select
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import serial
from pymavlink.dialects.v20 import common as mavlink2

from drivers.px4.mapping import Px4Mapping
from drivers.px4.spec import (
    ACTUATOR_MODE_ARMED,
    CMD_SET_MESSAGE_INTERVAL,
    MAV_AUTOPILOT_PX4,
    MAV_TYPE_QUADROTOR,
    MSG_HIL_STATE_QUATERNION,
    RESULT_ACCEPTED,
    RESULT_DENIED,
    SENSOR_FIELDS_ALL,
    SITL_HOME,
)
from hil.bench.supervision import SignalFlag
from hil.emulator.px4.config import Px4StandinConfig
from hil.emulator.px4.coupling import ImuModel, MotorLag, QuadXMixer, vehicle_thrust_max
from hil.emulator.px4.mavlink import StreamLink
from hil.emulator.px4.standin import Px4Standin
from hil.frames import (
    flu_from_frd,
    frd_from_flu,
    geodetic_from_world,
    ned_from_world,
    q_ned_from_frd_from_world_flu,
    q_world_from_flu_from_ned_frd,
    world_from_geodetic,
    world_from_ned,
)
from hil.model.params import PlantParams, Px4Params
from hil.model.rotors import RotorParams, real_thrusts
from hil.model.state import IOMEGA, IQDOT, IQW, OMEGA_BODY, P_QUAD, QUAT_WXYZ, initial_state
from hil.scenario.loader import ScenarioError, load_scenario

SIM_SYSID, SIM_COMPID = 1, 51  # the simulator's own MAVLink identity (a choice)


def parse_sim_url(url: str) -> tuple[str, str, int]:
    """``tcpin:HOST:PORT`` -> ("tcpin", host, port); ``serial:DEVICE:BAUD`` -> ("serial", ...).

    ValueError naming the URL otherwise.
    """
    kind, _, rest = url.partition(":")
    where, _, number = rest.rpartition(":")
    if kind not in ("tcpin", "serial") or not where or not number.isdigit():
        raise ValueError(
            f"simulator link {url!r}: expected tcpin:HOST:PORT (PX4 SITL connects to it) or "
            "serial:DEVICE:BAUD (a Pixhawk's USB port in HITL)"
        )
    return kind, where, int(number)


@dataclass(frozen=True)
class SimLinkConfig:
    """Where the simulator link is served, what it sends, and the vehicle's motors."""

    url: str = "tcpin:127.0.0.1:4560"
    sensor_hz: float = 250.0  # HIL_SENSOR (PX4's simulator expects 4 ms)
    gps_hz: float = 10.0  # HIL_GPS; 0 disables
    origin: tuple[float, float, float] = SITL_HOME  # world origin (lat, lon, alt)
    actuator_timeout_s: float = 0.5  # no HIL_ACTUATOR_CONTROLS this long: motors stop

    def __post_init__(self) -> None:
        parse_sim_url(self.url)
        if not self.sensor_hz > 0.0 or not self.gps_hz >= 0.0:
            raise ValueError("SimLinkConfig: sensor_hz must be > 0 and gps_hz >= 0")


@dataclass
class SimLinkFaults:
    """Fault injection; may be changed while running."""

    drop_input: bool = False  # nothing from PX4 arrives (the link towards the simulator is cut)


@dataclass
class SimLinkCounters:
    """What came in, what went out, and what was rejected and why."""

    connects: int = 0
    messages: int = 0
    bad_data: int = 0  # garbage, bad CRC, bad length
    unknown_id: int = 0
    rejected_controls: int = 0  # non-finite or outside [-1, 1]
    actuator_controls: int = 0
    actuator_timeouts: int = 0
    sensors_sent: int = 0
    gps_sent: int = 0
    states_sent: int = 0

    @property
    def rejected(self) -> int:
        return self.bad_data + self.unknown_id + self.rejected_controls


class Px4SimLink:
    """The emulator's side of PX4's simulator link, clocked from outside like the stand-in:
    ``step(t, plant_state) -> (f, tau_flu)``; ``poll()`` only handles input."""

    def __init__(
        self,
        config: SimLinkConfig | None = None,
        params: PlantParams | None = None,
        px4: Px4Params | None = None,
        rotors: RotorParams | None = None,
    ) -> None:
        self.config = config or SimLinkConfig()
        self.params = params or PlantParams()
        self.faults = SimLinkFaults()
        self.counters = SimLinkCounters()
        # the motors as the stand-in's: the scenario's rotors and throttle mapping
        mapping = Px4Mapping.from_params(self.params, px4)
        self.rotors = rotors or RotorParams()
        self.mixer = QuadXMixer(self.rotors, vehicle_thrust_max(mapping, self.rotors))
        self.motors = MotorLag(self.rotors.motor_tau_s)
        self.imu = ImuModel(self.params.g)
        self.controls = np.zeros(4)  # the last accepted motor outputs, 0..1
        self.armed = False  # as the last HIL_ACTUATOR_CONTROLS said
        self.px4_heartbeat: Any = None  # PX4's last HEARTBEAT on this link
        self.on_event: Callable[[str, str], None] | None = None  # (kind, detail)
        self.t = 0.0
        self._stepped = False
        self._controls_t: float | None = None
        self._timed_out = False
        self._due = {"sensor": 0.0, "gps": 0.0, "state": 0.0}
        self._state_period = 0.0  # HIL_STATE_QUATERNION: off until PX4 asks
        self._x = initial_state(np.zeros(4))
        self._link = StreamLink(SIM_SYSID, SIM_COMPID)
        self._server: socket.socket | None = None
        kind, where, number = parse_sim_url(self.config.url)
        if kind == "tcpin":
            self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._server.bind((where, number))
            self._server.listen(1)
            self._server.setblocking(False)
        else:
            try:
                self._link.port = serial.Serial(where, number, timeout=0)
            except (OSError, serial.SerialException) as exc:
                raise ValueError(f"simulator link {self.config.url}: cannot open ({exc})") from exc
            self.counters.connects += 1

    # public API ---------------------------------------------------------------------------
    @property
    def port(self) -> int:
        """The TCP port served (0 on a serial link)."""
        return int(self._server.getsockname()[1]) if self._server is not None else 0

    @property
    def url(self) -> str:
        if self._server is not None:
            return f"tcpin:{self._server.getsockname()[0]}:{self.port}"
        return self.config.url

    @property
    def connected(self) -> bool:
        return self._link.open

    def fileno(self) -> int:
        fd = self._link.fileno()
        if fd is not None:
            return fd
        assert self._server is not None
        return self._server.fileno()

    def close(self) -> None:
        self._link.close()
        if self._server is not None:
            self._server.close()

    def poll(self) -> None:
        """Accept PX4's connection and handle what it sent."""
        self._receive()

    def step(
        self, t: float, plant_state: np.ndarray, receive: bool = True
    ) -> tuple[float, np.ndarray]:
        """Advance to time ``t`` (s): send what is due, return the motors' (f, tau_flu)."""
        x = np.asarray(plant_state, dtype=float)
        dt = t - self.t if self._stepped else 0.0
        if dt < 0.0:
            raise ValueError(f"Px4SimLink.step: time went backwards ({self.t} -> {t})")
        self.t, self._x, self._stepped = t, x, True
        self.imu.update(dt, x)
        if receive:
            self._receive()
        self._send_due(t, x)
        if (
            self.armed
            and self._controls_t is not None
            and t - self._controls_t > self.config.actuator_timeout_s
        ):
            self.armed = False
            self.controls = np.zeros(4)
            self.counters.actuator_timeouts += 1
            self._event(
                "sim_link_timeout",
                f"no actuator outputs from PX4 for {t - self._controls_t:.2f} s: motors stop",
            )
        command = np.zeros(4)
        if self.armed and self.rotors.enabled:  # the real motors' curve of PX4's outputs
            # PX4's outputs are motor outputs already: its own thrust model is applied
            real_thrusts(self.controls * self.mixer.thrust_max, self.mixer.thrust_max,
                         self.rotors.thrust_curve, 0.0, command)  # fmt: skip
        elif self.armed:
            command = self.controls * self.mixer.thrust_max
        f, tau_frd = self.mixer.wrench(self.motors.update(dt, command))
        return f, np.asarray(flu_from_frd(tau_frd))

    # input --------------------------------------------------------------------------------
    def _receive(self) -> None:
        if self._server is not None and not self._link.open:
            try:
                conn, _ = self._server.accept()
            except (BlockingIOError, InterruptedError, OSError):
                return
            self._link.attach(conn)
            self.counters.connects += 1
            self._event("sim_link_connected", "PX4 connected to the simulator link")
        while self._link.open:
            data = self._link.read()
            if data is None:
                self._lost("PX4 closed the simulator link")
                return
            if not data:
                return
            if self.faults.drop_input:
                continue
            for msg in self._link.parse(data):
                self._handle(msg)

    def _lost(self, why: str) -> None:
        self._link.close()
        self._event("sim_link_lost", why)

    def _handle(self, msg: Any) -> None:
        if isinstance(msg, mavlink2.MAVLink_bad_data):
            self.counters.bad_data += 1
            return
        if isinstance(msg, mavlink2.MAVLink_unknown):
            self.counters.unknown_id += 1
            return
        self.counters.messages += 1
        if isinstance(msg, mavlink2.MAVLink_hil_actuator_controls_message):
            controls = np.asarray(msg.controls[:4], dtype=float)
            if not np.all(np.isfinite(controls)) or np.any(np.abs(controls) > 1.0):
                self.counters.rejected_controls += 1
                return
            self.counters.actuator_controls += 1
            self.armed = bool(int(msg.mode) & ACTUATOR_MODE_ARMED)
            self.controls = np.clip(controls, 0.0, 1.0)  # rotors do not run backwards
            self._controls_t = self.t
        elif isinstance(msg, mavlink2.MAVLink_heartbeat_message):
            self.px4_heartbeat = msg
        elif isinstance(msg, mavlink2.MAVLink_command_long_message):
            self._on_command(msg)

    def _on_command(self, msg: Any) -> None:
        result = RESULT_DENIED
        if int(msg.command) == CMD_SET_MESSAGE_INTERVAL and math.isfinite(msg.param2):
            if int(msg.param1) == MSG_HIL_STATE_QUATERNION:
                interval_us = float(msg.param2)
                self._state_period = interval_us * 1e-6 if interval_us > 0 else 0.0
                self._due["state"] = self.t
                result = RESULT_ACCEPTED
        self._link.tx.command_ack_send(
            int(msg.command), result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        self._flush()

    # output -------------------------------------------------------------------------------
    def _send_due(self, t: float, x: np.ndarray) -> None:
        if not self._link.open:
            return
        periods = {
            "sensor": 1.0 / self.config.sensor_hz,
            "gps": 1.0 / self.config.gps_hz if self.config.gps_hz > 0 else 0.0,
            "state": self._state_period,
        }
        for name, period in periods.items():
            if period <= 0.0 or t < self._due[name]:
                continue
            due = self._due[name] + period
            self._due[name] = due if due > t else t + period
            getattr(self, f"_send_{name}")(t, x)
        self._flush()

    def _flush(self) -> None:
        if not self._link.flush():
            self._lost("the simulator link broke while sending")

    def _send_sensor(self, t: float, x: np.ndarray) -> None:
        imu = self.imu.sample(x)
        self._link.tx.hil_sensor_send(
            int(t * 1e6),
            *(float(v) for v in imu.acc_frd),
            *(float(v) for v in imu.gyro_frd),
            *(float(v) for v in imu.mag_frd),
            imu.pressure_hpa,
            0.0,
            imu.alt_m,
            imu.temperature_c,
            SENSOR_FIELDS_ALL,
            0,
        )
        self.counters.sensors_sent += 1

    def _geodetic(self, x: np.ndarray) -> tuple[int, int, int]:
        lat, lon, alt = geodetic_from_world(x[P_QUAD], self.config.origin)
        return round(float(lat) * 1e7), round(float(lon) * 1e7), int(alt * 1000.0)

    def _send_gps(self, t: float, x: np.ndarray) -> None:
        lat, lon, alt_mm = self._geodetic(x)
        v_ned = ned_from_world(x[IQDOT : IQDOT + 3]) * 100.0  # cm/s
        speed = float(math.hypot(v_ned[0], v_ned[1]))
        cog = round(math.degrees(math.atan2(v_ned[1], v_ned[0])) % 360.0 * 100.0)
        self._link.tx.hil_gps_send(
            int(t * 1e6), 3, lat, lon, alt_mm, 30, 50, int(speed),
            *(round(float(v)) for v in v_ned), cog if speed > 1.0 else 65535, 12, 0, 0,
        )  # fmt: skip
        self.counters.gps_sent += 1

    def _send_state(self, t: float, x: np.ndarray) -> None:
        lat, lon, alt_mm = self._geodetic(x)
        q = q_ned_from_frd_from_world_flu(x[IQW : IQW + 4])
        w = frd_from_flu(x[IOMEGA : IOMEGA + 3])
        v_ned = ned_from_world(x[IQDOT : IQDOT + 3]) * 100.0
        acc_mg = self.imu.sample(x).acc_frd / self.params.g * 1000.0
        self._link.tx.hil_state_quaternion_send(
            int(t * 1e6), [float(v) for v in q], *(float(v) for v in w), lat, lon, alt_mm,
            *(round(float(v)) for v in v_ned), 0, 0, *(round(float(v)) for v in acc_mg),
        )  # fmt: skip
        self.counters.states_sent += 1

    def _event(self, kind: str, detail: str) -> None:
        if self.on_event is not None:
            self.on_event(kind, detail)


# ------------------------------------------------------------------------------------------
# A Pixhawk in HITL, for tests.


def plant_state_from_hil(x: np.ndarray, msg: Any, origin: tuple[float, float, float]) -> None:
    """Write HIL_STATE_QUATERNION's attitude, rates, position and velocity into plant state x."""
    q_ned_frd = np.asarray(msg.attitude_quaternion, dtype=float)
    x[QUAT_WXYZ] = q_world_from_flu_from_ned_frd(q_ned_frd / np.linalg.norm(q_ned_frd))
    x[OMEGA_BODY] = flu_from_frd(np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed]))
    x[P_QUAD] = world_from_geodetic(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, origin)
    x[IQDOT : IQDOT + 3] = world_from_ned(np.array([msg.vx, msg.vy, msg.vz]) / 100.0)


class HitlAutopilot:
    """A PX4 stand-in on the far side of the simulator link (see the module docstring).

    Its offboard link is the stand-in's UDP endpoint (``port``); ``run(stop)`` connects to the
    simulator at ``sim_host:sim_port`` (retrying until ``connect_timeout_s``) and serves both
    links until ``stop`` is set.
    """

    def __init__(
        self,
        sim_host: str,
        sim_port: int,
        config: Px4StandinConfig | None = None,
        params: PlantParams | None = None,
        origin: tuple[float, float, float] = SITL_HOME,
        connect_timeout_s: float = 30.0,
        px4: Px4Params | None = None,
        rotors: RotorParams | None = None,
    ) -> None:
        config = replace(config or Px4StandinConfig(), hil_enabled=True)
        self.standin = Px4Standin(config, params, px4, rotors)
        self.sim_address = (sim_host, sim_port)
        self.origin = origin
        self.connect_timeout_s = connect_timeout_s
        self.link = StreamLink(self.standin.config.sysid, self.standin.config.compid)
        self.x = initial_state(np.zeros(4))
        self.sensors = 0
        self.outputs_sent = 0

    @property
    def port(self) -> int:
        """The offboard link's UDP port (where the PX4 driver sends)."""
        return self.standin.port

    def close(self) -> None:
        self.link.close()
        self.standin.close()

    def _connect(self) -> None:
        deadline = time.monotonic() + self.connect_timeout_s
        while True:
            try:
                sock = socket.create_connection(self.sim_address, timeout=1.0)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise ConnectionError(
                        f"no simulator accepted a connection on TCP {self.sim_address} "
                        f"within {self.connect_timeout_s:g} s"
                    ) from None
                time.sleep(0.1)  # PX4 retries as well
        self.link.attach(sock)
        self._heartbeat()
        self.link.tx.command_long_send(
            SIM_SYSID, SIM_COMPID, CMD_SET_MESSAGE_INTERVAL, 0, MSG_HIL_STATE_QUATERNION, 5000,
            0, 0, 0, 0, 0,
        )  # fmt: skip
        self.link.flush()

    def _heartbeat(self) -> None:
        s = self.standin
        self.link.tx.heartbeat_send(
            MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, s.base_mode, s.custom_mode, s.system_status
        )

    def run(self, stop: threading.Event | SignalFlag) -> None:
        """Serve both links until ``stop`` is set or the simulator goes away."""
        self._connect()
        next_beat = time.monotonic() + 1.0
        while not stop.is_set():
            fd = self.link.fileno()
            if fd is None:
                return
            ready, _, _ = select.select([fd, self.standin.fileno()], [], [], 0.05)
            if self.standin.fileno() in ready:
                self.standin.poll()
            if fd in ready:
                data = self.link.read()
                if data is None:
                    return  # the simulator closed the link
                for msg in self.link.parse(data):
                    self._handle(msg)
            if time.monotonic() >= next_beat:
                next_beat += 1.0
                self._heartbeat()
            if not self.link.flush():
                return

    def _handle(self, msg: Any) -> None:
        if isinstance(msg, mavlink2.MAVLink_hil_state_quaternion_message):
            plant_state_from_hil(self.x, msg, self.origin)
        elif isinstance(msg, mavlink2.MAVLink_hil_sensor_message):
            self.sensors += 1
            gyro = np.array([msg.xgyro, msg.ygyro, msg.zgyro])
            if not np.all(np.isfinite(gyro)):
                return
            self.x[IOMEGA : IOMEGA + 3] = flu_from_frd(gyro)  # the rate loop runs on the gyro
            t = msg.time_usec * 1e-6
            if t < self.standin.t:
                return  # time went backwards: not a sample of this link's clock
            self.standin.step(t, self.x)
            controls = np.zeros(16)
            if self.standin.armed:
                controls[:4] = self.standin.inner.actuator_outputs
            mode = 1 | (ACTUATOR_MODE_ARMED if self.standin.armed else 0)
            self.link.tx.hil_actuator_controls_send(
                msg.time_usec, [float(v) for v in controls], mode, 0
            )
            self.outputs_sent += 1


def main(argv: list[str] | None = None) -> int:
    """Run a :class:`HitlAutopilot` until interrupted (``python -m hil.emulator.px4_hitl``)."""
    p = argparse.ArgumentParser(
        prog="python -m hil.emulator.px4_hitl",
        description="An emulated Pixhawk in HITL: connects to a simulator link, serves MAVLink "
        "offboard on UDP.",
    )
    p.add_argument("--sim", required=True, help="the simulator link, tcp:HOST:PORT")
    p.add_argument("--host", default="127.0.0.1", help="offboard link: UDP address to bind")
    p.add_argument("--port", type=int, default=14580, help="offboard link: UDP port to bind")
    p.add_argument(
        "--scenario",
        default=None,
        help="the vehicle the firmware flies: the scenario's plant, [px4] and [rotors] "
        "(default: the paper's mapping, no rotor model)",
    )
    args = p.parse_args(argv)
    kind, _, rest = args.sim.partition(":")
    host, _, port = rest.rpartition(":")
    if kind != "tcp" or not host or not port.isdigit():
        print(f"px4_hitl: --sim {args.sim!r}: expected tcp:HOST:PORT", file=sys.stderr)
        return 2
    vehicle: dict[str, Any] = {}
    if args.scenario is not None:
        try:
            sc = load_scenario(args.scenario)
        except ScenarioError as exc:
            print(f"px4_hitl: {exc}", file=sys.stderr)
            return 2
        vehicle = {"params": sc.plant, "px4": sc.px4, "rotors": sc.rotors}
    stop = SignalFlag()  # set in a signal handler: no threading.Event
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        autopilot = HitlAutopilot(
            host,
            int(port),
            Px4StandinConfig(host=args.host, port=args.port, heartbeat_hz=2.0),
            **vehicle,
        )
    except OSError as exc:
        print(
            f"px4_hitl: cannot bind UDP {args.host}:{args.port} ({exc.strerror})", file=sys.stderr
        )
        return 1
    print(f"px4_hitl: offboard link on udp {args.host}:{autopilot.port}", flush=True)
    try:
        autopilot.run(stop)
    except ConnectionError as exc:
        print(f"px4_hitl: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        pass
    finally:
        autopilot.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
