"""A recording read with ``spill``: its decoded columns in temporary files, the same bits as
the read into memory, and their pages out of the process's memory once released."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from hil.recording import RecordingError, read_flight, write_flight
from tests.recording.conftest import random_columns
from tests.recording.test_recording_chunked_read import _mixed_recording


def _same_bits(a: pl.DataFrame, b: pl.DataFrame) -> None:
    assert a.columns == b.columns and a.height == b.height
    for name in a.columns:
        x = a[name].cast(pl.Float64).to_numpy()
        y = b[name].cast(pl.Float64).to_numpy()
        assert np.ascontiguousarray(x).tobytes() == np.ascontiguousarray(y).tobytes(), name


def _rss_file_kib() -> int:
    """This process's resident file-backed pages (KiB): mapped files' pages in memory."""
    status = Path("/proc/self/status")
    if not status.exists():
        pytest.skip("needs /proc/self/status (Linux)")
    for line in status.read_text().splitlines():
        if line.startswith("RssFile:"):
            return int(line.split()[1])
    pytest.skip("the kernel reports no RssFile")


def test_a_spilled_read_is_the_read_into_memory(tmp_path: Path) -> None:
    """Five topics, one at 100 Hz (joined as of its latest sample), raw bus samples, events:
    every column, and a few of them, the same bits in files as in memory."""
    path = tmp_path / "mixed.mcap"
    _mixed_recording(path)
    for columns in (None, ["x", "x_d", "theta_x", "thrust"]):
        in_memory = read_flight(path, columns)
        spilled = read_flight(path, columns, spill=True)
        assert in_memory.spill is None and spilled.spill is not None
        _same_bits(in_memory.frame, spilled.frame)
        assert spilled.events == in_memory.events


def test_a_salvaged_recording_spills_as_its_columns_grow(tmp_path: Path) -> None:
    """Cut before its summary, the file gives no message counts: the spilled columns start
    small and grow (copied into bigger files), and still match the read into memory."""
    path = tmp_path / "mixed.mcap"
    _mixed_recording(path)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: int(path.stat().st_size * 0.8)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the salvage warning
        in_memory = read_flight(cut)
        spilled = read_flight(cut, spill=True)
    assert 1024 < in_memory.frame.height < 6000  # past the first capacity, short of the whole
    _same_bits(in_memory.frame, spilled.frame)


def test_released_pages_leave_the_process_and_read_back(tmp_path: Path) -> None:
    """Reading four spilled columns of 200 000 rows brings their 6.1 MiB into memory; release
    takes them out again (RssFile drops by their size), and they read back the same."""
    path = tmp_path / "long.mcap"
    write_flight(path, random_columns(200_000, seed=4))
    names = ["x", "y", "z", "theta_x"]
    flight = read_flight(path, names, spill=True)
    expected = read_flight(path, names)
    before_touch = _rss_file_kib()
    finite = [int(np.isfinite(flight.frame[n].to_numpy()).sum()) for n in names]
    touched = _rss_file_kib()
    flight.release()
    released = _rss_file_kib()
    size_kib = len(names) * 200_000 * 8 / 1024
    assert touched - before_touch >= 0.9 * size_kib
    assert touched - released >= 0.9 * size_kib
    assert finite == [int(np.isfinite(expected.frame[n].to_numpy()).sum()) for n in names]
    _same_bits(expected.frame, flight.frame)


def test_no_room_for_the_spill_is_a_one_line_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A temporary folder without room (the reservation refused, as a full disk refuses it) is
    a RecordingError naming the folder and the size, before any column is written."""
    import errno
    import os

    path = tmp_path / "f.mcap"
    write_flight(path, random_columns(3000))

    def full(fd: int, offset: int, size: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "posix_fallocate", full)
    with pytest.raises(RecordingError, match=r"no room for \d+ MB of decoded columns in .*TMPDIR"):
        read_flight(path, ["x"], spill=True)
