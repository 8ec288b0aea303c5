"""Bench timing in real time: exp2_landing over the bus for 60 s (the landing, then hover).

Run: .venv/bin/python benchmarks/bench_latency.py [--duration 60] [--no-rt] [--tls | --compare]
     [--runs N]
Prints the latency from the emulator's publication of a mocap frame to the PX4 setpoint that
answers it arriving back in the emulator (p50, p99, max, over every frame), the share of 1 kHz
plant steps that started more than one period late, the plant step's cost, and the scheduler
the processes ran with. Targets (issue): p99 <= 2 ms, deadline misses <= 0.1 %.
``--tls`` flies on the secured bus (mTLS with a throw-away bench CA, the roles' ACL, signed
MAVLink); ``--compare`` flies plain, then secured, and prints the cost of TLS. ``--runs N``
flies N times and counts the runs that meet both targets (the issue asks for 8 of 10), then
prints the machine's own floor beside them (``bench_machine_floor.py``, 20 s per case).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

P99_TARGET_MS = 2.0
LATE_TARGET = 0.001  # share of plant steps more than one period late


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=60.0, help="flight time (s)")
    parser.add_argument(
        "--no-rt", action="store_true", help="leave every process at the default scheduler"
    )
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--tls", action="store_true", help="the secured bus (mTLS, ACL, signing)")
    mode.add_argument("--compare", action="store_true", help="plain, then secured")
    parser.add_argument("--runs", type=int, default=1, help="flights, counted against the targets")
    args = parser.parse_args()
    if args.runs > 1:
        repeated(args)
        return
    runs = [False, True] if args.compare else [args.tls]
    results = [fly(args, secured) for secured in runs]
    if args.compare and all(r for r in results):
        plain, tls = results
        print(
            "TLS cost (secured - plain): "
            f"p50 {tls['latency_p50_ms'] - plain['latency_p50_ms']:+.2f} ms, "
            f"p99 {tls['latency_p99_ms'] - plain['latency_p99_ms']:+.2f} ms"
        )


def repeated(args: argparse.Namespace) -> None:
    """``--runs``: each flight's p99 and late share, the runs meeting both targets, the floor."""
    rows = []
    for k in range(args.runs):
        print(f"run {k + 1} of {args.runs}", flush=True)
        rows.append(fly(args, args.tls))
    print(
        f"\n{args.runs} runs of {args.duration:g} s"
        f" (p99 target <= {P99_TARGET_MS} ms, late <= 0.1 %):"
    )
    met = 0
    for k, r in enumerate(rows, 1):
        if not r:
            print(f"  run {k}: no timing")
            continue
        ok = r["latency_p99_ms"] <= P99_TARGET_MS and r["deadline_miss_ratio"] <= LATE_TARGET
        met += ok
        print(
            f"  run {k}: p99 {r['latency_p99_ms']:.2f} ms, late {r['deadline_miss_ratio']:.3%}"
            f"{'  meets both' if ok else ''}"
        )
    p99s = sorted(r["latency_p99_ms"] for r in rows if r)
    lates = sorted(r["deadline_miss_ratio"] for r in rows if r)
    if p99s:
        print(
            f"  p99 {p99s[0]:.2f}-{p99s[-1]:.2f} ms, late {lates[0]:.3%}-{lates[-1]:.3%};"
            f" runs meeting both targets: {met} of {args.runs} (target: 8 of 10)"
        )
    print("the machine's floor (bench_machine_floor.py --seconds 20):", flush=True)
    floor = Path(__file__).with_name("bench_machine_floor.py")
    subprocess.run([sys.executable, str(floor), "--seconds", "20"], check=False)


def fly(args: argparse.Namespace, secured: bool) -> dict[str, float]:
    from hil.bench import BenchOptions, BenchProfile, run_bench

    text = Path("scenarios/exp2_landing.toml").read_text()
    text = text.replace("duration_s = 15.0", f"duration_s = {args.duration:g}")
    work = Path(tempfile.mkdtemp(prefix="bench-latency-"))
    scenario = work / "exp2_landing_long.toml"
    scenario.write_text(text)
    profile = BenchProfile()
    if secured:
        from hil.bus.security import generate_keys

        generate_keys(work / "keys")
        profile = BenchProfile(security="mtls", keys=str(work / "keys"))
    result = run_bench(
        scenario,
        BenchOptions(
            lockstep=False,
            out=work / "flight.mcap",
            realtime_priority=not args.no_rt,
            profile=profile,
        ),
    )
    timing = result.get("timing", {})
    logs = Path(result["run_dir"])
    schedulers = sorted(
        {
            line.split("scheduler: ", 1)[1].strip()
            for f in logs.glob("*.log")
            for line in f.read_text().splitlines()
            if "scheduler: " in line
        }
    )
    bus = "secured bus (mTLS, ACL, signed MAVLink)" if secured else "plain bus"
    print(f"exp2_landing, {args.duration:g} s in real time on {os.cpu_count()} cores, {bus}")
    print(f"  status {result['status']} {result['reason']}".rstrip())
    print(f"  landing {json.dumps(result['landing'])}")
    if not timing:
        print("  no timing (the emulator did not finish the flight)")
        return {}
    print(
        "  mocap frame -> PX4 setpoint back in the emulator:"
        f" p50 {timing['latency_p50_ms']:.2f} ms,"
        f" p99 {timing['latency_p99_ms']:.2f} ms, max {timing['latency_max_ms']:.2f} ms"
        f" over {timing['samples']:.0f} frames (target p99 <= 2 ms)"
    )
    print(
        f"  1 kHz plant steps more than one period late: {timing['deadline_miss_ratio']:.3%}"
        f" of {timing['steps']:.0f} (target <= 0.1 %), in {timing['stalls']:.0f} runs;"
        f" start lateness p99 {timing['lateness_p99_ms']:.2f} ms,"
        f" max {timing['lateness_max_ms']:.2f} ms"
    )
    print(
        f"  plant step cost: mean {timing['step_cost_mean_us']:.0f} us,"
        f" p99 {timing['step_cost_p99_us']:.0f} us"
    )
    print(f"  schedulers: {', '.join(schedulers) or 'default'}")
    print(f"  idle CPUs: {timing.get('cpu_wakeup', 'default')}")
    return {k: float(v) for k, v in timing.items() if isinstance(v, int | float)}


if __name__ == "__main__":
    main()
