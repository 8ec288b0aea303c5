"""Acceptance checks: adaptive passes, PD fails on swing, garbage exits 2; JUnit; pytest plugin."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from functools import cache
from pathlib import Path

import pytest

from hil.cli import main


@cache
def _recordings(root: str) -> dict[str, Path]:
    """exp1_t1 flown by the adaptive controller and by PD, recorded with `hil sim`."""
    out = {}
    for ctrl in ("adaptive", "pd"):
        path = Path(root) / f"exp1_t1_{ctrl}.mcap"
        assert main(["sim", "exp1_t1", "--controller", ctrl, "--out", str(path), "--json"]) == 0
        out[ctrl] = path
    return out


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return _recordings(str(tmp_path_factory.mktemp("flights")))


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CABLEBENCH_CACHE", str(tmp_path / "cache"))


def test_adaptive_passes(recordings: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    """An adaptive exp1_t1 recording passes every criterion against PD and LQR (exit 0)."""
    capsys.readouterr()
    assert main(["accept", str(recordings["adaptive"]), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["passed"] is True
    names = {c["name"] for c in data["criteria"]}
    assert {"swing_max_x", "swing_max_y", "swing_rms_x", "swing_rms_y"} <= names
    for c in data["criteria"]:
        assert set(c) >= {"name", "value", "limit", "passed"}


def test_pd_fails_on_swing(recordings: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    """A PD exp1_t1 recording as the candidate fails the swing criteria against LQR (exit 1)."""
    capsys.readouterr()
    assert main(["accept", str(recordings["pd"]), "--baselines", "lqr", "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    failed = {c["name"] for c in data["criteria"] if not c["passed"]}
    assert failed & {"swing_max_x", "swing_max_y", "swing_rms_x", "swing_rms_y"}


def test_random_bytes_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A file of random bytes: exit 2 with one line naming the file."""
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(bytes(range(256)) * 7)
    assert main(["accept", str(junk)]) == 2
    err = capsys.readouterr().err
    assert str(junk) in err and err.count("\n") == 1 and "Traceback" not in err


def test_junit_one_case_per_criterion(recordings: dict[str, Path], tmp_path: Path) -> None:
    """The JUnit XML parses with the standard parser and holds one case per criterion."""
    xml_path = tmp_path / "accept.xml"
    json_path = tmp_path / "accept.json"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        main(["accept", str(recordings["adaptive"]), "--junit", str(xml_path), "--json"])
    data = json.loads(buf.getvalue())
    json_path.write_text(buf.getvalue())
    root = ET.parse(xml_path).getroot()
    cases = root.findall(".//testcase")
    assert len(cases) == len(data["criteria"])
    assert {c.get("name") for c in cases} == {c["name"] for c in data["criteria"]}
    assert root.find(".//failure") is None


def test_pytest_flights_plugin(recordings: dict[str, Path], pytester: pytest.Pytester) -> None:
    """`pytest --flights DIR` reports one item per flight and criterion."""
    folder = recordings["adaptive"].parent
    result = pytester.runpytest("--flights", str(folder), "-q", "-p", "no:cacheprovider")
    outcomes = result.parseoutcomes()
    n_items = outcomes.get("passed", 0) + outcomes.get("failed", 0)
    # two flights, the same criteria each; the PD flight fails its swing criteria
    assert n_items % 2 == 0 and n_items >= 2 * 10
    assert outcomes.get("failed", 0) >= 2
    result.stdout.fnmatch_lines(["*exp1_t1_pd.mcap*swing*"])


def test_refit_and_baseline_logs(
    recordings: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    """--refit flies the baselines on the fitted coefficients; --baseline-log uses a given log."""
    capsys.readouterr()
    assert main(["accept", str(recordings["adaptive"]), "--refit", "--json"]) == 0
    refit = json.loads(capsys.readouterr().out)
    assert refit["passed"] is True
    code = main(
        ["accept", str(recordings["adaptive"]), "--baselines", "",
         "--baseline-log", str(recordings["pd"]), "--json"]
    )  # fmt: skip
    given = json.loads(capsys.readouterr().out)
    assert code == 0
    swing = next(c for c in given["criteria"] if c["name"] == "swing_max_x")
    assert set(swing["baselines"]) == {"pd"}


def test_scenario_without_baseline_gains(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A scenario with no [controller.pd] table cannot fly that baseline: exit 2, one line."""
    out = tmp_path / "g1.mcap"
    assert main(["sim", "sim1_group1", "--out", str(out), "--json"]) == 0
    capsys.readouterr()
    assert main(["accept", str(out)]) == 2
    err = capsys.readouterr().err
    assert "no [controller.pd] table" in err and err.count("\n") == 1
