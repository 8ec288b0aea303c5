"""The lockstep bench's whole run against real time: ``hil bench exp2_landing`` (15 s of flight)
timed in its phases, against issue 15's targets (whole run >= 3x real time, start-up <= 2 s,
flight >= 4x, shutdown <= 0.5 s).

Start-up runs from the call to the ``flight_start`` event on the runner's bus (the router, the
emulator, the drivers and the controller started and active, the preflight settle); the flight
to ``flight_end``; shutdown from there until the run returns (the processes stopped, the
recording closed and read back for the metrics).

Each run's start-up is also split at the moments the process logs and ready files record
(wall clock, from the call): the router ready, the emulator ready (its plant loaded, its
endpoints announced), every driver active (the PX4's arming and OFFBOARD take PX4's 1 s of
setpoint proof of life), then the preflight's settle. The shutdown's share that reads the
recording back for the metrics is timed by reading it again.

Run: .venv/bin/python benchmarks/bench_lockstep.py [--runs N] [--scenario NAME]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any


def timed_run(scenario: str, out: Path) -> dict[str, Any]:
    """One lockstep run: its phases' wall times (s) and its status."""
    from hil.bench import BenchOptions, run_bench
    from hil.bus import Bus, Received, keys

    marks: dict[str, float] = {}
    subscriptions = []

    def on_event(received: Received) -> None:
        kind = str(received.msg.kind)
        if kind in ("flight_start", "flight_end") and kind not in marks:
            marks[kind] = time.perf_counter()

    def on_bus(bus: Bus) -> None:
        subscriptions.append(bus.subscribe(keys.EVENTS, on_event))

    wall_started = time.time()
    started = time.perf_counter()
    result = run_bench(scenario, BenchOptions(lockstep=True, out=out, force=True), on_bus=on_bus)
    ended = time.perf_counter()
    if "flight_start" not in marks or "flight_end" not in marks:
        raise SystemExit(f"{scenario}: no flight_start / flight_end seen ({result['status']})")
    from hil.recording import read_flight

    t_read = time.perf_counter()
    read_flight(out)
    read_back = time.perf_counter() - t_read
    run_dir = Path(result["run_dir"])
    active = [_stamp(line) for line in _log_lines(run_dir) if ": active: " in line]
    return {
        "status": result["status"],
        "reason": result["reason"],
        "router_ready": (run_dir / "router.json").stat().st_mtime - wall_started,
        "emulator_ready": (run_dir / "emulator.json").stat().st_mtime - wall_started,
        "drivers_active": max(active) - wall_started,
        "read_back": read_back,
        "total": ended - started,
        "startup": marks["flight_start"] - started,
        "flight": marks["flight_end"] - marks["flight_start"],
        "shutdown": ended - marks["flight_end"],
    }


def _log_lines(run_dir: Path) -> list[str]:
    return [line for log in sorted(run_dir.glob("*.log")) for line in log.read_text().splitlines()]


def _stamp(line: str) -> float:
    """The wall time (s since the epoch) of a node's log line, stamped HH:MM:SS.mmm today."""
    import datetime

    hms = datetime.datetime.strptime(line.split(" ", 1)[0], "%H:%M:%S.%f").time()
    return datetime.datetime.combine(datetime.date.today(), hms).timestamp()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--scenario", default="exp2_landing")
    args = parser.parse_args()
    from hil.scenario import load_scenario

    duration_s = load_scenario(args.scenario).duration_s
    out = Path(tempfile.mkdtemp()) / "lockstep.mcap"
    runs = []
    for k in range(args.runs):
        run = timed_run(args.scenario, out)
        runs.append(run)
        if run["status"] != "COMPLETE":
            print(f"run {k + 1}: {run['status']}: {run['reason']}")
        print(
            f"run {k + 1}: {run['status']}, total {run['total']:.2f} s "
            f"({duration_s / run['total']:.2f}x real time): start-up {run['startup']:.2f} s, "
            f"flight {run['flight']:.2f} s ({duration_s / run['flight']:.2f}x), "
            f"shutdown {run['shutdown']:.2f} s"
        )
        print(
            f"  start-up: router ready {run['router_ready']:.2f} s, emulator ready "
            f"{run['emulator_ready']:.2f} s, every driver active {run['drivers_active']:.2f} s, "
            f"flight_start {run['startup']:.2f} s; shutdown: of it reading the recording back "
            f"{run['read_back']:.2f} s"
        )

    def median(key: str) -> float:
        return statistics.median(r[key] for r in runs)

    print(f"\n{args.scenario}, {duration_s:g} s of flight, lockstep, median of {len(runs)} runs:")
    rows = [
        ("whole run", f"{duration_s / median('total'):.2f}x real time", ">= 3x"),
        ("start-up", f"{median('startup'):.2f} s", "<= 2 s"),
        ("flight", f"{duration_s / median('flight'):.2f}x real time", ">= 4x"),
        ("shutdown", f"{median('shutdown'):.2f} s", "<= 0.5 s"),
    ]
    for name, value, target in rows:
        print(f"  {name:10s} {value:18s} target {target}")


if __name__ == "__main__":
    main()
