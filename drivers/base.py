"""The driver lifecycle every device shares (DESIGN.md §6, after ros2_control's hardware
interfaces): configure -> activate -> (read / write cycles) -> deactivate, plus an error state.

``deactivate`` always reaches the device's safe state (winch holds, relay keeps the payload,
vehicle leaves offboard), also when called from the error state or twice. Real and emulated
backends run the same driver code; only the configuration (port, URL, pin factory) differs.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field


class DriverState(enum.Enum):
    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"  # configured: link open, device identified, outputs safe
    ACTIVE = "active"  # read/write cycles running
    ERROR = "error"  # a fault was seen; outputs were driven safe


class CycleStatus(enum.Enum):
    """Result of one read or write cycle."""

    OK = "ok"
    STALE = "stale"  # no fresh data from the device this cycle
    TIMEOUT = "timeout"  # the device did not answer
    FAULT = "fault"  # the device reported an error (e.g. overload)
    REJECTED = "rejected"  # the command was refused (wrong state, out of range)


class DriverError(RuntimeError):
    """A driver could not configure or talk to its device; the message names the device."""


@dataclass
class DriverStatus:
    """What a driver reports after each cycle and on the bus."""

    state: DriverState = DriverState.UNCONFIGURED
    last_cycle: CycleStatus = CycleStatus.OK
    detail: str = ""
    faults: list[str] = field(default_factory=list)


class Driver:
    """Base class: subclasses implement the ``_on_*`` hooks; the transitions are checked here."""

    name = "driver"

    def __init__(self) -> None:
        self.status = DriverStatus()

    @property
    def state(self) -> DriverState:
        return self.status.state

    def configure(self) -> None:
        if self.state not in (DriverState.UNCONFIGURED, DriverState.INACTIVE):
            raise DriverError(f"{self.name}: configure from {self.state.value}")
        try:
            self._on_configure()
        except Exception as exc:
            self._fail(f"configure failed: {exc}")
            raise DriverError(f"{self.name}: configure failed: {exc}") from exc
        self.status.state = DriverState.INACTIVE

    def activate(self) -> None:
        if self.state is not DriverState.INACTIVE:
            raise DriverError(f"{self.name}: activate from {self.state.value}")
        try:
            self._on_activate()
        except Exception as exc:
            self._fail(f"activate failed: {exc}")
            raise DriverError(f"{self.name}: activate failed: {exc}") from exc
        self.status.state = DriverState.ACTIVE

    def deactivate(self) -> None:
        """Reach the safe state; never raises (a failure is recorded in the status)."""
        try:
            self._on_deactivate()
        except Exception as exc:  # safe-state attempts must not mask the original problem
            self.status.faults.append(f"deactivate: {exc}")
        if self.state is not DriverState.ERROR:
            self.status.state = DriverState.INACTIVE

    def _fail(self, detail: str) -> None:
        self.status.faults.append(detail)
        self.status.detail = detail
        self.status.state = DriverState.ERROR
        try:
            self._on_deactivate()
        except Exception as exc:
            self.status.faults.append(f"safe state after fault: {exc}")

    # hooks -------------------------------------------------------------------------------
    def _on_configure(self) -> None:
        raise NotImplementedError

    def _on_activate(self) -> None:
        raise NotImplementedError

    def _on_deactivate(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Driver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.deactivate()
