"""Shared data for the recording tests."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from hil.recording.schema import COLUMNS


def random_columns(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """All canonical columns with random values (NaN, inf and -0.0 sprinkled in).

    ``t`` is whole nanoseconds divided by 1e9, so it round trips exactly through the stamps.
    """
    rng = np.random.default_rng(seed)
    columns = {}
    for name in COLUMNS:
        if name == "t":
            continue
        values = rng.standard_normal(n) * 10.0 ** rng.integers(-6, 6, n)
        special = rng.integers(0, n, 4)
        values[special] = [np.nan, np.inf, -np.inf, -0.0]
        columns[name] = values
    steps = rng.integers(500_000, 1_500_000, n)  # about 1 kHz, irregular
    columns["t"] = np.cumsum(steps) / 1e9
    return columns


@pytest.fixture
def columns() -> dict[str, np.ndarray]:
    return random_columns(2000)


@pytest.fixture
def make_columns() -> Callable[..., dict[str, np.ndarray]]:
    return random_columns
