"""Record a ``hil sim`` flight into an MCAP file while it flies, or a finished one afterwards.

:class:`SimRecording` is the one code path: ``hil sim`` streams into it from inside
:func:`hil.sim.simulate` (its ``sink``), :func:`write_sim_result` writes a finished
:class:`SimResult` through it in one append.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING

import numpy as np

from hil import __version__
from hil.recording import FlightWriter
from hil.recording.messages import Event
from hil.scenario.loader import Scenario
from hil.sim.simulator import SimResult, simulate

if TYPE_CHECKING:
    import polars as pl


def flight_metadata(
    scenario: Scenario, controller: str, seed: int, source: str = "hil sim"
) -> dict[str, str]:
    """The start metadata (``"hil"``) of a recording made by ``source`` (``hil sim``,
    ``hil bench lockstep`` ...): scenario, controller, seed, version and plant.

    The outcome (status, reason, final error) is only known at the end: see :func:`sim_outcome`.
    """
    return {
        "scenario": scenario.name,
        "scenario_path": scenario.source_path,
        "scenario_sha256": scenario.sha256(),
        "scenario_toml": scenario.source_text,
        "paper_ref": scenario.paper_ref,
        "controller": controller,
        "seed": str(seed),
        "version": __version__,
        "source": source,
        "plant_params": json.dumps(scenario.plant.to_dict()),
        "p_d": json.dumps([float(v) for v in scenario.p_d]),
    }


def sim_outcome(result: SimResult) -> tuple[str, str, dict[str, str]]:
    """(status, reason, extra) of a finished run for :meth:`SimRecording.finish`."""
    extra = {"final_error": json.dumps([float(v) for v in result.final_error])}
    return result.status.value, result.reason, extra


class SimRecording:
    """A simulated flight streamed into an MCAP recording as it flies.

    Contract:

    * The constructor creates ``path`` (its folder too) and writes the start metadata
      (:func:`flight_metadata`; ``controller`` None is the scenario's default, ``seed`` None the
      scenario's). An existing ``path`` is a :class:`~hil.recording.RecordingPathError` and is
      left as it was unless ``force`` (then it is replaced).
    * :meth:`append` takes the *new* rows as canonical columns: a mapping from column name to
      a 1-D array, every array of the same length n >= 0, ``t`` (flight time, s) included and
      non-decreasing, not before the last row appended before; the same column names in every
      call (the first call fixes them; a topic's columns come all or none, as in
      :meth:`hil.recording.FlightWriter.write_columns`), and the events not given before (any
      stamps, any order). When it returns, those rows and events are written and the file is
      flushed to the operating system: a process killed after that has them in its file (the
      reader salvages it). A kill loses only what was not yet appended, so a caller that
      appends at least every 0.1 s of flight time loses at most 0.1 s of flight. The arrays
      are encoded during the call and not kept; the caller may reuse them. Cost: one zstd
      chunk per call, about 0.1-0.3 ms for 10-100 rows of every topic on this machine.
    * :meth:`finish` writes the run's outcome (metadata ``"hil_run"``: ``status``, ``reason``
      and ``extra``, str -> str) after the data and closes the file (summary, footer); nothing
      can be appended after. A recording that is never finished (killed, or :meth:`close`
      without :meth:`finish`) has no outcome: the reader gives no ``status``.
    * As a context manager: leaving the block closes the file; if the block raised
      KeyboardInterrupt before :meth:`finish`, the outcome ``INTERRUPTED`` is written first;
      any other exception leaves the outcome unknown (no ``status``), as a kill would.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        scenario: Scenario,
        controller: str | None = None,
        seed: int | None = None,
        *,
        force: bool = False,
    ) -> None:
        name = controller or scenario.default_controller
        if name not in scenario.controllers:
            raise KeyError(
                f"controller {name!r} not in scenario {scenario.name!r} "
                f"(it has: {', '.join(scenario.controllers)})"
            )
        self.path = Path(path)
        self.controller = name
        self.seed = scenario.sim.seed if seed is None else int(seed)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = FlightWriter(
            self.path, flight_metadata(scenario, name, self.seed), overwrite=force
        )
        self._columns: frozenset[str] | None = None
        self.rows = 0  # rows appended so far
        self.finished = False

    def append(self, columns: Mapping[str, np.ndarray], events: Sequence[Event] = ()) -> None:
        """Write the new rows and events and flush the file (see the class's contract)."""
        names = frozenset(columns)
        if self._columns is None:
            self._columns = names
        elif names != self._columns:
            added = ", ".join(sorted(names - self._columns)) or "none"
            gone = ", ".join(sorted(self._columns - names)) or "none"
            raise ValueError(
                f"{self.path}: append needs the columns of the first append "
                f"(added: {added}; missing: {gone})"
            )
        self._writer.write_columns(columns, events)
        self._writer.flush()
        self.rows += len(columns["t"])

    def finish(self, status: str, reason: str, extra: Mapping[str, str] | None = None) -> None:
        """Write the run's outcome and close the file."""
        self._writer.write_outcome(status, reason, extra)
        self.finished = True
        self._writer.close()

    def close(self) -> None:
        """Close the file without an outcome (unless :meth:`finish` wrote one). Idempotent."""
        self._writer.close()

    def __enter__(self) -> SimRecording:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is not None and issubclass(exc_type, KeyboardInterrupt) and not self.finished:
            self.finish("INTERRUPTED", "Ctrl-C")
        self.close()


def simulate_recorded(
    recording: SimRecording,
    scenario: Scenario,
    controller: str | None = None,
    seed: int | None = None,
    progress: Callable[[float], None] | None = None,
) -> SimResult:
    """Fly with ``recording.append`` as the simulator's sink: the rows and events are streamed
    to disk at least every ``SINK_INTERVAL_S`` of flight time. The recording is not finished
    here (the caller writes the outcome)."""
    return simulate(scenario, controller, seed=seed, progress=progress, sink=recording.append)


def write_sim_result(path: str | Path, result: SimResult, *, force: bool = True) -> pl.DataFrame:
    """Write a finished ``result`` to ``path`` (parents created, an existing file replaced
    unless ``force=False``); return its canonical frame."""
    with SimRecording(path, result.scenario, result.controller, result.seed, force=force) as rec:
        rec.append(result.columns, result.events)
        rec.finish(*sim_outcome(result))
    import polars as pl

    return pl.DataFrame(result.columns)
