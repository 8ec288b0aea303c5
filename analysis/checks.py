"""Plausibility checks of a flight's data, as warnings (and what the metrics leave out for them).

* A stream that stops updating: the position repeating to the last bit for ``STALE_S`` or more
  while the vehicle is in the window (a real estimate always moves by some noise). Those rows
  are left out of the position metrics.
* Setpoints outside the flight: a position setpoint beyond the space the vehicle flew in the
  window (its bounding box, widened by ``SETPOINT_MARGIN_M`` or a quarter of its extent): a
  setpoint that is not the one the controller tracked (a fixed-wing navigation target, a frame
  mix-up, a land setpoint below the ground). The metrics keep those rows; the warning says
  where. (A setpoint present while disarmed or on the ground is only a note: autopilots keep
  publishing one there.)
* Position sources that disagree are checked where a log carries two (tlogs:
  ``LOCAL_POSITION_NED`` against ``GLOBAL_POSITION_INT``, in the ingest).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from analysis.phases import Interval, Phase, Window, closed_end, intersect, mask, merge, runs

STALE_S = 1.0  # a position repeating exactly for this long has stopped updating
SETPOINT_MARGIN_M = 2.0  # a setpoint this far outside the flown box (at least) is "outside"
SETPOINT_MARGIN_SHARE = 0.25  # ... or this share of the box's extent on that axis
POSITION = ("x", "y", "z")


def add_repeats(same: np.ndarray, v: np.ndarray) -> None:
    """Clear ``same`` on each row where ``v`` is not finite or differs from the previous row
    (``same`` starts True from the second row on: then, over the position columns, it is True
    where all of them repeat)."""
    same[0] = False
    same[1:] &= (v[1:] == v[:-1]) & np.isfinite(v[1:])


def stale_position(
    t: np.ndarray, same: np.ndarray, cols: Sequence[str], window: Sequence[Interval]
) -> tuple[list[Interval], str]:
    """Intervals (inside ``window``) where the position columns ``cols`` repeat exactly for
    STALE_S or longer (``same``: :func:`add_repeats` of each of them)."""
    if not cols or t.size < 3:
        return [], ""
    # a run of repeats: from the sample they repeat to the last repeat
    stale: list[Interval] = []
    for a, b in runs(t, same):
        i = int(np.searchsorted(t, a)) - 1
        start = float(t[max(i, 0)])
        if b - start >= STALE_S:
            stale.append((start, closed_end(b)))
    stale = intersect(merge(stale), window)
    if not stale:
        return [], ""
    total = sum(b - a for a, b in stale)
    spans = ", ".join(f"{a:.1f}-{b:.1f} s" for a, b in stale[:5])
    more = f" (+{len(stale) - 5} more)" if len(stale) > 5 else ""
    return stale, (
        f"position ({', '.join(cols)}) stops updating (repeats exactly) for {total:.1f} s in the "
        f"window: {spans}{more}; those rows are left out of the position metrics"
    )


@dataclass
class Outside:
    """The rows of one axis whose position setpoint lies outside the space flown (see the
    module) and how far beyond it the worst one is (m)."""

    axis: str
    rows: np.ndarray
    worst_m: float


def setpoint_outside(
    axis: str, t: np.ndarray, p: np.ndarray, d: np.ndarray, window: Window
) -> Outside:
    """:class:`Outside` of one axis: position ``p``, setpoint ``d``."""
    worst = 0.0
    rows = np.zeros(t.size, dtype=bool)
    for a, b in window.for_quantity(axis):
        sel = (t >= a) & (t <= b) & np.isfinite(p)
        if sel.sum() < 2:
            continue
        lo, hi = float(p[sel].min()), float(p[sel].max())
        margin = max(SETPOINT_MARGIN_M, SETPOINT_MARGIN_SHARE * (hi - lo))
        out = sel & np.isfinite(d) & ((d < lo - margin) | (d > hi + margin))
        if out.any():
            rows |= out
            worst = max(worst, float(np.max(np.maximum(lo - d[out], d[out] - hi))))
    return Outside(axis, rows, worst)


def setpoints_outside_flight(t: np.ndarray, axes: Sequence[Outside]) -> str:
    """A warning when position setpoints lie outside the space flown (see the module)."""
    found: list[str] = []
    for o in axes:
        if o.rows.any():
            spans = runs(t, o.rows)
            found.append(
                f"{o.axis}_d on {int(o.rows.sum())} rows (first {spans[0][0]:.1f}-"
                f"{spans[0][1]:.1f} s, up to {o.worst_m:.1f} m beyond)"
            )
    if not found:
        return ""
    return (
        "setpoints outside the space flown in the window: " + "; ".join(found) + ": the "
        "controller may not have tracked this setpoint (a navigation target, another frame?)"
    )


def setpoints_while_grounded(t: np.ndarray, present: np.ndarray, phases: Sequence[Phase]) -> str:
    """A note when position setpoints are present (``present``: a row with any of them) while
    disarmed or on the ground."""
    if not any(p.armed is not None or p.in_air is not None for p in phases):
        return ""
    ground = [(p.start, p.end) for p in phases if p.armed is False or p.in_air is False]
    if not ground:
        return ""
    outside = present & mask(t, ground)
    if not outside.any():
        return ""
    spans = runs(t, outside)
    total = sum(b - a for a, b in spans)
    return (
        f"position setpoints present while disarmed or on the ground for {total:.1f} s "
        f"({int(outside.sum())} rows, first {spans[0][0]:.1f}-{spans[0][1]:.1f} s): not part of "
        "the default window"
    )


def without(t: np.ndarray, values: np.ndarray, intervals: Sequence[Interval]) -> np.ndarray:
    """``values`` NaN on the rows inside ``intervals`` (a copy; ``values`` itself if none)."""
    if not intervals:
        return values
    out = values.copy()
    out[mask(t, intervals)] = np.nan
    return out
