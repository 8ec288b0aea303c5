"""Stopping ``hil bench`` from outside: SIGTERM, SIGINT and SIGHUP end the run in order within
5 s (every node exits 0 after its driver reached the safe state, the recording is closed, the
exit code is 128 + the signal); SIGKILL of the runner leaves no child flying (each gets the
parent-death signal from the kernel and goes to its safe state). No process of the run is left
behind in any case.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.bench.supervision import PARENT_DEATH_SIGNAL
from hil.recording import read_flight
from hil.recording.reader import RecordingWarning
from tests.support import until

STOP_WITHIN_S = 5.0  # the bound from the signal to the runner's exit
CHILDREN_GONE_WITHIN_S = 3.0  # after SIGKILL of the runner: each child stops by itself


def _children_of(runner_pid: int) -> dict[int, str]:
    """pid -> command line of the live processes the runner started (HIL_PARENT_PID names it)."""
    marker = f"HIL_PARENT_PID={runner_pid}".encode()
    found = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            if marker not in (proc / "environ").read_bytes().split(b"\0"):
                continue
            state = (proc / "stat").read_text().rsplit(")", 1)[1].split()[0]
            if state == "Z":
                continue  # exited, waiting for its parent to reap it
            found[int(proc.name)] = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
    return found


def _start_bench(scenario: str, out: Path) -> subprocess.Popen[str]:
    cli = subprocess.Popen(
        [sys.executable, "-m", "hil.cli", "bench", scenario, "--json", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # the recording opens at flight_start; then fly a little
    assert until(lambda: out.exists() or cli.poll() is not None, 120.0, 0.05)
    assert cli.poll() is None and out.exists(), "the flight did not start"
    time.sleep(0.5)
    return cli


@pytest.mark.parametrize(
    ("sig", "scenario"),
    [
        (signal.SIGTERM, "exp1_t1"),
        (signal.SIGHUP, "exp1_t1"),
        (signal.SIGINT, "exp2_landing"),
    ],
)
def test_stop_signal_ends_the_run_in_order(
    sig: signal.Signals, scenario: str, tmp_path: Path
) -> None:
    out = tmp_path / "stopped.mcap"
    cli = _start_bench(scenario, out)
    children = _children_of(cli.pid)
    assert any("emulator" in c for c in children.values()), children
    sent = time.monotonic()
    cli.send_signal(sig)
    stdout, stderr = cli.communicate(timeout=60)
    took = time.monotonic() - sent
    print(f"{sig.name}: the run stopped {took:.2f} s after the signal")
    assert cli.returncode == 128 + sig, stderr[-2000:]
    assert took < STOP_WITHIN_S, f"{sig.name}: the run took {took:.1f} s to stop"
    result = json.loads(stdout)
    assert result["status"] == "INTERRUPTED" and result["signal"] == sig.name
    # every node was stopped by the runner and exited 0: its finally reached the safe state
    assert set(result["exit_codes"]) == {"controller", "emulator", *result["drivers"]}
    assert all(code == 0 for code in result["exit_codes"].values()), result["exit_codes"]
    assert result["landing"]["released"] is False
    if "relay" in result["drivers"]:
        assert result["relay"]["energized"] is True  # the payload is still held
    assert _children_of(cli.pid) == {}, "a process of the run is still alive"
    flight = read_flight(out)
    assert flight.salvage.complete  # closed properly, not salvaged
    assert "stop" in [e.kind for e in flight.events]


@pytest.mark.wall_clock  # each orphan's way out is timed against the wall clock
def test_sigkill_of_the_runner_stops_every_child(tmp_path: Path) -> None:
    out = tmp_path / "orphaned.mcap"
    cli = _start_bench("exp2_landing", out)
    children = _children_of(cli.pid)
    roles = {c.split("hil.bench.nodes ", 1)[1].split()[0] for c in children.values()}
    assert roles == {"router", "emulator", "px4", "winch", "relay", "platform", "controller"}
    cli.kill()
    cli.wait(10)
    killed = time.monotonic()
    gone = until(lambda: not any(_alive(pid) for pid in children), CHILDREN_GONE_WITHIN_S, 0.01)
    left = {pid: cmd for pid, cmd in children.items() if _alive(pid)}
    for pid in left:  # do not leave them to the next test
        os.kill(pid, signal.SIGKILL)
    assert gone, f"still running {time.monotonic() - killed:.1f} s after the runner's death: {left}"
    # each driver took its device to the safe state (its log's last words)
    emulator = next(c for c in children.values() if "nodes emulator" in c)
    run_dir = Path(emulator.split("--ready-file ", 1)[1].split()[0]).parent
    for role in ("px4", "winch", "relay", "platform"):
        text = (run_dir / f"{role}.log").read_text()
        assert f"{PARENT_DEATH_SIGNAL.name}: closed in the safe state" in text, (role, text)
    assert "hold" in (run_dir / "winch.log").read_text().splitlines()[-2]  # the spool holds
    assert "energized" in (run_dir / "relay.log").read_text().splitlines()[-2]  # payload held
    # the recording keeps the flight up to the runner's death, readable by salvage, with no
    # run status (nothing says how the flight ended)
    with pytest.warns(RecordingWarning, match="not closed by its writer"):
        flight = read_flight(out)
    assert flight.frame.height > 0 and "status" not in flight.metadata


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_bad_endpoints_are_found_before_anything_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A busy --listen port, an unreachable --connect, an unknown controller: one line, exit 2,
    no process started and no recording."""
    import socket

    from hil.cli import main

    out = tmp_path / "never.mcap"
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        cases = [
            (["--listen", f"tcp/127.0.0.1:{port}"], f"--listen tcp/127.0.0.1:{port}: cannot"),
            (["--controller", "mpc"], "controller 'mpc' not in scenario"),
        ]
        for extra, message in cases:
            code = main(["bench", "exp1_t1", "--out", str(out), *extra])
            err = capsys.readouterr().err.strip()
            assert code == 2 and message in err and len(err.splitlines()) == 1, err
    # nothing listens on the port once it is closed
    code = main(["bench", "exp1_t1", "--out", str(out), "--connect", f"tcp/127.0.0.1:{port}"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "no router answers there" in err and len(err.splitlines()) == 1, err
    assert not out.exists()
    assert _children_of(os.getpid()) == {}
