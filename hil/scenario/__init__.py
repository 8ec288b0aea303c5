"""Scenario files: typed, validated records of one paper setup (or a user's own)."""

from hil.scenario.loader import (
    Scenario,
    ScenarioError,
    bundled_scenarios,
    idealised,
    load_scenario,
    resolve_scenario_path,
)

__all__ = [
    "Scenario",
    "ScenarioError",
    "bundled_scenarios",
    "idealised",
    "load_scenario",
    "resolve_scenario_path",
]
