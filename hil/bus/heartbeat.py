"""Heartbeats (``hil/heartbeat/<process>``) and a watchdog over the ones a process depends on.

Each bench process beats at a few hertz. A watchdog names the processes it needs and reports
which are late: no heartbeat for ``timeout_s`` of local monotonic time, or none yet. What a
process does about a late peer is its own decision (the relay driver disarms and keeps holding).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence

from hil.bus import keys, msgs
from hil.bus.session import Bus, BusError


class HeartbeatPublisher:
    """A thread beating ``hil/heartbeat/<process>`` at ``rate_hz`` with the process's state."""

    def __init__(
        self,
        bus: Bus,
        process: str | None = None,
        rate_hz: float = 5.0,
        state: Callable[[], str] | None = None,
    ) -> None:
        if not rate_hz > 0.0:
            raise ValueError(f"HeartbeatPublisher.rate_hz: must be > 0, got {rate_hz}")
        self.bus = bus
        self.process = process or bus.config.process
        self.key = keys.heartbeat(self.process)
        self.period_s = 1.0 / rate_hz
        self.state = state or (lambda: "")
        self.seq = 0
        self.missed = 0  # beats that could not be sent (bus down)
        self._stop = threading.Event()
        self._wake = threading.Event()  # beat_soon(): the next beat now
        self._thread: threading.Thread | None = None

    def beat(self) -> None:
        """Send one heartbeat now."""
        msg = msgs.heartbeat_msg(self.bus.now_ns(), self.process, self.seq, self.state())
        try:
            self.bus.publish(self.key, msg)
        except BusError:
            self.missed += 1
        self.seq += 1

    def beat_soon(self) -> None:
        """Have the thread beat now rather than at the end of its period (the state changed:
        a process waiting for it need not wait up to a period)."""
        self._wake.set()

    def start(self) -> HeartbeatPublisher:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(
                target=self._run, name=f"heartbeat-{self.process}", daemon=True
            )
            self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
            self._thread = None

    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.clear()
            self.beat()
            self._wake.wait(self.period_s)


class Watchdog:
    """Which of the named processes have not beaten within ``timeout_s``."""

    def __init__(self, bus: Bus, processes: Sequence[str], timeout_s: float = 1.0) -> None:
        if not timeout_s > 0.0:
            raise ValueError(f"Watchdog.timeout_s: must be > 0, got {timeout_s}")
        self.bus = bus
        self.processes = tuple(processes)
        self.timeout_s = timeout_s
        self._keys = {p: keys.heartbeat(p) for p in self.processes}
        self._subscriptions = [bus.subscribe(k) for k in self._keys.values()]

    def late(self) -> list[str]:
        """Processes whose last heartbeat is older than ``timeout_s`` (or that never beat)."""
        return [p for p, key in self._keys.items() if self.bus.age_s(key) > self.timeout_s]

    @property
    def healthy(self) -> bool:
        return not self.late()

    def close(self) -> None:
        for sub in self._subscriptions:
            sub.close()
        self._subscriptions = []
