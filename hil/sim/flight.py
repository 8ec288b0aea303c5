"""The one flight core: what every way of flying (``hil sim``, the batch mode's constants, the
bench's plant emulator) does after a plant step.

* :class:`RunStatus`: how a flight ended, with the bench's own outcomes beside the plant's.
* :func:`truth_row`: the recorded truth of one instant (the state, the cable tension; no cable
  geometry once the payload is released).
* :class:`FlightMonitor`: turns a step's flags into events (touchdown, end stop, slack) and
  decides whether the flight stops, with the thresholds named below.
* :func:`landing_summary`: release and touchdown from a flight's events; :func:`landing_line`
  and :func:`touchdown_text` say it in words.

The plant itself is :mod:`hil.model.dynamics` (a pure derivative and its RK4 step); stepping
and scheduling belong to the caller (Drake's plant / simulator split).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hil.model import dynamics as dyn
from hil.model.state import (
    IL,
    IL_DOT,
    IQW,
    ITHX,
    ITHY,
    IX,
    PAYLOAD_MODE,
    PAYLOAD_ON_CABLE,
)
from hil.recording.messages import Event
from hil.recording.schema import STATE_COLUMNS

SLACK_TOLERANCE_S = 0.05  # a slack cable for longer than this ends the run (the model needs T >= 0)
SWING_LIMIT_RAD = math.radians(80.0)  # Assumption 2 with margin: beyond it the run is LIMIT
DIVERGENCE_ERROR_M = 100.0  # |alpha - alpha_d| beyond this is DIVERGED

TRUTH_SIZE = len(STATE_COLUMNS)  # the state's 26 recorded values and the tension
_TENSION = STATE_COLUMNS.index("tension")
_CABLE_GEOMETRY = (slice(IL, ITHY + 1), slice(IL_DOT, IQW))  # l, theta_x, theta_y, their rates


class RunStatus(enum.Enum):
    """How a flight ended; only ``COMPLETE`` is a successful flight."""

    COMPLETE = "COMPLETE"  # flew its duration
    DIVERGED = "DIVERGED"  # non-finite state or tracking error beyond DIVERGENCE_ERROR_M
    CABLE_SLACK = "CABLE_SLACK"  # tension < 0 for longer than SLACK_TOLERANCE_S
    LIMIT = "LIMIT"  # swing beyond SWING_LIMIT_RAD (Assumption 2)
    GROUND_CONTACT = "GROUND_CONTACT"  # quadrotor, or the payload still on the cable, hit a surface
    # the bench's outcomes
    ABORTED = "ABORTED"  # the controller's safety monitor stopped commanding
    DEVICE_FAULT = "DEVICE_FAULT"  # a driver reported its device failed (link lost, overload)
    PROCESS_FAILED = "PROCESS_FAILED"  # a bench process died or did not start
    TIMEOUT = "TIMEOUT"  # no end of flight within the runner's wall-clock limit
    INTERRUPTED = "INTERRUPTED"  # stopped from outside (a signal, Ctrl-C)

    @classmethod
    def parse(cls, text: str) -> RunStatus:
        """The status named ``text`` (any case); ValueError names the known ones."""
        try:
            return cls(text.upper())
        except ValueError:
            known = ", ".join(s.value for s in cls)
            raise ValueError(f"unknown run status {text!r} (known: {known})") from None


def truth_row(x: np.ndarray, tension: float, out: np.ndarray | None = None) -> np.ndarray:
    """The recorded truth of state ``x``: its 26 values and the tension, in STATE_COLUMNS order;
    once the payload is released the cable has no geometry and no tension (NaN)."""
    row = np.empty(TRUTH_SIZE) if out is None else out
    row[0:_TENSION] = x[0:_TENSION]
    if x[PAYLOAD_MODE] == PAYLOAD_ON_CABLE:
        row[_TENSION] = tension
    else:
        row[_TENSION] = math.nan
        for part in _CABLE_GEOMETRY:
            row[part] = math.nan
    return row


@dataclass
class FlightMonitor:
    """Events from the plant's step flags and the stop decision, for one flight.

    Call :meth:`after_step` after every ``dyn.advance`` with the flags, tension and touchdown
    record it returned; it returns the events to record and, when the flight must end, the
    status and reason (and records the ``stop`` event itself).
    """

    end_stop_seen: bool = False
    slack_since: float | None = None
    stopped: tuple[RunStatus, str] | None = None
    counts: dict[str, int] = field(default_factory=dict)  # events by kind (see winch_limit)

    def after_step(
        self,
        t: float,
        x: np.ndarray,
        flags: int,
        tension: float,
        td: np.ndarray,
        alpha_d: np.ndarray | None = None,
    ) -> tuple[list[Event], tuple[RunStatus, str] | None]:
        """Events of the step that ended at flight time ``t`` and the stop decision.

        ``alpha_d`` is the reference position (x, y, z) at ``t`` for the divergence check
        (None: not checked).
        """
        events: list[Event] = []
        if flags & (dyn.FLAG_TOUCHDOWN_PLATFORM | dyn.FLAG_TOUCHDOWN_GROUND):
            kind = (
                "touchdown_platform" if flags & dyn.FLAG_TOUCHDOWN_PLATFORM else "touchdown_ground"
            )
            speed = float(np.linalg.norm(td[2:5]))
            detail = f"offset ({td[0]:+.3f}, {td[1]:+.3f}) m, speed {speed:.2f} m/s"
            events.append(Event(t, kind, detail, tuple(float(v) for v in td)))
        if flags & dyn.FLAG_WINCH_LIMIT:
            # an event the first time; ``counts["winch_limit"]`` counts the calls that reached it
            if not self.counts.get("winch_limit"):
                detail = f"winch at its supply limit, l_dot {x[IL_DOT]:+.3f} m/s"
                events.append(Event(t, "winch_limit", detail, (x[IL_DOT],)))
            else:
                self.counts["winch_limit"] += 1
        if flags & dyn.FLAG_END_STOP and not self.end_stop_seen:
            self.end_stop_seen = True
            l_m = x[IL]
            events.append(Event(t, "end_stop", f"spool end stop at l = {l_m:.3f} m", (l_m,)))
        if flags & dyn.FLAG_SLACK:
            if self.slack_since is None:
                self.slack_since = t
                events.append(Event(t, "cable_slack", f"tension {tension:.3f} N", (tension,)))
        else:
            self.slack_since = None
        stop = self._stop_decision(t, x, flags, alpha_d)
        if stop is not None:
            self.stopped = stop
            events.append(Event(t, "stop", f"{stop[0].value}: {stop[1]}"))
        for e in events:
            self.counts[e.kind] = self.counts.get(e.kind, 0) + 1
        return events, stop

    def _stop_decision(
        self, t: float, x: np.ndarray, flags: int, alpha_d: np.ndarray | None
    ) -> tuple[RunStatus, str] | None:
        if flags & dyn.FLAG_NONFINITE:
            return RunStatus.DIVERGED, "state became non-finite"
        if self.slack_since is not None and t - self.slack_since > SLACK_TOLERANCE_S:
            return RunStatus.CABLE_SLACK, f"cable slack for more than {SLACK_TOLERANCE_S} s"
        if (
            x[PAYLOAD_MODE] == PAYLOAD_ON_CABLE
            and max(abs(x[ITHX]), abs(x[ITHY])) > SWING_LIMIT_RAD
        ):
            return RunStatus.LIMIT, f"swing beyond {math.degrees(SWING_LIMIT_RAD):.0f} deg"
        if flags & dyn.FLAG_QUAD_GROUND:
            return RunStatus.GROUND_CONTACT, "quadrotor reached the ground"
        if flags & dyn.FLAG_CONTACT_ATTACHED:
            return RunStatus.GROUND_CONTACT, "payload hit a surface while on the cable"
        if alpha_d is not None and any(  # per axis: numpy's max of 3 cost 9 us a plant step
            abs(x[IX + j] - alpha_d[j]) > DIVERGENCE_ERROR_M for j in range(3)
        ):
            return RunStatus.DIVERGED, f"tracking error beyond {DIVERGENCE_ERROR_M} m"
        return None


def landing_summary(events: Iterable[Event]) -> dict[str, Any]:
    """``released``, ``landed_on_platform``, ``offset`` (m, from the platform's centre),
    ``touchdown_speed`` (m/s) and ``touchdown_t`` (s) from a flight's events (None where the
    payload never touched down)."""
    events = list(events)
    touch = [e for e in events if e.kind in ("touchdown_platform", "touchdown_ground")]
    out: dict[str, Any] = {
        "released": any(e.kind == "release" for e in events),
        "landed_on_platform": bool(touch) and touch[0].kind == "touchdown_platform",
        "offset": None,
        "touchdown_speed": None,
        "touchdown_t": None,
    }
    if touch:
        e = touch[0]
        out["offset"] = [float(e.values[0]), float(e.values[1])]
        out["touchdown_speed"] = float(np.linalg.norm(np.asarray(e.values[2:5], dtype=float)))
        out["touchdown_t"] = float(e.t)
    return out


def touchdown_text(landing: Mapping[str, Any]) -> str:
    """``offset (dx, dy) m, touchdown speed v m/s`` of a :func:`landing_summary` with a
    touchdown (the offset from the platform's centre)."""
    off = landing["offset"]
    return (
        f"offset ({off[0]:+.3f}, {off[1]:+.3f}) m, "
        f"touchdown speed {landing['touchdown_speed']:.2f} m/s"
    )


def landing_line(landing: Mapping[str, Any]) -> str:
    """The landing line of a flight's summary (``hil sim``, ``hil bench``)."""
    if landing.get("landed_on_platform"):
        return f"  landing        on the platform, {touchdown_text(landing)}"
    return f"  landing        released: {landing['released']}, on platform: no"
