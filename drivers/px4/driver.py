"""PX4 driver: offboard attitude-rate + thrust control over MAVLink 2 (DESIGN.md §6).

One code path for every backend; only ``Px4DriverConfig.url`` differs: ``udpin:HOST:PORT`` /
``udpout:HOST:PORT`` for SITL or the emulator's stand-in, a serial device such as
``/dev/ttyACM0`` (with ``baud``) for a Pixhawk. The link is pymavlink's ``mavutil`` with a
MAVLink 2 parser installed explicitly (mavutil would otherwise start in MAVLink 1).

Lifecycle (:class:`drivers.base.Driver`):

* ``configure``: open the link, start the link thread (own HEARTBEAT at 1 Hz, input handling),
  wait for the vehicle's HEARTBEAT and check that it is a PX4 autopilot.
* ``activate``: start the SET_ATTITUDE_TARGET stream, arm (the ack and the HEARTBEAT's armed
  flag confirm it, within the stream's warm-up), and enter offboard by PX4's rules (setpoints
  streamed for ``offboard_warmup_s`` >= 1 s, then DO_SET_MODE(1, 6, 0)). The mode change is
  PX4's ACCEPTED ack (its commander made the transition): the driver is active from it, and the
  next HEARTBEATs (1 Hz) must show OFFBOARD within ``confirm_timeout_s`` or the driver faults,
  as it does when the vehicle leaves offboard by itself.
* ``write(Px4Command(f, tau_flu))``: the controller's thrust (N) and body torque (FLU, N m),
  mapped by the paper's constants (:mod:`drivers.px4.mapping`) to the setpoint the thread
  streams at ``stream_rate_hz``. If ``write`` stops for ``setpoint_timeout_s`` the stream
  stops too, so a stalled controller leaves PX4 to its own offboard-loss failsafe instead of
  flying a stale command.
* ``read()``: the vehicle's state from its own HEARTBEAT (mode, armed, failsafe) into
  ``reading`` (a :class:`Px4VehicleState`); a link that is silent for ``link_timeout_s``, or
  the vehicle leaving offboard on its own, is a fault.
* ``deactivate``: leave offboard to AUTO.LOITER (DO_SET_MODE(1, 4, 3), done at PX4's
  ACCEPTED ack) if the vehicle is in offboard, then stop streaming. When the vehicle already
  left offboard (its failsafe), it is not overridden.
* ``close``: deactivate, then stop the link thread and close the link.

No field sent is ever NaN: unused command params are 0, the ignored attitude quaternion is
identity, and non-finite controller outputs are refused.

MAVLink 2 signing (``signing_key``, the bench's 32-byte ``mavlink.key``): every message the
driver sends is signed, and only signed messages from the vehicle are taken (a spoofed
HEARTBEAT or COMMAND_ACK is dropped by the parser). PX4 verifies them once the same key is set
on it (MAV_SIGN_CFG, the SETUP_SIGNING message over USB); the emulator's stand-in does.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from drivers.base import CycleStatus, Driver, DriverError, DriverState
from drivers.px4.mapping import Px4Mapping
from drivers.px4.signing import setup_signing
from drivers.px4.spec import (
    AUTO_SUB_MODE_NAMES,
    CMD_ARM_DISARM,
    CMD_DO_SET_MODE,
    FLAG_CUSTOM_MODE,
    FLAG_SAFETY_ARMED,
    FORCE_DISARM_MAGIC,
    HEARTBEAT_HZ,
    MAIN_AUTO,
    MAIN_MODE_NAMES,
    MAIN_OFFBOARD,
    MAV_AUTOPILOT_INVALID,
    MAV_AUTOPILOT_PX4,
    MAV_COMP_ID_AUTOPILOT,
    MAV_COMP_ID_ONBOARD_COMPUTER,
    MAV_STATE_ACTIVE,
    MAV_STATE_CRITICAL,
    MAV_STATE_EMERGENCY,
    MAV_TYPE_ONBOARD_CONTROLLER,
    OFFBOARD_PROOF_OF_LIFE_S,
    RESULT_ACCEPTED,
    RESULT_IN_PROGRESS,
    RESULT_NAMES,
    RESULT_TEMPORARILY_REJECTED,
    SUB_AUTO_LOITER,
    TYPE_MASK_BODY_RATES,
    VEHICLE_SYSID,
    modes_of_custom_mode,
)
from hil.model.params import PlantParams


def px4_mode_name(main: int, sub: int) -> str:
    """Readable PX4 mode, e.g. ``OFFBOARD`` or ``AUTO.LOITER``."""
    name = MAIN_MODE_NAMES.get(main, f"MAIN{main}")
    if main == MAIN_AUTO:
        return f"{name}.{AUTO_SUB_MODE_NAMES.get(sub, f'SUB{sub}')}"
    return name


def result_name(result: int | None) -> str:
    return "no ack" if result is None else RESULT_NAMES.get(result, f"result {result}")


@dataclass(frozen=True)
class Px4DriverConfig:
    """Where the vehicle is, who we are on the link, and the timing of the offboard stream."""

    url: str = "udpin:0.0.0.0:14540"  # PX4 SITL's offboard/API link sends here
    baud: int = 921600  # serial only
    mapping: Px4Mapping = field(default_factory=lambda: Px4Mapping.from_params(PlantParams()))
    source_system: int = VEHICLE_SYSID  # a companion computer on the vehicle's system id
    source_component: int = MAV_COMP_ID_ONBOARD_COMPUTER
    target_system: int = VEHICLE_SYSID
    target_component: int = MAV_COMP_ID_AUTOPILOT
    stream_rate_hz: float = 100.0  # the paper's inner-loop frequency fre
    offboard_warmup_s: float = 1.2  # PX4 needs OFFBOARD_PROOF_OF_LIFE_S of setpoints first
    heartbeat_wait_s: float = 5.0  # configure: first vehicle heartbeat
    link_timeout_s: float = 3.0  # no vehicle heartbeat this long: link lost
    setpoint_timeout_s: float | None = 0.5  # no write() this long: stop streaming
    ack_timeout_s: float = 0.5  # per attempt
    command_attempts: int = 4
    confirm_timeout_s: float = 3.0  # heartbeat confirmation of arm / mode changes
    heartbeat_hz: float = HEARTBEAT_HZ
    arm_on_activate: bool = True
    signing_key: bytes | None = None  # MAVLink 2 signing secret (32 bytes); None: unsigned
    signing_link_id: int = 1

    def __post_init__(self) -> None:
        sp_timeout = self.setpoint_timeout_s
        bounds = {
            "stream_rate_hz": (self.stream_rate_hz >= 50.0, ">= 50"),
            "offboard_warmup_s": (
                self.offboard_warmup_s >= OFFBOARD_PROOF_OF_LIFE_S,
                f">= {OFFBOARD_PROOF_OF_LIFE_S} (PX4's rule)",
            ),
            "heartbeat_wait_s": (self.heartbeat_wait_s > 0.0, "> 0"),
            "link_timeout_s": (self.link_timeout_s > 0.0, "> 0"),
            "setpoint_timeout_s": (sp_timeout is None or sp_timeout > 0.0, "> 0 or None"),
            "ack_timeout_s": (self.ack_timeout_s > 0.0, "> 0"),
            "command_attempts": (self.command_attempts >= 1, ">= 1"),
            "confirm_timeout_s": (self.confirm_timeout_s > 0.0, "> 0"),
            "heartbeat_hz": (self.heartbeat_hz > 0.0, "> 0"),
        }
        for name, (ok, bound) in bounds.items():
            if not ok:
                raise ValueError(
                    f"Px4DriverConfig.{name}: must be {bound}, got {getattr(self, name)}"
                )


@dataclass(frozen=True)
class Px4VehicleState:
    """What the vehicle's own messages say, plus the state of our stream."""

    connected: bool = False
    autopilot: int = 0
    armed: bool = False
    main_mode: int = 0
    sub_mode: int = 0
    system_status: int = 0
    heartbeat_age_s: float = math.inf
    offboard_lost: bool = False  # it left offboard without being asked
    streaming: bool = False
    stream_rate_hz: float = 0.0
    setpoints_sent: int = 0
    q_ned_frd: tuple[float, float, float, float] | None = None  # ATTITUDE_QUATERNION, wxyz

    @property
    def mode(self) -> str:
        return px4_mode_name(self.main_mode, self.sub_mode)

    @property
    def in_offboard(self) -> bool:
        return self.main_mode == MAIN_OFFBOARD

    @property
    def failsafe(self) -> bool:
        """PX4 reports CRITICAL (or EMERGENCY) while armed in a failsafe."""
        return self.system_status in (MAV_STATE_CRITICAL, MAV_STATE_EMERGENCY)

    def summary(self) -> str:
        flags = ["armed" if self.armed else "disarmed"]
        if self.failsafe:
            flags.append("failsafe")
        if self.offboard_lost:
            flags.append("offboard lost")
        return f"{self.mode} {' '.join(flags)}, heartbeat {self.heartbeat_age_s:.1f} s ago"


@dataclass(frozen=True)
class Px4Command:
    """Collective thrust (N) and body torque (FLU, N m) of the controller.

    ``send_now``: send the setpoint at once as well as in the stream (the bench does, so that a
    command reaches the vehicle one link hop after the controller made it); ``stamp_ms`` then
    goes into ``time_boot_ms`` (the bench sends the bus time of the mocap frame the command
    answers, by which the emulator matches command to frame).
    """

    thrust_n: float
    torque_flu_nm: np.ndarray
    stamp_ms: int | None = None
    send_now: bool = False


class Px4Driver(Driver[Px4Command, Px4VehicleState]):
    """PX4 over MAVLink: arm, offboard, and a body-rate + thrust setpoint stream."""

    name = "px4"

    def __init__(self, config: Px4DriverConfig | None = None) -> None:
        super().__init__()
        self.config = config or Px4DriverConfig()
        self._conn: Any = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._cond = threading.Condition()  # guards everything below; notified on input
        self._send_lock = threading.RLock()  # also orders the stream against write(send_now)
        self._t0 = time.monotonic()
        self._vehicle = Px4VehicleState()
        self._hb_time: float | None = None
        self._acks: dict[int, int] = {}
        self._link_error: str | None = None
        self._streaming = False
        self._stream_start = 0.0
        self._activating = False
        self._setpoint = (0.0, np.zeros(3))  # idle until the first write()
        self._setpoint_time = 0.0
        self._sent_times: deque[float] = deque(maxlen=1000)
        self._sent_count = 0
        self._offboard_engaged = False
        self._offboard_confirm_by: float | None = None  # acked, no HEARTBEAT shows it yet
        self._leaving_offboard = False
        self._next_heartbeat = 0.0
        self._next_setpoint = 0.0
        self._stamp_ms: int | None = None  # time_boot_ms of the setpoint (None: own clock)

    # lifecycle hooks ---------------------------------------------------------------------
    def _on_configure(self) -> None:
        if self._conn is None:
            self._open()
        ok = self._wait(lambda: self._hb_time is not None, self.config.heartbeat_wait_s)
        if not ok:
            raise DriverError(
                f"no HEARTBEAT from {self.config.target_system}/{self.config.target_component} "
                f"within {self.config.heartbeat_wait_s} s on {self.config.url}"
            )
        autopilot = self.vehicle.autopilot
        if autopilot != MAV_AUTOPILOT_PX4:
            raise DriverError(f"vehicle is not a PX4 autopilot (HEARTBEAT autopilot={autopilot})")

    def _on_activate(self) -> None:
        with self._cond:
            self._activating = True
        try:
            self.start_stream()
            if self.config.arm_on_activate:
                self.arm()
            self.start_offboard()
        finally:
            with self._cond:
                self._activating = False
                self._setpoint_time = time.monotonic()

    def _on_deactivate(self) -> None:
        try:
            v = self.vehicle
            with self._cond:
                unconfirmed = self._offboard_confirm_by is not None
            if (
                self._conn is not None
                and (v.in_offboard or unconfirmed)
                and v.heartbeat_age_s < self.config.link_timeout_s
            ):
                self.stop_offboard()
        finally:
            with self._cond:
                self._streaming = False
                self._offboard_engaged = False
                self._offboard_confirm_by = None

    # cycle -------------------------------------------------------------------------------
    def write(self, command: Px4Command) -> CycleStatus:
        """Set the thrust and body torque to stream (:class:`Px4Command`); non-finite is
        refused."""
        status = self._check()
        if status is not CycleStatus.OK:
            return self._cycle(status)
        return super().write(command)

    def _on_write(self, command: Px4Command) -> CycleStatus:
        f = float(command.thrust_n)
        stamp_ms, send_now = command.stamp_ms, command.send_now
        tau = np.asarray(command.torque_flu_nm, dtype=float).reshape(3)
        if not (math.isfinite(f) and np.all(np.isfinite(tau))):
            return self._cycle(CycleStatus.REJECTED, f"non-finite command f={f}, tau={tau}")
        throttle = self.config.mapping.throttle(float(f))
        rates = self.config.mapping.body_rates_frd(tau)
        with self._cond:
            self._setpoint = (throttle, rates)
            self._setpoint_time = time.monotonic()
            if stamp_ms is not None:
                self._stamp_ms = int(stamp_ms) & 0xFFFFFFFF
        if send_now:
            self._stream_once(time.monotonic())
        return CycleStatus.OK

    def _on_read(self) -> CycleStatus:
        """Update and check the vehicle state (``reading``, also :attr:`vehicle`)."""
        status = self._check()
        if status is CycleStatus.OK and self.state is DriverState.ERROR:
            status = CycleStatus.FAULT
        self.reading = self.vehicle
        return self._cycle(status, self.reading.summary())

    @property
    def vehicle(self) -> Px4VehicleState:
        """A snapshot of the vehicle state."""
        with self._cond:
            now = time.monotonic()
            age = math.inf if self._hb_time is None else now - self._hb_time
            window = [t for t in self._sent_times if now - t <= 1.0]
            rate = 0.0
            if len(window) >= 2 and window[-1] > window[0]:
                rate = (len(window) - 1) / (window[-1] - window[0])
            return replace(
                self._vehicle,
                connected=age < self.config.link_timeout_s,
                heartbeat_age_s=age,
                streaming=self._streaming,
                stream_rate_hz=rate,
                setpoints_sent=self._sent_count,
            )

    def setpoint(self) -> tuple[float, np.ndarray]:
        """The (throttle, FRD body rates) being streamed."""
        with self._cond:
            return self._setpoint[0], self._setpoint[1].copy()

    # vehicle commands -------------------------------------------------------------------
    def start_stream(self) -> None:
        """Start streaming the current setpoint (the idle one until ``write``)."""
        self._require_link()
        with self._cond:
            if not self._streaming:
                self._streaming = True
                self._stream_start = time.monotonic()
                self._setpoint_time = self._stream_start
                self._next_setpoint = self._stream_start

    def arm(self) -> None:
        self._require_link()
        result = self._command(CMD_ARM_DISARM, 1.0)
        if result != RESULT_ACCEPTED:
            raise DriverError(f"arm refused ({result_name(result)})")
        if not self._wait(lambda: self._vehicle.armed, self.config.confirm_timeout_s):
            raise DriverError("arm acknowledged but the HEARTBEAT does not show armed")

    def disarm(self, force: bool = False) -> None:
        """Disarm; PX4 refuses it in the air unless ``force`` (param2 = 21196, a kill: the
        motors stop wherever the vehicle is)."""
        self._require_link()
        result = self._command(CMD_ARM_DISARM, 0.0, FORCE_DISARM_MAGIC if force else 0.0)
        if result != RESULT_ACCEPTED:
            raise DriverError(f"disarm refused ({result_name(result)})")
        if not self._wait(lambda: not self._vehicle.armed, self.config.confirm_timeout_s):
            raise DriverError("disarm acknowledged but the HEARTBEAT still shows armed")

    def start_offboard(self) -> None:
        """Enter OFFBOARD by PX4's rules: stream first, then DO_SET_MODE(1, 6, 0); engaged at
        PX4's ACCEPTED, which the next HEARTBEATs must confirm (module doc)."""
        self._require_link()
        with self._cond:
            if not self._streaming:
                raise DriverError("start_offboard: the setpoint stream is not running")
            warm = time.monotonic() - self._stream_start
        if warm < self.config.offboard_warmup_s:
            time.sleep(self.config.offboard_warmup_s - warm)
        deadline = time.monotonic() + self.config.confirm_timeout_s
        while True:
            result = self._command(CMD_DO_SET_MODE, FLAG_CUSTOM_MODE, MAIN_OFFBOARD, 0.0)
            if result == RESULT_ACCEPTED:
                break
            if result == RESULT_TEMPORARILY_REJECTED and time.monotonic() < deadline:
                time.sleep(0.2)
                continue
            raise DriverError(f"offboard refused ({result_name(result)})")
        with self._cond:
            self._offboard_engaged = True
            if self._vehicle.main_mode != MAIN_OFFBOARD:  # until a HEARTBEAT shows it
                self._offboard_confirm_by = time.monotonic() + self.config.confirm_timeout_s
            # PX4's ack: its commander is in OFFBOARD (Commander.cpp answers ACCEPTED only for
            # a transition it made); HEARTBEATs overwrite this view as they come
            self._vehicle = replace(
                self._vehicle, main_mode=MAIN_OFFBOARD, sub_mode=0, offboard_lost=False
            )

    def stop_offboard(self) -> None:
        """Leave offboard to AUTO.LOITER (Hold): DO_SET_MODE(1, 4, 3), done at PX4's ACCEPTED
        ack. Should PX4 stay in OFFBOARD regardless, the stream's end still hands the vehicle
        to its offboard-loss failsafe (COM_OF_LOSS_T)."""
        self._require_link()
        with self._cond:
            self._leaving_offboard = True
        try:
            result = self._command(CMD_DO_SET_MODE, FLAG_CUSTOM_MODE, MAIN_AUTO, SUB_AUTO_LOITER)
            if result != RESULT_ACCEPTED:
                raise DriverError(f"leaving offboard refused ({result_name(result)})")
            with self._cond:
                self._vehicle = replace(
                    self._vehicle, main_mode=MAIN_AUTO, sub_mode=SUB_AUTO_LOITER
                )
        finally:
            with self._cond:
                self._leaving_offboard = False
                self._offboard_engaged = False
                self._offboard_confirm_by = None

    def _on_release(self) -> None:
        """Stop the link thread and close the link (after the safe state)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        self._stop.clear()
        with self._cond:
            self._hb_time = None
            self._offboard_confirm_by = None
            self._vehicle = Px4VehicleState()

    # internals -----------------------------------------------------------------------------
    def _check(self) -> CycleStatus:
        """Turn what the link thread saw into a fault (in the caller's thread).

        Runs on every write: it reads the link's state directly, not the :attr:`vehicle`
        snapshot (whose stream-rate window costs tens of microseconds).
        """
        with self._cond:
            link_error = self._link_error
            v = self._vehicle
            hb_time = self._hb_time
            confirm_by = self._offboard_confirm_by
        now = time.monotonic()
        age = math.inf if hb_time is None else now - hb_time
        if link_error is not None and self.state is not DriverState.ERROR:
            self._fail(f"link: {link_error}")
            return CycleStatus.FAULT
        if age >= self.config.link_timeout_s and self.state is not DriverState.UNCONFIGURED:
            if self.state is DriverState.ACTIVE:
                self._fail(f"link lost: no HEARTBEAT for {age:.1f} s")
            return CycleStatus.TIMEOUT
        if v.offboard_lost and self.state is DriverState.ACTIVE:
            reason = " (failsafe)" if v.failsafe else ""
            self._fail(f"offboard lost: vehicle switched to {v.mode}{reason}")
            return CycleStatus.FAULT
        if confirm_by is not None and now > confirm_by and self.state is DriverState.ACTIVE:
            self._fail(
                f"offboard acknowledged but no HEARTBEAT showed OFFBOARD within "
                f"{self.config.confirm_timeout_s:g} s (it shows {v.mode})"
            )
            return CycleStatus.FAULT
        return CycleStatus.OK

    def _require_link(self) -> None:
        if self._conn is None:
            raise DriverError(f"{self.name}: not configured")

    def _open(self) -> None:
        cfg = self.config
        try:
            conn = mavutil.mavlink_connection(
                cfg.url,
                baud=cfg.baud,
                source_system=cfg.source_system,
                source_component=cfg.source_component,
            )
        except Exception as exc:
            raise DriverError(f"cannot open {cfg.url}: {exc}") from exc
        # MAVLink 2 from the first byte, whatever mavutil's global dialect is.
        conn.mav = mavlink2.MAVLink(
            conn, srcSystem=cfg.source_system, srcComponent=cfg.source_component
        )
        conn.mav.robust_parsing = True
        if cfg.signing_key is not None:
            setup_signing(conn.mav, cfg.signing_key, link_id=cfg.signing_link_id)
        conn.first_byte = False
        conn.WIRE_PROTOCOL_VERSION = "2.0"
        self._conn = conn
        self._thread = threading.Thread(target=self._run, name="px4-link", daemon=True)
        self._thread.start()

    def _wait(self, predicate: Callable[[], bool], timeout: float) -> bool:
        with self._cond:
            return self._cond.wait_for(predicate, timeout)

    def _send(self, build: Callable[[Any], None]) -> None:
        with self._send_lock:
            build(self._conn.mav)

    def _command(self, command: int, *params: float) -> int | None:
        """COMMAND_LONG with retries; the ack's result, or None without one. Unused params 0."""
        values = [float(p) for p in params] + [0.0] * (7 - len(params))
        if not all(math.isfinite(v) for v in values):
            raise DriverError(f"command {command}: non-finite parameter {values}")
        cfg = self.config
        for attempt in range(cfg.command_attempts):
            with self._cond:
                self._acks.pop(command, None)

            def build(mav: Any, confirmation: int = attempt) -> None:
                mav.command_long_send(
                    cfg.target_system, cfg.target_component, command, confirmation, *values
                )

            self._send(build)
            with self._cond:
                got = self._cond.wait_for(lambda: command in self._acks, cfg.ack_timeout_s)
                if not got:
                    continue
                result = self._acks.pop(command)
                if result != RESULT_IN_PROGRESS:
                    return result
                # IN_PROGRESS: wait for the final ack
                if self._cond.wait_for(lambda: command in self._acks, cfg.confirm_timeout_s):
                    return self._acks.pop(command)
                return None
        return None

    # link thread ---------------------------------------------------------------------------
    def _run(self) -> None:
        period = 1.0 / self.config.stream_rate_hz
        try:
            while not self._stop.is_set():
                self._drain()
                now = time.monotonic()
                if now >= self._next_heartbeat:
                    self._send_heartbeat()
                    self._next_heartbeat = now + 1.0 / self.config.heartbeat_hz
                wake = self._next_heartbeat
                with self._cond:
                    streaming = self._streaming
                if streaming:
                    if now >= self._next_setpoint:
                        self._stream_once(now)
                        self._next_setpoint += period
                        if self._next_setpoint <= now:
                            self._next_setpoint = now + period
                    wake = min(wake, self._next_setpoint)
                timeout = min(max(0.0, wake - time.monotonic()), 0.05)
                if timeout > 0.0:
                    self._conn.select(timeout)
        except Exception as exc:  # reported as a fault by the next read()/write()
            with self._cond:
                self._link_error = f"{type(exc).__name__}: {exc}"
                self._cond.notify_all()

    def _drain(self) -> None:
        while True:
            try:
                msg = self._conn.recv_msg()
            except OSError:
                return
            if msg is None:
                return
            self._handle(msg)

    def _handle(self, msg: Any) -> None:
        cfg = self.config
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src != (cfg.target_system, cfg.target_component):
            return
        with self._cond:
            if kind == "HEARTBEAT":
                self._on_heartbeat(msg)
            elif kind == "COMMAND_ACK":
                target = (getattr(msg, "target_system", 0), getattr(msg, "target_component", 0))
                if target[0] in (0, cfg.source_system) and target[1] in (0, cfg.source_component):
                    self._acks[int(msg.command)] = int(msg.result)
            elif kind == "ATTITUDE_QUATERNION":
                q = (float(msg.q1), float(msg.q2), float(msg.q3), float(msg.q4))
                self._vehicle = replace(self._vehicle, q_ned_frd=q)
            else:
                return
            self._cond.notify_all()

    def _on_heartbeat(self, msg: Any) -> None:
        main, sub = modes_of_custom_mode(int(msg.custom_mode))
        if main == MAIN_OFFBOARD:
            self._offboard_confirm_by = None
        # until a HEARTBEAT has shown the acked OFFBOARD, one that does not may predate it
        confirmed = self._offboard_confirm_by is None
        lost = self._vehicle.offboard_lost or (
            self._offboard_engaged
            and confirmed
            and not self._leaving_offboard
            and main != MAIN_OFFBOARD
        )
        self._hb_time = time.monotonic()
        self._vehicle = replace(
            self._vehicle,
            autopilot=int(msg.autopilot),
            armed=bool(int(msg.base_mode) & FLAG_SAFETY_ARMED),
            main_mode=main,
            sub_mode=sub,
            system_status=int(msg.system_status),
            offboard_lost=lost,
        )

    def _send_heartbeat(self) -> None:
        self._send(
            lambda mav: mav.heartbeat_send(
                MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE
            )
        )

    def _stream_once(self, now: float) -> None:
        # Read and send under one lock: otherwise the stream thread could read a set-point, lose
        # the race to a write(send_now) of a newer one, and send the older one last.
        with self._send_lock:
            self._stream_once_locked(now)

    def _stream_once_locked(self, now: float) -> None:
        timeout = self.config.setpoint_timeout_s
        with self._cond:
            fresh = self._activating or timeout is None or now - self._setpoint_time <= timeout
            throttle, rates = self._setpoint
            stamp_ms = self._stamp_ms
        if not fresh:
            return  # a stalled controller: let the vehicle's offboard-loss failsafe act
        values = [float(rates[0]), float(rates[1]), float(rates[2]), float(throttle)]
        if not all(math.isfinite(v) for v in values):
            return
        cfg = self.config
        time_boot_ms = int((now - self._t0) * 1000.0) & 0xFFFFFFFF
        if stamp_ms is not None:
            time_boot_ms = stamp_ms
        self._send(
            lambda mav: mav.set_attitude_target_send(
                time_boot_ms,
                cfg.target_system,
                cfg.target_component,
                TYPE_MASK_BODY_RATES,
                [1.0, 0.0, 0.0, 0.0],
                *values,
            )
        )
        with self._cond:
            self._sent_times.append(now)
            self._sent_count += 1
