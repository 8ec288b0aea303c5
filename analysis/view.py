"""A rerun view of one flight: 3-D scene (quadrotor pose, cable, payload, platform, trails) and the
time series behind the metrics, sent as whole columns (``rerun.send_columns``), not row by row."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

TIMELINE = "flight_time"


def _xyz(frame: pl.DataFrame, suffix: str = "") -> np.ndarray | None:
    names = [f"x{suffix}", f"y{suffix}", f"z{suffix}"]
    if not all(n in frame.columns for n in names):
        return None
    return np.column_stack([frame[n].to_numpy() for n in names])


def log_flight(frame: pl.DataFrame, events: Sequence[object] = (), recording: Any = None) -> None:
    """Send a canonical frame to the current (or given) rerun recording, column by column."""
    import rerun as rr

    t = frame["t"].to_numpy()
    idx = [rr.TimeColumn(TIMELINE, duration=t)]
    rr.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True, recording=recording)
    quad = _xyz(frame)
    if quad is not None:
        if all(c in frame.columns for c in ("qw", "qx", "qy", "qz")):
            q_xyzw = np.column_stack([frame[c].to_numpy() for c in ("qx", "qy", "qz", "qw")])
            tf_columns = rr.Transform3D.columns(translation=quad, quaternion=q_xyzw)
        else:
            tf_columns = rr.Transform3D.columns(translation=quad)
        rr.send_columns("world/quadrotor", indexes=idx, columns=tf_columns, recording=recording)
        rr.log(
            "world/quadrotor/body",
            rr.Boxes3D(half_sizes=[[0.22, 0.22, 0.04]], colors=[[40, 120, 220]]),
            static=True,
            recording=recording,
        )
        rr.log(
            "world/quadrotor_trail",
            rr.LineStrips3D([quad[np.isfinite(quad).all(1)]]),
            static=True,
            recording=recording,
        )
    payload = _xyz(frame, "_p")
    if payload is not None:
        rr.send_columns(
            "world/payload",
            indexes=idx,
            columns=rr.Points3D.columns(positions=payload, radii=np.full(len(t), 0.04)),
            recording=recording,
        )
        rr.log(
            "world/payload_trail",
            rr.LineStrips3D([payload[np.isfinite(payload).all(1)]]),
            static=True,
            recording=recording,
        )
        if quad is not None:
            on_cable = (
                frame["payload_mode"].to_numpy() == 0.0
                if "payload_mode" in frame.columns
                else np.ones(len(t), bool)
            )
            strips = np.stack([quad, payload], axis=1)
            strips[~on_cable] = np.nan
            rr.send_columns(
                "world/cable",
                indexes=idx,
                columns=rr.LineStrips3D.columns(strips=strips),
                recording=recording,
            )
    platform = _xyz(frame, "_m")
    if platform is not None:
        rr.send_columns(
            "world/platform",
            indexes=idx,
            columns=rr.Transform3D.columns(translation=platform),
            recording=recording,
        )
        rr.log(
            "world/platform/deck",
            rr.Boxes3D(half_sizes=[[0.25, 0.25, 0.01]], colors=[[60, 170, 90]]),
            static=True,
            recording=recording,
        )
    series = [c for c in frame.columns if c != "t" and frame[c].dtype == pl.Float64]
    for name in series:
        values = frame[name].to_numpy()
        if name.startswith("theta"):
            values = np.degrees(values)
        rr.send_columns(
            f"series/{name}",
            indexes=idx,
            columns=rr.Scalars.columns(scalars=values),
            recording=recording,
        )
    for axis in ("x", "y", "z", "l"):
        if axis in frame.columns and f"{axis}_d" in frame.columns:
            e = frame[axis].to_numpy() - frame[f"{axis}_d"].to_numpy()
            rr.send_columns(
                f"errors/e_{axis}",
                indexes=idx,
                columns=rr.Scalars.columns(scalars=e),
                recording=recording,
            )
    for ev in events:
        te = float(getattr(ev, "t", np.nan))
        rr.set_time(TIMELINE, duration=te, recording=recording)
        rr.log(
            "events",
            rr.TextLog(f"{getattr(ev, 'kind', '')}: {getattr(ev, 'detail', '')}"),
            recording=recording,
        )


def save_rrd(
    frame: pl.DataFrame, events: Sequence[object], path: Path, name: str = "flight"
) -> Path:
    """Write the flight as a rerun recording file (.rrd)."""
    import rerun as rr

    rec = rr.RecordingStream(f"cablebench_{name}")
    path.parent.mkdir(parents=True, exist_ok=True)
    rec.save(str(path))
    log_flight(frame, events, recording=rec)
    rec.flush()
    return path


def spawn_viewer(frame: pl.DataFrame, events: Sequence[object], name: str = "flight") -> None:
    """Open a rerun viewer on the flight."""
    import rerun as rr

    rr.init(f"cablebench_{name}", spawn=True)
    log_flight(frame, events)
