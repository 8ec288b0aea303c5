"""``hil sim`` killed with SIGKILL mid-flight leaves a recording that misses at most 0.1 s."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from hil.recording import RecordingWarning, read_flight
from tests.conftest import flight

SCENARIO = "exp1_t1"
BOUND_S = 0.1
KILLS = 6

# ``hil sim`` (hil.cli.main, the same code path as the ``hil`` command) with one instrument:
# after every call of the compiled flight loop the flight time it reached is stored in a file
# mapped shared (np.memmap); the kernel keeps those pages when the process is killed.
CHILD = textwrap.dedent(
    """
    import inspect
    import sys
    import numpy as np
    import hil.sim.kernel as kernel

    reached = np.memmap(sys.argv[1], dtype=np.float64, mode="r+", shape=(1,))
    _fly = kernel.fly
    names = list(inspect.signature(_fly.py_func).parameters)
    at_h, at_li = names.index("h"), names.index("LI")

    def fly(*args):
        done = _fly(*args)
        h, loop_i = args[at_h], args[at_li]  # fly's arguments h and LI
        reached[0] = loop_i[kernel.LI_STEP] * h
        return done

    kernel.fly = fly
    from hil.cli import main
    raise SystemExit(main(sys.argv[2:]))
    """
)


def test_sigkill_mid_flight_loses_at_most_0_1_s(tmp_path: Path) -> None:
    """Kill ``hil sim`` at seeded random flight times; the salvaged file reaches the flight
    time the simulator had reached at the kill, less at most 0.1 s.

    The measurement: the child stores, after each call of the compiled flight loop
    (``hil.sim.kernel.fly``, one block of at most ``SINK_INTERVAL_S`` = 0.05 s between two
    calls of the recording's sink), the flight time that call reached, in a shared
    memory-mapped file. The parent waits until that value passes a
    random target, sends SIGKILL and, once the child is dead, reads the last value stored:
    the flight time of the last completed plant step before the kill (the simulator can have
    been at most one call further, partway). That is compared with the newest row the
    salvaged recording holds. The rows salvaged are also checked against an uninterrupted
    flight: a prefix of it, bit for bit.
    """
    whole = flight(SCENARIO)
    rng = np.random.default_rng(20240610)
    t0, t1 = 0.3, 0.95 * float(whole.t_end)  # one random kill in each of KILLS slices
    targets = t0 + (np.arange(KILLS) + rng.uniform(0, 1, KILLS)) * (t1 - t0) / KILLS
    gaps = []
    for i, target in enumerate(targets):
        out = tmp_path / f"killed_{i}.mcap"
        note = tmp_path / f"reached_{i}.f64"
        note.write_bytes(np.zeros(1).tobytes())
        reached = np.memmap(note, dtype=np.float64, mode="r", shape=(1,))
        child = subprocess.Popen(
            [sys.executable, "-c", CHILD, str(note), "sim", SCENARIO, "--out", str(out)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        try:
            deadline = time.monotonic() + 60.0
            while reached[0] < target and child.poll() is None:
                assert time.monotonic() < deadline, "the simulator never reached the target"
            assert child.poll() is None, "hil sim ended before the kill"
            os.kill(child.pid, signal.SIGKILL)
        finally:
            child.wait()
        assert child.returncode == -signal.SIGKILL
        t_kill = float(reached[0])
        with pytest.warns(RecordingWarning, match="not closed by its writer"):
            salvaged = read_flight(out)
        assert "status" not in salvaged.metadata  # killed: outcome unknown
        t = salvaged.frame["t"].to_numpy()
        n = t.size
        assert np.array_equal(salvaged.frame["x"].to_numpy(), whole.columns["x"][:n])
        gaps.append(t_kill - float(t[-1]))
        assert t[-1] >= t_kill - BOUND_S - 1e-9, (target, t_kill, t[-1])
    print(
        f"\n{KILLS} kills at flight times {', '.join(f'{t:.2f}' for t in targets)} s: "
        f"recorded flight time behind the simulator's by {min(gaps):.3f}-{max(gaps):.3f} s"
    )
