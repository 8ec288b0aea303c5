"""``hil sim`` and ``hil demo`` as library functions: fly a scenario into a recording and return
its summary; fly the demo's flights and write its report.

They print nothing: progress goes to the callbacks they are given, the summary text is
:func:`sim_summary_text`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from hil.scenario.loader import Scenario, ScenarioError, idealised, load_scenario

DEMO_FLIGHTS = (
    ("exp1_t1", "adaptive"),
    ("exp1_t1", "pd"),
    ("exp1_t1", "lqr"),
    ("exp2_landing", "adaptive"),
)


def run_sim(
    scenario_name: str | Path | Scenario,
    controller: str | None,
    out: Path | None,
    seed: int | None = None,
    sensor: bool | None = None,
    progress: Callable[[float], None] | None = None,
    force: bool = False,
    default_out: Path | None = None,
    ideal: bool = False,
) -> dict[str, Any]:
    """Fly a scenario, stream its recording to disk and return the summary ``hil sim`` prints
    (``--json``: status, reason, scenario, controller, seed, log, duration_s, final_error,
    metrics, events, counts, and landing for a landing mission).

    ``scenario_name`` is a path, a bundled name or a Scenario record (a campaign's row).
    ``ideal`` flies it with the winch and rotor models off (:func:`hil.scenario.idealised`).

    The recording's path (``out``, else ``default_out``, else ``logs/NAME_CTRL.mcap``, or the
    first free ``..._<k>.mcap``) is checked before the flight: an existing ``out`` without
    ``force``, or a path that cannot be written, is a RecordingPathError (exit 2).
    """
    from analysis.metrics import flight_metrics
    from hil.recording import recording_path
    from hil.sim.record import SimRecording, sim_outcome, simulate_recorded

    scenario = (
        load_scenario(scenario_name) if isinstance(scenario_name, str | Path) else scenario_name
    )
    if controller is not None and controller not in scenario.controllers:
        raise ScenarioError(
            f"{scenario.source_path}: no [controller.{controller}] table "
            f"(this scenario has: {', '.join(scenario.controllers)})"
        )
    if ideal:
        scenario = idealised(scenario)
    if sensor is not None:
        scenario = replace(scenario, sensor=replace(scenario.sensor, enabled=sensor))
    name = controller or scenario.default_controller
    default = default_out or Path("logs") / f"{scenario.name}_{name}.mcap"
    path = recording_path(out, default, force=force)
    with SimRecording(path, scenario, name, seed, force=force) as recording:
        result = simulate_recorded(recording, scenario, name, seed=seed, progress=progress)
        recording.finish(*sim_outcome(result))
    summary: dict[str, Any] = {
        "status": result.status.value,
        "reason": result.reason,
        "scenario": scenario.name,
        "controller": result.controller,
        "seed": result.seed,
        "log": str(path),
        "duration_s": result.t_end,
        "final_error": [float(v) for v in result.final_error],
        "metrics": flight_metrics(result.columns),
        "events": [{"t": e.t, "kind": e.kind, "detail": e.detail} for e in result.events],
        "counts": result.counts,
    }
    if scenario.release.enabled:
        summary["landing"] = result.landing()
    return summary


def sim_summary_text(summary: dict[str, Any]) -> str:
    """What ``hil sim`` prints of a :func:`run_sim` summary: status, recording, final error,
    Table II / III, landing, event counts."""
    from analysis.metrics import metrics_lines
    from hil.sim.flight import landing_line

    fe = summary["final_error"]
    lines = [
        f"{summary['scenario']} / {summary['controller']}: "
        f"{summary['status']} ({summary['reason']})",
        f"  recording      {summary['log']}",
        f"  final error    x {fe[0]:+.4f}  y {fe[1]:+.4f}  z {fe[2]:+.4f}  l {fe[3]:+.4f} m",
        *metrics_lines(summary["metrics"]),
    ]
    if summary.get("landing") is not None:
        lines.append(landing_line(summary["landing"]))
    counts = summary.get("counts") or {}
    if counts:
        lines.append("  events         " + ", ".join(f"{k} {n}" for k, n in sorted(counts.items())))
    return "\n".join(lines)


def run_demo(out_dir: Path, progress: Callable[[int, str], None] | None = None) -> Path:
    """Fly exp1_t1 with the three controllers and exp2_landing; write recordings and a report
    (``out_dir/report.md``, :func:`analysis.report.demo_markdown`); return the report's path.

    The folder is the demo's own: a second run replaces the recordings and the report of the
    first (their names are fixed, the report links them). Every path is checked writable
    before the first flight. ``progress`` gets the flights done and the one under way.
    """
    from analysis.report import demo_markdown
    from hil.recording import recording_path

    report_step = progress or (lambda _done, _label: None)
    paths = [
        recording_path(out_dir / f"{scenario}_{controller}.mcap", force=True)
        for scenario, controller in DEMO_FLIGHTS
    ]
    summaries: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    for done, ((scenario, controller), path) in enumerate(zip(DEMO_FLIGHTS, paths, strict=True)):
        label = f"{scenario} / {controller}"
        report_step(done, label)
        summaries.append(run_sim(scenario, controller, path, force=True))
        report_step(done + 1, label)
    elapsed_s = time.perf_counter() - t0
    paper_refs = [load_scenario(s["scenario"]).paper_ref for s in summaries]
    report = out_dir / "report.md"
    report.write_text(demo_markdown(summaries, paper_refs, elapsed_s))
    return report
