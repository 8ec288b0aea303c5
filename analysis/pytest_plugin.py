"""pytest plugin: ``pytest --flights DIR`` turns each flight log in DIR into test items, one per
acceptance criterion (the same criteria as ``hil accept``). Registered as the ``cablebench``
pytest11 entry point."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

FLIGHT_SUFFIXES = {".mcap", ".ulg", ".bin", ".tlog", ".bag", ".tsv", ".txt"}


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("cablebench")
    group.addoption(
        "--flights", action="store", default=None, metavar="DIR",
        help="check every flight log in DIR against the PD/LQR baselines (hil accept criteria)",
    )  # fmt: skip
    group.addoption(
        "--flights-scenario", action="store", default=None, metavar="FILE",
        help="scenario for logs that do not name theirs",
    )  # fmt: skip


class FlightFile(pytest.File):
    """One flight log: its verdict is computed once, each criterion is an item."""

    def collect(self) -> Iterator[pytest.Item]:
        from analysis.accept import accept

        scenario = self.config.getoption("--flights-scenario")
        try:
            verdict = accept(self.path, scenario)
        except Exception as exc:  # an unusable log is one failing item saying why
            yield FlightCriterion.from_parent(self, name="ingest", criterion=None, error=str(exc))
            return
        for c in verdict.criteria:
            yield FlightCriterion.from_parent(self, name=c.name, criterion=c, error="")


class FlightCriterion(pytest.Item):
    def __init__(self, *, criterion: Any, error: str, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.criterion = criterion
        self.error = error

    def runtest(self) -> None:
        if self.criterion is None:
            raise FlightCheckError(self.error)
        c = self.criterion
        if not c.passed:
            base = ", ".join(f"{k} {v:.4g}" for k, v in c.baselines.items())
            raise FlightCheckError(
                f"{c.name}: {c.value:.4g} against limit {c.limit:.4g}"
                + (f" (baselines: {base})" if base else "")
                + (f"; {c.detail}" if c.detail else "")
            )

    def repr_failure(self, excinfo: pytest.ExceptionInfo[BaseException], style: Any = None) -> str:
        if isinstance(excinfo.value, FlightCheckError):
            return str(excinfo.value)
        return str(super().repr_failure(excinfo))

    def reportinfo(self) -> tuple[Path, int, str]:
        return self.path, 0, f"{self.path.name}::{self.name}"


class FlightCheckError(Exception):
    """A criterion failed (reported as one line, no traceback)."""


def pytest_collection_modifyitems(
    session: pytest.Session, config: pytest.Config, items: list[pytest.Item]
) -> None:
    folder = config.getoption("--flights")
    if not folder:
        return
    root = Path(folder)
    if not root.is_dir():
        raise pytest.UsageError(f"--flights: {root} is not a folder")
    for path in sorted(root.iterdir()):
        if path.suffix.lower() in FLIGHT_SUFFIXES:
            items.extend(FlightFile.from_parent(session, path=path).collect())
