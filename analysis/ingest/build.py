"""The ingested flight record and the builder that assembles its canonical frame."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from analysis.ingest.derive import (
    NS_PER_S,
    align,
    hold_limit_ns,
    interp_at,
    latest_at,
    savgol_rate,
)
from analysis.ingest.profile import AlignmentSettings, DerivativeSettings
from hil.frames import cable_coordinates
from hil.recording.messages import Event
from hil.recording.schema import COLUMNS

if TYPE_CHECKING:
    from analysis.columns import FlightColumns

QUAT_NORM_TOLERANCE = 0.1  # |q| further than this from 1: not an attitude (unset or corrupt)
SERIES = {
    "attitude": ("qw", "qx", "qy", "qz"),  # estimate, body FLU to world
    "body_rates": ("omega_x", "omega_y", "omega_z"),  # estimate, FLU, rad/s
    "attitude_setpoint": ("qw", "qx", "qy", "qz"),
    "rate_setpoint": ("omega_x", "omega_y", "omega_z"),
    "thrust_setpoint": ("thrust",),  # normalized collective thrust, 0..1 up
    "throttle": ("throttle",),  # throttle out as the autopilot logs it, 0..1
    "actuators": (),  # out_0, out_1, ...: the outputs as logged (normalized or PWM)
}


@dataclass
class IngestedFlight:
    """One flight from any format.

    ``frame``: the canonical polars frame (``hil.recording.schema.COLUMNS``; a channel the log
    lacks is absent, never zeros; non-canonical extras are prefixed, e.g. ``sp_`` for attitude
    and rate setpoints). ``kind``: the format name. ``notes``: what was lost, converted or
    derived, and with which settings. ``events``: discrete events, ``t`` on the frame's clock.
    ``warnings``: what was skipped or looks wrong (damaged data, implausible streams).
    ``series``: topics at their own rates, ``t`` on the frame's clock (``SERIES``), for what
    the rows' rate would blur (attitude and body-rate tracking, actuator outputs).
    """

    frame: pl.DataFrame
    kind: str
    source: Path
    metadata: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    series: dict[str, pl.DataFrame] = field(default_factory=dict)
    # a long recording's columns, kept in temporary files (:mod:`analysis.columns`); None: in
    # memory
    spilled: FlightColumns | None = None

    @property
    def duration_s(self) -> float:
        """Time from the first to the last row."""
        if self.frame.height == 0:
            return 0.0
        t = self.frame["t"].to_numpy()
        return float(t[-1] - t[0])


def stamp_spikes(stamps: np.ndarray) -> np.ndarray:
    """True for samples out of order with both neighbours, in stored order: later than the
    next and not earlier than the previous, or earlier than the previous and not later than
    the next (one damaged stamp among ordered ones); the ends against their one neighbour."""
    t = np.asarray(stamps, dtype=np.int64)
    out = np.zeros(t.size, dtype=bool)
    if t.size < 3:
        return out
    up = np.zeros(t.size, dtype=bool)
    down = np.zeros(t.size, dtype=bool)
    up[1:-1] = (t[1:-1] > t[2:]) & (t[1:-1] >= t[:-2]) & (t[2:] >= t[:-2])
    down[1:-1] = (t[1:-1] < t[:-2]) & (t[1:-1] <= t[2:]) & (t[2:] >= t[:-2])
    out = up | down
    out[0] = t[0] > t[1] and t[1] <= t[2]
    out[-1] = t[-1] < t[-2] and t[-2] >= t[-3]
    return out


def convert_quats(q: np.ndarray, convert: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """``convert`` applied to the usable rows of (n, 4) quaternions; NaN rows where a
    quaternion is missing (NaN) or degenerate (norm far from 1, e.g. all zeros)."""
    q = np.asarray(q, dtype=float)
    out = np.full(q.shape, np.nan)
    norm = np.linalg.norm(q, axis=-1)
    ok = np.isfinite(norm) & (np.abs(norm - 1.0) < QUAT_NORM_TOLERANCE)
    if ok.any():
        out[ok] = convert(q[ok] / norm[ok, None])
    return out


class FrameBuilder:
    """Columns of one canonical frame, one row per (sorted, distinct) stamp of a base topic."""

    def __init__(
        self,
        base_ns: np.ndarray,
        notes: list[str],
        alignment: AlignmentSettings | None = None,
        warnings: list[str] | None = None,
        file_order: bool = False,
    ) -> None:
        """``warnings``: where to report dropped rows (else ``notes``); ``file_order``: the
        rows are stored in time order, so a row whose stamp breaks the order on both sides (a
        damaged stamp) is dropped rather than moved to where its stamp points."""
        stamps = np.asarray(base_ns, dtype=np.int64)
        sink = warnings if warnings is not None else notes
        valid = np.ones(stamps.size, dtype=bool)
        if file_order:
            valid = ~stamp_spikes(stamps)
            if not valid.all():
                sink.append(
                    f"{int((~valid).sum())} rows whose stamp breaks the time order of their "
                    "neighbours (damaged?) dropped"
                )
        candidates = np.flatnonzero(valid)
        order = candidates[np.argsort(stamps[candidates], kind="stable")]
        keep = np.ones(order.size, dtype=bool)
        keep[1:] = np.diff(stamps[order]) != 0
        if not keep.all():
            sink.append(f"{int((~keep).sum())} rows with a repeated stamp dropped")
        self.index = order[keep]  # rows of the base topic, in frame order
        self.stamps_ns = stamps[self.index]
        self.t0_ns = int(self.stamps_ns[0]) if self.stamps_ns.size else 0
        self.t = (self.stamps_ns - self.t0_ns) / NS_PER_S
        self.notes = notes
        self.columns: dict[str, np.ndarray] = {}
        self.series: dict[str, pl.DataFrame] = {}
        self.alignment = alignment or AlignmentSettings()

    @property
    def rows(self) -> int:
        return int(self.stamps_ns.size)

    def t_of(self, stamp_ns: int | float) -> float:
        """A stamp on the frame's clock (seconds since the first row)."""
        return (float(stamp_ns) - self.t0_ns) / NS_PER_S

    def take(self, values: np.ndarray) -> np.ndarray:
        """Base-topic values in frame order."""
        return np.asarray(values, dtype=float)[self.index]

    def set(self, names: Sequence[str], values: np.ndarray) -> None:
        """Columns already on the rows, shape (rows,) or (rows, len(names))."""
        v = np.asarray(values, dtype=float).reshape(self.rows, len(names))
        for i, name in enumerate(names):
            self.columns[name] = v[:, i]

    def hold(self, names: Sequence[str], src_ns: np.ndarray, values: np.ndarray) -> None:
        """Columns from another topic: latest sample at or before each row (see derive)."""
        v = np.asarray(values, dtype=float).reshape(len(src_ns), len(names))
        self.set(names, latest_at(self.stamps_ns, src_ns, v, hold_limit_ns(src_ns)))

    def interp(self, names: Sequence[str], src_ns: np.ndarray, values: np.ndarray) -> None:
        """Columns from another topic, linearly interpolated onto the rows (see derive)."""
        v = np.asarray(values, dtype=float).reshape(len(src_ns), len(names))
        self.set(names, interp_at(self.stamps_ns, src_ns, v, hold_limit_ns(src_ns)))

    def setpoint(self, names: Sequence[str], src_ns: np.ndarray, values: np.ndarray) -> None:
        """Setpoint columns from another topic, aligned as the profile's ``[alignment]`` says
        (the one rule of every ingest path; see :class:`AlignmentSettings`)."""
        v = np.asarray(values, dtype=float).reshape(len(src_ns), len(names))
        self.set(names, align(self.stamps_ns, src_ns, v, self.alignment))

    def add_series(self, name: str, src_ns: np.ndarray, columns: dict[str, np.ndarray]) -> None:
        """A topic at its own rate (sorted, repeated stamps dropped), ``t`` on the frame clock."""
        stamps = np.asarray(src_ns, dtype=np.int64)
        order = np.argsort(stamps, kind="stable")
        keep = np.ones(order.size, dtype=bool)
        keep[1:] = np.diff(stamps[order]) != 0
        idx = order[keep]
        data = {"t": (stamps[idx] - self.t0_ns) / NS_PER_S}
        data.update({k: np.asarray(v, dtype=float)[idx] for k, v in columns.items()})
        self.series[name] = pl.DataFrame(data)

    def has(self, *names: str) -> bool:
        return all(n in self.columns for n in names)

    def rates(
        self, sources: Sequence[str], targets: Sequence[str], settings: DerivativeSettings
    ) -> None:
        """Derive ``targets`` as Savitzky-Golay derivatives of ``sources`` (noted with settings)."""
        used = None
        for src, dst in zip(sources, targets, strict=True):
            d, u = savgol_rate(self.t, self.columns[src], settings)
            if u is None:
                continue
            self.columns[dst] = d
            used = u
        if used is None:
            self.notes.append(f"{', '.join(targets)}: too few samples to differentiate; absent")
        else:
            self.notes.append(f"{', '.join(targets)} derived: {used.describe()}")

    def derive_from_positions(self, settings: DerivativeSettings) -> None:
        """Fill in what the positions allow: missing velocities, cable coordinates, their rates.

        When both the quadrotor (x, y, z) and the payload (x_p, y_p, z_p) are present,
        l, theta_x, theta_y come from xi_p - xi (:func:`hil.frames.cable_coordinates`).
        """
        groups = (
            (("x", "y", "z"), ("x_dot", "y_dot", "z_dot")),
            (("x_p", "y_p", "z_p"), ("x_p_dot", "y_p_dot", "z_p_dot")),
            (("x_m", "y_m"), ("x_m_dot", "y_m_dot")),
        )
        for sources, targets in groups:
            if self.has(*sources) and not self.has(*targets):
                self.rates(sources, targets, settings)
        if self.has("x", "y", "z", "x_p", "y_p", "z_p"):
            quad = np.column_stack([self.columns[n] for n in ("x", "y", "z")])
            payload = np.column_stack([self.columns[n] for n in ("x_p", "y_p", "z_p")])
            if "l" in self.columns:
                self.columns["l_winch"] = self.columns.pop("l")
                self.columns.pop("l_dot", None)
                self.notes.append("cable length from the winch kept as l_winch; l from markers")
            self.set(("l", "theta_x", "theta_y"), np.column_stack(cable_coordinates(quad, payload)))
            self.notes.append(
                "l, theta_x, theta_y derived from xi_p - xi: l = |d|, theta_y = asin(d_y / l), "
                "theta_x = atan2(d_x, -d_z) (as hil.frames.q_from_markers)"
            )
        names = [n for n in ("l", "theta_x", "theta_y") if self.has(n) and not self.has(f"{n}_dot")]
        if names:
            self.rates(names, [f"{n}_dot" for n in names], settings)

    def frame(self) -> pl.DataFrame:
        """The canonical frame: ``t``, canonical columns in schema order, then the extras."""
        data: dict[str, np.ndarray] = {"t": self.t}
        for name in COLUMNS:
            if name in self.columns:
                data[name] = self.columns[name]
        for name, values in self.columns.items():
            if name not in COLUMNS:
                data[name] = values
        return pl.DataFrame({k: pl.Series(k, v, dtype=pl.Float64) for k, v in data.items()})
