"""Scenario files: every bundled one loads; bad ones fail with one line naming file, key, bound."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.scenario import ScenarioError, bundled_scenarios, load_scenario
from hil.scenario.loader import SCENARIO_DIR

BASE = (SCENARIO_DIR / "exp1_t1.toml").read_text()


def test_bundled_scenarios_load() -> None:
    """All seven paper setups are bundled and valid."""
    names = set(bundled_scenarios())
    assert {
        "sim1_group1", "sim1_group2", "sim1_group3", "sim2_robustness",
        "exp1_t1", "exp1_t2", "exp2_landing",
    } <= names  # fmt: skip
    for name in names:
        sc = load_scenario(name)
        assert sc.duration_s > 0 and sc.controllers


def test_exp1_t1_values_from_the_paper() -> None:
    """exp1_t1 carries the printed masses, gains and trajectory parameters."""
    sc = load_scenario("exp1_t1")
    assert (sc.plant.M, sc.plant.m) == (1.74, 0.103)
    assert set(sc.controllers) == {"adaptive", "pd", "lqr"}
    assert sc.controllers["lqr"].K_p[2, 3] == -0.3875
    assert sc.controllers["adaptive"].K_p[3, 3] == 18.0
    assert list(sc.p_d) == [1.8, 2.2, 1.2, 0.9]


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (
            lambda s: s.replace("[plant]\n", "[plant]\nmass_of_moon = 3\n"),
            "unknown key 'mass_of_moon'",
        ),
        (lambda s: s.replace("m = 0.103", "m = -0.103"), "plant.m: must be > 0"),
        (
            lambda s: s.replace("pd = [1.8, 2.2, 1.2, 0.9]", "pd = [1.8, 2.2, 1.2, 0.5]"),
            "l_d must not decrease",
        ),
        (lambda s: s.replace("zeta = [1.2, 1.2, 1.2, 1.2]", "zeta = [1.2, 1.2, 1.2, 0.0]"), "zeta"),
        (lambda s: s.replace("duration_s = 15.0", "duration_s = 2.0"), "Property 2"),
        (lambda s: s + "\n[gremlins]\nx = 1\n", "unknown table [gremlins]"),
        (lambda s: s.replace("d_p = 0.1 ", "d_p = -1.0 "), "d_p: must be >= 0"),
        (lambda s: s.replace("control_hz = 100.0", "control_hz = 300.0"), "whole number"),
        (
            lambda s: s.replace("[controller.pd]\n", "[controller.pd]\nK_i = 1\n"),
            "controller.pd: unknown key 'K_i'",
        ),
        (lambda s: s.replace('kind = "logcosh"', 'kind = "spline"'), "trajectory.kind"),
        (lambda s: s.replace("[scenario]", "[scenario"), "not valid TOML"),
    ],
)
def test_bad_scenarios_fail_with_one_line(tmp_path: Path, edit, expected: str) -> None:  # type: ignore[no-untyped-def]
    """Each kind of mistake gives one ScenarioError line naming the file and what is wrong."""
    path = _write(tmp_path, edit(BASE))
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    message = str(err.value)
    assert "\n" not in message
    assert str(path) in message
    assert expected in message


def test_missing_file_names_the_bundled_ones() -> None:
    """An unknown name lists the bundled scenarios."""
    with pytest.raises(ScenarioError, match=r"bundled: .*exp1_t1"):
        load_scenario("no_such_scenario")
