"""The frames the way a real Qualisys system delivers them: the emulator serves QTM's real-time
protocol, the mocap driver (qtm-rt, its own process) puts the poses on the bus."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.bench import BenchOptions, load_profile, run_bench
from hil.recording import read_flight


@pytest.mark.wall_clock
def test_exp2_landing_with_frames_through_qtm_and_the_mocap_driver(tmp_path: Path) -> None:
    profile = tmp_path / "qtm.toml"
    profile.write_text("[mocap]\nqtm = true\n")
    options = BenchOptions(lockstep=False, out=tmp_path / "qtm.mcap", profile=load_profile(profile))
    result = run_bench("exp2_landing", options)
    assert result["status"] == "COMPLETE", (result["reason"], result["events"])
    assert result["exit_codes"]["mocap"] == 0
    mocap = [(e["t"], e["kind"]) for e in result["events"] if e["kind"].startswith("mocap")]
    kinds = [kind for _, kind in mocap]
    # the stream never failed; on a loaded 2-core machine the real-time path (emulator, QTM
    # TCP, qtm-rt, Zenoh) can stall >= MOCAP_HOLD_S once: then the controller holds and says
    # so, and the frames must come back
    assert "mocap_fault" not in kinds, mocap
    assert kinds.count("mocap_stale") <= 1, mocap
    assert kinds.count("mocap_back") == kinds.count("mocap_stale"), mocap
    landing = result["landing"]
    assert landing["released"] and landing["landed_on_platform"], landing
    m = result["metrics"]
    # twice the simulator's (with the rotor model e_z max 40 mm, e_x RMS 10.5 mm)
    assert m["e_z_max"] < 0.08 and m["e_x_rms"] < 0.021, m
    # every frame went the whole way: the emulator saw the set-points answering them
    timing = result["timing"]
    assert timing["samples"] > 0.95 * 1500, timing  # 15 s at 100 Hz
    print({k: timing[k] for k in ("latency_p50_ms", "latency_p99_ms", "deadline_miss_ratio")})
    flight = read_flight(tmp_path / "qtm.mcap").frame
    assert flight.height > 1000
