"""Relay driver of the payload electromagnet: a low-level triggered relay on a Pi GPIO (gpiozero).

Safe state = magnet energized = payload held. The GPIO is a gpiozero
``OutputDevice(pin, active_high=False, initial_value=True)``: value 1 drives the pin LOW, which
closes the relay, and ``initial_value=True`` drives it LOW from the moment the pin becomes an
output (``False`` would open the relay and ``None`` leaves an undefined level, protocols.md §7).

The payload drops only through the two-step release below. Nothing else opens the relay:
``deactivate()``, ``close()``, the error state, an exception in the caller, a late heartbeat of a
watched process, the bus going away, and malformed, stale or unexpected commands all leave it
closed (they disarm at most).

Release protocol (keys in :mod:`hil.bus.keys`):

1. The driver publishes ``hil/state/relay`` (RelayState) with a random 32-bit ``challenge``,
   renewed after every arm attempt and at every activation.
2. The commander sends ``hil/cmd/release/arm`` (ReleaseArm) with ``token = challenge`` and a fresh
   bus-time stamp (within ``max_arm_age_s``). Accepted only while the driver is ACTIVE, the bus is
   connected, every watched process is beating and the payload is still held; then the driver is
   armed for ``arm_window_s`` (local monotonic time) and publishes ``armed = true``.
3. Within the window the commander sends ``hil/cmd/release`` (std_msgs/Bool) ``data = true``;
   the relay opens and ``released_at`` is published. ``data = false`` disarms.

A replayed arm fails on the token (each challenge arms at most once), a release without a live
arm is refused, and both are counted in ``rejected``.

What software cannot cover: if the relay's own process or Pi dies, the line is released (gpiozero
resets pins to inputs at exit) and the module's pull-up opens the relay. ``close()`` therefore
keeps the pin driven; keep the relay process alive for the whole flight.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from gpiozero import OutputDevice

from drivers.base import CycleStatus, Driver, DriverError, DriverState
from hil.bus import keys, msgs
from hil.bus.codec import message_class
from hil.bus.heartbeat import Watchdog
from hil.bus.session import Bus, BusError, BusStatus, Received, Subscription


@dataclass(frozen=True)
class RelayConfig:
    """Pin, polarity and the timing of the release protocol."""

    pin: int | str = 17
    active_high: bool = False  # low-level triggered relay board
    arm_window_s: float = 2.0  # the release must follow the arm within this
    max_arm_age_s: float = 0.5  # an arm stamped further from now (either way) is stale
    watch: tuple[str, ...] = ("controller",)  # processes whose heartbeats must be alive
    heartbeat_timeout_s: float = 1.0
    state_period_s: float = 0.1  # RelayState at 10 Hz from poll(), and on every change

    def __post_init__(self) -> None:
        bounds = {
            "arm_window_s": 0.0 < self.arm_window_s <= 10.0,
            "max_arm_age_s": 0.0 < self.max_arm_age_s <= 5.0,
            "heartbeat_timeout_s": self.heartbeat_timeout_s > 0.0,
            "state_period_s": self.state_period_s > 0.0,
        }
        for name, ok in bounds.items():
            if not ok:
                raise ValueError(f"RelayConfig.{name}: out of range, got {getattr(self, name)}")
        if isinstance(self.watch, str):
            raise TypeError("RelayConfig.watch: a tuple of process names")


def _random_token() -> int:
    return secrets.randbelow(0xFFFFFFFF) + 1  # never 0 (the value of an unset field)


class RelayDriver(Driver):
    """The electromagnet relay; see the module docstring for the release protocol."""

    name = "relay"

    def __init__(
        self,
        config: RelayConfig | None = None,
        bus: Bus | None = None,
        pin_factory: Any = None,
        token_source: Callable[[], int] = _random_token,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__()
        self.config = config or RelayConfig()
        self.bus = bus
        self._pin_factory = pin_factory
        self._token_source = token_source
        self._monotonic = monotonic
        self._lock = threading.RLock()
        self._device: OutputDevice | None = None
        self._subs: list[Subscription] = []
        self._watchdog: Watchdog | None = None
        self.challenge = 0
        self._armed_until: float | None = None
        self.released_at_ns: int | None = None
        self.rejected = 0
        self.detail = ""
        self._last_state_pub = -float("inf")
        # Commands are taken only between _on_activate and _on_deactivate; the base class flips
        # ``state`` after the hooks return, so ``state`` alone would leave a short window.
        self._accepting = False

    # state -------------------------------------------------------------------------------
    @property
    def energized(self) -> bool:
        """The relay is closed (read back from the pin level); False before configure."""
        if self._device is None:
            return False
        level = bool(round(float(self._device.pin.state)))
        return level == self.config.active_high  # active-low: LOW = closed

    @property
    def armed(self) -> bool:
        with self._lock:
            return self._armed_until is not None and self._monotonic() <= self._armed_until

    @property
    def malformed(self) -> int:
        """Payloads on the two command keys that failed to decode."""
        if self.bus is None:
            return 0
        d = self.bus.decoder
        return d.stats(keys.CMD_RELEASE).rejected + d.stats(keys.CMD_RELEASE_ARM).rejected

    def state_msg(self, now_ns: int | None = None) -> Any:
        """This driver's RelayState message."""
        with self._lock:
            remaining = 0.0
            if self._armed_until is not None:
                remaining = max(0.0, self._armed_until - self._monotonic())
            released = msgs.time_msg(self.released_at_ns or 0)
            return message_class(keys.RELAY_STATE)(
                stamp=msgs.time_msg(self._now(now_ns)),
                energized=self.energized,
                armed=remaining > 0.0,
                challenge=self.challenge,
                arm_remaining=remaining,
                released_at=released,
                rejected=self.rejected & 0xFFFFFFFF,
                malformed=self.malformed & 0xFFFFFFFF,
                state=self.state.value,
                detail=self.detail,
            )

    # lifecycle ---------------------------------------------------------------------------
    def _on_configure(self) -> None:
        with self._lock:
            if self._device is None:
                self._device = OutputDevice(
                    self.config.pin,
                    active_high=self.config.active_high,
                    initial_value=True,
                    pin_factory=self._pin_factory,
                )
            if not self.energized and self.released_at_ns is None:
                self._device.on()
            if not self.energized and self.released_at_ns is None:
                raise DriverError(f"relay: pin {self.config.pin} does not read back as energized")
            self._new_challenge()
        if self.bus is not None and not self._subs:
            self._subs = [
                self.bus.subscribe(keys.CMD_RELEASE_ARM, self._on_arm_sample),
                self.bus.subscribe(keys.CMD_RELEASE, self._on_release_sample),
            ]
            if self.config.watch:
                self._watchdog = Watchdog(
                    self.bus, self.config.watch, self.config.heartbeat_timeout_s
                )
            self.bus.add_status_listener(self._on_bus_status)
        self.publish_state()

    def _on_activate(self) -> None:
        with self._lock:
            self._disarm("activated")
            self._new_challenge()
            self._accepting = True
        self.publish_state()

    def _on_deactivate(self) -> None:
        with self._lock:
            self._accepting = False
            self._disarm("deactivated")
            # Re-assert the hold; after an explicit release the magnet is left open, so that it
            # cannot catch a payload resting on the platform again (hold() does that on purpose).
            if self._device is not None and self.released_at_ns is None:
                self._device.on()
        self.publish_state()

    def close(self) -> None:
        """Deactivate and let go of the bus; the pin stays driven (the payload stays held)."""
        self.deactivate()
        for sub in self._subs:
            sub.close()
        self._subs = []
        if self._watchdog is not None:
            self._watchdog.close()
            self._watchdog = None

    def hold(self) -> None:
        """Energize again after a release (the operator attaches a new payload)."""
        with self._lock:
            self._disarm("hold")
            if self._device is not None:
                self._device.on()
            self.released_at_ns = None
        self.publish_state()

    # commands ----------------------------------------------------------------------------
    def arm(self, token: int, stamp_ns: int, now_ns: int | None = None) -> CycleStatus:
        """Step 1: arm for ``arm_window_s`` if the token and the stamp are right."""
        with self._lock:
            now = self._now(now_ns)
            expected = self.challenge
            self._new_challenge()  # every attempt uses the challenge up (never the same again)
            reason = self._refusal(now)
            if reason is None and (expected == 0 or int(token) != expected):
                reason = "arm: wrong token (a replay, or an old RelayState)"
            age_s = abs(now - int(stamp_ns)) / 1e9
            if reason is None and age_s > self.config.max_arm_age_s:
                reason = f"arm: stale, stamp {age_s:.3f} s from bus time"
            if reason is not None:
                return self._reject(reason)
            self._armed_until = self._monotonic() + self.config.arm_window_s
            self.detail = "armed"
        self.publish_state(now_ns)
        return CycleStatus.OK

    def release(self, now_ns: int | None = None) -> CycleStatus:
        """Step 2: open the relay if armed; refused (and counted) otherwise."""
        with self._lock:
            now = self._now(now_ns)
            reason = self._refusal(now)
            if reason is None and not self.armed:
                reason = "release: not armed (or the arm window has passed)"
            if reason is not None:
                self._disarm(None)
                return self._reject(reason)
            assert self._device is not None
            self._device.off()
            self._armed_until = None
            self.released_at_ns = now
            self.detail = "released"
            ok = not self.energized
        self.publish_state(now_ns)
        return CycleStatus.OK if ok else CycleStatus.FAULT

    def disarm(self, reason: str = "disarmed") -> None:
        with self._lock:
            self._disarm(reason)
        self.publish_state()

    def poll(self, now_ns: int | None = None) -> CycleStatus:
        """One cycle: watchdog, bus, arm expiry, pin read-back; RelayState when due."""
        status = CycleStatus.OK
        with self._lock:
            late = self._watchdog.late() if self._watchdog is not None else []
            if late:
                self._disarm(f"heartbeat late: {', '.join(late)}")
                status = CycleStatus.STALE
            if self.bus is not None and not self.bus.connected:
                self._disarm(f"bus {self.bus.status.value}")
                status = CycleStatus.STALE
            if self._armed_until is not None and self._monotonic() > self._armed_until:
                self._disarm("arm window passed")
            if self._device is not None and self.released_at_ns is None and not self.energized:
                self._device.on()  # someone else moved the pin: hold again and report it
                self.detail = f"pin {self.config.pin} found open without a release; re-energized"
                status = CycleStatus.FAULT
        now = self._monotonic()
        if now - self._last_state_pub >= self.config.state_period_s:
            self.publish_state(now_ns)
        return status

    def publish_state(self, now_ns: int | None = None) -> bool:
        """Publish RelayState; False if there is no bus or it is down (never raises)."""
        if self.bus is None or self.bus.status is BusStatus.CLOSED:
            return False
        self._last_state_pub = self._monotonic()
        try:
            self.bus.publish(keys.STATE_RELAY, self.state_msg(now_ns))
        except BusError:
            return False
        return True

    # internals ---------------------------------------------------------------------------
    def _now(self, now_ns: int | None) -> int:
        if now_ns is not None:
            return int(now_ns)
        return self.bus.now_ns() if self.bus is not None else time.time_ns()

    def _new_challenge(self) -> None:
        token = 0
        while token == 0 or token == self.challenge:
            token = int(self._token_source()) & 0xFFFFFFFF
        self.challenge = token

    def _refusal(self, now_ns: int) -> str | None:
        """Why no arm or release may happen now, or None."""
        if self.state is not DriverState.ACTIVE or not self._accepting:
            return f"driver {self.state.value}, not active"
        if self.released_at_ns is not None:
            return "already released"
        if self.bus is not None and not self.bus.connected:
            return f"bus {self.bus.status.value}"
        late = self._watchdog.late() if self._watchdog is not None else []
        if late:
            return f"heartbeat late: {', '.join(late)}"
        return None

    def _reject(self, reason: str) -> CycleStatus:
        self.rejected += 1
        self.detail = reason
        self.status.last_cycle = CycleStatus.REJECTED
        self.publish_state()
        return CycleStatus.REJECTED

    def _disarm(self, reason: str | None) -> None:
        if self._armed_until is not None and reason is not None:
            self.detail = f"disarmed: {reason}"
        self._armed_until = None

    def _on_arm_sample(self, received: Received) -> None:
        self.arm(received.msg.token, msgs.stamp_ns(received.msg), received.t_ns)

    def _on_release_sample(self, received: Received) -> None:
        if received.msg.data:
            self.release(received.t_ns)
        else:
            self.disarm("release false")

    def _on_bus_status(self, status: BusStatus) -> None:
        if status is not BusStatus.CONNECTED:
            with self._lock:
                self._disarm(f"bus {status.value}")
