"""Library functions behind ``hil analyze``, ``hil fit``, ``hil convert`` and ``hil view`` (``hil
report``: :mod:`analysis.report`): each takes paths, returns data (and the text the command
prints) or writes files, and prints nothing.

Every one reads its logs through :func:`load` with the same :class:`ReadOptions` (``--profile``,
``--kind``, ``--align``). Batch functions read every log, keep the good ones and name each bad
one (``failed``) instead of stopping at the first.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from hil.errors import UserError, user_error_code
from hil.model.params import PlantParams

if TYPE_CHECKING:
    from analysis.checks import Outside
    from analysis.columns import FlightColumns
    from analysis.ingest.profile import Profile
    from analysis.metrics import WindowMetrics
    from analysis.phases import Interval, Window


class AnalysisError(UserError):
    """A log that a command cannot use for what it was asked (one line, exit 2)."""


@dataclass(frozen=True)
class ReadOptions:
    """How logs are read: an ingest profile (a file or a bundled name), a forced format, the
    setpoint alignment (``METHOD[:LIMIT_S]``, overriding the profile's)."""

    profile: str | Path | None = None
    kind: str | None = None
    align: str | None = None

    def resolved(self) -> Profile | None:
        from dataclasses import replace

        from analysis.ingest.profile import Profile, load_profile, parse_alignment

        prof = load_profile(self.profile) if self.profile is not None else None
        if self.align is not None:
            prof = replace(prof or Profile(), alignment=parse_alignment(self.align))
        return prof


@dataclass
class LoadedFlight:
    """One flight as the analysis commands see it."""

    path: Path
    kind: str
    frame: pl.DataFrame
    events: list[Any]
    metadata: dict[str, Any]
    notes: list[str]
    warnings: list[str] = field(default_factory=list)
    series: dict[str, pl.DataFrame] = field(default_factory=dict)
    # a long recording's columns, kept in temporary files (:mod:`analysis.columns`); None: in
    # memory
    spilled: FlightColumns | None = None

    def columns(self) -> FlightColumns:
        """The flight's columns as the analysis reads them (:mod:`analysis.columns`)."""
        from analysis.columns import FlightColumns

        return self.spilled if self.spilled is not None else FlightColumns(self.frame)

    @property
    def duration_s(self) -> float:
        t = self.frame["t"].drop_nulls().to_numpy()
        return float(t.max() - t.min()) if t.size else 0.0

    @property
    def label(self) -> str:
        sc = self.metadata.get("scenario")
        ctrl = self.metadata.get("controller")
        return f"{sc} {ctrl}" if sc and ctrl else self.path.stem


# the frame columns :func:`analyse` reads (besides t): phases, checks, Table II / III metrics
ANALYZE_COLUMNS = (
    "x", "y", "z", "l", "theta_x", "theta_y", "payload_mode", "x_d", "y_d", "z_d", "l_d",
)  # fmt: skip


def load(
    path: str | Path,
    options: ReadOptions | None = None,
    profile: Profile | None = None,
    columns: Sequence[str] | None = None,
) -> LoadedFlight:
    """Ingest any log the analysis package reads (see :mod:`analysis.ingest`); ``profile``
    (already resolved) takes the place of ``options.profile``; ``columns``: the frame columns
    the caller needs (see :func:`analysis.ingest.load_flight`; None: all)."""
    import warnings as _warnings

    from analysis.ingest import load_flight

    opts = options or ReadOptions()
    prof = profile if profile is not None else opts.resolved()
    with _warnings.catch_warnings():
        _warnings.simplefilter("ignore")  # the warnings are in the flight, and printed from it
        flight = load_flight(Path(path), prof, opts.kind, columns)
    return LoadedFlight(
        path=Path(path),
        kind=flight.kind,
        frame=flight.frame,
        events=list(flight.events),
        metadata=dict(flight.metadata),
        notes=list(flight.notes),
        warnings=list(flight.warnings),
        series=dict(flight.series),
        spilled=flight.spilled,
    )


def load_many(
    paths: Sequence[str | Path],
    options: ReadOptions | None = None,
    progress: Callable[[float], None] | None = None,
    share: float = 1.0,
    columns: Sequence[str] | None = None,
) -> tuple[list[LoadedFlight], list[dict[str, str]]]:
    """Every log that reads, and ``{"log", "error"}`` for each that does not (a user error:
    bad input; anything else is a bug and propagates); ``columns`` as :func:`load`."""
    opts = options or ReadOptions()
    prof = opts.resolved()
    good: list[LoadedFlight] = []
    bad: list[dict[str, str]] = []
    for i, p in enumerate(paths):
        try:
            good.append(load(p, opts, prof, columns))
        except Exception as exc:
            if user_error_code(exc) is None:
                raise
            bad.append({"log": str(p), "error": one_line(exc)})
        if progress is not None:
            progress(share * (i + 1) / len(paths))
    return good, bad


def one_line(exc: BaseException) -> str:
    text = str(exc)
    return text.splitlines()[0] if text else type(exc).__name__


CLOCKS = {
    "mcap-hil": "flight time of the recording (simulation or bus clock)",
    "ulog": "PX4 boot time (topic timestamps)",
    "dataflash": "vehicle boot time (TimeUS / TimeMS)",
    "tlog": "ground station receive time (tlog record stamps)",
    "qtm-tsv": "QTM capture time (Time column, or Frame / FREQUENCY)",
    "pose-txt": "the file's time column",
}


def metric_unit(key: str) -> str:
    if key.endswith("_deg"):
        return "deg"
    if key.endswith("_dps"):
        return "deg/s"
    return "m"


def clock_of(flight: LoadedFlight) -> str:
    """Which clock the flight's ``t`` is on."""
    return str(flight.metadata.get("clock") or CLOCKS.get(flight.kind, "the log's stamps"))


WHOLE = {
    "mcap-hil": "the flight from the start of the trajectory, payload on the cable",
}


@dataclass
class Analysis:
    """A flight's phases, the window its metrics were taken over, the metrics with their
    sample counts, per-phase metrics and the warnings of the checks."""

    phases: list[Any]
    window: Any
    metrics: dict[str, float]
    samples: dict[str, dict[str, Any]]
    phase_metrics: list[dict[str, Any]]
    warnings: list[str]
    notes: list[str]


def _position_axes(
    columns: FlightColumns,
    win: Window,
    windows: list[WindowMetrics],
    stale: list[Interval],
    same: np.ndarray | None = None,
    present: np.ndarray | None = None,
) -> list[Outside]:
    """Each position axis's setpoint check (:func:`analysis.checks.setpoint_outside`) and
    errors over ``windows``, the rows in ``stale`` left out; with ``same`` and ``present``,
    also where the positions repeat and where any setpoint is present. Each axis's position
    and setpoint asked for together, once."""
    from analysis import checks
    from analysis.metrics import error_of

    t = columns.t
    outside: list[Outside] = []
    for a in checks.POSITION:
        has_p, has_d = a in columns.names, f"{a}_d" in columns.names
        p = d = None
        if has_p and has_d:
            p, d = columns.get(a, f"{a}_d")
        elif has_p and same is not None:
            (p,) = columns.get(a)
        elif has_d and present is not None:
            (d,) = columns.get(f"{a}_d")
        if p is not None and same is not None:
            checks.add_repeats(same, p)
        if d is not None and present is not None:
            present |= np.isfinite(d)
        if p is None or d is None:
            continue
        p = checks.without(t, p, stale)
        outside.append(checks.setpoint_outside(a, t, p, d, win))
        for w in windows:
            w.add(f"e_{a}", ("max", "rms"), a, error_of(p, d))
    return outside


def analyse(flight: LoadedFlight, window: str | None = None, mode: str | None = None) -> Analysis:
    """Phases, window (default: controlled in air; or ``--window`` / ``--mode``), checks and
    metrics, over the whole window and per phase. The columns are asked for a quantity at a
    time (:mod:`analysis.columns`)."""
    from analysis import checks
    from analysis.ingest.profile import AlignmentSettings
    from analysis.metrics import WindowMetrics, add_window_metrics, metric_rows
    from analysis.phases import (
        Window,
        chosen_window,
        closed_end,
        flight_phases,
        has_phase_info,
        intersect,
    )

    columns = flight.columns()
    t = columns.t
    spans = [t] + [s["t"].to_numpy() for s in flight.series.values() if s.height]
    t_all = np.concatenate(spans) if spans else t
    t_range = (float(t_all.min()), closed_end(float(t_all.max()))) if t_all.size else (0.0, 0.0)
    phases, notes = flight_phases(columns, flight.events, flight.metadata)
    whole = WHOLE.get(flight.kind, "the whole log (it records no arming, landing or flight mode)")
    family = flight.metadata.get("mode_family")
    win = chosen_window(phases, family, t_range, whole, window, mode)
    warnings: list[str] = []
    if win.default and has_phase_info(phases) and not win.intervals:
        never = not any(p.armed for p in phases)
        warnings.append(
            ("never armed" if never else "never in the air under control")
            + ": no flight to measure, so no tracking metrics (--window START:END measures "
            "any stretch anyway)"
        )
    pm = columns.get("payload_mode")[0] if "payload_mode" in columns.names else None
    rows = metric_rows(t, pm)
    windows = [WindowMetrics(win, t, rows)]
    phase_windows: list[WindowMetrics | None] = []
    if has_phase_info(phases):
        for p in phases:
            span = [(p.start, p.end)]
            sub = Window(
                win.description,
                intersect(win.intervals, span),
                {k: intersect(v, span) for k, v in win.per_axis.items()},
                win.default,
            )
            phase_windows.append(WindowMetrics(sub, t, rows) if sub.intervals else None)
    every = windows + [w for w in phase_windows if w is not None]

    # the rows where the position stops updating are known once all three axes are read:
    # then the axes are measured again without them (read again only when there are such rows)
    same = np.ones(t.size, dtype=bool)
    present = np.zeros(t.size, dtype=bool)
    outside = _position_axes(columns, win, every, [], same, present)
    position = [a for a in checks.POSITION if a in columns.names]
    stale, message = checks.stale_position(t, same, position, win.intervals)
    del same
    if message:
        warnings.append(message)
        outside = _position_axes(columns, win, every, stale)
    message = checks.setpoints_outside_flight(t, outside)
    if message:
        warnings.append(message)
    grounded = checks.setpoints_while_grounded(t, present, phases)
    if grounded and win.default:
        notes.append(grounded)
    add_window_metrics(every, columns, error_axes=("l",))
    align = flight.metadata.get("alignment") or {}
    alignment = AlignmentSettings(
        align.get("method", AlignmentSettings.method), align.get("limit_s")
    )
    if flight.series:
        for w in every:
            w.add_tracking(flight.series, alignment)
    metrics, samples, few = windows[0].result()
    warnings += few
    phase_metrics = []
    for p, pw in zip(phases if phase_windows else [], phase_windows, strict=True):
        m, n, _ = pw.result() if pw is not None else ({}, {}, [])
        phase_metrics.append({**p.to_dict(), "metrics": m, "metric_samples": n})
    return Analysis(phases, win, metrics, samples, phase_metrics, warnings, notes)


def flight_entry(
    flight: LoadedFlight, window: str | None = None, mode: str | None = None
) -> dict[str, Any]:
    """The JSON entry of one flight: log, kind, duration_s, clock, window, metrics with their
    samples, phases with their metrics, warnings, notes."""
    a = analyse(flight, window, mode)
    entry: dict[str, Any] = {
        "log": str(flight.path),
        "kind": flight.kind,
        "duration_s": flight.duration_s,
        "clock": clock_of(flight),
        "window": a.window.to_dict(),
        "metrics": a.metrics,
        "metric_samples": a.samples,
        "phases": a.phase_metrics,
        "warnings": list(flight.warnings) + a.warnings,
    }
    vehicle = flight.metadata.get("vehicle_clock_span_s")
    if vehicle is not None:
        entry["vehicle_clock_span_s"] = vehicle
    notes = list(flight.notes) + a.notes
    if notes:
        entry["notes"] = notes
    return entry


def analyze(
    paths: Sequence[str | Path],
    progress: Callable[[float], None] | None = None,
    options: ReadOptions | None = None,
    window: str | None = None,
    mode: str | None = None,
) -> dict[str, Any]:
    """Metrics of every flight: ``{"flights": [entry, ...], "failed": [{"log", "error"}]}``
    (a log whose ``--window`` / ``--mode`` selects nothing is one of the failed)."""
    flights, failed = load_many(paths, options, progress, columns=ANALYZE_COLUMNS)
    entries = []
    for f in flights:
        try:
            entries.append(flight_entry(f, window, mode))
        except Exception as exc:
            if user_error_code(exc) is None:
                raise
            failed.append({"log": str(f.path), "error": f"{f.path}: {one_line(exc)}"})
    return {"flights": entries, "failed": failed}


def analyze_text(result: dict[str, Any]) -> str:
    """What ``hil analyze`` prints of :func:`analyze`'s result: per flight its kind, duration,
    clock, window, each metric with its unit and samples, warnings and notes."""
    lines = []
    for entry in result["flights"]:
        lines.append(
            f"{entry['log']} ({entry['kind']}, {entry['duration_s']:.2f} s, {entry['clock']})"
        )
        win = entry["window"]
        lines.append(f"  window: {win['description']} ({win['duration_s']:.2f} s)")
        if not entry["metrics"]:
            lines.append("  no metric computable in the window")
        for key, value in entry["metrics"].items():
            unit = metric_unit(key)
            n = entry["metric_samples"].get(key, {})
            span = f"  n={n['n']}, {n['start_s']:.2f}-{n['end_s']:.2f} s" if n.get("n") else ""
            lines.append(f"  {key:24s} {value:10.4f} {unit:5s}{span}")
        lines += [f"  warning: {warning}" for warning in entry.get("warnings", [])]
        lines += [f"  note: {note}" for note in entry.get("notes", [])]
    return "\n".join(lines)


def model_params(flight: LoadedFlight, params_file: str | Path | None = None) -> PlantParams:
    """The plant record to fit against: a scenario/params file, else the log's own metadata."""
    if params_file is not None:
        from hil.scenario import load_scenario

        return load_scenario(params_file).model
    text = flight.metadata.get("plant_params")
    if text:
        return PlantParams.from_dict(json.loads(text), where=f"{flight.path} metadata")
    from hil.scenario import ScenarioError

    raise ScenarioError(
        f"{flight.path}: the log carries no plant parameters; give --scenario FILE with the "
        "masses (M, m, g) of the vehicle"
    )


FIT_NEEDS = {
    "x, y, z (quadrotor position)": ("x", "y", "z"),
    "x_p, y_p, z_p (payload position)": ("x_p", "y_p", "z_p"),
    "f (collective thrust, N)": ("f",),
    "qw, qx, qy, qz (attitude)": ("qw", "qx", "qy", "qz"),
    "f_l (cable force, N)": ("f_l",),
}


def fit_inputs_missing(frame: pl.DataFrame) -> list[str]:
    """What the offline fit needs that the frame lacks (the payload, the thrust, ...)."""
    have = set(frame.columns)
    markers = {"x_meas", "y_meas", "z_meas", "x_p_meas", "y_p_meas", "z_p_meas"} <= have
    return [
        what
        for what, cols in FIT_NEEDS.items()
        if not set(cols) <= have and not (markers and "position" in what)
    ]


def fit(
    path: str | Path,
    params_file: str | Path | None = None,
    options: ReadOptions | None = None,
    progress: Callable[[float], None] | None = None,
) -> dict[str, Any]:
    """Fitted coefficients with 95% intervals, identifiability, online comparison.
    ``progress`` gets the fraction done (the log read, then the fit)."""
    from analysis.fit import FIT_COLUMNS, FitError, fit_resistance

    report_progress = progress or (lambda _frac: None)
    report_progress(0.0)
    flight = load(path, options, columns=FIT_COLUMNS)
    report_progress(0.3)
    missing = fit_inputs_missing(flight.frame)
    if missing:
        raise AnalysisError(
            f"{flight.path}: the fit of the resistance coefficients needs a payload on a cable "
            f"and the inputs of (7); this {flight.kind} log lacks {'; '.join(missing)}"
        )
    params = model_params(flight, params_file)
    try:
        result = fit_resistance(flight.frame, params)
    except FitError as exc:
        raise AnalysisError(f"{flight.path}: cannot fit: {exc}") from exc
    out = result.to_dict()
    out["log"] = str(flight.path)
    report_progress(1.0)
    return out


def fit_text(log: str | Path, result: dict[str, Any]) -> str:
    """What ``hil fit`` prints of :func:`fit`'s result: each coefficient with its 95% interval
    (and whether the flight excited it), the condition number, too few samples."""
    lines = [f"{log}: resistance coefficients (95% interval)"]
    for key in ("d_x", "d_y", "d_z", "d_l", "d_p"):
        lo, hi = result["ci95"][key]
        flag = "" if result.get("excited", {}).get(key, True) else "   (not excited)"
        lines.append(f"  {key}  {result[key]:8.4f}  [{lo:8.4f}, {hi:8.4f}] N s/m{flag}")
    if "condition_number" in result:
        lines.append(f"  condition number {result['condition_number']:.3g}")
    need = result.get("settings", {}).get("min_samples_for_excitation")
    if need is not None and result.get("n_samples", need) < need:
        lines.append(
            f"  only {result['n_samples']} usable samples (at least {need} needed to call an axis "
            "excited): record at the mocap rate or higher, with the cable taut"
        )
    return "\n".join(lines)


def convert(
    path: str | Path, to: str, out: str | Path | None = None, options: ReadOptions | None = None
) -> Path:
    """Write the canonical frame of a log as parquet or CSV (default: next to the log)."""
    flight = load(path, options)
    target = Path(out) if out is not None else Path(path).with_suffix(f".{to}")
    if to == "parquet":
        flight.frame.write_parquet(target)
    elif to == "csv":
        flight.frame.write_csv(target)
    else:
        raise ValueError(f"--to: must be parquet or csv, got {to!r}")
    return target


def view(
    path: str | Path, out: str | Path | None = None, options: ReadOptions | None = None
) -> Path | None:
    """Open a rerun viewer on the flight, or save it to an .rrd file."""
    from analysis.view import save_rrd, spawn_viewer

    flight = load(path, options)
    if out is not None:
        return save_rrd(flight.frame, flight.events, Path(out), name=flight.path.stem)
    spawn_viewer(flight.frame, flight.events, name=flight.path.stem)
    return None
