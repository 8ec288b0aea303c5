"""What this machine's scheduler allows a 1 kHz loop, without the bench: the floor under
``bench_latency.py``'s deadline-miss figure.

Run: .venv/bin/python benchmarks/bench_machine_floor.py [--seconds 30] [--work-us 150]

A loop with the emulator's real-time settings (SCHED_FIFO 60 alone on the emulator's CPU,
the PM QoS wake-up request, the same sleep-then-poll wait) does ``--work-us`` of busy work per
1 ms period, twice: with the other CPUs idle, then with a process keeping them 50 % busy in
4 ms bursts (about the bench's load). Prints the share of periods that started more than one
period late, how many separate stalls caused them, the longest, and at which millisecond of
each 100 ms the stalls began (a fixed phase points at the host's scheduler, not at the loop).
"""

from __future__ import annotations

import argparse
import os
import select
import socket
import subprocess
import sys
import time
from collections import Counter

import numpy as np

from hil.bench.realtime import RT_PRIORITY, cpu_plan, cpu_wakeup_latency
from hil.emulator.plant import SPIN_S

PERIOD_NS = 1_000_000


# 50 % busy in 4 ms bursts on the given CPUs from a given time on (a stand-in for the bench's
# other processes); a bare interpreter, started before this process turns SCHED_FIFO.
LOAD = """
import os, sys, time
os.sched_setaffinity(0, {int(c) for c in sys.argv[1].split(",")})
begin, end = float(sys.argv[2]), float(sys.argv[3])
while time.monotonic() < begin:
    time.sleep(0.01)
while time.monotonic() < end:
    burst = time.monotonic()
    while time.monotonic() - burst < 0.004:
        pass
    time.sleep(0.004)
"""


def loop(seconds: float, work_us: float) -> np.ndarray:
    """Lateness (ms) of each period's start, under the emulator's settings."""
    n = round(seconds * 1000)
    wait_on = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # select() on a quiet socket
    wait_on.bind(("127.0.0.1", 0))
    lateness = np.zeros(n)
    start = time.monotonic_ns()
    for k in range(n):
        due = start + k * PERIOD_NS
        while (now := time.monotonic_ns()) < due:
            select.select([wait_on], [], [], max(0.0, (due - now) / 1e9 - SPIN_S))
        lateness[k] = (now - due) / 1e6
        busy = time.monotonic_ns()
        while time.monotonic_ns() - busy < work_us * 1000:
            pass
    wait_on.close()
    return lateness


def report(label: str, lateness: np.ndarray) -> None:
    missed = lateness > 1.0
    starts = np.flatnonzero(missed & ~np.concatenate([[False], missed[:-1]]))
    phases = Counter(int(i % 100) for i in starts).most_common(3)
    print(
        f"  {label}: {missed.mean():.3%} of {lateness.size} periods late, in {starts.size} stalls,"
        f" longest {lateness.max():.2f} ms; stalls began at ms (of 100) {phases}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--work-us", type=float, default=150.0, help="busy work per period")
    args = parser.parse_args()

    allowed = set(os.sched_getaffinity(0))
    own = cpu_plan("emulator", allowed)
    others = cpu_plan("runner", allowed)
    load = None
    if others != own:
        begin = time.monotonic() + args.seconds + 2.0  # after the idle run
        load = subprocess.Popen(
            [
                sys.executable,
                "-c",
                LOAD,
                ",".join(str(c) for c in sorted(others)),
                str(begin),
                str(begin + args.seconds + 2.0),
            ]
        )
    os.sched_setaffinity(0, own)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(RT_PRIORITY["emulator"]))
        scheduler = f"SCHED_FIFO {RT_PRIORITY['emulator']}"
    except OSError as exc:
        scheduler = f"SCHED_OTHER (SCHED_FIFO refused: {exc.strerror})"
    try:
        with cpu_wakeup_latency() as wakeup:
            print(
                f"1 kHz loop, {args.work_us:g} us of work per period, {scheduler} on CPU"
                f" {sorted(own)}, idle CPUs: {wakeup}"
            )
            report("other CPUs idle", loop(args.seconds, args.work_us))
            if load is None:
                print("  (one CPU only: no loaded run)")
                return
            while time.monotonic() < begin + 0.5:
                time.sleep(0.05)
            report(f"CPU {sorted(others)} 50 % busy", loop(args.seconds, args.work_us))
    finally:
        if load is not None:
            load.terminate()
            load.wait()


if __name__ == "__main__":
    main()
