"""The paper's metrics: Table II (swing angles, degrees) and Table III (tracking errors, metres).

Window: every sample from the start of the trajectory (t >= 0) to the end of the flight while the
payload hangs on the cable (``payload_mode == 0``; nothing after the release). Maxima are of the
absolute value, RMS is sqrt(mean(v^2)) over the samples of the window (uniform sampling assumed,
as the recordings are). Tracking errors are e = alpha - alpha_d against the desired trajectory.
A metric whose columns the frame lacks is absent from the result. The sums run over blocks of
``BLOCK_ROWS`` rows (a flight of up to that many rows sums as one numpy reduction), so that a
long flight's metrics take no copy of its columns.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Mapping

    import polars as pl

    from analysis.columns import FlightColumns
    from analysis.ingest.profile import AlignmentSettings
    from analysis.phases import Window

TABLE2_KEYS = ("theta_x_max_deg", "theta_y_max_deg", "theta_x_rms_deg", "theta_y_rms_deg")
TABLE3_KEYS = tuple(f"e_{a}_{s}" for s in ("max", "rms") for a in "xyzl")
METRIC_KEYS = TABLE2_KEYS + TABLE3_KEYS


BLOCK_ROWS = 1 << 20  # rows per block of the sums

# the values of a metric on the rows [start, stop): a column, or a column minus its setpoint
ValuesOf = Callable[[int, int], np.ndarray]


def metric_rows(t: np.ndarray, payload_mode: np.ndarray | None) -> np.ndarray:
    """The rows the metrics are computed over (see the module docstring)."""
    rows = t >= 0.0
    if payload_mode is not None:
        rows &= payload_mode == 0.0
    return rows


@dataclass
class MaxRms:
    """max |v| and sqrt(mean v^2) over the finite values of the chosen rows, with how many
    there were and the first and last of their rows (-1 when none)."""

    max: float = math.nan
    rms: float = math.nan
    n: int = 0
    first: int = -1
    last: int = -1


def max_rms(rows: np.ndarray, values_of: ValuesOf) -> MaxRms:
    """:class:`MaxRms` of ``values_of`` over ``rows`` (bool), BLOCK_ROWS rows at a time."""
    top, squares, n, first, last = -math.inf, 0.0, 0, -1, -1
    for start in range(0, rows.size, BLOCK_ROWS):
        stop = min(start + BLOCK_ROWS, rows.size)
        v = values_of(start, stop)
        ok = rows[start:stop] & np.isfinite(v)
        used = np.flatnonzero(ok)
        if used.size == 0:
            continue
        if first < 0:
            first = start + int(used[0])
        last = start + int(used[-1])
        v = v[used]
        top = max(top, float(np.max(np.abs(v))))
        squares += float(np.sum(v * v))
        n += used.size
    if n == 0:
        return MaxRms()
    return MaxRms(top, math.sqrt(squares / n), n, first, last)


def degrees_of(theta: np.ndarray) -> ValuesOf:
    return lambda a, b: np.degrees(theta[a:b])


def error_of(value: np.ndarray, setpoint: np.ndarray) -> ValuesOf:
    return lambda a, b: value[a:b] - setpoint[a:b]


def flight_metrics(frame: pl.DataFrame | Mapping[str, np.ndarray]) -> dict[str, float]:
    """Table II and Table III metrics of one flight (keys: METRIC_KEYS, where computable):
    :class:`WindowMetrics` over every row the metrics take (module docstring). ``frame``: the
    flight's frame or its columns as arrays (a simulated flight's, without polars)."""
    from analysis.columns import FlightColumns
    from analysis.phases import Window

    cols = FlightColumns(frame)
    pm = cols.get("payload_mode")[0] if "payload_mode" in cols.names else None
    whole = WindowMetrics(
        Window("every row", [(-math.inf, math.inf)]), cols.t, metric_rows(cols.t, pm)
    )
    add_window_metrics([whole], cols)
    return {k: whole.metrics[k] for k in METRIC_KEYS if k in whole.metrics}


# The paper's printed values (Exp I-T1): Table II per controller, Table III for the proposed one.
PAPER_TABLES: dict[str, dict[str, dict[str, float]]] = {
    "Exp I-T1": {
        "adaptive": {
            "theta_x_max_deg": 8.5652, "theta_y_max_deg": 8.4102,
            "theta_x_rms_deg": 2.4279, "theta_y_rms_deg": 2.3591,
            "e_x_max": 0.2036, "e_y_max": 0.1771, "e_z_max": 0.0810, "e_l_max": 0.0411,
            "e_x_rms": 0.0586, "e_y_rms": 0.0523, "e_z_rms": 0.0291, "e_l_rms": 0.0077,
        },
        "lqr": {
            "theta_x_max_deg": 23.6697, "theta_y_max_deg": 25.2789,
            "theta_x_rms_deg": 5.8479, "theta_y_rms_deg": 6.4155,
        },
        "pd": {
            "theta_x_max_deg": 27.5882, "theta_y_max_deg": 30.3067,
            "theta_x_rms_deg": 8.4733, "theta_y_rms_deg": 8.7156,
        },
    },
}  # fmt: skip


def paper_values(paper_ref: str, controller: str) -> dict[str, float]:
    """The paper's printed metrics for a scenario and controller ({} when it prints none)."""
    return PAPER_TABLES.get(paper_ref, {}).get(controller, {})


def metrics_table_markdown(rows: list[tuple[str, dict[str, float], dict[str, float]]]) -> str:
    """A markdown table: one row per (label, ours, paper) with 'ours (paper)' cells."""
    header = "| flight | " + " | ".join(METRIC_KEYS) + " |"
    sep = "|---|" + "---|" * len(METRIC_KEYS)
    lines = [header, sep]
    for label, ours, paper in rows:
        cells = []
        for k in METRIC_KEYS:
            if k not in ours:
                cells.append("—")
            elif k in paper:
                cells.append(f"{ours[k]:.4f} ({paper[k]:.4f})")
            else:
                cells.append(f"{ours[k]:.4f}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def metrics_lines(m: dict[str, float]) -> list[str]:
    """The Table II and Table III lines of a flight's summary (``hil sim``, ``hil bench``),
    each where its metrics are present."""
    lines = []
    if "theta_x_max_deg" in m:
        lines.append(
            f"  swing (II)     max {m['theta_x_max_deg']:.3f} / {m['theta_y_max_deg']:.3f} deg, "
            f"RMS {m['theta_x_rms_deg']:.3f} / {m['theta_y_rms_deg']:.3f} deg (theta_x / theta_y)"
        )
    if "e_x_max" in m:
        mx = " ".join(f"{m[f'e_{a}_max']:.4f}" for a in "xyzl")
        rms = " ".join(f"{m[f'e_{a}_rms']:.4f}" for a in "xyzl")
        lines.append(f"  errors (III)   max {mx} m, RMS {rms} m (x y z l)")
    return lines


def metrics_frame(rows: list[tuple[str, dict[str, float]]]) -> pl.DataFrame:
    """One row per flight (column ``flight``), one column per metric (null where absent)."""
    import polars as pl

    data: dict[str, list[object]] = {"flight": [label for label, _ in rows]}
    for key in METRIC_KEYS:
        data[key] = [m.get(key) for _, m in rows]
    return pl.DataFrame(
        data, schema={"flight": pl.String, **dict.fromkeys(METRIC_KEYS, pl.Float64)}
    )


# --- metrics over a window, with their sample counts ----------------------------------------

MIN_METRIC_SAMPLES = 20  # fewer samples than this: the metric is reported with a warning
MIN_METRIC_SHARE = 0.5  # ... or fewer than this share of its window's rows


@dataclass
class WindowMetrics:
    """Table II / III metrics over one window (per quantity), each with its sample count and
    time span, and warnings for metrics taken from few samples; filled a quantity at a time
    (:meth:`add`), so that the caller holds only that quantity's columns. ``rows``: as
    :func:`metric_rows` (from t = 0, payload on the cable)."""

    window: Window
    t: np.ndarray
    rows: np.ndarray
    metrics: dict[str, float] = field(default_factory=dict)
    samples: dict[str, dict[str, Any]] = field(default_factory=dict)
    _warnings: dict[str, str] = field(default_factory=dict)

    def add(self, prefix: str, suffixes: tuple[str, str], quantity: str, values: ValuesOf) -> None:
        """The max and RMS of ``values`` (keys ``prefix_suffix``) over the quantity's rows, in
        place of any added before; none where no row has a value."""
        from analysis.phases import mask

        keys = [f"{prefix}_{suffixes[0]}", f"{prefix}_{suffixes[1]}"]
        for k in keys:
            self.metrics.pop(k, None)
            self.samples.pop(k, None)
            self._warnings.pop(k, None)
        rows = self.rows & mask(self.t, self.window.for_quantity(quantity))
        m = max_rms(rows, values)
        if m.n == 0:
            return
        self.metrics[keys[0]], self.metrics[keys[1]] = m.max, m.rms
        info = {"n": m.n, "start_s": float(self.t[m.first]), "end_s": float(self.t[m.last])}
        for k in keys:
            self.samples[k] = info
        n_rows = int(rows.sum())
        if m.n < MIN_METRIC_SAMPLES or m.n < MIN_METRIC_SHARE * n_rows:
            self._warnings[keys[0]] = (
                f"{prefix} from only {m.n} of the {n_rows} rows of its window (the rest "
                "lack a value or a setpoint): read it with care"
            )

    def add_tracking(
        self, series: dict[str, pl.DataFrame], alignment: AlignmentSettings | None = None
    ) -> None:
        """Attitude and body-rate tracking at the estimate's own rate (:mod:`analysis.tracking`)."""
        from analysis.ingest.profile import AlignmentSettings as _Alignment
        from analysis.tracking import tracking_metrics

        tracked, tracked_n, _ = tracking_metrics(
            series,
            self.window.for_quantity("attitude"),
            self.window.for_quantity("rates"),
            alignment or _Alignment(),
        )
        self.metrics.update(tracked)
        self.samples.update(tracked_n)
        for stem in ("err_rms_deg", "rate_err_rms_dps"):
            for axis in ("roll", "pitch", "yaw"):
                info = tracked_n.get(f"{axis}_{stem}")
                if info is not None and info["n"] < MIN_METRIC_SAMPLES:
                    self._warnings[f"{axis}_{stem}"] = (
                        f"{axis}_{stem.replace('_rms', '')} from only {info['n']} samples: read "
                        "it with care"
                    )

    def result(self) -> tuple[dict[str, float], dict[str, dict[str, Any]], list[str]]:
        """(metrics, their samples, warnings), Table II and III keys first, in their order."""
        out = self.metrics
        order = [k for k in METRIC_KEYS if k in out] + [k for k in out if k not in METRIC_KEYS]
        warned = [k for k in order if k in self._warnings]
        return (
            {k: out[k] for k in order},
            {k: self.samples[k] for k in order},
            [self._warnings[k] for k in warned],
        )


def add_window_metrics(
    windows: list[WindowMetrics],
    columns: FlightColumns,
    error_axes: Sequence[str] = ("x", "y", "z", "l"),
) -> None:
    """Each window's Table II / III metrics from ``columns``, a quantity at a time (each
    quantity's columns asked for once, for all windows): the errors of ``error_axes`` (the
    caller may measure the others itself, from positions it has checked) and the swing."""
    for axis in error_axes:
        if {axis, f"{axis}_d"} <= columns.names:
            values = error_of(*columns.get(axis, f"{axis}_d"))
            for w in windows:
                w.add(f"e_{axis}", ("max", "rms"), axis, values)
    for axis in ("x", "y"):
        if f"theta_{axis}" in columns.names:
            values = degrees_of(*columns.get(f"theta_{axis}"))
            for w in windows:
                w.add(f"theta_{axis}", ("max_deg", "rms_deg"), "theta", values)
