"""Crash safety: what a killed writer leaves is salvaged, losing no more than the flush bound."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from hil.recording import (
    CHUNK_SIZE_BYTES,
    CONTROL_TOPIC,
    FLUSH_INTERVAL_S,
    STATE_TOPIC,
    Flight,
    FlightWriter,
    RecordingError,
    RecordingWarning,
    available_topics,
    read_flight,
)
from hil.recording.schema import CONTROL_COLUMNS, STATE_COLUMNS

N_STATE = len(STATE_COLUMNS)
N_CTRL = len(CONTROL_COLUMNS)
STATE_RECORD = 9 + 22 + 12 + 8 * N_STATE  # bytes of one /hil/state message record
FLUSH_INTERVAL_NS = round(FLUSH_INTERVAL_S * 1e9)


def _state(i: np.ndarray) -> np.ndarray:
    """Deterministic state rows: row i holds i + k / 100 in column k."""
    return i[:, None] + np.arange(N_STATE)[None, :] / 100.0


def _read_salvaged(path: Path) -> Flight:
    with pytest.warns(RecordingWarning, match="not closed by its writer"):
        return read_flight(path)


def _write_snapshots(path: Path) -> tuple[list[tuple[int, int, int]], np.ndarray]:
    """Stream a flight (1 kHz state, 100 Hz control, slow stretch at the end).

    After each write call, note (file size, state rows accepted, last state stamp): what a
    kill at that moment would leave on disk and what the writer had been given.
    """
    t_fast = np.arange(3000, dtype=np.int64) * 1_000_000
    t_slow = t_fast[-1] + np.arange(1, 41, dtype=np.int64) * 50_000_000  # 20 Hz
    t_state = np.concatenate([t_fast, t_slow])
    snapshots = []
    with FlightWriter(path, {"scenario": "salvage"}) as writer:
        for i0 in range(0, t_state.size, 10):
            rows = np.arange(i0, min(i0 + 10, t_state.size))
            writer.write_rows(STATE_TOPIC, t_state[rows], _state(rows))
            if i0 % 100 == 0:
                writer.write_rows(CONTROL_TOPIC, t_state[i0 : i0 + 1], np.full((1, N_CTRL), i0))
            if i0 % 1000 == 0:
                writer.write_event(int(t_state[i0]), "mark", str(i0))
            snapshots.append((os.path.getsize(path), int(rows[-1]) + 1, int(t_state[rows[-1]])))
    return snapshots, t_state


def _check_prefix(frame_x: np.ndarray, t: np.ndarray, t_state: np.ndarray) -> int:
    n = frame_x.size
    assert np.array_equal(frame_x, np.arange(n, dtype=np.float64))
    assert np.array_equal(np.round(t * 1e9).astype(np.int64), t_state[:n])
    return n


def test_kill_at_any_write_loses_at_most_the_flush_bound(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    snapshots, t_state = _write_snapshots(path)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    for k in sorted({*range(23, len(snapshots), 23), len(snapshots) - 1}):
        size, accepted, last_stamp = snapshots[k]
        cut.write_bytes(data[:size])
        flight = _read_salvaged(cut)
        assert not flight.salvage.complete and flight.salvage.lost_bytes == 0
        assert flight.metadata == {"scenario": "salvage"}
        x = flight.frame["x"].to_numpy()
        n = _check_prefix(x, flight.frame["t"].to_numpy(), t_state)
        lost = accepted - n
        assert lost * STATE_RECORD <= CHUNK_SIZE_BYTES + STATE_RECORD, (k, lost)
        if lost:
            assert last_stamp - t_state[n] < FLUSH_INTERVAL_NS, (k, lost)


def test_truncation_at_arbitrary_offsets(tmp_path: Path) -> None:
    """A torn last record (kill during a write) is dropped, with the bytes lost reported."""
    path = tmp_path / "full.mcap"
    _, t_state = _write_snapshots(path)
    data = path.read_bytes()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunk_ends = sorted(c.chunk_start_offset + c.chunk_length for c in summary.chunk_indexes)
    cut = tmp_path / "cut.mcap"
    rng = np.random.default_rng(0)
    offsets = [*rng.integers(chunk_ends[0], len(data), 12), chunk_ends[3], chunk_ends[3] + 5]
    previous = 0
    for offset in sorted(int(o) for o in offsets):
        cut.write_bytes(data[:offset])
        flight = _read_salvaged(cut)
        n = _check_prefix(flight.frame["x"].to_numpy(), flight.frame["t"].to_numpy(), t_state)
        assert n >= previous  # a longer file never yields less
        previous = n
        assert flight.salvage.read_bytes + flight.salvage.lost_bytes == offset
        complete_chunks = sum(end <= offset for end in chunk_ends)
        assert flight.salvage.read_bytes >= chunk_ends[complete_chunks - 1]
    # a file cut before its first chunk has topics but nothing to read
    first_chunk = min(c.chunk_start_offset for c in summary.chunk_indexes)
    cut.write_bytes(data[: first_chunk + 100])
    with pytest.warns(RecordingWarning), pytest.raises(RecordingError, match="no messages"):
        read_flight(cut)
    with pytest.warns(RecordingWarning):
        assert STATE_TOPIC in available_topics(cut)


def test_chunks_respect_the_flush_bound(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    _write_snapshots(path)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) > 10
    for chunk in summary.chunk_indexes:
        assert chunk.uncompressed_size < CHUNK_SIZE_BYTES + STATE_RECORD
        assert chunk.message_end_time - chunk.message_start_time < FLUSH_INTERVAL_NS
    slow = [c for c in summary.chunk_indexes if c.message_start_time > 3_000_000_000]
    assert len(slow) >= 6  # the 20 Hz stretch is cut by time, not by size


CHILD = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from hil.recording import FlightWriter, STATE_TOPIC
    writer = FlightWriter(sys.argv[1], {"run": "killed"})
    for i0 in range(0, 100_000, 20):
        rows = np.arange(i0, i0 + 20)
        state = rows[:, None] + np.arange(N_STATE)[None, :] / 100.0
        writer.write_rows(STATE_TOPIC, rows * 1_000_000, state)
        print(i0 + 20, flush=True)
        time.sleep(0.0005)
    """
).replace("N_STATE", str(N_STATE))


def test_writer_killed_mid_flight_is_salvaged(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert child.stdout is not None
        accepted = 0
        while accepted < 2000:
            line = child.stdout.readline()
            assert line, "writer process ended early"
            accepted = int(line)
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait()
    assert child.returncode == -signal.SIGKILL
    flight = _read_salvaged(path)
    assert flight.metadata == {"run": "killed"}
    n = flight.frame.height
    expected = np.arange(n)[:, None] + np.arange(N_STATE)[None, :] / 100.0
    assert np.array_equal(flight.frame.select(STATE_COLUMNS).to_numpy(), expected)
    assert n >= accepted - (CHUNK_SIZE_BYTES // STATE_RECORD + 1)


@pytest.mark.parametrize(
    "content",
    [
        b"",
        bytes(np.random.default_rng(7).integers(0, 256, 20_000, dtype=np.uint8)),
        b"time,x,y\n0.0,1.0,2.0\n",
        b"\x89MCAP0\r\n" + bytes(np.random.default_rng(8).integers(0, 256, 500, dtype=np.uint8)),
    ],
    ids=["empty", "random", "csv", "magic-then-garbage"],
)
def test_not_a_recording_is_one_clear_error(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "junk.mcap"
    path.write_bytes(content)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordingWarning)
        with pytest.raises(RecordingError) as info:
            read_flight(path)
    message = str(info.value)
    assert message.startswith(str(path)) and "\n" not in message
    assert isinstance(info.value, ValueError)
