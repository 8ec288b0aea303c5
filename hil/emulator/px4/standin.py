"""PX4 stand-in: the autopilot as seen on its offboard/API MAVLink link (DESIGN.md §6).

It speaks MAVLink 2 over UDP (:mod:`hil.emulator.px4.mavlink`) and behaves like PX4 where the
bench depends on it (facts and sources in ``shared/notes/protocols.md`` §1-2; the numbers in
:mod:`drivers.px4.spec`):

* HEARTBEAT from sysid 1 / compid 1, type 2 (quadrotor), autopilot 12 (PX4), ``base_mode`` with
  CUSTOM_MODE_ENABLED (+ SAFETY_ARMED when armed), ``custom_mode = main << 16 | sub << 24``,
  ``system_status`` STANDBY / ACTIVE / CRITICAL (armed in failsafe).
* COMMAND_LONG (to sysid/compid 1/1 or broadcast) answered with COMMAND_ACK to the sender:
  400 arm/disarm; 176 DO_SET_MODE with PX4's small-integer main/sub mode in param2/param3, each
  cast to uint8 (offboard is TEMPORARILY_REJECTED until setpoints have streamed above 2 Hz for
  1 s; an unknown main mode, e.g. the packed word 0x00060000 cast to 0, is ACCEPTED and changes
  nothing, as in PX4's Commander); 511 SET_MESSAGE_INTERVAL; 512 REQUEST_MESSAGE; 520
  capabilities; anything else UNSUPPORTED. AUTOPILOT_VERSION is sent when asked, PING answered.
* Offboard loss: no setpoint for ``offboard_loss_timeout_s`` (PX4's COM_OF_LOSS_T) in OFFBOARD
  switches to AUTO.LOITER (hold) with the failsafe flag, then after ``failsafe_hold_s`` to
  AUTO.LAND (a descent at ``land_speed``); a landing is detected from the vertical speed and the
  vehicle disarms.
* SET_ATTITUDE_TARGET with body rates (type_mask 0x80: FRD rad/s + thrust 0..1; rates clipped to
  ``max_rate``) is the proof of life in any mode and, in OFFBOARD only, feeds a body-rate PID,
  a PX4 quad-X mixer with motor saturation and first-order motor lag
  (:mod:`hil.emulator.px4.coupling`), giving the collective thrust f (N) and the body torques
  (FLU, N m) for the plant. The throttle maps to thrust by the inverse of the paper's mapping
  (Section IV-B): ``f = G_s + (u - u_h) / k_f``, u_h and k_f from the scenario's ``[px4]``
  table (:class:`hil.model.params.Px4Params`).
* ATTITUDE_QUATERNION (NED from FRD), HIGHRES_IMU and EXTENDED_SYS_STATE are streamed from the plant
  state at configurable rates.

Malformed input (garbage, bad CRC, truncated packets, unknown ids, non-finite fields, other
targets) is counted in :class:`~hil.emulator.px4.config.Px4Counters` and never acted upon. Each
UDP datagram is parsed on its own, so a truncated packet cannot swallow the next one.

Well-formed but hostile input is refused as PX4 refuses it:

* MAVLink 2 message signing (:meth:`Px4Standin.enable_signing`, the bench's ``mavlink.key``):
  every message must carry a valid signature of the shared secret with a timestamp newer than
  the last of its stream (pymavlink's check), as PX4 with ``MAV_SIGN_CFG`` = 2 (always) demands;
  only RADIO_STATUS may come unsigned (PX4's exception). The stand-in signs what it sends.
* a disarm (400, param1 0) while the vehicle is in the air is DENIED unless param2 is PX4's
  force magic 21196 ("Disarming denied: not landed"); in the air = armed and more than
  ``landed_height_m`` above ``ground_z`` or moving vertically faster than 0.3 m/s;
* commands and setpoints from a system the vehicle does not serve (``served_systems``: its
  own system id, where the companion computer sits, and the ground stations' 245 and 255) are
  ignored and counted;
* telemetry goes to the last sender of an accepted message only (a forged or refused datagram
  no longer redirects it).

The class is driven by an external clock: ``step(t, plant_state) -> (f, tau_flu)`` advances it to
time ``t`` (lockstep on a simulated clock, or real time), ``poll()`` only handles input.
:class:`hil.emulator.px4.runner.Px4StandinRunner` runs it in real time on a thread (for MAVSDK
and the driver tests).

Not emulated (choices): attitude setpoints (type_mask bit 128 clear) are counted as unsupported;
position/velocity setpoints are unknown messages to it; no parameters, missions or RC; POSCTL,
ALTCTL, STABILIZED, MANUAL and ACRO all behave like Hold (there are no sticks).
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from drivers.px4.mapping import Px4Mapping
from drivers.px4.spec import (
    CMD_ARM_DISARM,
    CMD_DO_SET_MODE,
    CMD_REQUEST_CAPABILITIES,
    CMD_REQUEST_MESSAGE,
    CMD_SET_MESSAGE_INTERVAL,
    FLAG_AUTO,
    FLAG_CUSTOM_MODE,
    FLAG_GUIDED,
    FLAG_HIL,
    FLAG_MANUAL,
    FLAG_SAFETY_ARMED,
    FLAG_STABILIZE,
    FORCE_DISARM_MAGIC,
    LANDED_IN_AIR,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    MAIN_ACRO,
    MAIN_ALTCTL,
    MAIN_AUTO,
    MAIN_MANUAL,
    MAIN_OFFBOARD,
    MAIN_POSCTL,
    MAIN_STABILIZED,
    MASK_IGNORE_ATTITUDE,
    MASK_IGNORE_PITCH_RATE,
    MASK_IGNORE_ROLL_RATE,
    MASK_IGNORE_THRUST,
    MASK_IGNORE_YAW_RATE,
    MAV_AUTOPILOT_PX4,
    MAV_STATE_ACTIVE,
    MAV_STATE_CRITICAL,
    MAV_STATE_STANDBY,
    MAV_TYPE_QUADROTOR,
    MSG_ATTITUDE_QUATERNION,
    MSG_AUTOPILOT_VERSION,
    MSG_EXTENDED_SYS_STATE,
    MSG_HEARTBEAT,
    MSG_HIGHRES_IMU,
    MSG_RADIO_STATUS,
    RESULT_ACCEPTED,
    RESULT_DENIED,
    RESULT_TEMPORARILY_REJECTED,
    RESULT_UNSUPPORTED,
    SUB_AUTO_LAND,
    SUB_AUTO_LOITER,
    custom_mode_word,
)
from hil.emulator.px4.config import Px4Counters, Px4Faults, Px4StandinConfig, SetpointRecord
from hil.emulator.px4.coupling import ImuModel, InnerLoop, hold_setpoint
from hil.emulator.px4.mavlink import UdpLink, finite
from hil.frames import frd_from_flu, q_ned_from_frd_from_world_flu
from hil.model.params import PlantParams, Px4Params
from hil.model.rotors import RotorParams
from hil.model.state import IOMEGA, IQDOT, IQW, initial_state

HOLD_LIKE_MODES = (MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_ACRO, MAIN_STABILIZED)
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # "v1.15.0 official"


class Px4Standin:
    """PX4 on its offboard link, clocked from outside (lockstep or real time)."""

    def __init__(
        self,
        config: Px4StandinConfig | None = None,
        params: PlantParams | None = None,
        px4: Px4Params | None = None,
        rotors: RotorParams | None = None,
    ) -> None:
        self.config = config or Px4StandinConfig()
        self.params = params or PlantParams()
        self.faults = Px4Faults()
        self.counters = Px4Counters()
        self.mapping = Px4Mapping.from_params(self.params, px4)
        self.rotors = rotors or RotorParams()
        self.inner = InnerLoop(self.mapping, self.rotors, self.config.gains, self.params.J)

        cfg = self.config
        self.link = UdpLink(cfg.host, cfg.port, cfg.sysid, cfg.compid, cfg.remote, self.counters)
        self._lock = threading.RLock()

        self.t = 0.0
        self._stepped = False
        self.armed = False
        self.main_mode, self.sub_mode = self.config.initial_mode
        self.failsafe = False
        self._failsafe_t = 0.0
        self._still_since: float | None = None
        self._sp_last_t: float | None = None
        self._sp_stream_start = 0.0
        self._sp_rates = np.zeros(3)
        self._sp_thrust = 0.0
        self._setpoint_log: deque[SetpointRecord] = deque(maxlen=20000)
        # called with each accepted setpoint (the bench measures its latency with it)
        self.on_setpoint: Callable[[SetpointRecord], None] | None = None
        self._x = initial_state(np.zeros(4))
        self.signing = False
        self.imu = ImuModel(self.params.g)
        self.last_output: tuple[float, np.ndarray] = (0.0, np.zeros(3))
        self._streams: dict[int, list[float]] = {}
        for msg_id, hz in (
            (MSG_HEARTBEAT, self.config.heartbeat_hz),
            (MSG_ATTITUDE_QUATERNION, self.config.attitude_hz),
            (MSG_HIGHRES_IMU, self.config.imu_hz),
            (MSG_EXTENDED_SYS_STATE, self.config.extended_state_hz),
        ):
            self._streams[msg_id] = [1.0 / hz if hz > 0.0 else 0.0, 0.0]

    # public API ---------------------------------------------------------------------------
    @property
    def port(self) -> int:
        return self.link.port

    def fileno(self) -> int:
        return self.link.fileno()

    def enable_signing(self, secret_key: bytes) -> None:
        """Accept only signed messages (RADIO_STATUS excepted) and sign what goes out."""
        with self._lock:
            self.link.enable_signing(secret_key)
            self.signing = True

    def in_air(self) -> bool:
        """Armed and above the ground (or moving vertically): PX4's land detector's view."""
        if not self.armed:
            return False
        height = float(self._x[2]) - self.config.ground_z
        return height > self.config.landed_height_m or abs(float(self._x[IQDOT + 2])) > 0.3

    def close(self) -> None:
        self.link.close()

    def __enter__(self) -> Px4Standin:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def custom_mode(self) -> int:
        return custom_mode_word(self.main_mode, self.sub_mode)

    @property
    def base_mode(self) -> int:
        """HEARTBEAT base_mode as PX4 builds it (HEARTBEAT.hpp)."""
        mode = FLAG_CUSTOM_MODE
        if self.armed:
            mode |= FLAG_SAFETY_ARMED
        if self.config.hil_enabled:
            mode |= FLAG_HIL
        if self.main_mode == MAIN_AUTO:
            mode |= FLAG_AUTO | FLAG_GUIDED | FLAG_STABILIZE
        elif self.main_mode in (MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_STABILIZED):
            mode |= FLAG_MANUAL | FLAG_STABILIZE
        elif self.main_mode == MAIN_ACRO:
            mode |= FLAG_MANUAL
        return mode  # OFFBOARD with body rates: attitude control is off, no extra flag

    @property
    def system_status(self) -> int:
        if not self.armed:
            return MAV_STATE_STANDBY
        return MAV_STATE_CRITICAL if self.failsafe else MAV_STATE_ACTIVE

    def setpoints(self) -> list[SetpointRecord]:
        """Accepted attitude-rate setpoints so far (most recent 20000)."""
        with self._lock:
            return list(self._setpoint_log)

    def proof_of_life(self, t: float | None = None) -> bool:
        """PX4's offboard rule: setpoints above ``proof_of_life_min_hz`` for ``proof_of_life_s``."""
        t = self.t if t is None else t
        if self._sp_last_t is None:
            return False
        fresh = t - self._sp_last_t <= 1.0 / self.config.proof_of_life_min_hz
        return fresh and t - self._sp_stream_start >= self.config.proof_of_life_s

    def wait_readable(self, timeout: float) -> bool:
        """Block up to ``timeout`` s until a datagram is waiting."""
        return self.link.wait_readable(timeout)

    def poll(self) -> None:
        """Receive and handle input at the current clock, and send what is due."""
        with self._lock:
            self._receive()
            self._handle_due()
            self._flush()

    def step(
        self, t: float, plant_state: np.ndarray, receive: bool = True
    ) -> tuple[float, np.ndarray]:
        """Advance to time ``t`` (s) with the plant's current state; return (f, tau_flu).

        ``receive=False`` skips reading the socket (a caller that polls it already).
        """
        with self._lock:
            x = np.asarray(plant_state, dtype=float)
            dt = t - self.t if self._stepped else 0.0
            if dt < 0.0:
                raise ValueError(f"Px4Standin.step: time went backwards ({self.t} -> {t})")
            self.t = t
            self._x = x
            self.imu.update(dt, x)
            if receive:
                self._receive()
            self._handle_due()
            self._update_modes(t, x)
            throttle, rates = self._control_setpoint(x)
            omega_frd = np.asarray(frd_from_flu(x[IOMEGA : IOMEGA + 3]))
            self.last_output = self.inner.update(dt, throttle, rates, omega_frd, self.armed)
            self._send_streams(t, x)
            self._flush()
            self._stepped = True
            return self.last_output

    # modes and control ----------------------------------------------------------------------
    def _set_mode(self, main: int, sub: int) -> None:
        self.main_mode, self.sub_mode = main, sub
        self.failsafe = False
        self._still_since = None

    def _update_modes(self, t: float, x: np.ndarray) -> None:
        cfg = self.config
        if self.main_mode == MAIN_OFFBOARD:
            lost = self._sp_last_t is None or t - self._sp_last_t > cfg.offboard_loss_timeout_s
            if lost:
                self._set_mode(MAIN_AUTO, SUB_AUTO_LOITER)
                self.failsafe = self.armed
                self._failsafe_t = t
        if (
            self.failsafe
            and self.armed
            and (self.main_mode, self.sub_mode) == (MAIN_AUTO, SUB_AUTO_LOITER)
            and cfg.failsafe_hold_s is not None
            and t - self._failsafe_t >= cfg.failsafe_hold_s
        ):
            self.main_mode, self.sub_mode = MAIN_AUTO, SUB_AUTO_LAND
            self._still_since = None
        if self.armed and (self.main_mode, self.sub_mode) == (MAIN_AUTO, SUB_AUTO_LAND):
            if abs(x[IQDOT + 2]) < 0.1:
                if self._still_since is None:
                    self._still_since = t
                elif t - self._still_since >= cfg.land_detect_s:
                    self.armed = False  # landed: PX4 auto-disarms
                    self.failsafe = False
            else:
                self._still_since = None

    def _control_setpoint(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """Throttle and FRD rate setpoint of the active mode."""
        if self.main_mode == MAIN_OFFBOARD:
            return self._sp_thrust, self._sp_rates
        vz_sp = -self.config.land_speed if self.sub_mode == SUB_AUTO_LAND else 0.0
        if self.main_mode != MAIN_AUTO:
            vz_sp = 0.0
        cfg = self.config
        total_mass = self.params.M + self.params.m
        return hold_setpoint(
            x, self.mapping, total_mass, vz_sp, cfg.attitude_gain, cfg.vz_gain, cfg.max_rate
        )

    # input ------------------------------------------------------------------------------------
    def _receive(self) -> None:
        self.link.receive(self.t, self.faults)

    def _handle_due(self) -> None:
        for msg, addr in self.link.due(self.t):
            self._handle(msg, addr)

    def _handle(self, msg: Any, addr: tuple[str, int]) -> None:
        src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        if src == (self.config.sysid, self.config.compid):
            return  # our own echo
        self.counters.messages += 1
        if src[0] not in self.config.served_systems:
            self.counters.foreign_system += 1  # not a system this vehicle serves: ignored
            return
        if self.signing and msg.get_msgId() == MSG_RADIO_STATUS:
            return  # let through unsigned, as PX4 does; nothing to act on
        self.link.dest = addr  # like PX4's UDP link: answer whoever (accepted) talks to us
        if isinstance(msg, mavlink2.MAVLink_set_attitude_target_message):
            self._on_attitude_target(msg, src)
        elif isinstance(msg, mavlink2.MAVLink_command_long_message):
            self._on_command(msg, src)
        elif isinstance(msg, mavlink2.MAVLink_ping_message):
            if not self.faults.stop_answering and msg.target_system == 0:
                self.link.tx.ping_send(msg.time_usec, msg.seq, src[0], src[1])
                self._queue()

    def _for_us(self, target_system: int, target_component: int) -> bool:
        ok = target_system in (0, self.config.sysid) and target_component in (0, self.config.compid)
        if not ok:
            self.counters.wrong_target += 1
        return ok

    def _on_attitude_target(self, msg: Any, src: tuple[int, int]) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        mask = int(msg.type_mask)
        if not mask & MASK_IGNORE_ATTITUDE or mask & (
            MASK_IGNORE_ROLL_RATE | MASK_IGNORE_PITCH_RATE
        ):
            self.counters.unsupported_setpoint += 1  # only body-rate setpoints are emulated
            return
        yaw_rate = 0.0 if mask & MASK_IGNORE_YAW_RATE else float(msg.body_yaw_rate)
        thrust = self._sp_thrust if mask & MASK_IGNORE_THRUST else float(msg.thrust)
        rates = (float(msg.body_roll_rate), float(msg.body_pitch_rate), yaw_rate)
        if not finite(*rates, thrust):
            self.counters.nonfinite += 1
            return
        self.counters.setpoints += 1
        t = self.t
        if self._sp_last_t is None or t - self._sp_last_t > 1.0 / self.config.proof_of_life_min_hz:
            self._sp_stream_start = t  # the stream (re)starts: the 1 s count begins again
        self._sp_last_t = t
        self._sp_rates = np.clip(np.array(rates), -self.config.max_rate, self.config.max_rate)
        self._sp_thrust = float(np.clip(thrust, 0.0, 1.0))
        record = SetpointRecord(t, mask, rates, thrust, src, int(msg.time_boot_ms))
        self._setpoint_log.append(record)
        if self.on_setpoint is not None:
            self.on_setpoint(record)

    def _on_command(self, msg: Any, src: tuple[int, int]) -> None:
        if self.faults.stop_answering:
            return
        if not self._for_us(msg.target_system, msg.target_component):
            return
        cmd = int(msg.command)
        self.counters.commands[cmd] = self.counters.commands.get(cmd, 0) + 1
        result, reply = self._execute(cmd, msg)
        self.link.tx.command_ack_send(cmd, result, 0, 0, src[0], src[1])
        self._queue()
        if reply is not None:
            self._send_message(reply)

    def _execute(self, cmd: int, msg: Any) -> tuple[int, int | None]:
        """Result of a COMMAND_LONG and the id of a message to send after the ack (or None)."""
        p1, p2, p3 = float(msg.param1), float(msg.param2), float(msg.param3)
        if cmd == CMD_ARM_DISARM:
            if not finite(p1):
                self.counters.nonfinite += 1
                return RESULT_DENIED, None
            if p1 not in (0.0, 1.0):
                return RESULT_DENIED, None
            if p1 == 1.0:
                if self.main_mode == MAIN_OFFBOARD and not self.proof_of_life():
                    return RESULT_DENIED, None
                if not self.armed:
                    self.inner.reset()
                self.armed = True
            else:
                if self.in_air() and p2 != FORCE_DISARM_MAGIC:
                    self.counters.disarm_denied += 1  # "Disarming denied: not landed"
                    return RESULT_DENIED, None
                self.armed = False
                self.failsafe = False
            return RESULT_ACCEPTED, None
        if cmd == CMD_DO_SET_MODE:
            if not finite(p1, p2, p3):
                self.counters.nonfinite += 1
                return RESULT_DENIED, None
            base, main, sub = int(p1) & 0xFF, int(p2) & 0xFF, int(p3) & 0xFF
            if not base & FLAG_CUSTOM_MODE:
                return RESULT_TEMPORARILY_REJECTED, None
            if self.faults.ignore_mode_changes:
                return RESULT_ACCEPTED, None
            if main == MAIN_OFFBOARD:
                if not self.proof_of_life():
                    return RESULT_TEMPORARILY_REJECTED, None
                self._set_mode(MAIN_OFFBOARD, 0)
            elif main in HOLD_LIKE_MODES:
                self._set_mode(main, 0)
            elif main == MAIN_AUTO:
                if sub not in (0, SUB_AUTO_LOITER, SUB_AUTO_LAND):
                    return RESULT_TEMPORARILY_REJECTED, None  # sub mode not emulated
                self._set_mode(MAIN_AUTO, sub or SUB_AUTO_LOITER)
            # Any other main mode (e.g. 0, from a packed 0x00060000 cast to uint8) changes
            # nothing, yet PX4 acks it ACCEPTED: only the HEARTBEAT tells.
            return RESULT_ACCEPTED, None
        if cmd == CMD_SET_MESSAGE_INTERVAL:
            if not finite(p1, p2) or int(p1) not in self._streams:
                return RESULT_DENIED, None
            msg_id, interval_us = int(p1), p2
            default_hz = {
                MSG_HEARTBEAT: self.config.heartbeat_hz,
                MSG_ATTITUDE_QUATERNION: self.config.attitude_hz,
                MSG_HIGHRES_IMU: self.config.imu_hz,
                MSG_EXTENDED_SYS_STATE: self.config.extended_state_hz,
            }[msg_id]
            if interval_us < 0:
                period = 0.0
            elif interval_us == 0:
                period = 1.0 / default_hz if default_hz > 0 else 0.0
            else:
                period = interval_us * 1e-6
            self._streams[msg_id] = [period, self.t]
            return RESULT_ACCEPTED, None
        if cmd == CMD_REQUEST_MESSAGE:
            if not finite(p1):
                self.counters.nonfinite += 1
                return RESULT_DENIED, None
            msg_id = int(p1)
            if msg_id == MSG_AUTOPILOT_VERSION or msg_id in self._streams:
                return RESULT_ACCEPTED, msg_id
            return RESULT_DENIED, None
        if cmd == CMD_REQUEST_CAPABILITIES:
            return RESULT_ACCEPTED, MSG_AUTOPILOT_VERSION
        return RESULT_UNSUPPORTED, None

    # output -----------------------------------------------------------------------------------
    def _queue(self) -> None:
        """Queue what was just encoded, to leave after the latency."""
        self.link.queue(self.t + self.faults.latency_s)

    def _flush(self) -> None:
        self.link.flush(self.t)

    def _send_streams(self, t: float, x: np.ndarray) -> None:
        for msg_id, slot in self._streams.items():
            period, due = slot
            if period <= 0.0 or t < due:
                continue
            slot[1] = due + period if due + period > t else t + period
            self._send_message(msg_id)

    def _send_message(self, msg_id: int) -> None:
        t, x = self.t, self._x
        time_boot_ms = int(max(t, 0.0) * 1000.0) & 0xFFFFFFFF
        if msg_id == MSG_HEARTBEAT:
            if self.faults.drop_heartbeats:
                return
            self.link.tx.heartbeat_send(
                MAV_TYPE_QUADROTOR,
                MAV_AUTOPILOT_PX4,
                self.base_mode,
                self.custom_mode,
                self.system_status,
            )
        elif msg_id == MSG_ATTITUDE_QUATERNION:
            q = q_ned_from_frd_from_world_flu(x[IQW : IQW + 4])
            w = frd_from_flu(x[IOMEGA : IOMEGA + 3])
            self.link.tx.attitude_quaternion_send(
                time_boot_ms, *(float(v) for v in q), *(float(v) for v in w), [0.0, 0.0, 0.0, 0.0]
            )
        elif msg_id == MSG_HIGHRES_IMU:
            self._send_imu(t, x)
        elif msg_id == MSG_EXTENDED_SYS_STATE:
            landed = LANDED_ON_GROUND
            if self.armed:
                landing = (self.main_mode, self.sub_mode) == (MAIN_AUTO, SUB_AUTO_LAND)
                landed = LANDED_LANDING if landing else LANDED_IN_AIR
            self.link.tx.extended_sys_state_send(0, landed)
        elif msg_id == MSG_AUTOPILOT_VERSION:
            caps = (
                mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            )
            self.link.tx.autopilot_version_send(
                caps, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x4242
            )
            self.counters.autopilot_version_sent += 1
        else:
            return
        self._queue()

    def _send_imu(self, t: float, x: np.ndarray) -> None:
        imu = self.imu.sample(x)
        self.link.tx.highres_imu_send(
            int(max(t, 0.0) * 1e6),
            *(float(v) for v in imu.acc_frd),
            *(float(v) for v in imu.gyro_frd),
            *(float(v) for v in imu.mag_frd),
            imu.pressure_hpa,
            0.0,
            imu.alt_m,
            imu.temperature_c,
            0x1FFF,
            0,
        )
