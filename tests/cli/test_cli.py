"""The `hil` command line: JSON contract, exit codes, one-line errors, metrics consistency."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hil.cli import main

METRIC_KEYS = {
    "theta_x_max_deg", "theta_y_max_deg", "theta_x_rms_deg", "theta_y_rms_deg",
    "e_x_max", "e_y_max", "e_z_max", "e_l_max", "e_x_rms", "e_y_rms", "e_z_rms", "e_l_rms",
}  # fmt: skip


def test_sim_json_contract(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`hil sim --json` prints one object with status, log, final_error and the 12 metrics."""
    out = tmp_path / "f.mcap"
    argv = ["sim", "exp1_t1", "--controller", "lqr", "--ideal", "--out", str(out), "--json"]
    code = main(argv)
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert data["status"] == "COMPLETE" and data["controller"] == "lqr"
    assert data["log"] == str(out) and out.stat().st_size > 0
    assert len(data["final_error"]) == 4 and max(abs(v) for v in data["final_error"]) < 0.01
    assert set(data["metrics"]) == METRIC_KEYS


def test_sim_metrics_equal_those_of_the_recording(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The metrics `hil sim` prints equal those computed from its recording read back."""
    from analysis.metrics import flight_metrics
    from hil.recording import read_flight

    out = tmp_path / "landing.mcap"
    assert main(["sim", "exp2_landing", "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    again = flight_metrics(read_flight(out).frame)
    assert set(again) == set(printed["metrics"])
    for key, value in printed["metrics"].items():
        assert again[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    assert printed["landing"]["landed_on_platform"] is True


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["sim", "does_not_exist"], "no such scenario file"),
        (["sim", "sim1_group1", "--controller", "pd"], "no [controller.pd] table"),
    ],
)
def test_errors_are_one_line(
    argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """Bad input: exit 2 and a single line on stderr, no traceback."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err


def test_bad_scenario_file_exit_code(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A scenario with a negative mass exits 2 naming the file and the key."""
    from hil.scenario.loader import SCENARIO_DIR

    bad = tmp_path / "neg.toml"
    bad.write_text((SCENARIO_DIR / "exp1_t1.toml").read_text().replace("M = 1.74", "M = -1.74"))
    assert main(["sim", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "plant.M: must be > 0" in err and err.count("\n") == 1


def test_sim_prints_the_lost_motion_capture_frames(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A scenario whose [sensor] loses frames: `hil sim` counts them with the other events (in
    --json's counts and on the summary's events line), the first one in the events."""
    from hil.scenario.loader import SCENARIO_DIR

    text = (SCENARIO_DIR / "exp2_landing.toml").read_text()
    old = "enabled = false      # the Qualisys model"
    assert old in text
    lossy = tmp_path / "lossy.toml"
    lossy.write_text(text.replace(old, "dropout = 0.3\nenabled = true       # the Qualisys model"))
    assert main(["sim", str(lossy), "--out", str(tmp_path / "a.mcap"), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    n = data["counts"]["frame_dropped"]
    frames = 15 * 200 + 1
    assert abs(n - 0.3 * frames) < 5 * (frames * 0.3 * 0.7) ** 0.5
    assert [e["kind"] for e in data["events"]].count("frame_dropped") == 1
    assert main(["sim", str(lossy), "--out", str(tmp_path / "b.mcap")]) == 0
    events_line = [line for line in capsys.readouterr().out.splitlines() if "events " in line]
    assert len(events_line) == 1 and f"frame_dropped {n}" in events_line[0], events_line


def test_unknown_controller_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    """argparse rejects an unknown controller name with exit 2."""
    with pytest.raises(SystemExit) as exc:
        main(["sim", "exp1_t1", "--controller", "mpc"])
    assert exc.value.code == 2


def test_console_script_runs(tmp_path: Path) -> None:
    """The installed `hil` entry point runs a scenario end to end in a fresh process."""
    exe = Path(sys.executable).with_name("hil")
    out = tmp_path / "s.mcap"
    proc = subprocess.run(
        [str(exe), "sim", "exp1_t2", "--out", str(out)], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    assert "COMPLETE" in proc.stdout and out.exists()


def test_version_is_printed_on_stdout(capsys: pytest.CaptureFixture[str]) -> None:
    from importlib.metadata import version

    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    out = capsys.readouterr()
    assert out.out == f"hil {version('cablebench')}\n" and out.err == ""


def test_warm_up_compiles_each_kernel_then_loads_it(tmp_path: Path) -> None:
    """`hil warm-up` names each kernel it compiled; a flight after it loads them from the cache
    (no compilation in the flight: numba's dispatcher has its signature already)."""
    out = subprocess.run(
        [sys.executable, "-m", "hil.cli", "warm-up"], capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert [line.split(":")[0].strip() for line in lines[1:]] == [
        "the plant step (the bench's emulator)",
        "the flight loop (hil sim)",
        "the batch of flights (campaigns)",
    ]
    from hil.sim import kernel
    from hil.sim.warm import warm_up

    warm_up()
    assert kernel.fly.signatures, "the flight loop was not compiled or loaded"
