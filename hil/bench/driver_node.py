"""One node for every driver (DESIGN.md §10): ``python -m hil.bench.nodes ROLE ...`` with ROLE
px4, winch, relay, platform or mocap runs :func:`run_driver`, which builds the role's driver
from the node's arguments and hosts it on the bus. The drivers know nothing of the bus
(:mod:`drivers.base`); what a device's samples mean lives in a small adapter per device
(:data:`ADAPTERS`), not in copies of the loop.

The loop (:class:`DriverNode`), the same for every device:

1. configure; the adapter's ``start`` (publishers, hooks, its first state message) and
   ``prepare`` (the platform waits for its first pose); activate. A stop signal in between
   skips the rest.
2. inputs: every sample on the adapter's input keys goes to its ``handle``, on the bus's
   callback thread (a driver that is quick and thread-safe) or from the node's loop (``queued``:
   the winch, whose servo transfers take milliseconds). The node records when input came
   (the watchdog) and, before the flight only, re-activates a driver that its watchdog had
   taken to the safe state (``resumes_before_flight``).
3. every ``period_s``: the command watchdog (no input for ``input_timeout_s``: an event, and
   ``deactivate``, the safe state), then the adapter's ``poll`` (periodic read, status, fault
   events); a poll that returns False (a lost link) ends the node with exit code
   :data:`hil.bench.common.EXIT_DEVICE_ENDED` (exit 0 means the flight was over or the node
   was told to stop).
4. the end: SIGINT, SIGTERM or SIGHUP (:class:`hil.bench.common.Stop`), an exception, a poll
   that ends the node, or the end of the flight (``flight_end``) all call ``driver.close()``
   (the safe state, then the link released) and the adapter's ``finish`` (its last state
   message). At the end of the flight the relay node stays up, closed with its pin still
   driven, until it is stopped: the exit of its process releases the line, and what the relay
   does then is the wiring's (README, "The relay's wiring"). A fault the driver handles itself
   (the winch's overload: the hold) does not end the node, which goes on answering.

Per device (lockstep answers: the emulator waits at each controller tick for these state
messages stamped with the frame's time, sent after the command reached the device,
:meth:`hil.emulator.plant.PlantEmulator._wait_acks`):

=========  =====================================  ===============================  ===========
role       inputs -> driver                       state (lockstep answer)          watchdog
=========  =====================================  ===============================  ===========
px4        ``hil/cmd/px4`` -> Px4Command           ``hil/state/px4`` per command    the vehicle's
           (send now, stamped with the frame)      in lockstep; 10 Hz otherwise     own failsafe
winch      ``hil/cmd/winch`` -> WinchCommand,      ``hil/state/winch`` per command  0.5 s: hold
           then read
relay      ``hil/cmd/release/arm``,                ``hil/state/relay`` on change    (heartbeat
           ``hil/cmd/release`` -> RelayCommand     and at 10 Hz                     interlock)
platform   ``hil/mocap/platform`` -> on_mocap,     ``hil/state/platform`` per pose  0.5 s: stop
           then a follower step (Twist out)        used
mocap      (QTM's stream)                          poses on ``hil/mocap/*``         --
=========  =====================================  ===============================  ===========
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import queue
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar

from drivers.base import CycleStatus, Driver, DriverError, DriverState
from hil.bench.common import (
    COMMAND_TIMEOUT_S,
    EXIT_DEVICE_ENDED,
    FlightStarted,
    Stop,
    load,
    loaded,
    log,
    open_bus,
    publish_event,
)
from hil.bus import Bus, HeartbeatPublisher, Received, keys, msgs
from hil.bus.codec import message_class
from hil.bus.heartbeat import Watchdog
from hil.bus.session import BusError, BusStatus, Subscription
from hil.recording.cdr import NS_PER_S

PLATFORM_POSE_WAIT_S = 30.0  # the platform driver's wait for its first mocap pose


class DeviceAdapter:
    """What one device's node does besides the common loop (see the module docstring).

    ``driver`` is the device's driver, ``bus`` the node's session; subclasses set the class
    attributes and override the hooks they need.
    """

    role: ClassVar[str] = "driver"
    inputs: ClassVar[tuple[str, ...]] = ()  # keys whose samples go to handle()
    inputs_before_activation: ClassVar[bool] = False  # subscribed right after configure
    queued: ClassVar[bool] = False  # handled from the node's loop, not the bus thread
    thread_safe: ClassVar[bool] = False  # the driver takes calls from two threads at once
    period_s: ClassVar[float] = 0.05
    input_timeout_s: ClassVar[float | None] = None  # the command watchdog
    resumes_before_flight: ClassVar[bool] = False
    keep_alive_after_flight: ClassVar[bool] = False

    def __init__(self, driver: Driver[Any, Any], bus: Bus) -> None:
        self.driver = driver
        self.bus = bus
        self.subscriptions: list[Subscription] = []

    @classmethod
    def from_args(cls, args: argparse.Namespace, bus: Bus) -> DeviceAdapter:
        raise NotImplementedError

    def describe(self) -> str:
        """One line for the log: where the device is and how it is."""
        return self.driver.status.detail

    def start(self) -> None:
        """After configure: publishers, hooks, a first state message."""

    def prepare(self, stop: Stop) -> None:
        """Before activate (after start): wait for what activation needs."""

    def handle(self, received: Received) -> None:
        """One input sample (once the node takes inputs)."""

    def subscribe_inputs(self, target: Any = None) -> None:
        """Subscribe the input keys, to ``target`` (default: ``handle``; the node passes its own
        dispatch, a test may pass ``handle`` directly)."""
        for key in self.inputs:
            self.subscriptions.append(self.bus.subscribe(key, target or self.handle))

    def poll(self) -> bool:
        """Every ``period_s`` while the node runs; False ends the node."""
        return True

    def timeout_event(self, silent_s: float) -> tuple[str, str]:
        """The event (kind, detail) when the watchdog takes the device to its safe state."""
        return f"{self.role}_hold", f"no input for {silent_s:.1f} s: safe state"

    def finish(self) -> None:
        """After close: the last state message; close what start() opened."""
        for sub in self.subscriptions:
            sub.close()
        self.subscriptions = []

    def summary(self) -> str:
        """One line for the log at the end."""
        return f"{self.role} {self.driver.state.value}"


class DriverNode:
    """The common loop of a driver process (see the module docstring)."""

    def __init__(self, adapter: DeviceAdapter, bus: Bus) -> None:
        self.adapter = adapter
        self.bus = bus
        self.driver = adapter.driver
        self.role = adapter.role
        self.lock = threading.RLock()  # one driver call at a time, unless it is thread-safe
        self.activated = False
        self.closing = False
        self.last_input: float | None = None
        self.flight: FlightStarted | None = None
        self._inbox: queue.Queue[Received] = queue.Queue()
        self._finished = False

    @contextlib.contextmanager
    def guard(self) -> Iterator[None]:
        if self.adapter.thread_safe:
            yield
        else:
            with self.lock:
                yield

    def run(self, stop: Stop) -> int:
        a, d, bus = self.adapter, self.driver, self.bus
        ended_by_device = False
        beat = HeartbeatPublisher(bus, self.role, state=lambda: d.state.value).start()
        try:
            with self.guard():
                d.configure()
            beat.beat_soon()
            log(self.role, f"configured: {a.describe()}")
            self.flight = FlightStarted(bus)
            a.start()
            if a.inputs_before_activation:
                self._subscribe()
            if not stop:
                a.prepare(stop)
            if not stop:
                with self.guard():
                    d.activate()
                self.activated = True
                beat.beat_soon()  # the emulator starts the flight once every driver beats active
                log(self.role, f"active: {a.describe()}")
                loaded(self.role)
                if not a.inputs_before_activation:
                    self._subscribe()
            while not stop and not self.flight.ended:
                if a.queued:
                    with contextlib.suppress(queue.Empty):
                        self._on_input(self._inbox.get(timeout=a.period_s))
                else:
                    stop.wait(a.period_s)
                self._watchdog()
                if not a.poll():
                    ended_by_device = True
                    break
            if self.flight.ended and not stop:
                self._close()
                if a.keep_alive_after_flight:
                    log(self.role, "the flight has ended: closed, up until stopped")
                    while not stop:
                        stop.wait(0.1)
        finally:
            self._close()
            if stop.signal is not None:
                log(self.role, f"{stop.signal}: closed in the safe state")
            beat.stop()
            bus.close()
        return EXIT_DEVICE_ENDED if ended_by_device else 0

    def _subscribe(self) -> None:
        self.adapter.subscribe_inputs(self._inbox if self.adapter.queued else self._on_input)

    def _on_input(self, received: Received) -> None:
        if self.closing:
            return
        with self.guard():
            if self.closing:
                return
            self.last_input = time.monotonic()
            resume = (
                self.activated
                and self.adapter.resumes_before_flight
                and self.driver.state is DriverState.INACTIVE
                and not self.flight
            )
            if resume and self.adapter.inputs_before_activation:
                # activation needs this input (the platform's: a fresh pose), so it goes first
                self.adapter.handle(received)
                self._resume()
                return
            if resume:
                self._resume()
            self.adapter.handle(received)

    def _resume(self) -> None:
        """Held before the flight (a busy start-up), input again: active again."""
        try:
            self.driver.activate()
            log(self.role, "input again before the flight: active again")
        except DriverError as exc:
            publish_event(self.bus, f"{self.role}_fault", str(exc))

    def _watchdog(self) -> None:
        timeout = self.adapter.input_timeout_s
        if timeout is None or self.last_input is None:
            return  # the watchdog starts with the first input
        with self.guard():
            silent = time.monotonic() - self.last_input
            if self.driver.state is DriverState.ACTIVE and silent > timeout:
                kind, detail = self.adapter.timeout_event(silent)
                publish_event(self.bus, kind, detail)
                self.driver.deactivate()

    def _close(self) -> None:
        if self._finished:
            return
        self.closing = True
        with self.guard():
            self.driver.close()
        self.adapter.finish()
        log(self.role, self.adapter.summary())
        self._finished = True


# --- the devices ----------------------------------------------------------------------------


class Px4Adapter(DeviceAdapter):
    """The PX4 driver: commands sent at once, stamped with the frame they answer."""

    role = "px4"
    inputs = (keys.CMD_PX4,)
    thread_safe = True  # the driver locks itself; a read may wait seconds for an ack
    period_s = 0.1

    def __init__(self, driver: Any, bus: Bus, lockstep: bool = False) -> None:
        super().__init__(driver, bus)
        self.px4 = driver
        self.lockstep = lockstep
        self.status_cls = message_class(keys.PX4_STATUS)
        self.reported: set[str] = set()
        self.commands = 0
        # In lockstep a STATE_PX4 stamped t is the emulator's sign that the command for the
        # frame at t reached the vehicle; the periodic status therefore carries the stamp of
        # the last command answered, never the current bus time (it would answer a frame whose
        # command is still on its way).
        self.answered_ns = 0

    @classmethod
    def from_args(cls, args: argparse.Namespace, bus: Bus) -> Px4Adapter:
        from drivers.px4 import Px4Driver, Px4DriverConfig, Px4Mapping

        scenario = load(args)
        mapping = Px4Mapping.from_params(scenario.plant, scenario.px4)
        key = None
        if getattr(args, "keys", None):  # a secured bench signs its MAVLink too
            from hil.bus.security import mavlink_key

            key = mavlink_key(args.keys)
        config = Px4DriverConfig(url=args.url, baud=args.px4_baud, mapping=mapping, signing_key=key)
        return cls(Px4Driver(config), bus, lockstep=args.lockstep)

    def describe(self) -> str:
        return str(self.px4.vehicle.summary())

    def handle(self, received: Received) -> None:
        from drivers.px4 import Px4Command

        values = msgs.fixed_values(received.msg)
        t_ns = msgs.stamp_ns(received.msg)
        self.commands += 1
        if self.px4.state is DriverState.ACTIVE:
            command = Px4Command(
                float(values[0]), values[1:4], stamp_ms=t_ns // 1_000_000, send_now=True
            )
            self.px4.write(command)
        if self.lockstep:  # the emulator waits for this answer; in real time 10 Hz is enough
            self.answered_ns = max(self.answered_ns, t_ns)
            self.publish_status(t_ns)

    def poll(self) -> bool:
        d = self.px4
        d.read()
        v = d.vehicle
        if d.state is DriverState.ERROR and "error" not in self.reported:
            self.reported.add("error")
            publish_event(self.bus, "px4_fault", f"driver error: {d.status.detail}")
        for flag, text in (
            (v.offboard_lost, f"the vehicle left offboard by itself ({v.mode})"),
            (v.failsafe, f"the vehicle reports a failsafe ({v.mode})"),
            (not v.connected, "the vehicle's heartbeat is lost"),
        ):
            if flag and text not in self.reported:
                self.reported.add(text)
                publish_event(self.bus, "px4_fault", text)
        self.publish_status(self.answered_ns if self.lockstep else self.bus.now_ns())
        return True

    def publish_status(self, t_ns: int) -> None:
        d = self.px4
        v = d.vehicle
        self.bus.publish(
            keys.STATE_PX4,
            self.status_cls(
                stamp=msgs.time_msg(t_ns),
                connected=v.connected,
                armed=v.armed,
                offboard=v.in_offboard,
                failsafe=v.failsafe,
                offboard_lost=v.offboard_lost,
                main_mode=v.main_mode,
                sub_mode=v.sub_mode,
                mode=v.mode,
                heartbeat_age=min(v.heartbeat_age_s, 1e9),
                state=d.state.value,
                detail=d.status.detail,
            ),
        )

    def finish(self) -> None:
        super().finish()
        with contextlib.suppress(BusError):
            self.publish_status(self.answered_ns if self.lockstep else self.bus.now_ns())

    def summary(self) -> str:
        sent = self.px4.vehicle.setpoints_sent
        return f"commands received {self.commands}, setpoints sent {sent}"


class WinchAdapter(DeviceAdapter):
    """The winch driver: each command written, the spool read, the state stamped with it."""

    role = "winch"
    inputs = (keys.CMD_WINCH,)
    queued = True  # servo transfers take milliseconds: not on the bus thread
    period_s = 0.05
    input_timeout_s = COMMAND_TIMEOUT_S
    resumes_before_flight = True

    def __init__(self, driver: Any, bus: Bus) -> None:
        super().__init__(driver, bus)
        self.winch = driver
        self.reported: set[str] = set()

    @classmethod
    def from_args(cls, args: argparse.Namespace, bus: Bus) -> WinchAdapter:
        from drivers.dynamixel import DynamixelWinch, WinchConfig
        from hil.sim.reference import start_state

        l0 = float(start_state(load(args))[3])
        config = WinchConfig(
            port=args.port,
            baud=args.baud,
            dxl_id=args.dxl_id,
            l_zero=l0,
            latency_timer_ms=args.latency_timer_ms,
        )
        return cls(DynamixelWinch(config), bus)

    def describe(self) -> str:
        return f"{self.winch.config.port}, {self.winch.mode}"

    def timeout_event(self, silent_s: float) -> tuple[str, str]:
        return "winch_hold", f"no winch command for {COMMAND_TIMEOUT_S:g} s: the winch holds"

    def handle(self, received: Received) -> None:
        from drivers.dynamixel import WinchCommand
        from drivers.dynamixel.winch import RAD_PER_COUNT

        w = self.winch
        t_ns = msgs.stamp_ns(received.msg)
        status = CycleStatus.REJECTED
        effort = received.msg.effort  # one entry (the decoder checks the command's shape)
        if w.state is DriverState.ACTIVE and len(effort) == 1:
            status = w.write(WinchCommand(float(effort[0])))
            read_status = w.read()
            if status is CycleStatus.OK:
                status = read_status
        if status is CycleStatus.FAULT or w.state is DriverState.ERROR:
            text = f"winch {status.value}: {w.status.detail}"
            if text not in self.reported:
                self.reported.add(text)
                publish_event(self.bus, "winch_fault", text)
        elif status is CycleStatus.TIMEOUT:  # one lost answer: the next cycle retries
            publish_event(self.bus, "winch_comm", f"winch timeout: {w.status.detail}")
        r = w.reading
        values = (r.l, r.l_dot, r.tension) if r is not None else (math.nan,) * 3
        joints = [keys.WINCH_JOINT], [values[0]], [values[1]], [values[2]]
        if r is not None and w.state is DriverState.ACTIVE:  # current mode
            joints[0].append(keys.WINCH_MOTOR_JOINT)
            joints[1].append(r.position * RAD_PER_COUNT)
            joints[2].append(r.omega)
            joints[3].append(w.config.torque_constant * r.current)
        self.bus.publish(keys.STATE_WINCH, msgs.joint_state(t_ns, *joints))

    def summary(self) -> str:
        return f"winch {self.winch.state.value}, {self.winch.mode}"


class RelayAdapter(DeviceAdapter):
    """The relay driver on the bus: the release handshake's keys in, ``hil/state/relay`` out,
    the heartbeats of the watched processes and the bus status as the driver's interlock."""

    role = "relay"
    inputs = (keys.CMD_RELEASE_ARM, keys.CMD_RELEASE)
    inputs_before_activation = True  # refused (and counted) until active
    thread_safe = True  # the driver locks itself
    period_s = 0.02
    keep_alive_after_flight = True  # the exit of the process releases the line

    def __init__(self, driver: Any, bus: Bus) -> None:
        super().__init__(driver, bus)
        self.relay = driver
        self.watchdog: Watchdog | None = None
        self._last_state_pub = -math.inf

    @classmethod
    def from_args(cls, args: argparse.Namespace, bus: Bus) -> RelayAdapter:
        from drivers.relay import RelayConfig, RelayDriver

        pin_factory: Any = None
        if args.pin_factory == "mock":
            from gpiozero.pins.mock import MockFactory

            pin_factory = MockFactory()
        else:
            os.environ["GPIOZERO_PIN_FACTORY"] = args.pin_factory  # gpiozero picks it up
        driver = RelayDriver(RelayConfig(pin=args.pin, watch=("controller",)), pin_factory)
        return cls(driver, bus)

    def describe(self) -> str:
        r = self.relay.snapshot()
        return f"pin {self.relay.config.pin}, {'energized' if r.energized else 'open'}"

    def start(self) -> None:
        cfg = self.relay.config
        self.relay.on_change = self.publish_state
        if cfg.watch and self.watchdog is None:
            self.watchdog = Watchdog(self.bus, cfg.watch, cfg.heartbeat_timeout_s)
        self.bus.add_status_listener(self._on_bus_status)
        self.publish_state()

    @property
    def malformed(self) -> int:
        """Payloads on the two command keys that failed to decode."""
        d = self.bus.decoder
        return d.stats(keys.CMD_RELEASE).rejected + d.stats(keys.CMD_RELEASE_ARM).rejected

    def update_interlock(self) -> None:
        """The driver's interlock from the watched heartbeats and the bus status."""
        reasons = []
        late = self.watchdog.late() if self.watchdog is not None else []
        if late:
            reasons.append(f"heartbeat late: {', '.join(late)}")
        if not self.bus.connected:
            reasons.append(f"bus {self.bus.status.value}")
        self.relay.set_interlock("; ".join(reasons) or None)

    def handle(self, received: Received) -> None:
        from drivers.relay import RelayCommand

        msg = received.msg
        self.update_interlock()  # judged at the moment the command is handled
        if received.key == keys.CMD_RELEASE_ARM:
            self.relay.write(RelayCommand.arm(msg.token, msgs.stamp_ns(msg), received.t_ns))
        elif msg.data:
            self.relay.write(RelayCommand.release(received.t_ns))
        else:
            self.relay.write(RelayCommand.disarm("release false"))

    def cycle(self) -> CycleStatus:
        """One poll: interlock, the driver's read, RelayState when due."""
        self.update_interlock()
        status = self.relay.read()
        if time.monotonic() - self._last_state_pub >= self.relay.config.state_period_s:
            self.publish_state()
        return status

    def poll(self) -> bool:
        self.cycle()
        return True

    def publish_state(self, now_ns: int | None = None) -> bool:
        """Publish RelayState; False if the bus is down (never raises)."""
        if self.bus.status is BusStatus.CLOSED:
            return False
        self._last_state_pub = time.monotonic()
        r = self.relay.snapshot()
        msg = message_class(keys.RELAY_STATE)(
            stamp=msgs.time_msg(self.bus.now_ns() if now_ns is None else now_ns),
            energized=r.energized,
            armed=r.armed,
            challenge=r.challenge,
            arm_remaining=r.arm_remaining,
            released_at=msgs.time_msg(r.released_at_ns or 0),
            rejected=r.rejected & 0xFFFFFFFF,
            malformed=self.malformed & 0xFFFFFFFF,
            state=r.state,
            detail=r.detail,
        )
        try:
            self.bus.publish(keys.STATE_RELAY, msg)
        except BusError:
            return False
        return True

    def _on_bus_status(self, status: BusStatus) -> None:
        if status is not BusStatus.CONNECTED:
            self.relay.set_interlock(f"bus {status.value}")

    def finish(self) -> None:
        super().finish()
        if self.watchdog is not None:
            self.watchdog.close()
            self.watchdog = None
        self.publish_state()  # the last word: energized (held) unless released

    def summary(self) -> str:
        r = self.relay.snapshot()
        return f"relay {r.state}, {'energized' if r.energized else 'open'}, rejected {r.rejected}"


class PlatformAdapter(DeviceAdapter):
    """The platform driver: each pose of the platform's mocap body steps the follower (a Twist
    on ``cmd_vel``), then the state stamped with the pose answers the frame."""

    role = "platform"
    inputs = (keys.MOCAP_PLATFORM,)
    inputs_before_activation = True  # activation needs a fresh pose
    period_s = 0.05
    input_timeout_s = COMMAND_TIMEOUT_S
    resumes_before_flight = True

    def __init__(self, driver: Any, bus: Bus) -> None:
        super().__init__(driver, bus)
        self.platform = driver
        driver.sink = self.send
        self.steps = 0

    @classmethod
    def from_args(cls, args: argparse.Namespace, bus: Bus) -> PlatformAdapter:
        from drivers.platform import PlatformDriver, PlatformDriverConfig

        scenario = load(args)
        driver = PlatformDriver(
            PlatformDriverConfig(rate_hz=scenario.sim.control_hz),
            trajectory=scenario.trajectory if scenario.platform.follow_trajectory else None,
            t0_ns=None,  # set by the flight_start event
            clock_ns=bus.now_ns,
            lockstep=args.lockstep,
            reference_step_ns=round(NS_PER_S / scenario.sim.plant_hz),  # the frames' grid
        )
        return cls(driver, bus)

    def describe(self) -> str:
        pose = self.platform.pose
        if pose is None:
            return f"no pose yet, {self.steps} steps"
        return f"at ({pose.position[0]:+.2f}, {pose.position[1]:+.2f}), {self.steps} steps"

    def start(self) -> None:
        self.subscriptions.append(self.bus.subscribe(keys.EVENTS, self._on_event))

    def _on_event(self, received: Received) -> None:
        if received.msg.kind == "flight_start":
            self.platform.t0_ns = msgs.stamp_ns(received.msg)

    def prepare(self, stop: Stop) -> None:
        d = self.platform
        started = time.monotonic()
        reported = False
        while d.pose_age_s() > d.config.mocap_timeout_s and not stop:
            waited = time.monotonic() - started
            if waited > PLATFORM_POSE_WAIT_S:
                break  # activate() says what is missing
            if waited > 5.0 and not reported:
                reported = True
                counts = ", ".join(f"{s.delivered} delivered" for s in self.subscriptions[-1:])
                log(self.role, f"no pose on {keys.MOCAP_PLATFORM} after {waited:.0f} s ({counts})")
            stop.wait(0.02)
        log(self.role, f"first pose after {time.monotonic() - started:.2f} s")

    def feed(self, received: Received) -> Any:
        """A pose sample to the driver (no cycle); returns the pose or None (out of order)."""
        position, q = msgs.pose_of(received.msg)
        return self.platform.on_mocap(msgs.stamp_ns(received.msg), position, q, received.mono_ns)

    def handle(self, received: Received) -> None:
        pose = self.feed(received)
        if pose is not None and self.platform.state is DriverState.ACTIVE:
            self.step(pose.t_ns)  # one cycle per frame

    def step(self, now_ns: int | None = None) -> CycleStatus:
        """One follower cycle; the pose it used, once the Twist is out, on ``hil/state/platform``
        (stamped with the pose: in lockstep, the answer to that frame)."""
        d = self.platform
        status = d.step(now_ns)
        self.steps += 1
        pose = d.stepped_pose
        if status in (CycleStatus.OK, CycleStatus.TIMEOUT) and pose is not None:
            values = [*pose.position, *pose.velocity]
            with contextlib.suppress(BusError):
                self.bus.publish(
                    keys.STATE_PLATFORM, msgs.fixed(keys.PLATFORM_STATE, pose.t_ns, values)
                )
        return status

    def send(self, command: Any) -> None:
        """The driver's sink: a Twist on ``cmd_vel`` (raises BusError when the bus is down)."""
        self.bus.publish(keys.CMD_PLATFORM_VEL, msgs.planar_twist(*command))

    def timeout_event(self, silent_s: float) -> tuple[str, str]:
        return "platform_stop", f"no platform pose for {silent_s:.1f} s: stop"


class MocapAdapter(DeviceAdapter):
    """The mocap driver: QTM's bodies as PoseStamped on ``hil/mocap/*``; a lost link ends the
    node (the controller reacts to a stale stream)."""

    role = "mocap"
    period_s = 0.05

    def __init__(self, driver: Any, bus: Bus) -> None:
        super().__init__(driver, bus)
        self.mocap = driver
        driver.on_pose = self.publish

    @classmethod
    def from_args(cls, args: argparse.Namespace, bus: Bus) -> MocapAdapter:
        from drivers.mocap import MocapDriver, MocapDriverConfig, StampSource

        config = MocapDriverConfig(host=args.qtm_host, stamp=StampSource(args.qtm_stamp))
        if args.qtm_port is not None:  # else QTM's own port
            config = dataclasses.replace(config, port=args.qtm_port)
        return cls(MocapDriver(config, clock_ns=bus.now_ns), bus)

    def describe(self) -> str:
        c = self.mocap.config
        return f"QTM at {c.host}:{c.port}, {self.mocap.status.state.value}"

    def start(self) -> None:
        self.bus.declare_publishers(*self.mocap.config.bodies.values())

    def publish(self, pose: Any) -> None:
        """The driver's sink: one body's pose (raises BusError when the bus is down)."""
        self.bus.publish(pose.key, msgs.pose_stamped(pose.t_ns, pose.p_world_m, pose.q_wxyz))

    def poll(self) -> bool:
        # a stale stream is the controller's to react to; a lost link is reported here
        if self.mocap.read() is CycleStatus.FAULT:
            publish_event(self.bus, "mocap_fault", self.mocap.status.detail)
            return False
        return True

    def summary(self) -> str:
        c = self.mocap.counters
        return f"frames {c.frames}, poses {c.published}, missed {c.missed_frames}"


ADAPTERS: dict[str, type[DeviceAdapter]] = {
    a.role: a for a in (Px4Adapter, WinchAdapter, RelayAdapter, PlatformAdapter, MocapAdapter)
}


# A driver's device address that the emulator announces in its ready file:
# role -> (the node's argument, the ready file's key).
EMULATED_ENDPOINTS = {
    "px4": ("url", "px4_url"),
    "winch": ("port", "winch_port"),
    "mocap": ("qtm_port", "qtm_port"),
}
ENDPOINTS_WAIT_S = 60.0  # the runner's own limit for the emulator's start


def await_endpoints(args: argparse.Namespace, stop: Stop) -> bool:
    """Wait for the emulator's ready file (``--endpoints-file``) and take this role's device
    address from it where the arguments give none. The node is started beside the emulator,
    so that its imports and its bus session overlap the emulator's start; the file is written
    once the emulator answers. False if a stop came first (nothing was configured)."""
    path = Path(args.endpoints_file)
    deadline = time.monotonic() + ENDPOINTS_WAIT_S
    while not path.exists():
        if stop.wait(0.01):
            return False
        if time.monotonic() > deadline:
            raise DriverError(f"{path}: no endpoints from the emulator in {ENDPOINTS_WAIT_S:g} s")
    endpoints = json.loads(path.read_text())
    if args.role in EMULATED_ENDPOINTS:
        name, key = EMULATED_ENDPOINTS[args.role]
        if getattr(args, name) is None:
            value = endpoints.get(key)
            if not value:
                raise DriverError(f"{path}: the emulator announced no {key!r}")
            setattr(args, name, int(value) if name == "qtm_port" else value)
    return True


def run_driver(args: argparse.Namespace, stop: Stop) -> int:
    """The node of ``args.role``: its device's address (from the emulator's ready file when
    the device is emulated), its adapter from the arguments, then the common loop."""
    bus = open_bus(args, args.role)
    try:
        if args.endpoints_file is not None and not await_endpoints(args, stop):
            log(args.role, f"{stop.signal}: stopped before the emulator was ready")
            bus.close()
            return 0
        adapter = ADAPTERS[args.role].from_args(args, bus)
    except BaseException:
        bus.close()
        raise
    return DriverNode(adapter, bus).run(stop)
