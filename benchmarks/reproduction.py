"""Writes docs/reproduction.md: the paper's Table II and Table III next to the simulator (the
idealised plant, with the MX-64 winch model, with the winch and the rotor model as the bundled
experiments fly) and the bench (lockstep, the bundled scenario), the Exp II release and
touchdown, and the Simulation II shifts next to the paper's.

Run: .venv/bin/python benchmarks/reproduction.py [--out docs/reproduction.md] [--no-bench]
(about 3 minutes with the bench on 2 cores). Every figure of the page is computed here; a row
that differs from the paper by more than 30 % says so, with the reason where one is measured.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

PAPER_TABLE_II = {  # Exp I-T1, deg: theta_x max, theta_y max, theta_x RMS, theta_y RMS
    "adaptive": (8.5652, 8.4102, 2.4279, 2.3591),
    "lqr": (23.6697, 25.2789, 5.8479, 6.4155),
    "pd": (27.5882, 30.3067, 8.4733, 8.7156),
}
PAPER_TABLE_III = {  # Exp I-T1, the proposed controller, m
    "max": (0.2036, 0.1771, 0.0810, 0.0411),
    "rms": (0.0586, 0.0523, 0.0291, 0.0077),
}
PAPER_RELEASE_T = 5.0  # Exp II: "at t = 5 s, the payload release condition is satisfied"
SWING_KEYS = ("theta_x_max_deg", "theta_y_max_deg", "theta_x_rms_deg", "theta_y_rms_deg")
TRACK_KEYS = {
    "max": ("e_x_max", "e_y_max", "e_z_max", "e_l_max"),
    "rms": ("e_x_rms", "e_y_rms", "e_z_rms", "e_l_rms"),
}
OFF_BY = 0.30  # a value outside paper x (1 +- OFF_BY) is marked


def _fmt(value: float, paper: float, digits: int) -> str:
    mark = "" if not math.isfinite(value) or abs(value / paper - 1.0) <= OFF_BY else " **"
    return f"{value:.{digits}f}{mark}"


def _sim2_shifts(cols: dict[str, np.ndarray]) -> dict[str, float]:
    """Peak |e_x| over [10, 20) s and |e_y| over [20, 30) s (m), as the impulse fit reads them."""
    t = cols["t"]
    out = {}
    for axis, (a, b) in {"x": (10.0, 20.0), "y": (20.0, 30.0)}.items():
        win = (t >= a) & (t < b)
        out[axis] = float(np.max(np.abs(cols[axis][win] - cols[f"{axis}_d"][win])))
    return out


def _landing_row(release_t: float | None, landing: dict[str, Any]) -> str:
    """Release time, where the payload came down, its offset and touchdown speed, in words."""
    rel = "no release" if release_t is None else f"{release_t:.2f} s"
    if landing.get("offset") is None:
        return f"{rel} | no touchdown | - | -"
    where = "platform" if landing["landed_on_platform"] else "ground"
    off = landing["offset"]
    return (
        f"{rel} | {where} | ({off[0]:+.3f}, {off[1]:+.3f}) m | {landing['touchdown_speed']:.2f} m/s"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("docs/reproduction.md"))
    parser.add_argument("--no-bench", action="store_true", help="leave the bench column out")
    args = parser.parse_args()

    import polars as pl

    from analysis.metrics import flight_metrics
    from hil.scenario import Scenario, idealised, load_scenario
    from hil.sim import SimResult, simulate

    def sensor_on(sc: Scenario) -> Scenario:
        return dataclasses.replace(sc, sensor=dataclasses.replace(sc.sensor, enabled=True))

    def with_winch_only(sc: Scenario) -> Scenario:
        ideal = idealised(sc)
        return dataclasses.replace(
            ideal, plant=dataclasses.replace(ideal.plant, winch=sc.plant.winch)
        )

    base = sensor_on(load_scenario("exp1_t1"))
    landing = sensor_on(load_scenario("exp2_landing"))
    variants = {  # column -> the scenario it flies
        "sim, ideal": idealised,
        "sim + winch": with_winch_only,
        "sim + winch + rotors": lambda sc: sc,
    }

    def release_t(events: list[Any]) -> float | None:
        """The release's time in a flight's events (Event records or the bench's dicts)."""
        for e in events:
            kind, t = (e["kind"], e["t"]) if isinstance(e, dict) else (e.kind, e.t)
            if kind == "release":
                return float(t)
        return None

    columns: dict[str, dict[str, dict[str, float]]] = {}  # column -> controller -> metrics
    landings: dict[str, str] = {}  # column -> Exp II row
    for label, make in variants.items():
        sc = make(base)
        columns[label] = {}
        for ctrl in PAPER_TABLE_II:
            r: SimResult = simulate(sc, ctrl)
            m = flight_metrics(pl.DataFrame(r.columns))
            m["status"] = r.status.value  # type: ignore[assignment]
            m["slack"] = float(r.counts.get("cable_slack", 0))
            m["saturation"] = float(r.counts.get("rotor_saturation", 0))
            columns[label][ctrl] = m
            print(f"{label} {ctrl}: {r.status.value}", file=sys.stderr, flush=True)
        r = simulate(make(landing))
        landings[label] = _landing_row(release_t(r.events), r.landing())
    if not args.no_bench:
        from hil.bench.runner import BenchOptions, run_bench

        work = Path(tempfile.mkdtemp(prefix="reproduction-"))
        columns["bench"] = {}
        for name in ("exp1_t1", "exp2_landing"):
            text = Path(load_scenario(name).source_path).read_text()
            pattern = r"(?m)^\[sensor\]\nenabled = false.*$"
            on, n = re.subn(pattern, "[sensor]\nenabled = true", text)
            assert n == 1, f"{name}: its [sensor] table does not start with enabled = false"
            scenario_file = work / f"{name}.toml"
            scenario_file.write_text(on)
            for ctrl in PAPER_TABLE_II if name == "exp1_t1" else ("adaptive",):
                res = run_bench(
                    scenario_file,
                    BenchOptions(lockstep=True, controller=ctrl, out=work / f"{name}_{ctrl}.mcap"),
                )
                print(f"bench {name} {ctrl}: {res['status']}", file=sys.stderr, flush=True)
                if name == "exp2_landing":
                    landings["bench"] = _landing_row(release_t(res["events"]), res["landing"])
                    continue
                m = dict(res["metrics"])
                m["status"] = res["status"]
                m["slack"] = float(sum(e["kind"] == "cable_slack" for e in res["events"]))
                m["saturation"] = math.nan
                columns["bench"][ctrl] = m

    names = list(columns)
    lines = [
        "# Reproducing the paper's numbers",
        "",
        "Generated by `.venv/bin/python benchmarks/reproduction.py`; do not edit by hand.",
        "Exp I-T1 (`scenarios/exp1_t1.toml`) with its motion-capture model on (200 Hz, 5 ms,",
        "0.5 mm), flown by the simulator on the idealised plant (`hil sim --ideal`), with the",
        "MX-64 winch model (`hil/model/winch.py`), with the winch and the rotor model",
        "(`hil/model/rotors.py`: PX4's rate loop, allocation, thrust curve and motor lag) as the",
        "bundled scenario has them, and by the bench in lockstep on the bundled scenario (the",
        "emulator's feed from the same `[sensor]` table). (19)'s rate feed-forward is off in",
        "every column, as the bundled experiments have it. `**` marks a value more than 30 %",
        "from the paper's.",
        "",
        "## Table II: payload swing (deg)",
        "",
        "| controller | quantity | paper | " + " | ".join(names) + " |",
        "|---|---|---|" + "---|" * len(names),
    ]
    for ctrl, paper in PAPER_TABLE_II.items():
        for key, p in zip(SWING_KEYS, paper, strict=True):
            cells = [_fmt(columns[n][ctrl].get(key, math.nan), p, 2) for n in names]
            lines.append(
                f"| {ctrl} | {key.replace('_deg', '')} | {p:.2f} | " + " | ".join(cells) + " |"
            )
    lines += [
        "",
        "## Table III: tracking errors of the proposed controller (m)",
        "",
        "| quantity | paper | " + " | ".join(names) + " |",
        "|---|---|" + "---|" * len(names),
    ]
    for kind, paper in PAPER_TABLE_III.items():
        for key, p in zip(TRACK_KEYS[kind], paper, strict=True):
            cells = [_fmt(columns[n]["adaptive"].get(key, math.nan), p, 4) for n in names]
            lines.append(f"| {key} | {p:.4f} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Outcome, cable-slack events and rotor saturation per flight",
        "",
        "(saturated: plant intervals, between ticks, frames and records, with a motor clipped)",
        "",
        "| controller | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for ctrl in PAPER_TABLE_II:
        cells = []
        for n in names:
            m = columns[n][ctrl]
            sat = "" if math.isnan(m["saturation"]) else f", {m['saturation']:.0f} saturated"
            cells.append(f"{m['status']}, {m['slack']:.0f} slack{sat}")
        lines.append(f"| {ctrl} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Exp II: release and touchdown (`scenarios/exp2_landing.toml`, adaptive, sensor on)",
        "",
        "| | release | came down on | offset from the platform's centre | touchdown speed |",
        "|---|---|---|---|---|",
        f"| paper | {PAPER_RELEASE_T:.2f} s | platform | not printed | not printed |",
    ]
    lines += [f"| {n} | {row} |" for n, row in landings.items()]
    # the numbers the explanations quote, computed here
    real = columns["sim + winch + rotors"]
    ideal = columns["sim, ideal"]

    def swing_ratios(cols: dict[str, dict[str, float]], which: range) -> list[float]:
        """value / paper of the PD and LQR swing entries ``which`` (indices of SWING_KEYS)."""
        return [cols[c][SWING_KEYS[i]] / PAPER_TABLE_II[c][i] for c in ("pd", "lqr") for i in which]

    e_l_paper = PAPER_TABLE_III["max"][3]
    e_l_ideal = ideal["adaptive"]["e_l_max"] / e_l_paper
    e_l_winch = columns["sim + winch"]["adaptive"]["e_l_max"] / e_l_paper
    e_l_rms_winch = columns["sim + winch"]["adaptive"]["e_l_rms"] / PAPER_TABLE_III["rms"][3]
    e_z = {n: columns[n]["adaptive"]["e_z_max"] / PAPER_TABLE_III["max"][2] for n in names}
    e_xy = [
        columns[n]["adaptive"][k] / p
        for n in names
        for kind, paper in PAPER_TABLE_III.items()
        for k, p in zip(TRACK_KEYS[kind][0:2], paper[0:2], strict=True)
    ]
    adaptive_off = [  # the adaptive controller's Table II entries beyond 30 %, with the models on
        f"{key.replace('_deg', '')} {real['adaptive'][key] / p:.2f}"
        for key, p in zip(SWING_KEYS, PAPER_TABLE_II["adaptive"], strict=True)
        if abs(real["adaptive"][key] / p - 1.0) > OFF_BY
    ]
    hover = simulate(idealised(base), "adaptive")
    t, f_l = hover.columns["t"], hover.columns["f_l"]
    f_l_std = float(np.std(f_l[t > 12.0]))
    weight = base.plant.m * base.plant.g
    no_noise = idealised(
        dataclasses.replace(base, sensor=dataclasses.replace(base.sensor, noise_std_m=0.0))
    )
    slack_no_noise = simulate(no_noise, "adaptive").counts.get("cable_slack", 0)
    u_h = base.px4.u_h
    sim2 = simulate(load_scenario("sim2_robustness"))
    shifts = _sim2_shifts(sim2.columns)
    lines += [
        "",
        "## Where it differs by more than 30 %, and why (as far as measured)",
        "",
        f"- PD and LQR swing peaks: {min(swing_ratios(ideal, range(0, 2))):.2f}-"
        f"{max(swing_ratios(ideal, range(0, 2))):.2f} of the paper's on the idealised plant,",
        f"  {min(swing_ratios(real, range(0, 2))):.2f}-{max(swing_ratios(real, range(0, 2))):.2f}"
        " with the winch and rotor models; their RMS",
        f"  {min(swing_ratios(real, range(2, 4))):.2f}-{max(swing_ratios(real, range(2, 4))):.2f}"
        ". The two baselines stay nearly indistinguishable while the paper has LQR",
        "  clearly better. Whether any plausible set of the values the paper does not give brings",
        "  every entry within 30 % is searched by `benchmarks/table2_search.py`.",
        "- The adaptive controller's swing beyond 30 % with the winch and rotor models: "
        + (", ".join(adaptive_off) or "none")
        + " of the paper's;",
        "  the paper's adaptive flight swings alike about x and y, the simulated one more about y",
        "  (the move is longer in y: 2.2 against 1.8 m).",
        f"- e_l max: {e_l_ideal:.2f} of the paper's on the idealised plant (the cable axis carries",
        f"  only the payload), {e_l_winch:.2f} with the MX-64's reflected inertia (e_l RMS",
        f"  {e_l_rms_winch:.1f}x the paper's).",
        "- e_z max of the proposed controller, of the paper's: "
        + ", ".join(f"{n} {v:.2f}" for n, v in e_z.items())
        + ".",
        "  The rotor model is what raises it: the paper's mapping k_f = 0.2 / G_s puts zero",
        f"  thrust at throttle {u_h - 0.2:.2f}, a real rotor at 0, so a change of f asked for",
        f"  comes out at 0.2 / u_h = {0.2 / u_h:.2f} of it (linear motors, hover calibrated at",
        f"  u_h = {u_h}).",
        f"- Tracking e_x, e_y: {min(e_xy):.2f}-{max(e_xy):.2f} of the paper's (max and RMS, every",
        "  column); room air, the vehicle's real drag and the radio are not modelled, and which of",
        "  them the paper's errors come from is not measured.",
        "- Cable-slack events on the idealised plant come from the motion-capture noise",
        "  differentiated into l_dot and fed through the winch's derivative gain on the light",
        f"  cable axis: f_l std {f_l_std:.2f} N at hover (t > 12 s) against the payload's",
        f"  {weight:.2f} N weight; {slack_no_noise} slack events with the noise set to 0. The",
        "  winch model's reflected inertia removes them.",
        "",
        "## Simulation II",
        "",
        "The impulse duration of `scenarios/sim2_robustness.toml` is fitted to the paper's printed",
        "shifts by `benchmarks/sim2_impulse_duration.py`: peak e_x over 10-20 s",
        f"{shifts['x']:.4f} m against 0.3512 m, peak e_y over 20-30 s {shifts['y']:.4f} m",
        "against 0.3908 m.",
        "",
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
