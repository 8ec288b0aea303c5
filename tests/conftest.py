"""Shared fixtures: flights are simulated once per test session and reused."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import pytest

from hil.scenario import Scenario, load_scenario
from hil.sim import SimResult, simulate

pytest_plugins = ["pytester"]

REPO = Path(__file__).resolve().parents[1]
SHARED_REAL = REPO.parent / "shared" / "data" / "real"


@cache
def scenario(name: str) -> Scenario:
    return load_scenario(name)


@cache
def flight(name: str, controller: str | None = None) -> SimResult:
    """One simulated flight of a bundled scenario, cached for the session."""
    return simulate(scenario(name), controller)


@pytest.fixture
def real_data() -> Path:
    if not SHARED_REAL.is_dir():
        pytest.skip(f"third-party logs not present at {SHARED_REAL} (a fresh clone has none)")
    return SHARED_REAL


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Close the buses a failed test left open: their Zenoh threads would keep the test process
    from exiting. Named, so that the leak is seen."""
    from hil.bus import Bus

    leaked = Bus.open_buses()
    for bus in leaked:
        bus.close()
    if leaked:
        names = ", ".join(sorted(b.config.process for b in leaked))
        print(f"\nconftest: closed {len(leaked)} bus(es) left open by the tests: {names}")
