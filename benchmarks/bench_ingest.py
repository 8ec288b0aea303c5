"""Ingest speed: a simulated flight (10 minutes by default) recorded at 1 kHz (mocap model on),
read back into the canonical frame plus the Table II/III metrics; the decode rate in messages
per second; the whole ``hil analyze`` as a process of its own (wall time, peak resident memory)
against the targets of a big log; and the floor under them: the time just to read and
decompress the file's chunks, and the size of the columns ``hil analyze`` reads (a long
recording's are spilled to temporary files: see ``analysis.columns``).

Run: .venv/bin/python benchmarks/bench_ingest.py [--minutes M] [--repeat N] [--recording PATH]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_ANALYZE_S = 3.0  # hil analyze of a 10-minute 1 kHz recording
TARGET_PEAK_MIB = 300.0  # ... and of any longer one
MIB = 1024 * 1024


def _timed_process(argv: list[str]) -> tuple[float, float]:
    """Wall time (s) and peak resident memory (MiB: the kernel's VmHWM of the process, read
    until it exits; getrusage would count the copy of this big process the child forks from)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    peak_kib = 0
    while proc.poll() is None:
        try:
            status = Path(f"/proc/{proc.pid}/status").read_text()
        except OSError:
            break
        for line in status.splitlines():
            if line.startswith("VmHWM:"):
                peak_kib = max(peak_kib, int(line.split()[1]))
        time.sleep(0.02)
    _, err = proc.communicate()
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} exited {proc.returncode}: {err.decode().strip()}")
    return time.perf_counter() - t0, peak_kib / 1024


def _write_recording(path: Path, minutes: float) -> tuple[int, float]:
    """Simulate sim1_group2 for ``minutes`` at 1 kHz with the mocap model and record it;
    (rows, seconds to write the file)."""
    from dataclasses import replace

    from hil.recording import write_flight
    from hil.scenario import load_scenario
    from hil.sim import simulate

    sc = load_scenario("sim1_group2")
    sc = replace(
        sc,
        duration_s=minutes * 60.0,
        sim=replace(sc.sim, record_hz=1000.0),
        sensor=replace(sc.sensor, enabled=True),
    )
    result = simulate(sc)
    t0 = time.perf_counter()
    write_flight(path, result.columns, result.events, {"scenario": sc.name})
    return len(result.columns["t"]), time.perf_counter() - t0


def _read_floor_s(path: Path) -> float:
    """Seconds to read every chunk record of the file and decompress it (nothing decoded)."""
    from hil.recording.reader import _chunk, _decompress

    t0 = time.perf_counter()
    with open(path, "rb") as f:
        f.seek(8)  # the magic
        while len(head := f.read(9)) == 9:
            opcode, length = head[0], int.from_bytes(head[1:9], "little")
            if opcode == 0x02:  # the footer
                break
            if opcode == 0x06:  # a chunk
                _decompress(_chunk(f.read(length)))
            else:
                f.seek(length, 1)
    return time.perf_counter() - t0


def _summary(values: list[float]) -> str:
    return f"best {min(values):.2f}, median {statistics.median(values):.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument(
        "--recording", type=Path, help="write the flight here and keep it (reused if it exists)"
    )
    parser.add_argument(
        "--no-frame", action="store_true", help="skip the in-process read of the whole frame"
    )
    args = parser.parse_args()

    from analysis.columns import SPILL_ABOVE_BYTES
    from analysis.commands import ANALYZE_COLUMNS
    from analysis.ingest import load_flight
    from analysis.metrics import flight_metrics
    from hil.recording import available_topics

    with tempfile.TemporaryDirectory() as tmp:
        path = args.recording or Path(tmp) / "long.mcap"
        t_write = None
        if not path.exists():
            _, t_write = _write_recording(path, args.minutes)
        size_mb = path.stat().st_size / 1e6
        n_topics = len([t for t in available_topics(path) if t != "/hil/events"])
        analyze_s, peaks = [], []
        for _ in range(args.repeat):  # the whole command a user runs, as a process of its own
            t_cli, peak_mib = _timed_process(
                [str(Path(sys.executable).with_name("hil")), "analyze", str(path)]
            )
            analyze_s.append(t_cli)
            peaks.append(peak_mib)
        floor_s = min(_read_floor_s(path) for _ in range(args.repeat))
        frame_s = []
        if not args.no_frame:
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                flight = load_flight(path)
                metrics = flight_metrics(flight.frame)
                frame_s.append(time.perf_counter() - t0)
                n, width = flight.frame.height, flight.frame.width
                del flight
            assert len(metrics) == 12
        else:
            flight = load_flight(path, columns=())
            n, width = flight.frame.height, len(ANALYZE_COLUMNS) + 1
            del flight
    n_messages = n * n_topics
    written = f" (written in {t_write:.2f} s)" if t_write is not None else ""
    print(
        f"{args.minutes:g} min of sim1_group2 at 1 kHz: {n} rows x {n_topics} topics = "
        f"{n_messages} messages, {size_mb:.1f} MB{written}"
    )
    if frame_s:
        print(
            f"ingest of the whole frame ({width} columns) + metrics: {_summary(frame_s)} s "
            f"of {args.repeat}; decode rate {n_messages / min(frame_s):.3g} messages/s"
        )
    print(
        f"hil analyze, whole process: {_summary(analyze_s)} s (target <= {TARGET_ANALYZE_S:g} s "
        f"for 10 min); peak {max(peaks):.0f} MiB resident (target <= {TARGET_PEAK_MIB:g} MiB)"
    )
    columns_mib = n * (len(ANALYZE_COLUMNS) + 1) * 8 / MIB
    spilled = n * len(ANALYZE_COLUMNS) * 8 > SPILL_ABOVE_BYTES
    where = "in temporary files, a step's columns in memory at a time" if spilled else "in memory"
    print(
        f"floor: reading + decompressing the chunks alone {floor_s:.2f} s (best of "
        f"{args.repeat}); the {len(ANALYZE_COLUMNS) + 1} float64 columns hil analyze reads "
        f"{columns_mib:.0f} MiB, {where} (spilled above {SPILL_ABOVE_BYTES / MIB:.0f} MiB)"
    )


if __name__ == "__main__":
    main()
