"""Library functions behind ``hil analyze``, ``hil fit``, ``hil report``, ``hil convert`` and
``hil view``: each takes paths, returns data or writes files, and prints nothing."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import polars as pl

from analysis.metrics import flight_metrics, metrics_table_markdown, paper_values
from hil.model.params import PlantParams


@dataclass
class LoadedFlight:
    """One flight as the analysis commands see it."""

    path: Path
    kind: str
    frame: pl.DataFrame
    events: list[Any]
    metadata: dict[str, str]
    notes: list[str]

    @property
    def duration_s(self) -> float:
        t = self.frame["t"].drop_nulls().to_numpy()
        return float(t.max() - t.min()) if t.size else 0.0

    @property
    def label(self) -> str:
        sc = self.metadata.get("scenario")
        ctrl = self.metadata.get("controller")
        return f"{sc} {ctrl}" if sc and ctrl else self.path.stem


def load(path: str | Path) -> LoadedFlight:
    """Ingest any log the analysis package reads (see :mod:`analysis.ingest`)."""
    from analysis.ingest import load_flight

    flight = load_flight(Path(path))
    return LoadedFlight(
        path=Path(path),
        kind=flight.kind,
        frame=flight.frame,
        events=list(getattr(flight, "events", []) or []),
        metadata=dict(getattr(flight, "metadata", {}) or {}),
        notes=list(getattr(flight, "notes", []) or []),
    )


def flight_entry(flight: LoadedFlight) -> dict[str, Any]:
    """The JSON entry of one flight: log, kind, duration_s, metrics (+ notes)."""
    entry: dict[str, Any] = {
        "log": str(flight.path),
        "kind": flight.kind,
        "duration_s": flight.duration_s,
        "metrics": flight_metrics(flight.frame),
    }
    if flight.notes:
        entry["notes"] = flight.notes
    return entry


def analyze(
    paths: Sequence[str | Path], progress: Callable[[float], None] | None = None
) -> dict[str, Any]:
    """Metrics of every flight: ``{"flights": [entry, ...]}``."""
    entries = []
    for i, p in enumerate(paths):
        entries.append(flight_entry(load(p)))
        if progress is not None:
            progress((i + 1) / len(paths))
    return {"flights": entries}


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


def fit(path: str | Path, params_file: str | Path | None = None) -> dict[str, Any]:
    """Fitted coefficients with 95% intervals, identifiability, online comparison."""
    from analysis.fit import fit_resistance

    flight = load(path)
    result = fit_resistance(flight.frame, model_params(flight, params_file))
    out = result.to_dict()
    out["log"] = str(flight.path)
    return out


def convert(path: str | Path, to: str, out: str | Path | None = None) -> Path:
    """Write the canonical frame of a log as parquet or CSV (default: next to the log)."""
    flight = load(path)
    target = Path(out) if out is not None else Path(path).with_suffix(f".{to}")
    if to == "parquet":
        flight.frame.write_parquet(target)
    elif to == "csv":
        flight.frame.write_csv(target)
    else:
        raise ValueError(f"--to: must be parquet or csv, got {to!r}")
    return target


def view(path: str | Path, out: str | Path | None = None) -> Path | None:
    """Open a rerun viewer on the flight, or save it to an .rrd file."""
    from analysis.view import save_rrd, spawn_viewer

    flight = load(path)
    if out is not None:
        return save_rrd(flight.frame, flight.events, Path(out), name=flight.path.stem)
    spawn_viewer(flight.frame, flight.events, name=flight.path.stem)
    return None


def report(
    paths: Sequence[str | Path],
    out_dir: str | Path,
    progress: Callable[[float], None] | None = None,
) -> Path:
    """``out_dir/report.md`` with the metrics tables, the figures, the fit and a flight summary."""
    from analysis.figures import figure_set

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    flights = []
    for i, p in enumerate(paths):
        flights.append(load(p))
        if progress is not None:
            progress(0.5 * (i + 1) / len(paths))
    rows = [
        (
            f.label,
            flight_metrics(f.frame),
            paper_values(f.metadata.get("paper_ref", ""), f.metadata.get("controller", "")),
        )
        for f in flights
    ]
    lines = ["# Flight report", "", "## Flights", ""]
    lines.append("| log | kind | duration (s) | status | events |")
    lines.append("|---|---|---|---|---|")
    for f in flights:
        events = ", ".join(f"{e.kind} at {e.t:.2f} s" for e in f.events) or "—"
        status = f.metadata.get("status", "—")
        lines.append(f"| `{f.path}` | {f.kind} | {f.duration_s:.2f} | {status} | {events} |")
    lines += [
        "",
        "## Table II / III",
        "",
        "Swing angles in degrees, tracking errors in metres against the desired trajectory (the",
        "paper's printed value in parentheses where the flight is one of its scenarios). Window:",
        "from the start of the trajectory to the end of the flight, nothing after the release.",
        "",
        metrics_table_markdown(rows),
        "",
    ]
    figures = figure_set([(f.label, f.frame) for f in flights], out / "figures", flights[0].events)
    if progress is not None:
        progress(0.8)
    lines += ["## Figures", ""]
    for fig in figures:
        if fig.suffix == ".png":
            lines.append(f"![{fig.stem}]({fig.relative_to(out)})")
    lines += ["", "## Resistance coefficients (offline fit)", ""]
    for f in flights:
        try:
            from analysis.fit import fit_resistance

            res = fit_resistance(f.frame, model_params(f)).to_dict()
        except Exception as exc:  # a flight without what the fit needs: say why, keep going
            lines.append(f"- {f.label}: not fitted ({str(exc).splitlines()[0]})")
            continue
        cells = ", ".join(
            f"{k} = {res[k]:.4f} [{res['ci95'][k][0]:.4f}, {res['ci95'][k][1]:.4f}]"
            for k in ("d_x", "d_y", "d_z", "d_l", "d_p")
        )
        lines.append(f"- {f.label}: {cells}")
    notes = [n for f in flights for n in f.notes]
    if notes:
        lines += ["", "## Notes", ""] + [f"- {n}" for n in notes]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    if progress is not None:
        progress(1.0)
    return path
