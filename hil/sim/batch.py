"""Batch mode: many flights stepped by one compiled, parallel kernel (Monte Carlo campaigns).

Every flight of a batch has its own scenario values (plant, controller gains and model,
trajectory, sensor latency/noise/filter and the feed's jitter, loss and network hop, platform,
release, wind, gusts, impulses) and its own seed; flights whose rates and duration agree run
in one call of :func:`_fly_kernel`, one flight per core at a time (``numba.prange``). Each
flight is :func:`hil.sim.kernel.fly`, the compiled loop :func:`hil.sim.simulate` runs, so a
batch flight is the flight ``hil sim`` flies, to the bit (``tests/sim/test_batch_features.py``
checks each feature).

The Table II/III metrics come from the recorded rows through
:func:`analysis.metrics.flight_metrics`, as for a recording. A batch keeps of the events the
first of each kind and their counts (release, touchdown, end stop, slack, stop, winch limit,
frame dropped); the full list is the re-flown flight's.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numba
import numpy as np

from hil.model.disturbances import pack_gusts, pack_impulses
from hil.model.params import PlantParams
from hil.model.state import STATE_SIZE
from hil.recording.messages import Event
from hil.scenario.loader import Scenario
from hil.sim import kernel
from hil.sim.flight import RunStatus, landing_summary
from hil.sim.kernel import K_KINDS
from hil.sim.reference import reference_rows, start_state
from hil.sim.simulator import make_controller

# The recorded columns a batch keeps (those the metrics read), by their place in the kernel's row.
REC_COLUMNS = ("t", "payload_mode", "theta_x", "theta_y", "x", "y", "z", "l")
_REC_INDEX = np.array([kernel.ROW_COLUMNS.index(c) for c in REC_COLUMNS], dtype=np.int64)


@numba.njit(parallel=True, cache=True, error_model="numpy")
def _fly_kernel(
    X, P, G, S, ref_idx, refs_ctrl, refs_rec, ENV, IMP, GUST, WIND, CFG, Z, FD,
    h, n_steps_total, spt, spr, spf, rec_cols,
):  # pragma: no cover - compiled  # fmt: skip
    """Every flight in :func:`hil.sim.kernel.fly` in one call, one flight per core at a time;
    each keeps its recorded columns ``rec_cols`` and the first event of each kind."""
    n = X.shape[0]
    n_rec = refs_rec.shape[1]
    n_frames = Z.shape[1]
    LI = np.zeros((n, kernel.LI_SIZE), dtype=np.int64)
    REC = np.full((n, n_rec, rec_cols.shape[0]), np.nan)
    EV = np.full((n, kernel.K_SIZE, kernel.EV_WIDTH), np.nan)
    K = np.zeros((n, kernel.K_SIZE), dtype=np.int64)
    to_end = n_steps_total + 1  # no block ends: each flight in one call
    for i in numba.prange(n):
        r = ref_idx[i]
        kernel.fly(
            X[i], P[i], G[i], S[i], refs_ctrl[r], refs_rec[r], ENV[i], IMP[i], GUST[i], WIND[i],
            CFG[i], Z[i], FD[i], h, n_steps_total, spt, spr, spf, to_end, True, rec_cols, REC[i],
            np.empty((n_frames, 6)), np.empty(n_frames), LI[i], np.zeros(kernel.LF_SIZE), EV[i],
            K[i],
        )  # fmt: skip
    return LI, REC, EV, K


# ---------------------------------------------------------------------------------------------


@dataclass
class FlightOutcome:
    """One flight of a batch: how it ended, its metrics and landing, its first events."""

    status: RunStatus
    reason: str
    controller: str
    seed: int
    t_end: float
    final_state: np.ndarray
    final_error: np.ndarray  # alpha - p_d at the end (4)
    metrics: dict[str, float]
    landing: dict[str, Any]
    events: list[Event] = field(default_factory=list)  # the first of each kind
    counts: dict[str, int] = field(default_factory=dict)  # events by kind
    plant_steps: int = 0


def _shape_key(sc: Scenario) -> tuple[Any, ...]:
    """Flights with the same key share one kernel call (same step counts and record rows)."""
    s = sc.sim
    return (
        sc.duration_s, s.plant_hz, s.control_hz, s.record_hz,
        sc.sensor.enabled, sc.sensor.rate_hz if sc.sensor.enabled else 0.0,
    )  # fmt: skip


def _traj_key(sc: Scenario) -> str:
    return json.dumps(sc.raw.get("trajectory", {}), sort_keys=True, default=str)


def _pad(tables: list[np.ndarray], inert_col: int) -> np.ndarray:
    rows = max(t.shape[0] for t in tables)
    out = np.zeros((len(tables), rows, tables[0].shape[1]))
    out[:, :, inert_col] = -1.0
    for i, t in enumerate(tables):
        out[i, : t.shape[0]] = t
    return out


def fly_batch(
    scenarios: Sequence[Scenario],
    controllers: Sequence[str | None] | None = None,
    seeds: Sequence[int | None] | None = None,
) -> list[FlightOutcome]:
    """Fly every scenario (with its controller and seed; None: the scenario's) in the compiled
    kernel, in parallel; flight i equals ``simulate(scenarios[i], controllers[i], seeds[i])``."""
    from analysis.metrics import flight_metrics

    n = len(scenarios)
    if n == 0:
        raise ValueError("fly_batch: no flights given")
    controllers = list(controllers) if controllers is not None else [None] * n
    seeds = list(seeds) if seeds is not None else [None] * n
    if len(controllers) != n or len(seeds) != n:
        raise ValueError("fly_batch: one controller and one seed per scenario")
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i, sc in enumerate(scenarios):
        groups.setdefault(_shape_key(sc), []).append(i)
    results: list[FlightOutcome | None] = [None] * n
    for idx in groups.values():
        first = scenarios[idx[0]]
        sim = first.sim
        h = 1.0 / sim.plant_hz
        spt = round(sim.plant_hz / sim.control_hz)
        spr = round(sim.plant_hz / sim.record_hz)
        spf = round(sim.plant_hz / first.sensor.rate_hz) if first.sensor.enabled else 0
        n_steps = round(first.duration_s * sim.plant_hz)
        n_rec = n_steps // spr + 1
        t_rec = np.arange(n_rec) * (spr * h)
        t_ctrl = np.arange(n_steps // spt + 1) * (spt * h)
        n_frames = n_steps // spf + 1 if spf else 1
        traj_of: dict[str, int] = {}
        refs_c: list[np.ndarray] = []
        refs_r: list[np.ndarray] = []
        ref_idx = np.empty(len(idx), dtype=np.int64)
        X, P, G, S, ENV, CFG, WIND = [], [], [], [], [], [], []
        imps, gusts = [], []
        Z = np.zeros((len(idx), n_frames if spf else 1, 6))
        FD = np.empty((len(idx), n_frames))
        names: list[str] = []
        seed_used: list[int] = []
        for j, i in enumerate(idx):
            sc = scenarios[i]
            key = _traj_key(sc)
            if key not in traj_of:
                traj_of[key] = len(refs_c)
                refs_c.append(reference_rows(sc.trajectory, t_ctrl))
                refs_r.append(reference_rows(sc.trajectory, t_rec))
            ref_idx[j] = traj_of[key]
            ctrl = make_controller(sc, controllers[i])
            names.append(ctrl.name)
            seed = sc.sim.seed if seeds[i] is None else int(seeds[i])  # type: ignore[arg-type]
            seed_used.append(seed)
            X.append(start_state(sc))
            P.append(sc.plant.to_array())
            G.append(ctrl.gains)
            S.append(ctrl.initial_state())
            ENV.append(kernel.flight_env(sc))
            CFG.append(kernel.flight_config(sc))
            WIND.append(np.asarray(sc.wind, dtype=float))
            imps.append(pack_impulses(sc.impulses))
            gusts.append(pack_gusts(sc.gusts))
            if spf and sc.sensor.noise_std_m:
                Z[j] = np.random.default_rng(seed).standard_normal((n_frames, 6))
            FD[j] = kernel.frame_delays(sc, n_frames, seed)
        Xa = np.ascontiguousarray(np.stack(X))
        LI, REC, EV, K = _fly_kernel(
            Xa, np.stack(P), np.stack(G), np.stack(S), ref_idx,
            np.ascontiguousarray(np.stack(refs_c)), np.ascontiguousarray(np.stack(refs_r)),
            np.stack(ENV), _pad(imps, 5), _pad(gusts, 1), np.stack(WIND), np.stack(CFG), Z, FD,
            h, n_steps, spt, spr, spf, _REC_INDEX,
        )  # fmt: skip
        for j, i in enumerate(idx):
            sc = scenarios[i]
            nr = int(LI[j, kernel.LI_NREC])
            rows = REC[j, :nr]
            ref = refs_r[ref_idx[j]][:nr]
            columns = {
                **{c: rows[:, k] for k, c in enumerate(REC_COLUMNS)},
                "x_d": ref[:, 0], "y_d": ref[:, 1], "z_d": ref[:, 2], "l_d": ref[:, 3],
            }  # fmt: skip
            status, reason = kernel.STOPS[int(LI[j, kernel.LI_CODE])]
            reason = reason or f"ran {sc.duration_s:g} s"
            events = [kernel.event_of(EV[j, e]) for e in range(int(LI[j, kernel.LI_NEV]))]
            counts = {k: int(K[j, c]) for c, k in enumerate(K_KINDS) if K[j, c]}
            xf = Xa[j].copy()
            results[i] = FlightOutcome(
                status=status,
                reason=reason,
                controller=names[j],
                seed=seed_used[j],
                t_end=float(rows[-1, 0]),
                final_state=xf,
                final_error=xf[0:4] - sc.p_d,
                metrics=flight_metrics(columns),
                landing=landing_summary(events),
                events=events,
                counts=counts,
                plant_steps=int(LI[j, kernel.LI_STEP]),
            )
    return [r for r in results if r is not None]


# ---------------------------------------------------------------------------------------------


@dataclass
class BatchResult:
    """Per-flight outcome of a batch: status, final state and the Table II/III metrics."""

    status: list[RunStatus]
    final_state: np.ndarray  # (n, STATE_SIZE)
    final_error: np.ndarray  # (n, 4): alpha - p_d at the end
    theta_max_deg: np.ndarray  # (n, 2)
    theta_rms_deg: np.ndarray  # (n, 2)
    e_max: np.ndarray  # (n, 4)
    e_rms: np.ndarray  # (n, 4)
    plant_steps: int  # plant steps taken over all flights


def simulate_batch(
    scenario: Scenario,
    plants: Sequence[PlantParams],
    controller: str | None = None,
    gains: np.ndarray | None = None,
) -> BatchResult:
    """Fly ``scenario`` once per plant in ``plants`` in parallel (:func:`fly_batch`).

    ``gains`` is not supported any more (give the gains through the scenario's controller).
    """
    if len(plants) == 0:
        raise ValueError("simulate_batch: no plants given")
    if gains is not None:
        raise ValueError("simulate_batch: per-flight gains go through the scenarios (fly_batch)")
    out = fly_batch([replace(scenario, plant=p) for p in plants], [controller] * len(plants))

    def col(keys: tuple[str, ...]) -> np.ndarray:
        return np.array([[o.metrics.get(k, math.nan) for k in keys] for o in out])

    return BatchResult(
        status=[o.status for o in out],
        final_state=np.stack([o.final_state for o in out]),
        final_error=np.stack([o.final_error for o in out]),
        theta_max_deg=col(("theta_x_max_deg", "theta_y_max_deg")),
        theta_rms_deg=col(("theta_x_rms_deg", "theta_y_rms_deg")),
        e_max=col(tuple(f"e_{a}_max" for a in "xyzl")),
        e_rms=col(tuple(f"e_{a}_rms" for a in "xyzl")),
        plant_steps=sum(o.plant_steps for o in out),
    )


__all__ = [
    "STATE_SIZE",
    "BatchResult",
    "FlightOutcome",
    "fly_batch",
    "simulate_batch",
]
