"""`hil analyze | fit | report | convert | view` on real files, as a user runs them."""

from __future__ import annotations

import json
from pathlib import Path

import polars as pl
import pytest

from hil.cli import main
from tests.conftest import SHARED_REAL

SITL_ULOG = SHARED_REAL / "px4_pyulog_sample_px4_events_sitl.ulg"


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:  # type: ignore[type-arg]
    """A `hil sim --ideal` recording of exp1_t2 and the summary `hil sim --json` printed for it
    (the fit recovers the plant's coefficients where f and f_l act as recorded: with the rotor
    model the thrust is the motors', not the command, and d_z comes out 0.51 for 0.3)."""
    import contextlib
    import io

    path = tmp_path_factory.mktemp("sim") / "exp1_t2.mcap"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["sim", "exp1_t2", "--ideal", "--out", str(path), "--json"]) == 0
    return path, json.loads(buf.getvalue())


def test_analyze_equals_sim_metrics(sim_log, capsys: pytest.CaptureFixture[str]) -> None:  # type: ignore[no-untyped-def]
    """The metrics `hil analyze` computes on a `hil sim` recording equal those sim printed."""
    path, printed = sim_log
    capsys.readouterr()
    assert main(["analyze", str(path), "--json"]) == 0
    flights = json.loads(capsys.readouterr().out)["flights"]
    assert len(flights) == 1
    entry = flights[0]
    assert entry["kind"] == "mcap-hil" and entry["log"] == str(path)
    assert entry["duration_s"] == pytest.approx(printed["duration_s"])
    assert set(entry["metrics"]) == set(printed["metrics"])
    for key, value in printed["metrics"].items():
        assert entry["metrics"][key] == pytest.approx(value, rel=1e-9, abs=1e-12), key


def test_analyze_reads_only_the_columns_it_uses(sim_log: tuple[Path, dict[str, object]]) -> None:
    """`hil analyze` decodes only ANALYZE_COLUMNS of a recording, and says exactly what the
    analysis of the whole frame says."""
    from analysis import commands

    path, _ = sim_log
    some = commands.load(path, columns=commands.ANALYZE_COLUMNS)
    assert set(some.frame.columns) == {"t", *commands.ANALYZE_COLUMNS}
    whole = commands.load(path)
    assert len(whole.frame.columns) > len(some.frame.columns)
    assert commands.analyze([path])["flights"] == [commands.flight_entry(whole)]


def test_analyze_px4_sitl_against_trajectory_setpoint(capsys: pytest.CaptureFixture[str]) -> None:
    """A PX4 SITL ULog: position tracking errors against trajectory_setpoint, no swing keys."""
    if not SITL_ULOG.exists():
        pytest.skip(f"third-party log not present: {SITL_ULOG} (a fresh clone has none)")
    assert main(["analyze", str(SITL_ULOG), "--json"]) == 0
    entry = json.loads(capsys.readouterr().out)["flights"][0]
    assert entry["kind"] == "ulog"
    m = entry["metrics"]
    assert {"e_x_max", "e_y_max", "e_z_max", "e_x_rms", "e_y_rms", "e_z_rms"} <= set(m)
    assert not any(k.startswith("theta") or k.startswith("e_l") for k in m)
    assert 0 < m["e_x_rms"] < 1.0 and 0 < m["e_z_max"] < 3.0
    assert any("trajectory_setpoint" in n for n in entry["notes"])


def test_fit_json_keys(sim_log, capsys: pytest.CaptureFixture[str]) -> None:  # type: ignore[no-untyped-def]
    """`hil fit --json`: d_x .. d_p and a [low, high] ci95 pair for each; close to the plant."""
    path, _ = sim_log
    capsys.readouterr()
    assert main(["fit", str(path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    for key, truth in (("d_x", 0.3), ("d_y", 0.3), ("d_z", 0.3), ("d_l", 0.2), ("d_p", 0.1)):
        lo, hi = data["ci95"][key]
        assert lo <= data[key] <= hi
        assert data[key] == pytest.approx(truth, rel=0.05), key


def test_report_and_convert_and_view(sim_log, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """report.md with tables and figures; parquet round trip; an .rrd recording is written."""
    path, _ = sim_log
    out = tmp_path / "report"
    assert main(["report", str(path), "--out", str(out)]) == 0
    text = (out / "report.md").read_text()
    assert "Table II / III" in text and "theta_x_max_deg" in text and "d_p =" in text
    assert (out / "figures" / "states.png").stat().st_size > 10_000
    assert (out / "figures" / "paths.pdf").exists()
    pq = tmp_path / "f.parquet"
    assert main(["convert", str(path), "--to", "parquet", "--out", str(pq)]) == 0
    from hil.recording import read_flight

    original = read_flight(path).frame
    again = pl.read_parquet(pq)
    assert again.columns == original.columns and again.equals(original)
    rrd = tmp_path / "f.rrd"
    assert main(["view", str(path), "--out", str(rrd)]) == 0
    assert rrd.stat().st_size > 10_000


def test_unreadable_log_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Random bytes: one line naming the file, exit 2."""
    junk = tmp_path / "junk.ulg"
    junk.write_bytes(b"\x13\x37" * 500)
    assert main(["analyze", str(junk)]) == 2
    err = capsys.readouterr().err
    assert str(junk) in err and err.count("\n") == 1


def test_analyze_csv_table(sim_log, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """`hil analyze --csv` writes one row per flight with the metric columns."""
    path, printed = sim_log
    out = tmp_path / "m.csv"
    assert main(["analyze", str(path), "--csv", str(out)]) == 0
    table = pl.read_csv(out)
    assert table["flight"].to_list() == [str(path)]
    assert table["e_x_rms"][0] == pytest.approx(printed["metrics"]["e_x_rms"], rel=1e-12)


def _pose_log(path: Path) -> Path:
    """A pose text file: a log any command reads, without payload, thrust or setpoints."""
    lines = [f"{1000 + i / 50:.3f} {0.01 * i:.4f} 0.0 1.0 0 0 0 1" for i in range(200)]
    path.write_text("# time x y z qx qy qz qw\n" + "\n".join(lines) + "\n")
    return path


def test_batch_reports_every_good_log_and_names_each_bad_one(
    sim_log,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],  # type: ignore[no-untyped-def]
) -> None:
    path, printed = sim_log
    pose = _pose_log(tmp_path / "track.txt")
    junk = tmp_path / "junk.ulg"
    junk.write_bytes(b"\x13\x37" * 500)
    missing = tmp_path / "nope.tlog"
    capsys.readouterr()
    logs = [str(path), str(junk), str(pose), str(missing)]
    assert main(["analyze", *logs, "--json"]) == 1
    captured = capsys.readouterr()
    data = json.loads(captured.out)
    assert [e["log"] for e in data["flights"]] == [str(path), str(pose)]
    assert [b["log"] for b in data["failed"]] == [str(junk), str(missing)]
    assert data["flights"][0]["metrics"]["e_x_rms"] == pytest.approx(printed["metrics"]["e_x_rms"])
    err = captured.err.splitlines()
    assert len(err) == 2 and str(junk) in err[0] and str(missing) in err[1]
    # the text output lists the good ones too
    assert main(["analyze", *logs]) == 1
    out = capsys.readouterr().out
    assert str(path) in out and str(pose) in out
    # one bad log alone is bad input
    assert main(["analyze", str(junk)]) == 2


def test_fit_on_a_log_without_a_payload_says_what_is_missing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pose = _pose_log(tmp_path / "track.txt")
    assert main(["fit", str(pose), "--scenario", "exp2_landing"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(pose) in err
    assert "x_p, y_p, z_p (payload position)" in err and "f_l (cable force, N)" in err
    assert "internal error" not in err


def test_fit_on_px4_sitl_ulog(capsys: pytest.CaptureFixture[str]) -> None:
    """What README suggests for foreign logs: exit 2 naming the missing payload, no traceback."""
    if not SITL_ULOG.exists():
        pytest.skip(f"third-party log not present: {SITL_ULOG} (a fresh clone has none)")
    assert main(["fit", str(SITL_ULOG), "--scenario", "exp2_landing"]) == 2
    err = capsys.readouterr().err
    assert "payload position" in err and "internal error" not in err and err.count("\n") == 1


def test_report_events_with_their_text(tmp_path: Path) -> None:
    if not SITL_ULOG.exists():
        pytest.skip(f"third-party log not present: {SITL_ULOG} (a fresh clone has none)")
    out = tmp_path / "r"
    assert main(["report", str(SITL_ULOG), "--out", str(out)]) == 0
    text = (out / "report.md").read_text()
    assert "mode: AUTO_TAKEOFF" in text and "message: " in text and "Landing detected" in text


def test_report_with_a_bad_log_among_good_ones(sim_log, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path, _ = sim_log
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"\x00" * 100)
    out = tmp_path / "r"
    assert main(["report", str(path), str(junk), "--out", str(out)]) == 1
    text = (out / "report.md").read_text()
    assert str(junk) in text and "not read" in text


def test_html_report_is_self_contained(sim_log, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """report.html beside report.md: every figure embedded, the tables, no outside reference."""
    import re

    path, _ = sim_log
    pose = _pose_log(tmp_path / "track.txt")
    out = tmp_path / "r"
    assert main(["report", str(path), str(pose), "--out", str(out)]) == 0
    page = (out / "report.html").read_text(encoding="utf-8")
    pngs = sorted((out / "figures").glob("*.png"))
    assert pngs and page.count('src="data:image/png;base64,') == len(pngs)
    assert not re.findall(r'(?:src|href)="(?!data:)', page)  # nothing to fetch
    assert "<table>" in page and "Windows and metrics" in page and "e_x_rms" in page
    assert str(pose) in page


def test_foreign_logs_get_no_empty_panels(tmp_path: Path) -> None:
    from analysis.commands import load
    from analysis.figures import figure_set, state_panels

    pose = load(_pose_log(tmp_path / "track.txt"))
    flights = [(pose.label, pose.frame)]
    assert state_panels(flights) == ["x", "y", "z"]  # no l, no swing: not drawn
    names = {p.stem for p in figure_set(flights, tmp_path / "f", pose.events, [pose.series])}
    assert names == {"states", "paths"}  # no inputs, estimates, landing, attitude, rates
