"""A recording analysed from temporary files (too long to hold whole) gives the analysis of
the same recording in memory, and sums over blocks of rows agree with one sum."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from analysis import columns as analysis_columns
from analysis import commands, metrics
from hil.recording import Event, write_flight
from tests.recording.conftest import random_columns


def _recording(path: Path) -> None:
    """Noise with structure: the payload released at 60 % of the rows, the position frozen
    for 1.5 s (a stale stream, measured again without those rows), a setpoint far off."""
    cols = random_columns(20_000, seed=7)
    t = cols["t"]
    cols["payload_mode"] = np.where(np.arange(t.size) < 12_000, 0.0, 1.0)
    frozen = np.flatnonzero((t > 4.0) & (t <= 5.5))
    for k in ("x", "y", "z"):
        cols[k][frozen] = cols[k][frozen[0] - 1]
    cols["y_d"][15_000:15_050] = 1e9  # beyond the flown box (the noise spans 1e6)
    write_flight(path, cols, [Event(1.0, "note", "mid-air", ())])


def test_a_spilled_recording_analyses_as_in_memory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "f.mcap"
    _recording(path)
    (in_memory,), _ = commands.load_many([path], columns=commands.ANALYZE_COLUMNS)
    monkeypatch.setattr(analysis_columns, "SPILL_ABOVE_BYTES", 0)
    (spilled,), _ = commands.load_many([path], columns=commands.ANALYZE_COLUMNS)
    assert in_memory.spilled is None and spilled.spilled is not None
    expected = commands.flight_entry(in_memory)
    assert any("stops updating" in w for w in expected["warnings"])
    assert any("outside the space flown" in w for w in expected["warnings"])
    assert len(expected["metrics"]) == 12
    assert commands.flight_entry(spilled) == expected


def test_block_sums_agree_with_one_sum(monkeypatch: pytest.MonkeyPatch) -> None:
    """max |v| and the RMS of 10 007 values with NaN among them, in one block and in blocks of
    1000 rows: the same maximum, count and first and last rows; the RMS to 1e-15."""
    rng = np.random.default_rng(2)
    v = rng.standard_normal(10_007) * 3.0
    v[rng.integers(0, v.size, 50)] = np.nan
    rows = rng.random(v.size) < 0.7
    one = metrics.max_rms(rows, lambda a, b: v[a:b])
    ok = rows & np.isfinite(v)
    assert one.max == np.max(np.abs(v[ok])) and one.n == ok.sum()
    assert one.rms == math.sqrt(np.mean(v[ok] ** 2))  # one block: numpy's own sum, bit for bit
    assert (one.first, one.last) == (np.flatnonzero(ok)[0], np.flatnonzero(ok)[-1])
    monkeypatch.setattr(metrics, "BLOCK_ROWS", 1000)
    blocks = metrics.max_rms(rows, lambda a, b: v[a:b])
    assert (blocks.max, blocks.n, blocks.first, blocks.last) == (
        one.max, one.n, one.first, one.last,
    )  # fmt: skip
    assert blocks.rms == pytest.approx(one.rms, rel=1e-15)
