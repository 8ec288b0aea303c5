"""The streaming ``hil sim`` recording: pieces equal the whole, a killed writer is salvaged with
no outcome, a finished one carries its status and reason."""

from __future__ import annotations

import itertools
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from hil.recording import (
    EVENTS_TOPIC,
    RUN_METADATA_NAME,
    FlightWriter,
    RecordingPathError,
    RecordingWarning,
    read_flight,
)
from hil.recording.messages import Event
from hil.recording.schema import STATE_COLUMNS
from hil.sim import SimResult
from hil.sim.record import SimRecording, sim_outcome, write_sim_result
from tests.conftest import flight

SCENARIO = "exp2_landing"  # platform and sensor topics, release and touchdown events


def _pieces(result: SimResult, seed: int) -> list[tuple[dict[str, np.ndarray], list[Event]]]:
    """The flight cut at random rows (empty pieces included), each piece with the events up to
    its last row's time (the rest with the last piece), as the simulator's sink gets them."""
    n = result.columns["t"].size
    rng = np.random.default_rng(seed)
    cuts = np.sort(rng.integers(0, n, 40))
    bounds = [0, *cuts.tolist(), n]
    pieces = []
    k_event = 0
    for lo, hi in itertools.pairwise(bounds):
        columns = {name: col[lo:hi].copy() for name, col in result.columns.items()}
        t_hi = result.columns["t"][hi - 1] if hi > 0 else -1.0
        k_next = k_event
        while k_next < len(result.events) and result.events[k_next].t <= t_hi:
            k_next += 1
        if hi == n:
            k_next = len(result.events)
        pieces.append((columns, list(result.events[k_event:k_next])))
        k_event = k_next
    return pieces


def _quiet_read(path: Path):  # type: ignore[no-untyped-def]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordingWarning)
        return read_flight(path)


def test_appended_in_pieces_reads_back_as_the_whole(tmp_path: Path) -> None:
    result = flight(SCENARIO)
    assert {e.kind for e in result.events} >= {"release", "touchdown_platform"}
    whole = tmp_path / "whole.mcap"
    write_sim_result(whole, result)
    streamed = tmp_path / "streamed.mcap"
    pieces = _pieces(result, seed=3)
    assert any(c["t"].size == 0 for c, _ in pieces)
    with SimRecording(streamed, result.scenario, result.controller, result.seed) as rec:
        for columns, events in pieces:
            rec.append(columns, events)
        rec.finish(*sim_outcome(result))
    assert rec.rows == result.columns["t"].size
    a, b = read_flight(whole), read_flight(streamed)
    assert a.salvage.complete and b.salvage.complete
    assert a.frame.equals(b.frame)
    assert np.array_equal(a.frame["x"].to_numpy(), result.columns["x"])
    assert a.events == b.events

    def to_the_ns(events: list[Event]) -> list[tuple[int, str, str, tuple[float, ...]]]:
        """An event as the file holds it: its time to the nanosecond (4.8100000000000005 s,
        the flight's 481st tick, reads back as 4.81 s)."""
        return [(round(e.t * 1e9), e.kind, e.detail, tuple(e.values)) for e in events]

    assert to_the_ns(a.events) == to_the_ns(sorted(result.events, key=lambda e: e.t))
    assert a.metadata == b.metadata
    assert b.metadata["status"] == result.status.value == "COMPLETE"
    assert b.metadata["reason"] == result.reason
    assert b.metadata["controller"] == "adaptive" and b.metadata["scenario"] == SCENARIO


def test_each_append_is_on_disk_when_it_returns(tmp_path: Path) -> None:
    """After every append, the bytes on disk (as a kill would leave them) hold every row and
    event appended so far, and no outcome."""
    result = flight(SCENARIO)
    path = tmp_path / "live.mcap"
    appended = 0
    with SimRecording(path, result.scenario) as rec:
        for k, (columns, events) in enumerate(_pieces(result, seed=4)):
            rec.append(columns, events)
            appended += columns["t"].size
            if k % 5 or appended == 0:
                continue
            cut = tmp_path / "cut.mcap"
            cut.write_bytes(path.read_bytes())
            salvaged = _quiet_read(cut)
            assert not salvaged.salvage.complete and salvaged.salvage.lost_bytes == 0
            assert salvaged.frame.height == appended
            assert salvaged.frame["x"].to_numpy().tobytes() == (
                result.columns["x"][:appended].tobytes()
            )
            t_last = result.columns["t"][appended - 1]
            assert len(salvaged.events) == sum(e.t <= t_last for e in result.events)
            assert "status" not in salvaged.metadata and "reason" not in salvaged.metadata
            assert salvaged.metadata["scenario"] == SCENARIO
        rec.finish("COMPLETE", "ran")


KILLED_CHILD = textwrap.dedent(
    """
    import os, sys
    from hil.scenario import load_scenario
    from hil.sim import simulate
    from hil.sim.record import SimRecording
    result = simulate(load_scenario("exp1_t1"))
    rec = SimRecording(sys.argv[1], result.scenario)
    n = int(sys.argv[2])
    for lo in range(0, n, 7):
        hi = min(n, lo + 7)
        rec.append({k: v[lo:hi] for k, v in result.columns.items()}, [])
    os._exit(0)  # no finish, no close: as if killed
    """
)


def test_killed_writer_is_salvaged_without_a_status(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    n = 333
    subprocess.run([sys.executable, "-c", KILLED_CHILD, str(path), str(n)], check=True)
    with pytest.warns(RecordingWarning, match="not closed by its writer"):
        salvaged = read_flight(path)
    assert not salvaged.salvage.complete
    assert "status" not in salvaged.metadata and "reason" not in salvaged.metadata
    assert salvaged.metadata["source"] == "hil sim"
    whole = flight("exp1_t1")
    assert salvaged.frame.height == n  # every append was on disk
    assert np.array_equal(salvaged.frame["x"].to_numpy(), whole.columns["x"][:n])
    np.testing.assert_allclose(salvaged.frame["t"].to_numpy(), whole.columns["t"][:n], atol=1e-9)


def test_closed_without_finish_has_no_status_and_interrupt_is_recorded(tmp_path: Path) -> None:
    result = flight("exp1_t1")
    closed = tmp_path / "closed.mcap"
    with SimRecording(closed, result.scenario) as rec:
        rec.append({k: v[:50] for k, v in result.columns.items()})
    got = read_flight(closed)
    assert got.salvage.complete and "status" not in got.metadata

    interrupted = tmp_path / "interrupted.mcap"
    with pytest.raises(KeyboardInterrupt), SimRecording(interrupted, result.scenario) as rec:
        rec.append({k: v[:50] for k, v in result.columns.items()})
        raise KeyboardInterrupt
    got = read_flight(interrupted)
    assert got.metadata["status"] == "INTERRUPTED" and got.frame.height == 50

    failed = tmp_path / "failed.mcap"
    with pytest.raises(RuntimeError), SimRecording(failed, result.scenario) as rec:
        rec.append({k: v[:50] for k, v in result.columns.items()})
        raise RuntimeError("simulator bug")
    assert "status" not in read_flight(failed).metadata


def test_outcome_is_one_metadata_record_at_the_end(tmp_path: Path) -> None:
    result = flight("exp1_t1")
    path = tmp_path / "done.mcap"
    write_sim_result(path, result)
    with open(path, "rb") as f:
        reader = make_reader(f)
        records = list(reader.iter_metadata())
        summary = reader.get_summary()
    assert summary is not None
    names = [m.name for m in records]
    assert names == ["hil", "hil_clock", RUN_METADATA_NAME]
    start, run = records[0].metadata, records[2].metadata
    assert "status" not in start and "reason" not in start  # one place: the end
    assert run["status"] == "COMPLETE" and run["reason"] == result.reason
    assert "final_error" in run
    index = {m.name: m.offset for m in summary.metadata_indexes}
    last_chunk = max(c.chunk_start_offset for c in summary.chunk_indexes)
    assert index[RUN_METADATA_NAME] > last_chunk  # after the data


def test_append_checks_and_never_overwrites_without_force(tmp_path: Path) -> None:
    result = flight("exp1_t1")
    path = tmp_path / "r.mcap"
    path.write_bytes(b"an earlier recording")
    with pytest.raises(RecordingPathError, match=r"exists.*--force"):
        SimRecording(path, result.scenario)
    assert path.read_bytes() == b"an earlier recording"
    with SimRecording(path, result.scenario, force=True) as rec:
        rec.append({k: v[:10] for k, v in result.columns.items()})
        with pytest.raises(ValueError, match="columns of the first append"):
            rec.append({k: v[10:20] for k, v in result.columns.items() if k != "tension"})
        with pytest.raises(ValueError, match="before the previous one"):
            rec.append({k: v[5:8] for k, v in result.columns.items()})
        rec.finish("COMPLETE", "ok")
    assert read_flight(path).frame.height == 10


def test_events_may_come_out_of_stamp_order(tmp_path: Path) -> None:
    """Events keep their own stamps (late ones are not moved forward); the reader sorts."""
    path = tmp_path / "events.mcap"
    t = np.arange(1000, dtype=np.int64) * 1_000_000
    state = np.zeros((1000, len(STATE_COLUMNS)))
    with FlightWriter(path, {}, start_ns=0) as writer:
        writer.write_rows("/hil/state", t[:500], state[:500])
        writer.write_event(400_000_000, "later")
        writer.flush()
        writer.write_event(100_000_000, "earlier, sent late")
        writer.write_rows("/hil/state", t[500:], state[500:])
    with open(path, "rb") as f:
        messages = make_reader(f).iter_messages(log_time_order=False)
        in_file = [m.log_time for _, c, m in messages if c.topic == EVENTS_TOPIC]
    assert in_file == [400_000_000, 100_000_000]  # file order: as they came, true stamps
    got = read_flight(path).events
    assert [(e.t, e.kind) for e in got] == [(0.1, "earlier, sent late"), (0.4, "later")]
