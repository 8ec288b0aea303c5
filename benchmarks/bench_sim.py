"""Simulator speed: one exp1_t1 flight against real time, and the batch mode's plant steps/s.

Run: .venv/bin/python benchmarks/bench_sim.py [--flights N] [--repeat R]
Prints the figures; compilation happens (or is loaded from the cache) before timing.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--flights", type=int, default=256, help="flights in the batch")
    parser.add_argument("--repeat", type=int, default=5, help="timed repetitions (best is kept)")
    args = parser.parse_args()

    import numba

    from hil.scenario import load_scenario
    from hil.sim import simulate
    from hil.sim.batch import simulate_batch

    sc = load_scenario("exp1_t1")
    simulate(sc)  # compile / load the cache
    best = min(_timed(lambda: simulate(sc)) for _ in range(args.repeat))
    print(f"exp1_t1 single flight ({sc.duration_s:g} s simulated, 1 kHz plant, 100 Hz control):")
    print(f"  wall {best * 1e3:.1f} ms  ->  {sc.duration_s / best:.0f}x real time (one core)")

    rng = np.random.default_rng(0)
    plants = [
        sc.plant.replace(
            d_alpha=tuple(float(v) * rng.uniform(0.5, 1.5) for v in sc.plant.d_alpha),
            d_p=float(sc.plant.d_p * rng.uniform(0.5, 1.5)),
        )
        for _ in range(args.flights)
    ]
    simulate_batch(sc, plants[:2])  # compile / load the cache
    steps = 0
    best_b = float("inf")
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        res = simulate_batch(sc, plants)
        dt = time.perf_counter() - t0
        if dt < best_b:
            best_b, steps = dt, res.plant_steps
    print(
        f"batch: {args.flights} exp1_t1 flights on {numba.get_num_threads()} threads "
        f"({os.cpu_count()} cores): {steps} plant steps in {best_b:.2f} s"
    )
    print(f"  {steps / best_b:.3g} plant steps/s")


def _timed(fn) -> float:  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
