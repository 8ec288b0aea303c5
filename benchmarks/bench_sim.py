"""Simulator speed: one exp1_t1 flight against real time, the batch mode's plant steps/s, and the
machine's arithmetic limits they are bounded by.

Run: .venv/bin/python benchmarks/bench_sim.py [--flights N] [--repeat R] [--no-limits]
Prints the figures (best and median of R runs; wall time, and the flight's CPU time, which a
loaded machine inflates less); compilation happens (or is loaded from the cache) before timing.

The limits: tight numba loops of fused multiply-adds, scalar (40 independent chains, numba's
vectorisers off, in a child process) and vectorised (AVX2 over an array in L1), the throughput
of sin+cos pairs (glibc's sincos, which LLVM makes of them) and of divisions. One plant step
(RK4 of the model (7)-(9) and its hybrid checks) is ~1330 flops (issue 15's count), with 10
sin/cos pairs and 60 divisions (4 derivative evaluations of 2 pairs and 14 divisions, the
payload's position after the step, the quaternion's renormalisation): its floor in scalar code
is printed against the measured step, and against the issue's target of 1e7 steps/s on 2 cores
(200 ns per step per core).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

import numpy as np

FLOPS_PER_STEP = 1330  # issue 15's count for one RK4 step of the plant
SINGLE_TARGET_X = 1000.0  # issue 15: a single flight >= 1000x real time in-process
BATCH_TARGET = 1e7  # issue 15: batch >= 1e7 plant steps/s on 2 cores
SINCOS_PER_STEP = 10  # 2 per derivative (theta_x, theta_y) x 4, and 2 in the payload's sync
DIVS_PER_STEP = 60  # 14 per derivative x 4, 4 in the quaternion's renormalisation

_LIMITS = r"""
import math, sys, time
import numba
import numpy as np

CHAINS = 40  # independent chains: enough to cover the FMA latency of 2 pipes, also 4 wide
names = [f"a{i}" for i in range(CHAINS)]
src = "def fma(n, b, c):\n    " + " = ".join(names) + " = 1.0\n    for _ in range(n):\n"
src += "".join(f"        {a} = {a} * b + c\n" for a in names)
src += "    return " + " + ".join(names) + "\n"
exec(src)
fma = numba.njit(fastmath={"contract"})(fma)

@numba.njit(fastmath={"contract"})
def fma_array(n, b, c, acc):  # the loop vectoriser's AVX2 form (loads and stores from L1)
    for _ in range(n):
        for j in range(acc.shape[0]):
            acc[j] = acc[j] * b + c
    return acc.sum()

@numba.njit
def sincos(angles):
    s = 0.0
    for a in angles:
        s += math.sin(a) + math.cos(a)
    return s

@numba.njit
def divide(x, d):
    s = 0.0
    for v in x:
        s += d / v
    return s

def best(f, *args):
    f(*args)
    ts = []
    for _ in range(5):
        t0 = time.perf_counter(); f(*args); ts.append(time.perf_counter() - t0)
    return min(ts)

n = 1_000_000
b, c = 0.999999, 1e-7
if sys.argv[1] == "scalar":
    print(CHAINS * 2 * n / best(fma, n, b, c))  # flop/s
else:
    acc = np.ones(256)
    rate = 256 * 2 * (n // 32) / best(fma_array, n // 32, b, c, acc)
    angles = np.random.default_rng(0).uniform(-0.5, 0.5, 1_000_000)
    print(rate, best(sincos, angles) / angles.size, best(divide, angles + 2.0, 3.0) / angles.size)
"""


def machine_limits() -> tuple[float, float, float, float]:
    """(scalar FMA flop/s, vectorised FMA flop/s, s per sin+cos pair, s per division)."""
    novec = {**os.environ, "NUMBA_SLP_VECTORIZE": "0", "NUMBA_LOOP_VECTORIZE": "0"}
    run = [sys.executable, "-c", _LIMITS]
    scalar = float(subprocess.run([*run, "scalar"], capture_output=True, text=True, env=novec,
                                  check=True).stdout)  # fmt: skip
    out = subprocess.run([*run, "vector"], capture_output=True, text=True, check=True).stdout
    vector, sincos, div = (float(v) for v in out.split())
    return scalar, vector, sincos, div


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--flights", type=int, default=256, help="flights in the batch")
    parser.add_argument("--repeat", type=int, default=5, help="timed repetitions")
    parser.add_argument("--no-limits", action="store_true", help="skip the machine's limits")
    args = parser.parse_args()

    import numba

    from hil.scenario import idealised, load_scenario
    from hil.sim import simulate
    from hil.sim.batch import simulate_batch

    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    sc = load_scenario("exp1_t1")
    n_steps = round(sc.duration_s * sc.sim.plant_hz)
    for label, flown in (("as bundled: winch and rotor models", sc), ("--ideal", idealised(sc))):
        simulate(flown)  # compile / load the cache
        walls, cpus = [], []
        for _ in range(args.repeat):
            t0, c0 = time.perf_counter(), time.thread_time()
            simulate(flown)
            cpus.append(time.thread_time() - c0)
            walls.append(time.perf_counter() - t0)
        best, med = min(walls), statistics.median(walls)
        print(
            f"exp1_t1 single flight, {label} ({sc.duration_s:g} s simulated, 1 kHz plant, "
            "100 Hz control):"
        )
        verdict = "meets" if sc.duration_s / best >= SINGLE_TARGET_X else "misses"
        print(
            f"  wall best {best * 1e3:.1f} ms (median {med * 1e3:.1f})  ->  "
            f"{sc.duration_s / best:.0f}x real time (median {sc.duration_s / med:.0f}x), one core"
            f"  target >= {SINGLE_TARGET_X:.0f}x  {verdict}"
        )
        print(
            f"  cpu best {min(cpus) * 1e3:.1f} ms  ->  {sc.duration_s / min(cpus):.0f}x real "
            f"time; {min(cpus) / n_steps * 1e9:.0f} ns per plant step, the controller and "
            "recording included"
        )

    rng = np.random.default_rng(0)
    plants = [
        sc.plant.replace(
            d_alpha=tuple(float(v) * rng.uniform(0.5, 1.5) for v in sc.plant.d_alpha),
            d_p=float(sc.plant.d_p * rng.uniform(0.5, 1.5)),
        )
        for _ in range(args.flights)
    ]
    simulate_batch(sc, plants[:2])  # compile / load the cache
    rates = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        res = simulate_batch(sc, plants)
        rates.append(res.plant_steps / (time.perf_counter() - t0))
    print(
        f"batch: {args.flights} exp1_t1 flights on {numba.get_num_threads()} threads "
        f"({numba.threading_layer()} layer, {os.cpu_count()} cores): {res.plant_steps} plant steps"
    )
    verdict = "meets" if max(rates) >= BATCH_TARGET else "misses"
    print(
        f"  {max(rates):.3g} plant steps/s (median {statistics.median(rates):.3g})"
        f"  target >= {BATCH_TARGET:.0e}  {verdict}"
    )

    if args.no_limits:
        return
    scalar, vector, sincos, div = machine_limits()
    step_s = min(cpus) / n_steps
    floor_s = FLOPS_PER_STEP / scalar + SINCOS_PER_STEP * sincos + DIVS_PER_STEP * div
    print("machine limits (one core):")
    print(f"  FMA scalar {scalar / 1e9:.1f} Gflop/s, vectorised {vector / 1e9:.1f} Gflop/s")
    print(f"  sin+cos pair {sincos * 1e9:.1f} ns, division {div * 1e9:.2f} ns (throughput)")
    print(
        f"  one plant step: {FLOPS_PER_STEP} flops + {SINCOS_PER_STEP} sin/cos pairs + "
        f"{DIVS_PER_STEP} divisions >= {floor_s * 1e9:.0f} ns in scalar code "
        f"({FLOPS_PER_STEP / scalar * 1e9:.0f} + {SINCOS_PER_STEP * sincos * 1e9:.0f} + "
        f"{DIVS_PER_STEP * div * 1e9:.0f}); measured {step_s * 1e9:.0f} ns "
        f"(floor / measured {floor_s / step_s:.2f})"
    )
    print(
        f"  flops alone at the scalar FMA rate: {FLOPS_PER_STEP / scalar * 1e9:.0f} ns, at the "
        f"vectorised rate {FLOPS_PER_STEP / vector * 1e9:.0f} ns; the measured step runs at "
        f"{FLOPS_PER_STEP / step_s / scalar:.2f} of the scalar and "
        f"{FLOPS_PER_STEP / step_s / vector:.2f} of the vectorised FMA rate"
    )
    cores = os.cpu_count() or 1
    print(
        f"  1e7 steps/s on {cores} cores needs {cores / 1e7 * 1e9:.0f} ns per step per core; "
        f"the scalar floor allows {cores / floor_s:.3g} steps/s on {cores} cores"
    )


if __name__ == "__main__":
    main()
