"""Ctrl-C of ``hil bench`` mid-flight: every process of the run stops in order, the payload stays
held, the recording is complete up to the interrupt, the exit code is 130."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.recording import read_flight


def _processes_mentioning(text: str) -> list[str]:
    """Command lines of the live processes whose arguments contain ``text``."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if text in cmdline:
            found.append(cmdline)
    return found


def test_ctrl_c_mid_flight_stops_everything_and_keeps_the_recording(tmp_path: Path) -> None:
    out = tmp_path / "interrupted.mcap"
    cli = subprocess.Popen(
        [sys.executable, "-m", "hil.cli", "bench", "exp2_landing", "--json", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120.0
    while not out.exists() and time.monotonic() < deadline and cli.poll() is None:
        time.sleep(0.05)  # the recording opens at flight_start
    assert out.exists(), "the flight did not start"
    time.sleep(0.3)  # a fraction of the flight: long before the release at ~5.4 s
    cli.send_signal(signal.SIGINT)  # what a terminal's Ctrl-C sends to the foreground process
    stdout, stderr = cli.communicate(timeout=90)
    assert cli.returncode == 130, stderr[-2000:]
    result = json.loads(stdout)
    assert result["status"] == "INTERRUPTED"
    # each node was stopped by the runner's SIGINT and exited cleanly
    assert set(result["exit_codes"]) == {
        "controller",
        "px4",
        "winch",
        "relay",
        "platform",
        "emulator",
    }
    assert all(code == 0 for code in result["exit_codes"].values()), result["exit_codes"]
    assert _processes_mentioning(result["run_dir"]) == []  # the router is gone too
    assert result["relay"]["energized"] is True  # the payload is still held
    assert result["landing"]["released"] is False

    flight = read_flight(out)
    assert flight.salvage.complete and flight.salvage.lost_bytes == 0  # closed, not salvaged
    t = flight.frame["t"].to_numpy()
    assert 0.1 < t[-1] < 5.0  # the flight up to the interrupt
    kinds = [e.kind for e in flight.events]
    assert "stop" in kinds and "release" not in kinds


def test_a_failed_start_leaves_no_process_behind(monkeypatch: pytest.MonkeyPatch) -> None:
    """The runner's own set-up fails after the router is up: the router is stopped too."""
    import hil.bench.recorder
    from hil.bench import run_bench

    def broken(*_args: object, **_kwargs: object) -> None:
        raise OSError("disk full (injected)")

    before = set(_processes_mentioning("hil.bench.nodes router"))
    monkeypatch.setattr(hil.bench.recorder.BusRecorder, "__init__", broken)
    with pytest.raises(OSError, match="injected"):
        run_bench("exp2_landing")
    assert set(_processes_mentioning("hil.bench.nodes router")) - before == set()


def test_a_closed_stderr_does_not_cut_the_shutdown_short(tmp_path: Path) -> None:
    """``hil bench ... 2>&1 | head -1``: the progress lines after the first go to a closed pipe.
    The run still ends in order (it hung on "shutting down", the emulator left up)."""
    out = tmp_path / "closed_stderr.mcap"
    cli = subprocess.Popen(
        [sys.executable, "-m", "hil.cli", "bench", "exp2_landing", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert cli.stderr is not None
    first = cli.stderr.readline()
    assert first.startswith("hil bench: starting"), first
    cli.stderr.close()  # what head does once it has its line
    stdout, _ = cli.communicate(timeout=120)
    assert cli.returncode == 0, stdout[-2000:]
    assert "exp2_landing / adaptive on the bench (lockstep): COMPLETE" in stdout
    run_dir = next(line.split()[-1] for line in stdout.splitlines() if "process logs" in line)
    assert _processes_mentioning(run_dir) == []
    flight = read_flight(out)
    assert flight.salvage.complete and flight.metadata["status"] == "COMPLETE"
