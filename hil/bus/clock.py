"""Bus time: integer nanoseconds from one clock source per run (DESIGN.md §4).

* ``wall``: ``time.time_ns()`` on every machine (keep the machines on NTP/PTP for a multi-machine
  bench). Real-time runs with real electronics.
* ``lockstep``: one process (the simulator) owns the time and publishes it on ``hil/clock`` as
  ``rosgraph_msgs/Clock``; every other process follows the last value it received. Time never
  goes back: an older clock sample is ignored.
"""

from __future__ import annotations

import enum
import threading
import time
from typing import Protocol


class ClockSource(enum.Enum):
    WALL = "wall"
    LOCKSTEP = "lockstep"


class Clock(Protocol):
    def now_ns(self) -> int:
        """Current bus time, integer nanoseconds."""
        ...


class WallClock:
    """Bus time is the system's wall clock."""

    source = ClockSource.WALL

    def now_ns(self) -> int:
        return time.time_ns()


class LockstepClock:
    """Bus time set from outside (``hil/clock`` samples or the lockstep driver); monotone."""

    source = ClockSource.LOCKSTEP

    def __init__(self, t0_ns: int = 0) -> None:
        self._t_ns = int(t0_ns)
        self._cond = threading.Condition()

    def now_ns(self) -> int:
        with self._cond:
            return self._t_ns

    def advance_to(self, t_ns: int) -> bool:
        """Move the time forward to ``t_ns``; False (and no change) if that would go back."""
        with self._cond:
            if t_ns < self._t_ns:
                return False
            self._t_ns = int(t_ns)
            self._cond.notify_all()
            return True

    def wait_until(self, t_ns: int, timeout_s: float) -> bool:
        """Block until the bus time reaches ``t_ns`` or ``timeout_s`` of wall time passes."""
        with self._cond:
            return self._cond.wait_for(lambda: self._t_ns >= t_ns, timeout=timeout_s)
