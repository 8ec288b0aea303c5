"""Faults on the bench, each with its documented reaction (README, "Bench: faults and safe
reactions") and nothing lost from the recording. Every flight is a lockstep hover of the exp2
vehicle at its start point, with every part in its own process.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hil.bench import BenchOptions, run_bench
from hil.cli import main
from hil.recording import read_flight

FAULT_AT_S = 2.0


@pytest.fixture(scope="module")
def hover_scenario(tmp_path_factory: pytest.TempPathFactory) -> Path:
    text = Path("scenarios/exp2_landing.toml").read_text()
    text = text.replace("duration_s = 15.0", "duration_s = 6.0")
    text = text.replace("pd = [1.8, 3.0, 1.2, 0.9]", "pd = [0.0, 0.0, 1.8, 0.7]")
    path = tmp_path_factory.mktemp("faults") / "hover.toml"
    path.write_text(text)
    return path


def fly(scenario: Path, tmp_path: Path, **options: Any) -> dict[str, Any]:
    return run_bench(scenario, BenchOptions(lockstep=True, out=tmp_path / "f.mcap", **options))


def kinds(result: dict[str, Any]) -> list[str]:
    return [e["kind"] for e in result["events"]]


def state_rows(result: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    frame = read_flight(result["log"]).frame
    return frame["t"].to_numpy(), frame.select(["x", "y", "z"]).to_numpy()


def assert_payload_held(result: dict[str, Any]) -> None:
    assert result["relay"]["energized"] is True, result["relay"]
    assert "release" not in kinds(result)


def test_mocap_stops_for_half_a_second(hover_scenario: Path, tmp_path: Path) -> None:
    """Reaction: hover thrust, zero body rates, winch hold force while frames are missing;
    control resumes when they return. The flight completes near its hover point."""
    r = fly(hover_scenario, tmp_path, faults={"mocap_blackout": [FAULT_AT_S, 0.5]})
    assert r["status"] == "COMPLETE", r["reason"]
    k = kinds(r)
    assert k.index("fault") < k.index("mocap_stale") < k.index("mocap_back")
    assert "abort" not in k
    t, p = state_rows(r)
    assert np.all(np.diff(t) < 0.011), "the emulator's ground truth has a gap"
    drift = np.abs(p - np.array([0.0, 0.0, 1.8])).max()
    assert drift < 0.2, f"drifted {drift:.3f} m while blind"
    late = t > FAULT_AT_S + 2.5  # settled again after the blackout
    assert np.abs(p[late] - np.array([0.0, 0.0, 1.8])).max() < 0.05
    assert_payload_held(r)


def test_px4_link_stops(
    hover_scenario: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Reaction: PX4's offboard-loss failsafe (hold, then land); the driver reports the mode
    change it sees in the vehicle's heartbeat and the controller aborts."""
    r = fly(hover_scenario, tmp_path, faults={"px4_link_cut_at": FAULT_AT_S})
    assert r["status"] == "DEVICE_FAULT" and r["reason"].startswith("px4_fault"), r
    details = [e["detail"] for e in r["events"] if e["kind"] == "px4_fault"]
    assert any("left offboard" in d and "AUTO.LOITER" in d for d in details), details
    assert any(e["kind"] == "abort" and "PX4" in e["detail"] for e in r["events"])
    t, p = state_rows(r)
    assert t[-1] > 5.9, "the recording stops early"
    assert np.abs(p[:, 0:2]).max() < 0.3  # the hold keeps it near where it was
    assert_payload_held(r)
    # the recording says how the flight ended, and acceptance fails it on that
    assert read_flight(r["log"]).metadata["status"] == "DEVICE_FAULT"
    code = main(["accept", r["log"], "--json"])
    verdict = json.loads(capsys.readouterr().out)
    assert code == 1
    safety = [c for c in verdict["criteria"] if c["name"] == "no_safety_events"]
    assert not safety[0]["passed"] and "status DEVICE_FAULT" in safety[0]["detail"], safety


def test_dynamixel_overload(hover_scenario: Path, tmp_path: Path) -> None:
    """Reaction: the winch driver reports the overload, reboots the servo and holds the spool;
    the controller aborts and PX4 holds."""
    r = fly(hover_scenario, tmp_path, faults={"winch_overload_at": FAULT_AT_S})
    assert r["status"] == "DEVICE_FAULT" and r["reason"].startswith("winch_fault"), r
    faults = [e["detail"] for e in r["events"] if e["kind"] == "winch_fault"]
    assert any("overload" in d.lower() for d in faults), faults
    t, _ = state_rows(r)
    frame = read_flight(r["log"]).frame
    after = frame.filter(frame["t"] > FAULT_AT_S + 1.0)
    assert np.nanmax(np.abs(after["l"].to_numpy() - 0.7)) < 0.05  # the spool holds the payload
    assert t[-1] > 5.9
    assert_payload_held(r)


def test_emulator_killed_mid_flight(hover_scenario: Path, tmp_path: Path) -> None:
    """Reaction: the drivers' watchdogs see the plant go (PX4 heartbeat lost, no bus time), the
    controller aborts, every driver shuts down safe, and the recording keeps what it had."""
    r = fly(hover_scenario, tmp_path, kill_emulator_at_s=FAULT_AT_S)
    assert r["status"] == "PROCESS_FAILED" and "killed" in r["reason"]
    k = kinds(r)
    assert "abort" in k
    assert any(e["kind"] == "px4_fault" and "heartbeat" in e["detail"] for e in r["events"])
    t, _ = state_rows(r)
    assert FAULT_AT_S - 0.1 < t[-1] < FAULT_AT_S + 1.0  # salvaged up to the kill
    assert all(code == 0 for role, code in r["exit_codes"].items() if role != "emulator"), r[
        "exit_codes"
    ]
    assert_payload_held(r)


def test_a_recording_that_cannot_be_closed_still_stops_everything(
    hover_scenario: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The recording's close fails (a full disk): the error reaches the caller, and every
    process of the run, the router and the runner's own bus session are gone first."""
    from hil.bench.recorder import BusRecorder
    from hil.bus import Bus

    def full_disk(self: BusRecorder, *args: Any, **kwargs: Any) -> dict[str, Any]:
        raise OSError(28, "No space left on device")

    def bench_processes() -> set[str]:
        found = set()
        for proc in Path("/proc").iterdir():
            try:
                cmdline = (proc / "cmdline").read_bytes()
            except OSError:
                continue
            if b"hil.bench.nodes" in cmdline:
                found.add(proc.name)
        return found

    before = bench_processes()
    monkeypatch.setattr(BusRecorder, "close", full_disk)
    with pytest.raises(OSError, match="No space left"):
        fly(hover_scenario, tmp_path)
    assert bench_processes() - before == set()
    assert Bus.open_buses() == []
