"""Ingest speed: a 10-minute simulated flight recorded at 1 kHz (mocap model on), read back
into the canonical frame plus the Table II/III metrics; the decode rate in messages per second.

Run: .venv/bin/python benchmarks/bench_ingest.py [--minutes M]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    from dataclasses import replace

    from analysis.ingest import load_flight
    from analysis.metrics import flight_metrics
    from hil.recording import write_flight
    from hil.scenario import load_scenario
    from hil.sim import simulate

    sc = load_scenario("sim1_group2")
    sc = replace(
        sc,
        duration_s=args.minutes * 60.0,
        sim=replace(sc.sim, record_hz=1000.0),
        sensor=replace(sc.sensor, enabled=True),
    )
    result = simulate(sc)
    columns = result.columns
    n = len(columns["t"])
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "long.mcap"
        t0 = time.perf_counter()
        write_flight(path, columns, result.events, {"scenario": sc.name})
        t_write = time.perf_counter() - t0
        size_mb = path.stat().st_size / 1e6
        from hil.recording import available_topics

        n_topics = len([t for t in available_topics(path) if t != "/hil/events"])
        n_messages = n * n_topics
        best = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            flight = load_flight(path)
            metrics = flight_metrics(flight.frame)
            best = min(best, time.perf_counter() - t0)
    print(
        f"{args.minutes:g} min of sim1_group2 at 1 kHz: {n} rows x {n_topics} topics = "
        f"{n_messages} messages, {size_mb:.1f} MB (written in {t_write:.2f} s)"
    )
    print(f"ingest + metrics: {best:.2f} s (best of {args.repeat}; target < 5 s)")
    print(f"decode rate: {n_messages / best:.3g} messages/s")
    assert len(metrics) == 12


if __name__ == "__main__":
    main()
