"""Write a finished simulation as a flight recording (MCAP) with its metadata."""

from __future__ import annotations

import json
from pathlib import Path

import polars as pl

from hil import __version__
from hil.recording import write_flight
from hil.sim.simulator import SimResult


def sim_metadata(result: SimResult) -> dict[str, str]:
    """The recording's metadata: scenario, controller, seed, version, status and plant."""
    sc = result.scenario
    return {
        "scenario": sc.name,
        "scenario_path": sc.source_path,
        "scenario_sha256": sc.sha256(),
        "scenario_toml": sc.source_text,
        "paper_ref": sc.paper_ref,
        "controller": result.controller,
        "seed": str(result.seed),
        "version": __version__,
        "source": "hil sim",
        "status": result.status.value,
        "reason": result.reason,
        "plant_params": json.dumps(sc.plant.to_dict()),
        "p_d": json.dumps([float(v) for v in sc.p_d]),
        "final_error": json.dumps([float(v) for v in result.final_error]),
    }


def write_sim_result(path: str | Path, result: SimResult) -> pl.DataFrame:
    """Write ``result`` to ``path`` (parents created); return its canonical frame."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_flight(path, result.columns, result.events, sim_metadata(result))
    return pl.DataFrame(result.columns)
