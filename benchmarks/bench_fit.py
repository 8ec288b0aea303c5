"""Offline resistance fit speed and accuracy on a 60 s flight recorded at 1 kHz.

sim1_group2 lengthened to 60 s, motion-capture model on (0.5 mm per marker), recorded at 1 kHz
(60,001 rows), fitted with the defaults (instrumental variables, Huber, 400 bootstrap replicates).
The noise-free state columns of the same flight are fitted too: there every 1 kHz row is a
sample, the heavier case.

Run: .venv/bin/python benchmarks/bench_fit.py [--repeat R]
Prints the best fit time of R and the recovered coefficients against the scenario's plant.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=3, help="timed repetitions (best is kept)")
    args = parser.parse_args()

    import numpy as np
    import polars as pl

    from analysis.fit import COEFFICIENTS, FitResult, fit_resistance
    from hil.recording.schema import MEASUREMENT_COLUMNS
    from hil.scenario import load_scenario
    from hil.sim import simulate

    base = load_scenario("sim1_group2")
    sc = replace(
        base,
        duration_s=60.0,
        sensor=replace(base.sensor, enabled=True),
        sim=replace(base.sim, record_hz=1000.0),
    )
    t0 = time.perf_counter()
    res = simulate(sc)
    print(
        f"simulated {sc.name} for {sc.duration_s:g} s: {res.status.value} in "
        f"{time.perf_counter() - t0:.1f} s"
    )
    frame = pl.DataFrame(res.columns)
    truth = dict(zip(COEFFICIENTS, (*sc.plant.d_alpha, sc.plant.d_p), strict=True))

    cases = {
        "markers (noisy, 100 Hz frames)": frame,
        "state (noise-free, 1 kHz)": frame.drop(list(MEASUREMENT_COLUMNS)),
    }
    for label, data in cases.items():
        best = float("inf")
        fit: FitResult | None = None
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            fit = fit_resistance(data, sc.model, rng=np.random.default_rng(0))
            best = min(best, time.perf_counter() - t0)
        assert fit is not None
        print(
            f"\n{label}: {data.height} rows, {fit.n_samples} samples, "
            f"fit {best:.3f} s (best of {args.repeat}; target < 2 s)"
        )
        print(f"  {fit.ci_method}; condition number {fit.condition_number:.1f}")
        print(f"  {'coef':5} {'fit':>8} {'truth':>7} {'error':>8}  {'95 % interval':>19}  excited")
        for k in COEFFICIENTS:
            lo, hi = fit.ci95[k]
            err = 100.0 * (fit.coefficients[k] / truth[k] - 1.0)
            print(
                f"  {k:5} {fit.coefficients[k]:8.4f} {truth[k]:7.3f} {err:+7.2f}%  "
                f"[{lo:7.4f}, {hi:7.4f}]  {fit.excited[k]}"
            )


if __name__ == "__main__":
    main()
