"""exp2_landing flown over the bus in lockstep: every part in its own process, the real client
libraries against the stand-ins, compared with ``hil sim --sensor`` on the same scenario.

Tolerances (stated in the README's bench section): the bench differs from the simulator where
the hardware does, so the two flights agree to within what those differences explain:

* the attitude goes through PX4's rate loop, mixer and motor lag (tau -> rate setpoint
  k_o tau / fre) instead of the torque of (19) acting directly;
* f_l goes through the MX-64's Goal Current (3.36 mA = 0.33 N steps at r = 15 mm) and the
  emulated gear friction, which is why e_l is a few times larger on the bench;
* the release waits for the relay's two-step protocol and the magnet's 15 ms.

Measured (lockstep, this machine, against ``hil sim`` with the bench's mocap model, over the
window before the earlier of the two releases): swing RMS within 4 % and swing max within
13 % over runs (2.83-3.28 vs 2.91 deg theta_y max), e_x RMS 0.91-1.0 of the simulator's,
e_z max 7.8-8.1 vs 8.2 mm, e_l max 12-16 vs 2.4 mm (the winch), landing offset within 3 mm
and touchdown speed within 0.02 m/s; the release comes ~0.4 s later (the cable is ~1 cm short
of l_d, so the payload reaches d_r later on the slow final descent). Those ranges are from
before each controller tick waited for its frame (a quarter of the ticks ran before their frame
had been handled, and runs differed); since then runs repeat: swing max 3.00 vs 2.91 deg, e_x
RMS 10.46 vs 10.5 mm, e_z max 7.78 vs 8.2 mm, e_l max 11.85 mm. The tolerances below are kept
from the runs that differed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import polars as pl
import pytest

from analysis.commands import analyze
from analysis.metrics import flight_metrics
from hil.bench import BenchOptions, run_bench
from hil.recording import read_flight
from hil.sim.run import run_sim


@pytest.fixture(scope="module")
def bench_flight(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("bench") / "exp2_landing_bench.mcap"
    return run_bench("exp2_landing", BenchOptions(lockstep=True, out=out))


@pytest.fixture(scope="module")
def sim_flight(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """``hil sim`` with the motion-capture model set to what the bench's emulator publishes by
    default (100 Hz, no latency, no noise): the controller then sees the same measurements."""
    work = tmp_path_factory.mktemp("sim")
    text = Path("scenarios/exp2_landing.toml").read_text()
    text = text.replace("rate_hz = 200.0", "rate_hz = 100.0")
    text = text.replace("latency_s = 0.005", "latency_s = 0.0")
    text = text.replace("noise_std_m = 0.0005", "noise_std_m = 0.0")
    scenario = work / "exp2_landing_bench_mocap.toml"
    scenario.write_text(text)
    return run_sim(str(scenario), None, work / "exp2_landing_sim.mcap", sensor=True)


def test_lands_on_the_platform(bench_flight: dict[str, Any]) -> None:
    r = bench_flight
    assert r["status"] == "COMPLETE", r["reason"]
    assert r["late"] == {}, "a driver missed a lockstep frame"
    assert all(code == 0 for code in r["exit_codes"].values()), r["exit_codes"]
    land = r["landing"]
    assert land["released"] and land["landed_on_platform"]
    assert max(abs(v) for v in land["offset"]) < 0.25  # inside the 0.5 m footprint
    kinds = [e["kind"] for e in r["events"]]
    assert (
        kinds.index("release_trigger") < kinds.index("release") < kinds.index("touchdown_platform")
    )
    for bad in ("abort", "px4_fault", "winch_fault", "driver_late", "mocap_stale"):
        assert bad not in kinds


def _release_t(events: list[dict[str, Any]]) -> float:
    return min(e["t"] for e in events if e["kind"] == "release")


def test_metrics_agree_with_the_simulator(
    bench_flight: dict[str, Any], sim_flight: dict[str, Any]
) -> None:
    """Over the window both flights have (start to the earlier release): the metric window of
    each ends at its own release, which the relay protocol makes come 0.3-0.6 s later on the
    bench and not at the same instant in every run."""
    t_end = min(_release_t(bench_flight["events"]), _release_t(sim_flight["events"])) - 0.02
    frames = [read_flight(f["log"]).frame for f in (bench_flight, sim_flight)]
    b, s = (flight_metrics(f.filter(pl.col("t") <= t_end)) for f in frames)
    print({k: (round(b[k], 5), round(s[k], 5)) for k in b})
    # Over runs (before the ticks waited for their frames, see the module docstring) the swing
    # RMS was 0.99-1.04 of the simulator's and its swing max 0.97-1.13 (a peak, so one run's
    # extra sway shows fully): RMS within 10 %, max within 20 %.
    for key in ("theta_x_rms_deg", "theta_y_rms_deg"):
        assert b[key] == pytest.approx(s[key], rel=0.10), key
    for key in ("theta_x_max_deg", "theta_y_max_deg"):
        assert b[key] == pytest.approx(s[key], rel=0.20), key
    for key in ("e_x_rms", "e_y_rms", "e_x_max", "e_y_max"):
        # e_x RMS 0.91-1.0 of the simulator's 10.5 mm over runs (10.5-13.5 mm before the flight
        # waited for the motors)
        assert b[key] == pytest.approx(s[key], rel=0.35), key
    for key in ("e_z_rms", "e_z_max"):
        assert b[key] == pytest.approx(s[key], abs=0.003), key  # PX4's inner loop, motor lag
    for key in ("e_l_rms", "e_l_max"):
        assert b[key] < s[key] + 0.016, key  # Goal Current steps, gear friction (12-16 mm seen)
    bl, sl = bench_flight["landing"], sim_flight["landing"]
    assert bl["touchdown_speed"] == pytest.approx(sl["touchdown_speed"], abs=0.1)
    for i in range(2):
        assert bl["offset"][i] == pytest.approx(sl["offset"][i], abs=0.01)


def test_accept_passes_the_clean_bench_flight(
    bench_flight: dict[str, Any], capsys: pytest.CaptureFixture[str]
) -> None:
    """The recording carries its run status; ``hil accept`` judges it COMPLETE and passes it."""
    from hil.cli import main

    assert read_flight(bench_flight["log"]).metadata["status"] == "COMPLETE"
    code = main(["accept", bench_flight["log"], "--json"])
    verdict = json.loads(capsys.readouterr().out)
    assert code == 0, verdict
    safety = [c for c in verdict["criteria"] if c["name"] == "no_safety_events"]
    assert safety and safety[0]["passed"] and "status COMPLETE" in safety[0]["detail"]


def test_recording_reads_back_with_the_metrics_it_printed(bench_flight: dict[str, Any]) -> None:
    entry = analyze([bench_flight["log"]])["flights"][0]
    for key, value in bench_flight["metrics"].items():
        assert entry["metrics"][key] == pytest.approx(value, rel=1e-9, abs=1e-12)
    assert entry["duration_s"] == pytest.approx(15.0, abs=0.02)
    assert bench_flight["recorder"]["dropped"] == 0


def test_every_bus_key_is_recorded_and_decodes_with_third_party_readers(
    bench_flight: dict[str, Any],
) -> None:
    """The raw /bus/<key> channels, read with the mcap library and decoded by rosbags from the
    schema stored in the file (not from our type table)."""
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    counts: dict[str, int] = {}
    decoded: dict[str, Any] = {}
    stamps: dict[str, list[int]] = {"/bus/hil/cmd/winch": [], "/bus/hil/state/winch": []}
    stores: dict[str, Any] = {}
    with open(bench_flight["log"], "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            if not channel.topic.startswith("/bus/"):
                continue
            store = stores.get(schema.name)
            if store is None:
                store = stores[schema.name] = get_typestore(Stores.EMPTY)
                store.register(get_types_from_msg(schema.data.decode(), schema.name))
            decoded[channel.topic] = msg = store.deserialize_cdr(message.data, schema.name)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic in stamps:
                stamps[channel.topic].append(
                    msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                )
    for key in (
        "state/px4",
        "state/winch",
        "state/relay",
        "cmd/winch",
        "cmd/platform/cmd_vel",
        "mocap/platform",
        "clock",
        "heartbeat/controller",
        "cmd/release",
    ):
        assert counts.get(f"/bus/hil/{key}", 0) > 0, (key, sorted(counts))
    # 15 s of 100 Hz commands, one winch answer per command, stamped with the command's stamp;
    # the other answers recorded are to preflight commands (stamped before the flight's first
    # command), sent before the recording of raw samples began at flight_start
    commands, answers = stamps["/bus/hil/cmd/winch"], stamps["/bus/hil/state/winch"]
    assert len(commands) == pytest.approx(1500, abs=10)
    answered = [t for t in answers if t in set(commands)]
    assert len(answered) == pytest.approx(len(commands), abs=2)
    assert all(t < min(commands) for t in answers if t not in set(commands))
    assert decoded["/bus/hil/state/relay"].energized is False  # released by the end
    assert bench_flight["recorder"]["bus_samples"] == sum(counts.values())


def test_cli_json_shape_and_live_viewer(tmp_path: Path) -> None:
    """``hil bench --json --viewer`` on a short flight: the documented keys, exit 0, and the live
    rerun stream (saved to a file through HIL_BENCH_RRD on a machine without a screen)."""
    scenario = tmp_path / "short.toml"
    text = Path("scenarios/exp2_landing.toml").read_text()
    text = text.replace("duration_s = 15.0", "duration_s = 2.0")
    text = text.replace("pd = [1.8, 3.0, 1.2, 0.9]", "pd = [0.0, 0.0, 1.8, 0.7]")  # hover at p0
    scenario.write_text(text)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "hil.cli",
            "bench",
            str(scenario),
            "--lockstep",
            "--json",
            "--viewer",
            "--out",
            str(tmp_path / "short.mcap"),
        ],
        capture_output=True,
        text=True,
        timeout=180,
        env={**os.environ, "HIL_BENCH_RRD": str(tmp_path / "live.rrd")},
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["status"] == "COMPLETE"
    assert set(result["landing"]) == {
        "released",
        "landed_on_platform",
        "touchdown_speed",
        "offset",
        "touchdown_t",
    }
    assert result["landing"]["released"] is False  # hovering high above the platform
    assert {"e_x_rms", "theta_x_max_deg"} <= set(result["metrics"])
    assert Path(result["log"]).exists()
    assert (tmp_path / "live.rrd").stat().st_size > 10_000  # 2 s of 3-D scene and series
