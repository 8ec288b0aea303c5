"""Flight phases from a log (armed, in the air, flight mode) and the windows metrics are taken
over.

Phases come from the events every ingest path writes (``armed`` / ``disarmed``, ``mode``,
``takeoff`` / ``landed``) and from ``metadata["arming_logged"]`` (the log records the arming
state, so no ``armed`` event means never armed). Where a log has arming but no land detector,
"in the air" is taken from the height: more than ``IN_AIR_HEIGHT_M`` above where the vehicle was
armed (noted as such).

The default window of the metrics is the controlled in-air window: armed, in the air, and per
position axis only in flight modes whose controller holds that axis to a setpoint
(``MODE_CONTROL``: position modes all three, altitude modes z only, manual, stabilized, acro and
landing modes none; a landing mode commands a descent speed, not a height). Attitude tracking is
taken in every in-air mode but the acro ones; body-rate tracking in every in-air mode. A log with
none of these (our own recordings, motion capture) is measured whole. ``--window START:END``
(seconds on the log's clock, either end open) and ``--mode NAME`` replace the default window:
what they select is measured on every axis.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.errors import UserError

if TYPE_CHECKING:
    from analysis.columns import FlightColumns

Interval = tuple[float, float]
IN_AIR_HEIGHT_M = 0.5  # without a land detector: in the air this far above the arming height
ARMING_HEIGHT_S = 1.0  # the arming height: median z over this long from the arming
GROUND_BAND_M = 0.15  # touchdown: the height within this of the ground level after landing
GROUND_LEVEL_S = 1.0  # the ground level: median z over this long after the land detector
AXES = ("x", "y", "z")

# Which position axes a flight mode's controller holds to a setpoint, by autopilot family.
_POSITION = "xyz"
MODE_CONTROL: dict[str, dict[str, str]] = {
    "px4": {
        "MANUAL": "", "ALTCTL": "z", "POSCTL": _POSITION, "AUTO_MISSION": _POSITION,
        "AUTO_LOITER": _POSITION, "AUTO_RTL": _POSITION, "ACRO": "", "DESCEND": "",
        "TERMINATION": "", "OFFBOARD": _POSITION, "STAB": "", "AUTO_TAKEOFF": _POSITION,
        "AUTO_LAND": "xy", "AUTO_FOLLOW_TARGET": _POSITION, "AUTO_PRECLAND": "xy",
        "ORBIT": _POSITION, "AUTO_VTOL_TAKEOFF": _POSITION,
        # pymavlink's (tlog heartbeats), MAVROS' and QGroundControl's spellings of PX4's modes
        "STABILIZED": "", "RATTITUDE": "", "ALTITUDE": "z", "POSITION": _POSITION,
        "MISSION": _POSITION, "LOITER": _POSITION, "HOLD": _POSITION, "RTL": _POSITION,
        "RETURN": _POSITION, "TAKEOFF": _POSITION, "LAND": "xy", "PRECLAND": "xy",
        "FOLLOWME": _POSITION, "AUTO": _POSITION, "RTGS": _POSITION,
    },
    "copter": {
        "STABILIZE": "", "ACRO": "", "ALT_HOLD": "z", "AUTO": _POSITION, "GUIDED": _POSITION,
        "LOITER": _POSITION, "RTL": _POSITION, "CIRCLE": _POSITION, "LAND": "xy", "DRIFT": "",
        "SPORT": "z", "FLIP": "", "AUTOTUNE": "z", "POSHOLD": _POSITION, "BRAKE": _POSITION,
        "THROW": "", "AVOID_ADSB": _POSITION, "GUIDED_NOGPS": "", "SMART_RTL": _POSITION,
        "FLOWHOLD": "z", "FOLLOW": _POSITION, "ZIGZAG": _POSITION, "SYSTEMID": "",
        "AUTOROTATE": "", "AUTO_RTL": _POSITION, "TURTLE": "",
    },
    # fixed wing modes follow paths, not a point: only the multicopter (Q) modes are measured
    "plane": {
        "QHOVER": "z", "QLOITER": _POSITION, "QRTL": _POSITION, "QLAND": "xy",
        "QSTABILIZE": "", "QACRO": "", "QAUTOTUNE": "z",
        "MANUAL": "", "CIRCLE": "", "STABILIZE": "", "TRAINING": "", "ACRO": "",
        "FLY_BY_WIRE_A": "", "FLY_BY_WIRE_B": "", "CRUISE": "", "AUTOTUNE": "", "AUTO": "",
        "RTL": "", "LOITER": "", "TAKEOFF": "", "AVOID_ADSB": "", "GUIDED": "", "THERMAL": "",
        "INITIALISING": "",
    },
}  # fmt: skip
NO_ATTITUDE_MODES = frozenset({"ACRO", "QACRO", "TERMINATION", "FLIP", "TURTLE"})


class WindowError(UserError):
    """A --window or --mode that selects nothing the log has (one line, exit 2)."""


def mode_key(name: str) -> str:
    """A mode's name as the tables spell it: upper case, '.' and ' ' as '_' (AUTO.LOITER)."""
    return name.strip().upper().replace(".", "_").replace(" ", "_")


def mode_control(family: str | None, mode: str | None) -> str | None:
    """Axes the mode's controller holds ('xyz', 'z', 'xy', ''); None when not known."""
    if mode is None:
        return None
    key = mode_key(mode)
    tables = [MODE_CONTROL[family]] if family in MODE_CONTROL else list(MODE_CONTROL.values())
    for table in tables:
        if key in table:
            return table[key]
    return None


@dataclass
class Phase:
    """A stretch of constant arming, in-air and mode state (None: the log does not say)."""

    start: float
    end: float
    armed: bool | None
    in_air: bool | None
    mode: str | None

    def to_dict(self) -> dict[str, Any]:
        return {
            "start_s": self.start,
            "end_s": self.end,
            "armed": self.armed,
            "in_air": self.in_air,
            "mode": self.mode,
        }


@dataclass
class Window:
    """Time intervals (on the log's clock) a metric is taken over, per quantity."""

    description: str
    intervals: list[Interval]
    per_axis: dict[str, list[Interval]] = field(default_factory=dict)
    default: bool = True

    def for_quantity(self, name: str) -> list[Interval]:
        """The intervals of a quantity (``x``, ``y``, ``z``, ``attitude``, ``rates``, ...)."""
        return self.per_axis.get(name, self.intervals)

    def duration(self) -> float:
        return float(sum(b - a for a, b in self.intervals))

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "description": self.description,
            "intervals": [[a, b] for a, b in self.intervals],
            "duration_s": self.duration(),
        }
        differ = {
            k: [[a, b] for a, b in v] for k, v in self.per_axis.items() if v != self.intervals
        }
        if differ:
            out["per_quantity"] = differ
        return out


# --- intervals --------------------------------------------------------------------------------


def merge(intervals: Iterable[Interval]) -> list[Interval]:
    """Sorted, overlapping or touching intervals joined, empty ones dropped."""
    out: list[Interval] = []
    for a, b in sorted(i for i in intervals if i[1] > i[0]):
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


def intersect(a: Sequence[Interval], b: Sequence[Interval]) -> list[Interval]:
    out: list[Interval] = []
    for a0, a1 in a:
        for b0, b1 in b:
            lo, hi = max(a0, b0), min(a1, b1)
            if hi > lo:
                out.append((lo, hi))
    return merge(out)


def mask(t: np.ndarray, intervals: Sequence[Interval]) -> np.ndarray:
    """True for the stamps inside any interval, half open: [start, end). (A phase ends where the
    next begins; a window's last end is just past its last sample, see :func:`closed_end`.)"""
    m = np.zeros(t.shape, dtype=bool)
    for a, b in intervals:
        m |= (t >= a) & (t < b)
    return m


def closed_end(t: float) -> float:
    """An interval end that keeps the sample at ``t`` (the next float after it)."""
    return float(np.nextafter(t, np.inf))


def runs(t: np.ndarray, flags: np.ndarray) -> list[Interval]:
    """The intervals over which ``flags`` holds on the stamps ``t`` (sorted)."""
    out: list[Interval] = []
    if t.size == 0:
        return out
    edges = np.flatnonzero(np.diff(flags.astype(np.int8)))
    starts = [0, *(edges + 1)]
    ends = [*(edges), t.size - 1]
    for s, e in zip(starts, ends, strict=True):
        if flags[s]:
            out.append((float(t[s]), float(t[e])))
    return out


# --- phases -----------------------------------------------------------------------------------


def _timeline(
    events: Sequence[Any], on: str, off: str, initial: bool | None
) -> list[tuple[float, bool | None]]:
    """(time, state) steps of a two-state signal; the state before the first event is the
    opposite of that event, else ``initial``."""
    steps = sorted((float(e.t), e.kind == on) for e in events if e.kind in (on, off))
    if not steps:
        return [(-math.inf, initial)]
    return [(-math.inf, not steps[0][1]), *steps]


def _state_at(steps: list[tuple[float, Any]], t: float) -> Any:
    state = steps[0][1]
    for ts, s in steps:
        if ts <= t:
            state = s
        else:
            break
    return state


def _height_in_air(
    columns: FlightColumns, armed_steps: list[tuple[float, bool | None]]
) -> list[tuple[float, bool | None]] | None:
    """In-air steps from the height above the arming height (no land detector in the log)."""
    if "z" not in columns.names:
        return None
    t = columns.t
    (z,) = columns.get("z")
    starts = np.array([ts for ts, _ in armed_steps])
    states = np.array([bool(s) for _, s in armed_steps])
    at = np.maximum(np.searchsorted(starts, t, side="right") - 1, 0)
    armed = states[np.where(np.isnan(t), 0, at)]  # the step each stamp is in (_state_at)
    if not armed.any():
        return [(-math.inf, False)]
    in_air = np.zeros(t.size, dtype=bool)
    for a, b in runs(t, armed):
        near = (t >= a) & (t <= a + ARMING_HEIGHT_S) & np.isfinite(z)
        if not near.any():
            continue
        ground = float(np.median(z[near]))
        sel = (t >= a) & (t <= b)
        in_air[sel] = np.nan_to_num(z[sel], nan=-np.inf) > ground + IN_AIR_HEIGHT_M
    steps: list[tuple[float, bool | None]] = [(-math.inf, False)]
    for a, b in runs(t, in_air):
        steps += [(a, True), (b, False)]
    return steps


def _touchdowns(
    columns: FlightColumns, steps: list[tuple[float, bool | None]], notes: list[str]
) -> list[tuple[float, bool | None]]:
    """Each landing moved back to the touchdown: land detectors confirm the ground a second or
    so after it (PX4's land setpoint keeps descending meanwhile). The touchdown is the first
    sample from which the height stays within GROUND_BAND_M of the ground level (the median
    height over GROUND_LEVEL_S after the detector's landing)."""
    if "z" not in columns.names:
        return steps
    t = columns.t
    (z,) = columns.get("z")
    out: list[tuple[float, bool | None]] = []
    moved = []
    for i, (ts, state) in enumerate(steps):
        if state is False and i > 0 and steps[i - 1][1] is True and math.isfinite(ts):
            after = (t >= ts) & (t <= ts + GROUND_LEVEL_S) & np.isfinite(z)
            before = np.flatnonzero((t < ts) & (t > steps[i - 1][0]))
            if after.any() and before.size:
                ground = float(np.median(z[after]))
                near = np.abs(np.nan_to_num(z[before], nan=np.inf) - ground) <= GROUND_BAND_M
                k = before.size
                while k > 0 and near[k - 1]:
                    k -= 1
                if k < before.size:
                    td = float(t[before[k]])
                    moved.append(f"{td:.2f} s (detector {ts:.2f} s)")
                    ts = td
        out.append((ts, state))
    if moved:
        notes.append(
            f"touchdown taken where the height reached the ground level the land detector then "
            f"confirmed: {', '.join(moved)}"
        )
    return out


def flight_phases(
    columns: FlightColumns, events: Sequence[Any], metadata: dict[str, Any]
) -> tuple[list[Phase], list[str]]:
    """The log's phases and notes on how they were found (the height ``z`` read only where
    the log has no land detector, or for the touchdowns)."""
    notes: list[str] = []
    t = columns.t
    if t.size == 0:
        return [], notes
    t0, t1 = float(t[0]), float(t[-1])
    arming_logged = bool(metadata.get("arming_logged"))
    armed_steps = _timeline(events, "armed", "disarmed", False if arming_logged else None)
    air_steps: list[tuple[float, bool | None]] = _timeline(events, "takeoff", "landed", None)
    has_air = any(e.kind in ("takeoff", "landed") for e in events)
    has_arming = armed_steps[0][1] is not None
    if has_air:
        notes.append("in the air: from the log's land detector")
        air_steps = _touchdowns(columns, air_steps, notes)
    elif has_arming:
        steps = _height_in_air(columns, armed_steps)
        if steps is not None:
            air_steps = steps
            notes.append(
                f"in the air: no land detector in the log; taken as armed and more than "
                f"{IN_AIR_HEIGHT_M} m above the height at arming"
            )
    modes = sorted((float(e.t), str(e.detail)) for e in events if e.kind == "mode")
    mode_steps: list[tuple[float, str | None]] = [(-math.inf, None)]
    if modes:
        mode_steps = [(-math.inf, modes[0][1]), *modes]
    cuts = sorted({t0, t1} | {s for s, _ in armed_steps + air_steps + mode_steps if t0 < s < t1})
    phases: list[Phase] = []
    for a, b in itertools.pairwise(cuts):
        mid = 0.5 * (a + b)
        armed = _state_at(armed_steps, mid)
        in_air = _state_at(air_steps, mid)
        if armed is False:
            in_air = False  # disarmed: not flying under control, whatever a detector says
        ph = Phase(a, b, armed, in_air, _state_at(mode_steps, mid))
        if phases and (phases[-1].armed, phases[-1].in_air, phases[-1].mode) == (
            ph.armed,
            ph.in_air,
            ph.mode,
        ):
            phases[-1].end = b
        else:
            phases.append(ph)
    return phases, notes


def has_phase_info(phases: Sequence[Phase]) -> bool:
    return any(p.armed is not None or p.in_air is not None or p.mode is not None for p in phases)


def default_window(
    phases: Sequence[Phase], family: str | None, t_range: Interval, whole: str
) -> Window:
    """The controlled in-air window (see the module docstring)."""
    if not has_phase_info(phases):
        return Window(whole, [t_range], {})
    flying = [(p.start, p.end) for p in phases if p.armed is not False and p.in_air is not False]
    per_axis: dict[str, list[Interval]] = {}
    unknown_modes: set[str] = set()
    for axis in AXES:
        spans = []
        for p in phases:
            if p.armed is False or p.in_air is False:
                continue
            ctrl = mode_control(family, p.mode)
            if ctrl is None and p.mode is not None:
                unknown_modes.add(p.mode)
            if ctrl is None or axis in ctrl:
                spans.append((p.start, p.end))
        per_axis[axis] = merge(spans)
    per_axis["attitude"] = merge(
        (p.start, p.end)
        for p in phases
        if p.armed is not False
        and p.in_air is not False
        and (p.mode is None or mode_key(p.mode) not in NO_ATTITUDE_MODES)
    )
    per_axis["rates"] = merge(flying)
    parts = ["armed" if any(p.armed for p in phases) else "", "in the air"]
    desc = " and ".join(x for x in parts if x) or "in the air"
    if any(p.mode is not None for p in phases):
        desc += "; position errors per axis only in modes that hold it (default)"
    if unknown_modes:
        desc += f"; modes not known here, kept: {', '.join(sorted(unknown_modes))}"
    return Window(desc, merge(flying), per_axis)


def parse_window(text: str, t_range: Interval) -> Interval:
    """``START:END`` in seconds, either end open (``10:``, ``:20``, ``:`` = the whole log)."""
    start, sep, end = text.partition(":")
    if not sep:
        raise WindowError(f"--window {text!r}: expected START:END in seconds (either may be empty)")
    try:
        a = float(start) if start.strip() else t_range[0]
        b = closed_end(float(end)) if end.strip() else t_range[1]
    except ValueError:
        raise WindowError(f"--window {text!r}: START and END must be numbers of seconds") from None
    if b <= a:
        raise WindowError(f"--window {text!r}: END must be after START")
    return (a, b)


def text_window(text: str) -> str:
    return text if text.strip() != ":" else ": (the whole log)"


def chosen_window(
    phases: Sequence[Phase],
    family: str | None,
    t_range: Interval,
    whole: str,
    window: str | None = None,
    mode: str | None = None,
) -> Window:
    """The default window, or what ``--window`` / ``--mode`` select (both: their overlap)."""
    if window is None and mode is None:
        return default_window(phases, family, t_range, whole)
    spans: list[Interval] = [t_range]
    parts = []
    if window is not None:
        a, b = parse_window(window, t_range)
        spans = intersect(spans, [(a, b)])
        parts.append(f"--window {text_window(window)}")
    if mode is not None:
        wanted = {mode_key(m) for m in mode.split(",") if m.strip()}
        selected = [
            (p.start, p.end)
            for p in phases
            if p.mode is not None and mode_key(p.mode) in wanted and p.in_air is not False
        ]
        if not selected:
            seen = sorted({p.mode for p in phases if p.mode is not None})
            raise WindowError(
                f"--mode {mode}: no such flight mode in the air in this log; modes: "
                f"{', '.join(seen) or '(none logged)'}"
            )
        spans = intersect(spans, merge(selected))
        parts.append(f"--mode {mode} (in the air)")
    if not spans:
        raise WindowError(f"{' and '.join(parts)}: selects no time of this log")
    return Window(", ".join(parts) + "; every axis", spans, {}, default=False)
