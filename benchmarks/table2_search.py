"""Searches the values the paper does not give for a set that brings every Table II entry of
Exp I-T1 (payload swing, deg) within 30 % of the paper's, for the adaptive controller and the PD
and LQR baselines at once.

Run: .venv/bin/python benchmarks/table2_search.py [--samples N] [--refine M] [--seed S]
[--noise-seeds K] [--split-xy] [--json] (about 4 minutes with the defaults on 2 cores).

What it computes. Each sample is one set of the unknown values below, drawn uniformly in its
range (a seeded ``numpy.random.Generator``), written into ``scenarios/exp1_t1.toml``'s tables
and flown by all three controllers (:func:`hil.sim.batch.fly_batch`, the motion-capture noise
of seed 0, or of seeds 0..K-1 with ``--noise-seeds K``). Its score is the worst
``|value / paper - 1|`` over the 12 entries of Table II (and over the noise seeds); a sample
with a flight that does not end COMPLETE scores infinity. After the
random phase a local refinement perturbs the best set (Gaussian steps in the ranges scaled to
[0, 1], the step shrinking when a round brings no gain). Reported: the best set, its 12 ratios,
whether all are within 30 %; the best per controller and per group of controllers when each may
have its own set (a group that reaches 30 % alone while all three cannot is a conflict between
controllers); the lowest and highest ratio each entry reached; the best set re-flown with other
noise seeds; and a one-at-a-time sensitivity of the PD and LQR peaks from the best set (each
value moved to the ends of its range).

Always on: the MX-64 winch model, the rotor model and the motion-capture model (the paper flew
real hardware). The attitude gains, the cable-axis drag d_alpha[3], the masses, the PX4
mapping (u_h = 0.56) and the controllers' gains stay as the scenario has them. The ranges:

- d_p 0-0.3 N s/m (payload drag): the air drag of a 0.1 kg ball a few cm across is about
  0.003 N s/m at 1 m/s (rho Cd A v); the upper bound leaves room for the cable's drag and the
  rotor downwash the payload hangs in.
- d_xy, d_z 0.05-0.6 N s/m (vehicle drag d_alpha[0:2] and d_alpha[2]): linear (rotor-induced)
  drag of quadrotors of 1-2 kg is measured at 0.1-0.5 N s/m; x and y share one value (the
  F450 X-frame is symmetric in x and y and flies at yaw 0).
- winch inertia 0.5e-3-6e-3 kg m^2 at the output shaft: the estimate 3.4e-3 (a ~0.86 g cm^2
  rotor through the 200:1 gear) uncertain by a factor of about 2 either way.
- winch Coulomb friction 0-6e-3 N m and viscous friction 0-1e-3 N m s/rad at the output
  shaft: from none to three (five) times the choices 2e-3 (2e-4), still small against the
  payload's 0.015 N m of weight torque on the 15 mm spool.
- thrust_curve 0-1: the motors' thrust between linear and quadratic in the output (the whole
  physical range of PX4's model form); px4_thrust_model 0-1: PX4's THR_MDL_FAC, default 0,
  which a user may have tuned anywhere in its range.
- motor_tau 0.015-0.08 s: the spin-up time constant of 9-10 inch propellers on 900-1000 kV
  motors, from small fast props to large slow ones with a slow ESC filter.
- rate_loop off/on: whether PX4's rate loop sits between the torque of (19) and the motors
  (the paper sends body-rate setpoints, so "on" is its setup; "off" is the idealised one).
- latency 5-60 ms: Qualisys processing (~3-5 ms) plus the link to the Pi and from the Pi to
  PX4 over MAVLink (Wi-Fi and a serial link at 50-100 Hz can add tens of ms). The simulator
  reads frames at the 100 Hz control ticks, so latency acts in whole frame periods.
- noise 0.05-1 mm per marker: Qualisys rigid-body residuals in a lab volume.
- rate_filter 5-50 ms: the time constant of the velocity filter, from barely smoothed to a
  filter still faster than the swing (period 1.7-1.9 s).
- rate_hz 100 or 200 Hz: common Qualisys streaming rates (both divide the 1 kHz plant step).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import sys
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

PAPER_TABLE_II: dict[str, tuple[float, float, float, float]] = {  # Exp I-T1, deg
    "adaptive": (8.5652, 8.4102, 2.4279, 2.3591),
    "lqr": (23.6697, 25.2789, 5.8479, 6.4155),
    "pd": (27.5882, 30.3067, 8.4733, 8.7156),
}
CONTROLLERS = tuple(PAPER_TABLE_II)
SWING_KEYS = ("theta_x_max_deg", "theta_y_max_deg", "theta_x_rms_deg", "theta_y_rms_deg")
PAPER = np.array([PAPER_TABLE_II[c] for c in CONTROLLERS])  # (3, 4)
WITHIN = 0.30
GROUPS: dict[str, tuple[str, ...]] = {
    "adaptive": ("adaptive",),
    "lqr": ("lqr",),
    "pd": ("pd",),
    "lqr+pd": ("lqr", "pd"),
    "all three": CONTROLLERS,
}
SENSOR_RATES = (100.0, 200.0)


@dataclass(frozen=True)
class Param:
    """One unknown value and its range; ``kind`` "bool" and "rate" read u in [0, 1] as a
    choice (on from 0.5; the sensor rate of SENSOR_RATES)."""

    name: str
    low: float
    high: float
    unit: str
    kind: str = "float"

    def value(self, u: float) -> float | bool:
        if self.kind == "bool":
            return bool(u >= 0.5)
        if self.kind == "rate":
            return SENSOR_RATES[min(int(u * len(SENSOR_RATES)), len(SENSOR_RATES) - 1)]
        return self.low + u * (self.high - self.low)


def search_space(split_xy: bool = False) -> tuple[Param, ...]:
    """The values searched, in the module doc's ranges (d_y apart from d_x with ``split_xy``)."""
    drag = [Param("d_x", 0.05, 0.6, "N s/m"), Param("d_y", 0.05, 0.6, "N s/m")]
    return (
        Param("d_p", 0.0, 0.3, "N s/m"),
        *(drag if split_xy else [Param("d_xy", 0.05, 0.6, "N s/m")]),
        Param("d_z", 0.05, 0.6, "N s/m"),
        Param("winch_inertia", 0.5e-3, 6e-3, "kg m^2"),
        Param("winch_coulomb", 0.0, 6e-3, "N m"),
        Param("winch_viscous", 0.0, 1e-3, "N m s/rad"),
        Param("thrust_curve", 0.0, 1.0, ""),
        Param("px4_thrust_model", 0.0, 1.0, ""),
        Param("motor_tau_s", 0.015, 0.08, "s"),
        Param("rate_loop", 0.0, 1.0, "", "bool"),
        Param("latency_s", 0.005, 0.06, "s"),
        Param("noise_std_m", 0.05e-3, 1e-3, "m"),
        Param("rate_filter_s", 0.005, 0.05, "s"),
        Param("rate_hz", 100.0, 200.0, "Hz", "rate"),
    )


def values_of(space: tuple[Param, ...], u: np.ndarray) -> dict[str, float | bool]:
    """The named values of a point u in [0, 1]^len(space)."""
    return {p.name: p.value(float(x)) for p, x in zip(space, u, strict=True)}


def scenario_of(base_raw: dict[str, Any], v: dict[str, float | bool]) -> Any:
    """Exp I-T1 with the values ``v`` in its tables (winch, rotors and sensor models on)."""
    from hil.scenario.loader import scenario_from_dict

    raw = copy.deepcopy(base_raw)
    d_x = v.get("d_xy", v.get("d_x"))
    d_y = v.get("d_xy", v.get("d_y"))
    raw["plant"]["d_p"] = v["d_p"]
    raw["plant"]["d_alpha"] = [d_x, d_y, v["d_z"], raw["plant"]["d_alpha"][3]]
    raw["winch"] = {
        "enabled": True,
        "inertia": v["winch_inertia"],
        "coulomb_friction": v["winch_coulomb"],
        "viscous_friction": v["winch_viscous"],
    }
    raw["rotors"] = {
        "enabled": True,
        "thrust_curve": v["thrust_curve"],
        "px4_thrust_model": v["px4_thrust_model"],
        "motor_tau_s": v["motor_tau_s"],
        "rate_loop": v["rate_loop"],
    }
    raw.setdefault("sensor", {}).update(
        enabled=True,
        latency_s=v["latency_s"],
        noise_std_m=v["noise_std_m"],
        rate_filter_s=v["rate_filter_s"],
        rate_hz=v["rate_hz"],
    )
    return scenario_from_dict(raw, "exp1_t1-search")


def ratios_of(outcomes: list[Any]) -> np.ndarray:
    """(3, 4) value / paper per controller (CONTROLLERS order) and entry; NaN for a controller
    whose flight did not end COMPLETE."""
    from hil.sim import RunStatus

    out = np.full((len(CONTROLLERS), len(SWING_KEYS)), np.nan)
    for i, o in enumerate(outcomes):
        if o.status is RunStatus.COMPLETE:
            out[i] = [o.metrics[k] for k in SWING_KEYS]
    return out / PAPER


def score(ratios: np.ndarray, rows: tuple[int, ...] | None = None) -> float:
    """The worst |ratio - 1| over the entries of ``rows`` (default all); inf if one is NaN
    (a flight that did not end COMPLETE)."""
    r = ratios if rows is None else ratios[list(rows)]
    return math.inf if np.isnan(r).any() else float(np.max(np.abs(r - 1.0)))


def fly(
    base_raw: dict[str, Any],
    space: tuple[Param, ...],
    points: np.ndarray,
    noise_seeds: tuple[int, ...] = (0,),
) -> tuple[np.ndarray, list[list[str]]]:
    """Every point flown by the three controllers with each motion-capture noise seed, in one
    batch: the (n, 3, 4) ratios, each entry the one of the seed farthest from the paper's (NaN
    if a flight failed; so the score is the worst over the seeds), and each point's flight
    ends ("COMPLETE" or "STATUS: reason")."""
    from hil.sim import RunStatus
    from hil.sim.batch import fly_batch

    n_c, n_s = len(CONTROLLERS), len(noise_seeds)
    k = n_c * n_s  # flights per point: seed-major, then CONTROLLERS
    scenarios = []
    for u in points:
        scenarios += [scenario_of(base_raw, values_of(space, u))] * k
    controllers = list(CONTROLLERS) * n_s * len(points)
    seeds = [s for _ in points for s in noise_seeds for _ in CONTROLLERS]
    out = fly_batch(scenarios, controllers, seeds)
    ends = [
        "COMPLETE" if o.status is RunStatus.COMPLETE else f"{o.status.value}: {o.reason}"
        for o in out
    ]
    ratios = []
    for i in range(len(points)):
        first = i * k
        per_seed = np.stack(
            [ratios_of(out[first + s * n_c : first + (s + 1) * n_c]) for s in range(n_s)]
        )  # (seeds, 3, 4)
        dev = np.abs(per_seed - 1.0)
        farthest = np.argmax(np.where(np.isnan(dev), -1.0, dev), axis=0)
        worst = np.take_along_axis(per_seed, farthest[None], axis=0)[0]
        worst[np.isnan(per_seed).any(axis=0)] = np.nan
        ratios.append(worst)
    return np.stack(ratios), [ends[i * k : (i + 1) * k] for i in range(len(points))]


def search(
    base_raw: dict[str, Any],
    space: tuple[Param, ...],
    n_random: int,
    n_refine: int,
    seed: int,
    noise_seeds: tuple[int, ...] = (0,),
    chunk: int = 100,
) -> tuple[np.ndarray, np.ndarray, list[list[str]]]:
    """Random points, then rounds of Gaussian steps around the best so far (sigma 0.15 of each
    range, times 0.6 after a round without gain); returns points, ratios and flight ends."""
    rng = np.random.default_rng(seed)
    points: list[np.ndarray] = []
    ratios: list[np.ndarray] = []
    ends: list[list[str]] = []
    scores: list[float] = []
    t0 = time.perf_counter()

    def run(batch: np.ndarray, phase: str) -> None:
        r, e = fly(base_raw, space, batch, noise_seeds)
        points.extend(batch)
        ratios.extend(r)
        ends.extend(e)
        scores.extend(score(x) for x in r)
        print(
            f"{phase}: {len(points)} samples, {time.perf_counter() - t0:.0f} s, best worst "
            f"|ratio - 1| {min(scores):.3f}, {sum(map(math.isinf, scores))} with a failed flight",
            file=sys.stderr,
            flush=True,
        )

    for start in range(0, n_random, chunk):
        run(rng.random((min(chunk, n_random - start), len(space))), "random")
    sigma, done, per_round = 0.15, 0, 25
    while done < n_refine:
        before = min(scores)
        centre = points[int(np.argmin(scores))]
        m = min(per_round, n_refine - done)
        run(np.clip(centre + sigma * rng.standard_normal((m, len(space))), 0.0, 1.0), "refine")
        done += m
        if min(scores) >= before:
            sigma *= 0.6
    return np.stack(points), np.stack(ratios), ends


def best_per_group(ratios: np.ndarray) -> dict[str, tuple[float, int]]:
    """For each group of controllers: the lowest worst |ratio - 1| over the samples when only
    that group's flights count, and the sample that has it."""
    out = {}
    for name, group in GROUPS.items():
        rows = tuple(CONTROLLERS.index(c) for c in group)
        scores = np.array([score(r, rows) for r in ratios])
        i = int(np.argmin(scores))
        out[name] = (float(scores[i]), i)
    return out


def failure_by_half(space: tuple[Param, ...], points: np.ndarray, failed: np.ndarray) -> list:
    """Per value: the share of samples with a failed flight in the lower and the upper half of
    its range (the random and refinement samples together)."""
    rows = []
    for j, p in enumerate(space):
        low = points[:, j] < 0.5
        share = [float(failed[m].mean()) if m.any() else math.nan for m in (low, ~low)]
        rows.append((p.name, share[0], share[1]))
    return sorted(rows, key=lambda r: -abs(r[2] - r[1]))


def entry_ranges(ok: np.ndarray) -> dict[str, dict[str, list[float]]]:
    """Per controller: the lowest and highest ratio of each entry over the samples ``ok``
    (all three flights completed), and of theta_y max / theta_x max against the paper's."""
    out: dict[str, dict[str, list[float]]] = {}
    if not len(ok):
        return out
    for i, c in enumerate(CONTROLLERS):
        out[c] = {k: [float(ok[:, i, j].min()), float(ok[:, i, j].max())]
                  for j, k in enumerate(SWING_KEYS)}  # fmt: skip
        y_over_x = ok[:, i, 1] * PAPER[i, 1] / (ok[:, i, 0] * PAPER[i, 0])
        out[c]["y_over_x_max"] = [float(y_over_x.min()), float(y_over_x.max())]
    return out


def _largest(*changes: float) -> float:
    """The largest |change| of those known (NaN: a flight of the pair did not complete)."""
    known = [abs(c) for c in changes if math.isfinite(c)]
    return max(known) if known else math.nan


def sensitivity(
    base_raw: dict[str, Any], space: tuple[Param, ...], centre: np.ndarray
) -> tuple[dict[str, float], list[dict[str, Any]]]:
    """Each value moved alone to both ends of its range from ``centre``: the LQR and PD peaks
    (mean of theta_x and theta_y max, deg; NaN: the flight failed), the largest change from
    the centre's peaks (over both ends and both baselines, of the flights that completed)
    first."""
    points = [centre]
    for j in range(len(space)):
        for end in (0.0, 1.0):
            u = centre.copy()
            u[j] = end
            points.append(u)
    r, _ = fly(base_raw, space, np.stack(points))
    peak = (r[:, :, 0:2] * PAPER[None, :, 0:2]).mean(axis=2)  # (n, 3) deg
    lqr, pd = CONTROLLERS.index("lqr"), CONTROLLERS.index("pd")
    rows = []
    for j, p in enumerate(space):
        lo, hi = peak[1 + 2 * j], peak[2 + 2 * j]
        rows.append(
            {
                "param": p.name,
                "low": p.value(0.0),
                "high": p.value(1.0),
                "lqr_peak": [float(lo[lqr]), float(hi[lqr])],
                "pd_peak": [float(lo[pd]), float(hi[pd])],
                "change": _largest(*(end[c] - peak[0, c] for end in (lo, hi) for c in (lqr, pd))),
            }
        )
    rows.sort(key=lambda row: -row["change"] if math.isfinite(row["change"]) else math.inf)
    return {"lqr_peak": float(peak[0, lqr]), "pd_peak": float(peak[0, pd])}, rows


def run_search(
    n_random: int, n_refine: int, seed: int, split_xy: bool = False, n_noise: int = 1
) -> dict[str, Any]:
    """The whole computation of the module doc (each sample scored over the motion-capture
    noise seeds 0..n_noise-1); returns the report as a JSON-able dict."""
    from hil.scenario import load_scenario

    base_raw = load_scenario("exp1_t1").raw
    space = search_space(split_xy)
    t0 = time.perf_counter()
    noise_seeds = tuple(range(n_noise))
    points, ratios, ends = search(base_raw, space, n_random, n_refine, seed, noise_seeds)
    scores = np.array([score(r) for r in ratios])
    failed = np.isinf(scores)
    best = int(np.argmin(scores))
    other = tuple(range(n_noise, n_noise + 3))
    reseeded = [score(fly(base_raw, space, points[best][None], (s,))[0][0]) for s in other]
    centre, sens = sensitivity(base_raw, space, points[best])
    return {
        "samples": len(points),
        "random": n_random,
        "refine": n_refine,
        "seed": seed,
        "noise_seeds": list(noise_seeds),
        "other_noise_seeds": list(other),
        "split_xy": split_xy,
        "wall_s": time.perf_counter() - t0,
        "failed": int(failed.sum()),
        "flight_ends": dict(Counter(e for row in ends for e in row).most_common()),
        "space": [[p.name, p.low, p.high, p.unit] for p in space],
        "best": {
            "values": values_of(space, points[best]),
            "ratios": {
                c: dict(zip(SWING_KEYS, ratios[best, i].tolist(), strict=True))
                for i, c in enumerate(CONTROLLERS)
            },
            "worst": float(scores[best]),
            "all_within_30pct": bool(scores[best] <= WITHIN),
            "worst_reseeded": reseeded,
        },
        "per_group": {
            g: {"worst": s, "values": values_of(space, points[i])}
            for g, (s, i) in best_per_group(ratios).items()
        },
        "entry_range": entry_ranges(ratios[~failed]),
        "failure_by_half": failure_by_half(space, points, failed),
        "sensitivity_centre": centre,
        "sensitivity": sens,
    }


def _v(v: float | bool) -> str:
    return str(v) if isinstance(v, bool) else f"{v:.6g}"


def print_report(res: dict[str, Any]) -> None:
    """The report of :func:`run_search` as text (markdown tables)."""
    b = res["best"]
    print(
        f"{res['samples']} samples ({res['random']} random + {res['refine']} refinement, seed "
        f"{res['seed']}, noise seeds {res['noise_seeds']}"
        f"{', d_x and d_y apart' if res['split_xy'] else ''}), "
        f"{res['failed']} with a flight not COMPLETE, {res['wall_s']:.0f} s"
    )
    print("\nbest set:")
    for name, _, _, unit in res["space"]:
        print(f"  {name:18s} {_v(b['values'][name]):>10s} {unit}")
    print("\n| controller | entry | paper | best set | ratio |")
    print("|---|---|---|---|---|")
    for i, c in enumerate(CONTROLLERS):
        for j, k in enumerate(SWING_KEYS):
            r = b["ratios"][c][k]
            mark = "" if abs(r - 1.0) <= WITHIN else " **"
            print(f"| {c} | {k} | {PAPER[i, j]:.2f} | {r * PAPER[i, j]:.2f} | {r:.3f}{mark} |")
    print(f"\nworst |ratio - 1|: {b['worst']:.3f}; all 12 within 30 %: {b['all_within_30pct']}")
    print(
        f"the best set flown with the noise seeds {res['other_noise_seeds']}: worst |ratio - 1| "
        + ", ".join(f"{s:.3f}" for s in b["worst_reseeded"])
    )
    print("\nbest worst |ratio - 1| when only a group's flights count (each group its own set):")
    for g, row in res["per_group"].items():
        vals = ", ".join(f"{k}={_v(v)}" for k, v in row["values"].items())
        print(f"  {g:10s} {row['worst']:.3f}  ({vals})")
    print("\nratio range each entry reached over the samples whose three flights completed")
    print("(y/x: theta_y max over theta_x max, the paper's in brackets):")
    for i, (c, entries) in enumerate(res["entry_range"].items()):
        cells = [f"{k.replace('_deg', '')} {lo:.2f}-{hi:.2f}" for k, (lo, hi) in entries.items()]
        print(f"  {c:8s} {', '.join(cells)} ({PAPER[i, 1] / PAPER[i, 0]:.2f})")
    print("\nflight ends (three per sample):")
    for end, n in res["flight_ends"].items():
        print(f"  {n:6d}  {end}")
    print("share of samples with a failed flight, value in the lower / upper half of its range:")
    for name, lo, hi in res["failure_by_half"]:
        print(f"  {name:18s} {lo:.2f} / {hi:.2f}")
    c = res["sensitivity_centre"]
    print(
        "\none at a time from the best set (peak: mean of theta_x and theta_y max, deg; there "
        f"LQR {c['lqr_peak']:.2f}, PD {c['pd_peak']:.2f}; nan: the flight failed):"
    )
    print("| value | low -> high | LQR peak | PD peak | largest change |")
    print("|---|---|---|---|---|")
    for row in res["sensitivity"]:
        (la, lb), (pa, pb) = row["lqr_peak"], row["pd_peak"]
        print(f"| {row['param']} | {_v(row['low'])} -> {_v(row['high'])} | "
              f"{la:.2f} -> {lb:.2f} | {pa:.2f} -> {pb:.2f} | {row['change']:.2f} |")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=2500, help="random samples")
    parser.add_argument("--refine", type=int, default=None, help="refinement samples (N/2)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the search")
    parser.add_argument(
        "--noise-seeds", type=int, default=1, help="score each sample over this many noise seeds"
    )
    parser.add_argument("--split-xy", action="store_true", help="draw d_x and d_y apart")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args()
    n_refine = args.samples // 2 if args.refine is None else args.refine
    res = run_search(args.samples, n_refine, args.seed, args.split_xy, args.noise_seeds)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print_report(res)


if __name__ == "__main__":
    main()
