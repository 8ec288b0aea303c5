"""What a user waits for at the command line: whole-process wall time of ``hil --help``,
``hil sim exp1_t1`` (warm: the numba cache loaded), ``hil analyze`` of PX4's 4 MB sample ULog,
the first ``hil sim`` and ``hil warm-up`` (compiling, with an empty numba cache), against issue
15's targets, with the interpreter's own floor and the imports no command can avoid beside them,
and numba's own cost of a first call of any function it loads from its cache.

Run: .venv/bin/python benchmarks/bench_startup.py [--repeat N] [--ulog FILE] [--no-first-run]
The ULog defaults to ../shared/data/real/px4_pyulog_sample.ulg (skipped when absent).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SAMPLE_ULOG = REPO.parent / "shared" / "data" / "real" / "px4_pyulog_sample.ulg"
_SCRIPT = Path(sys.executable).with_name("hil")  # the console script pip installed
HIL = [str(_SCRIPT)] if _SCRIPT.is_file() else [sys.executable, "-m", "hil.cli"]
# The commands run as a user's shell runs them: Python caching its bytecode (a machine that sets
# PYTHONDONTWRITEBYTECODE recompiles every module of the project on every start, ~0.1 s).
CHILD_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def wall_times(argv: list[str], repeat: int, env: dict[str, str] | None = None) -> list[float]:
    """Wall time (s) of each of ``repeat`` runs of the command; a failing run ends the script."""
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        proc = subprocess.run(
            argv, capture_output=True, text=True, env=env or CHILD_ENV, check=False
        )
        times.append(time.perf_counter() - started)
        if proc.returncode != 0:
            raise SystemExit(f"{' '.join(argv)} exited {proc.returncode}: {proc.stderr.strip()}")
    return times


def row(name: str, times: list[float], target_s: float | None) -> None:
    best, median = min(times), statistics.median(times)
    verdict = "" if target_s is None else ("  meets" if best <= target_s else "  misses")
    target = "" if target_s is None else f"  target <= {target_s:.2f} s{verdict}"
    print(f"{name:34s} best {best:6.3f} s  median {median:6.3f} s{target}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=7, help="runs of each command")
    parser.add_argument("--ulog", type=Path, default=SAMPLE_ULOG)
    parser.add_argument("--no-first-run", action="store_true", help="skip the compiling run")
    args = parser.parse_args()
    n = args.repeat
    out = Path(tempfile.mkdtemp()) / "startup.mcap"
    sim = [*HIL, "sim", "exp1_t1", "--out", str(out), "--force"]
    wall_times(sim, 1)  # the numba cache filled
    print(f"whole-process wall time, {n} runs each, on {os.cpu_count()} cores, bytecode cached")
    row("python -c pass (the floor)", wall_times([sys.executable, "-c", "pass"], n), None)
    row(
        "import numpy, polars (the floor)",
        wall_times([sys.executable, "-c", "import numpy, polars"], n),
        None,
    )
    row("hil --help", wall_times([*HIL, "--help"], n), 0.15)
    row(
        "import numpy, numba (the floor)",
        wall_times([sys.executable, "-c", "import numpy, numba"], n),
        None,
    )
    # numba's own first call of a function it loads from its cache: it fills its typing and
    # lowering registries (and its BLAS check imports scipy.linalg), whatever the function
    tiny = Path(tempfile.mkdtemp())
    (tiny / "tiny_cached.py").write_text(
        "import numba\n\n\n@numba.njit(cache=True)\ndef one_more(x):\n    return x + 1\n"
    )
    first_call = [  # then its objects frozen out of the collector, as hil's exit does
        sys.executable, "-c", "import gc, tiny_cached; tiny_cached.one_more(1); gc.freeze()"
    ]  # fmt: skip
    tiny_env = {**CHILD_ENV, "PYTHONPATH": str(tiny)}
    wall_times(first_call, 1, tiny_env)  # compiled into the cache
    row("numba cached call (the floor)", wall_times(first_call, n, tiny_env), None)
    row("hil sim exp1_t1 (warm)", wall_times(sim, n), 0.35)
    if args.ulog.is_file():
        size_mb = args.ulog.stat().st_size / 1e6
        row(
            "import pyulog; parse (the floor)",
            wall_times(
                [sys.executable, "-c", f"from pyulog import ULog; ULog({str(args.ulog)!r})"], n
            ),
            None,
        )
        row(
            f"hil analyze ULog ({size_mb:.1f} MB)",
            wall_times([*HIL, "analyze", str(args.ulog)], n),
            0.35,
        )
    else:
        print(f"hil analyze ULog: skipped ({args.ulog} not present)")
    if not args.no_first_run:
        with tempfile.TemporaryDirectory() as cache:  # an empty numba cache: what install leaves
            env = {**CHILD_ENV, "NUMBA_CACHE_DIR": cache}
            row("first hil sim (compiling)", wall_times(sim, 1, env), 3.0)
        with tempfile.TemporaryDirectory() as cache:
            env = {**CHILD_ENV, "NUMBA_CACHE_DIR": cache}
            row("hil warm-up (empty cache)", wall_times([*HIL, "warm-up"], 1, env), None)


if __name__ == "__main__":
    main()
