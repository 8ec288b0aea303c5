"""The paper's simulations and Exp I-T1 reproduced: convergence, antiswing ordering, robustness."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from analysis.metrics import flight_metrics
from hil.sim import RunStatus, simulate
from tests.conftest import flight, scenario


def _errors(cols: dict[str, np.ndarray]) -> np.ndarray:
    return np.stack([cols[a] - cols[f"{a}_d"] for a in "xyzl"], axis=1)


@pytest.mark.parametrize("name", ["sim1_group1", "sim1_group2", "sim1_group3"])
def test_simulation1_converges(name: str) -> None:
    """Sim I: final tracking errors < 1 cm and swing < 0.1 deg; omega_hat bounded and settling."""
    r = flight(name)
    assert r.status is RunStatus.COMPLETE
    assert np.max(np.abs(r.final_error)) < 0.01
    cols = r.columns
    assert np.degrees(abs(cols["theta_x"][-1])) < 0.1
    assert np.degrees(abs(cols["theta_y"][-1])) < 0.1
    est = np.stack([cols[k] for k in cols if k.startswith("omega_hat")], axis=1)
    assert np.all(np.isfinite(est)) and np.max(np.abs(est)) < 5.0
    t = cols["t"]
    tail = est[t >= t[-1] - 5.0]
    assert np.max(np.ptp(tail, axis=0)) < 1e-3, "estimates still moving in the last 5 s"


def test_simulation1_groups_differ_in_estimates() -> None:
    """Sim I: heavier drag (group 3) is met by a larger estimate of d_x + d_p than group 1."""
    g1 = flight("sim1_group1").columns["omega_hat_x1"][-1]
    g3 = flight("sim1_group3").columns["omega_hat_x1"][-1]
    assert g3 > g1


def test_exp1_t1_swing_ordering() -> None:
    """Exp I-T1 (Table II): the adaptive controller's swing max and RMS are below PD's and LQR's."""
    import polars as pl

    m = {
        c: flight_metrics(pl.DataFrame(flight("exp1_t1", c).columns))
        for c in ("adaptive", "pd", "lqr")
    }
    for key in ("theta_x_max_deg", "theta_y_max_deg", "theta_x_rms_deg", "theta_y_rms_deg"):
        assert m["adaptive"][key] < m["pd"][key], key
        assert m["adaptive"][key] < m["lqr"][key], key
    for c in ("adaptive", "pd", "lqr"):
        error = flight("exp1_t1", c).final_error
        assert np.max(np.abs(error[0:3])) < 0.01, c
        # the MX-64's Goal Current steps (0.33 N on the cable) and gear friction against the
        # cable gain: the winch model stops 1-1.5 cm short
        assert abs(error[3]) < 0.02, c


def test_simulation2_rejects_each_impulse() -> None:
    """Sim II: each impulse's effect on the tracking error decays (vs the flight without it)."""
    sc = scenario("sim2_robustness")
    r = flight("sim2_robustness")
    r0 = simulate(replace(sc, impulses=()))
    assert r.status is RunStatus.COMPLETE and r0.status is RunStatus.COMPLETE
    t = r.columns["t"]
    dev = np.abs(_errors(r.columns) - _errors(r0.columns))
    peaks = []
    for imp in sc.impulses:
        win = (t >= imp.start_s) & (t < imp.start_s + 10.0)
        peak = np.max(dev[win])
        at_10s = np.max(dev[np.searchsorted(t, imp.start_s + 10.0) - 1])
        assert peak > 0.05, "the impulse should visibly push the vehicle"
        assert at_10s < 0.15 * peak and at_10s < 0.03, (imp, peak, at_10s)
        peaks.append(peak)
    # the printed shifts of the quadrotor impulses: e_x = 0.3512 m, e_y = 0.3908 m
    assert peaks[0] == pytest.approx(0.3512, rel=0.25)
    assert peaks[1] == pytest.approx(0.3908, rel=0.35)
    assert np.max(np.abs(r.final_error)) < 0.01
    assert np.max(dev[t >= t[-1] - 1.0]) < 0.01


def test_exp2_lands_on_the_platform() -> None:
    """Exp II: Algorithm 1 releases the payload near t = 5 s and it lands inside the footprint."""
    r = flight("exp2_landing")
    land = r.landing()
    assert land["released"] and land["landed_on_platform"]
    release = next(e for e in r.events if e.kind == "release")
    assert 3.0 < release.t < 8.0
    off = np.asarray(land["offset"])
    assert np.all(np.abs(off) < 0.25)  # half the 0.5 m footprint
    # the metrics window ends at the release
    import polars as pl

    m = flight_metrics(pl.DataFrame(r.columns))
    assert m["theta_x_max_deg"] < 10.0
