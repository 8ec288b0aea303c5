"""The compiled flight loop (hil.sim.kernel.fly) flies the flights the Python loop flew.

``simulate`` ran its per-tick loop in Python until the loop moved into the batch mode's compiled
kernel. The reference values below are that Python loop's output (final state, recorded rows,
events) on two bundled scenarios; the compiled loop must give them to 1e-12 (it gave them to
the bit on the machine the change was made on). A flight flown in blocks (between a sink's
calls, progress reports) must equal the flight flown in one call, to the bit.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hil.scenario import Scenario, idealised
from hil.sim import simulate
from hil.sim.simulator import SINK_INTERVAL_S
from tests.conftest import scenario

# scenario -> (final state, {column: values at rows 0, 500, 1000, -1}, [(t, kind) of events])
PYTHON_LOOP: dict[str, tuple[list[float], dict[str, list[float]], list[tuple[float, str]]]] = {
    "exp1_t1": (
        [
            1.7999750807061015, 2.199973634283472, 1.2000096899155746, 0.8999999854737887,
            5.039334927981112e-05, 0.00018821857785936594, 5.329376861048016e-06,
            2.8595324760480125e-05, -5.83361728655139e-06, 5.7761809451805675e-09,
            0.0005150722433709438, 0.0001292475746874389, 0.999999999995823,
            2.176288693541437e-06, 1.9020734230142753e-06, 4.389961174344536e-12,
            2.9063418470495675e-05, -2.6071895628484704e-05, 1.095597850622295e-10,
            1.8000204347188986, 2.200143030999811, 0.30000972152636074, 0.00046889437880082217,
            0.0001449181391284425, -5.794138759550519e-06, 0.0,
        ],
        {
            "x": [0.015286201908631725, 1.7758740675644298, 1.7993268272948175, 1.7999750807061015],
            "theta_x": [0.0, -0.03802853253753909, 0.0013974165280801274, 5.039334927981112e-05],
            "tension": [np.nan, 1.0101370506293263, 1.0094068930758047, 1.0093997872839267],
            "f": [17.656120332160842, 18.06322710265875, 18.061490482168598, 18.06140417151829],
            "omega_hat_x1": [0.0, 0.01805487618421746, 0.017862636583359896, 0.017862412902439683],
        },
        [],
    ),
    "exp2_landing": (
        [
            1.7994973690960194, 2.9991384671188452, 1.200016608423709, 0.8959795239204644,
            -0.011716922817662154, -0.02173347430534054, 0.00036285432918090803,
            0.0006224171953819846, -1.0027225791805506e-05, 0.007113399635233005,
            -0.0055113795664937975, -0.01528796538766887, 0.9999999997956659,
            1.7466966517818858e-05, -1.017710815298192e-05, -1.77676394711183e-10,
            -2.5238575819941236e-05, 1.4722445245786406e-05, 5.13453293921605e-10,
            1.7689680628194113, 2.946905235036125, 0.2, 1.0368620077860768e-07,
            2.29660049255731e-08, 0.0, 2.0,
        ],
        {
            "x": [0.001464094185069209, 0.7579452337046384, 1.7600008266412408, 1.7994973690960194],
            "theta_x": [0.0, np.nan, np.nan, np.nan],
            "f": [18.62698481469962, 17.148519158776924, 17.05770364016295, 17.05200756237145],
            "omega_hat_x1": [
                0.0, 0.0034265253350302936, 0.002459009336405866, 0.002273764452102806,
            ],
            "x_m": [
                0.001464094185069209, 0.7773383498330677, 1.7738201258743636, 1.7999999630045682,
            ],
        },
        [(4.98, "release"), (5.14, "touchdown_platform")],
    ),
}  # fmt: skip


def as_the_python_loop_flew(name: str) -> Scenario:
    """The bundled scenario as it was when the Python loop flew it: without the winch and rotor
    models, with (19)'s rate feed-forward."""
    sc = idealised(scenario(name))
    return replace(sc, attitude=replace(sc.attitude, rate_feedforward=True))


@pytest.mark.parametrize("name", list(PYTHON_LOOP))
def test_compiled_loop_flies_the_python_loops_flight(name: str) -> None:
    final, samples, events = PYTHON_LOOP[name]
    r = simulate(as_the_python_loop_flew(name))
    assert r.status.value == "COMPLETE"
    assert len(r.columns["t"]) == 1501
    np.testing.assert_allclose(r.final_state, final, rtol=1e-12, atol=1e-12)
    for column, values in samples.items():
        got = r.columns[column][[0, 500, 1000, -1]]
        np.testing.assert_allclose(got, values, rtol=1e-12, atol=1e-12, err_msg=column)
    assert [(e.t, e.kind) for e in r.events] == events


@pytest.mark.parametrize("name", ["exp2_landing", "exp1_t1", "sim2_robustness"])
def test_a_flight_in_blocks_is_the_flight_in_one_call(name: str) -> None:
    """With a sink and progress the loop returns to Python every SINK_INTERVAL_S; the chunks
    join into the whole flight's columns and events, bit for bit."""
    sc = scenario(name)
    whole = simulate(sc)
    chunks: list[tuple[dict[str, np.ndarray], list[object]]] = []
    reports: list[float] = []
    blocks = simulate(sc, sink=lambda c, e: chunks.append((c, list(e))), progress=reports.append)
    assert blocks.columns.keys() == whole.columns.keys()
    for name_, column in whole.columns.items():
        np.testing.assert_array_equal(blocks.columns[name_], column)
        joined = np.concatenate([c[name_] for c, _ in chunks])
        np.testing.assert_array_equal(joined, column)
    assert [e for _, es in chunks for e in es] == blocks.events == whole.events
    assert blocks.counts == whole.counts
    np.testing.assert_array_equal(blocks.final_state, whole.final_state)
    starts = np.array([c["t"][0] for c, _ in chunks if len(c["t"])])
    assert np.diff(starts).max() <= SINK_INTERVAL_S + 1e-9
    assert reports == sorted(reports) and reports[-1] == 1.0 and len(reports) >= 90
