"""A flight's columns as the analysis reads them: a few at a time, by name.

:func:`analysis.commands.analyse` asks for the columns each of its steps needs (``get``) and
lets go of them after. A recording whose columns would take more than ``SPILL_ABOVE_BYTES`` is
decoded into temporary files (:class:`hil.recording.reader.Spill`): each ``get`` first drops
the pages of the columns used before it from memory, so what the analysis holds is its stamps
and the columns of one step, however long the flight. The arrays are the same either way, so
the analysis of a flight does not depend on where its columns are.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import polars as pl

SPILL_ABOVE_BYTES = 128 * 1024 * 1024  # analysed columns bigger than this: kept in files


def _array(frame: pl.DataFrame | Mapping[str, np.ndarray], name: str) -> np.ndarray:
    """A column as float64: of a frame, null as NaN (no copy where it has no nulls); of a
    mapping of arrays (a simulated flight's columns), the array itself where it is float64."""
    if isinstance(frame, Mapping):
        return np.asarray(frame[name], dtype=np.float64)
    import polars as pl

    return frame[name].cast(pl.Float64).to_numpy()


class FlightColumns:
    """The stamps ``t`` (s) of a flight's rows and its other columns by name (float64, NaN
    where a row has no value), from a frame or from a mapping of equal-length arrays (which
    needs no polars). ``release``: called before each ``get`` to drop the pages of the
    columns used so far (a spilled recording's :meth:`hil.recording.Flight.release`)."""

    def __init__(
        self,
        frame: pl.DataFrame | Mapping[str, np.ndarray],
        release: Callable[[], None] | None = None,
    ) -> None:
        self._frame = frame
        self._release = release
        names = frame if isinstance(frame, Mapping) else frame.columns
        self.t = _array(frame, "t") if "t" in names else np.empty(0)
        self.names = frozenset(names) - {"t"}

    def get(self, *names: str) -> tuple[np.ndarray, ...]:
        if self._release is not None:
            self._release()
        return tuple(_array(self._frame, n) for n in names)
