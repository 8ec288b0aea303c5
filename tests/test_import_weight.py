"""What each entry point imports: the heavy libraries stay out of the paths that do not use them
(``benchmarks/bench_startup.py`` prints what that saves). Each case runs in a fresh interpreter
and names the heavy modules it found loaded."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
HEAVY = ("numpy", "polars", "numba", "scipy", "pymavlink", "gpiozero", "rerun", "matplotlib")

CASES = {
    # the parser of `hil --help` (and of every command before it runs)
    "from hil.cli import build_parser; build_parser()": (),
    # a bench process before its role is known; the drivers' own libraries come with the role
    "import hil.bench.nodes": ("numpy",),
    "import hil.bench.nodes, drivers.dynamixel, hil.sim.reference": ("numpy",),
    # loading a scenario: records only, no compiled code
    "from hil.scenario import load_scenario; load_scenario('exp2_landing')": ("numpy",),
    # `hil analyze`: the tables and the metrics, no compiled model
    "import analysis.commands, analysis.metrics, analysis.phases": ("numpy", "polars"),
    # the ingest package's names for a parser
    "from analysis.ingest import KINDS": (),
    # every attitude conversion of the analysis
    "import numpy as np; from hil import frames; frames.quat_from_rotation(np.eye(3)); "
    "frames.euler_zyx_from_q_wxyz(np.array([[1.0, 0, 0, 0]]))": ("numpy",),
}


def _heavy_loaded(code: str) -> list[str]:
    probe = f"{code}\nimport sys; print(sorted(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, cwd=REPO
    ).stdout
    return eval(out.strip().splitlines()[-1])  # a list of names printed by the probe


@pytest.mark.parametrize("code", list(CASES), ids=range(len(CASES)))
def test_entry_point_imports_only_what_it_uses(code: str) -> None:
    assert _heavy_loaded(code) == sorted(CASES[code]), code


def test_analyzing_a_ulog_imports_no_compiled_model_nor_other_formats(real_data: Path) -> None:
    ulog = real_data / "px4_pyulog_sample.ulg"
    code = (
        "import contextlib, io\nfrom hil.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        f"    assert main(['analyze', {str(ulog)!r}]) == 0"
    )
    assert _heavy_loaded(code) == ["numpy", "polars"]


def test_hil_sim_imports_neither_polars_nor_the_drivers_libraries(tmp_path: Path) -> None:
    """``hil sim`` needs numpy and numba (whose first use imports scipy for its BLAS check);
    its metrics take the flight's arrays, and the flight loop's PX4 mapping comes without
    pymavlink."""
    out = tmp_path / "flight.mcap"
    code = (
        "import contextlib, io\nfrom hil.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        f"    assert main(['sim', 'exp1_t1', '--out', {str(out)!r}]) == 0"
    )
    assert _heavy_loaded(code) == ["numba", "numpy", "scipy"]
