"""The motion-capture feed's way to the onboard computer (``[sensor]`` jitter_s, dropout,
network_latency_s, network_jitter_s; :class:`hil.scenario.loader.SensorSettings`).

With all four 0 a flight is the flight without them, to the bit, and the flight the code flew
before they existed. With them, each frame's delay lies within its configured bounds, frames
arrive in capture order (the kernel's queue is :func:`hil.sim.sensors.in_order_arrivals` of
:func:`hil.sim.kernel.frame_delays`, to the bit), the recorded measurement is the last frame
taken, the draws are seeded apart from the noise's, and lost frames are counted as
``frame_dropped``.
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hil.scenario import Scenario
from hil.scenario.loader import (
    SCENARIO_DIR,
    ScenarioError,
    SensorSettings,
    load_scenario,
    scenario_from_dict,
)
from hil.sim import RunStatus, SimResult, kernel, simulate
from hil.sim.sensors import frame_delays, in_order_arrivals
from tests.conftest import scenario

FEED_KEYS = ("jitter_s", "dropout", "network_latency_s", "network_jitter_s")
FEED: dict[str, Any] = {
    "jitter_s": 0.004,
    "dropout": 0.2,
    "network_latency_s": 0.003,
    "network_jitter_s": 0.006,
}


def with_sensor(name: str, winch: bool = False, before: bool = False, **sensor: Any) -> Scenario:
    """Bundled scenario ``name`` with its [sensor] table switched on and updated (through the
    loader, as a scenario file gives the keys), and with the winch model if ``winch``. With
    ``before``, as the bundled scenario was when the pinned flight below was flown: without the
    winch and rotor models, with (19)'s rate feed-forward."""
    raw = copy.deepcopy(scenario(name).raw)
    raw["sensor"] = {**raw.get("sensor", {}), "enabled": True, **sensor}
    if winch:
        raw["winch"] = {**raw.get("winch", {}), "enabled": True}
    if before:
        raw["winch"] = {**raw.get("winch", {}), "enabled": False}
        raw["rotors"] = {**raw.get("rotors", {}), "enabled": False}
        raw["attitude"] = {**raw.get("attitude", {}), "rate_feedforward": True}
    return scenario_from_dict(raw, f"{name}-feed")


def assert_same_flight(a: SimResult, b: SimResult) -> None:
    assert a.status is b.status and a.reason == b.reason
    assert a.columns.keys() == b.columns.keys()
    for name in a.columns:
        np.testing.assert_array_equal(a.columns[name], b.columns[name], err_msg=name)
    np.testing.assert_array_equal(a.final_state, b.final_state)
    events = [[(e.t, e.kind, e.detail) for e in r.events] for r in (a, b)]
    assert events[0] == events[1]
    assert a.counts == b.counts


def fly_and_keep_queue(
    monkeypatch: pytest.MonkeyPatch, sc: Scenario, seed: int = 0
) -> tuple[SimResult, dict[str, Any]]:
    """Fly ``sc`` and keep the kernel's frame queue (its arguments by name, last call)."""
    fly = kernel.fly
    names = list(inspect.signature(fly.py_func).parameters)
    seen: dict[str, Any] = {}

    def keeping(*args: Any) -> bool:
        seen.update(zip(names, args, strict=True))
        return bool(fly(*args))

    monkeypatch.setattr(kernel, "fly", keeping)
    return simulate(sc, seed=seed), seen


# --- all four 0: the flight as it was -----------------------------------------------------------

# exp2_landing with its [sensor] on (200 Hz, 5 ms, 0.5 mm noise), seed 0, as the code before the
# feed values flew it: final state, columns at rows 0, 500, 1000, -1, events (bits on the machine
# the change was made on; 1e-12 as tests/sim/test_compiled_loop.py allows elsewhere)
BEFORE_FINAL = [
    1.8033704714265146, 3.0019236013719297, 1.2020650032919713, 0.8963002080333269,
    -0.011839552557649813, -0.021218528468697425, -0.0018739914099298281,
    -0.0019549895129977336, -0.008088078381394317, 0.02966443610211035, -0.00783597902531146,
    -0.02149689191523939, 0.999763179396656, 0.02127423388535915, -0.0018351290506713352,
    -0.004198142047195142, -0.5915002662446802, 1.8373211502508817, 0.14410550913512746,
    1.772585752210415, 2.9469486849423134, 0.2, 1.0368620077860768e-07, 2.29660049255731e-08,
    0.0, 2.0,
]  # fmt: skip
BEFORE_SAMPLES = {
    "x": [0.001464094185069209, 0.7619064965801159, 1.7628609029366624, 1.8033704714265146],
    "x_meas": [0.0015269592956159057, 0.7612305642653074, 1.7630216396235863, 1.8034165258041779],
    "z_p_meas": [1.0975122458329518, 0.30474275605047935, 0.19915191235692323, 0.20090191192672954],
    "omega_hat_x1": [0.0, -0.001952740697208286, -0.009767576826929905, -0.016480033709147256],
}  # fmt: skip
BEFORE_EVENTS = [(4.95, "release"), (5.105, "touchdown_platform")]


def test_feed_values_zero_fly_the_flight_without_them() -> None:
    """The four keys given as 0 fly the flight without them, to the bit (columns, events,
    counts), and that flight is the one flown before the keys existed."""
    without = with_sensor("exp2_landing", before=True)
    zero: dict[str, Any] = dict.fromkeys(FEED_KEYS, 0.0)
    zeros = with_sensor("exp2_landing", before=True, **zero)
    assert "jitter_s" in zeros.raw["sensor"] and "jitter_s" not in without.raw["sensor"]
    assert zeros.sensor == without.sensor
    a, b = simulate(without), simulate(zeros)
    assert_same_flight(a, b)
    np.testing.assert_allclose(a.final_state, BEFORE_FINAL, rtol=1e-12, atol=1e-12)
    for column, values in BEFORE_SAMPLES.items():
        got = a.columns[column][[0, 500, 1000, -1]]
        np.testing.assert_allclose(got, values, rtol=1e-12, atol=1e-12, err_msg=column)
    assert [(e.t, e.kind) for e in a.events] == BEFORE_EVENTS
    # what the kernel is given: every frame's delay the latency, nothing drawn
    np.testing.assert_array_equal(kernel.frame_delays(zeros, 3001, 0), np.full(3001, 0.005))


# --- the delay of each frame ------------------------------------------------------------------


def test_frame_delays_lie_within_their_bounds_and_are_seeded() -> None:
    """latency + network latency + U[0, jitter] + U[0, network jitter]; lost frames NaN with the
    dropout's frequency; one generator's draws frame by frame; the network's fixed part alone
    draws nothing."""
    n = 20000
    d = frame_delays(n, 0.005, 0.004, 0.003, 0.006, 0.25, np.random.default_rng(3))
    kept = d[~np.isnan(d)]
    lo, hi = 0.005 + 0.003, 0.005 + 0.004 + 0.003 + 0.006
    assert np.all((kept >= lo) & (kept <= hi))
    # the sum of two uniforms: mean and variance (5 standard errors)
    mean, var = lo + 0.002 + 0.003, (0.004**2 + 0.006**2) / 12
    assert abs(kept.mean() - mean) < 5 * math.sqrt(var / kept.size)
    assert abs(kept.var() - var) < 0.05 * var
    assert kept.min() < lo + 0.0005 and kept.max() > hi - 0.0005  # the whole range is reached
    lost = np.isnan(d).sum()
    assert abs(lost - 0.25 * n) < 5 * math.sqrt(n * 0.25 * 0.75)
    # the draws: u = rng.random((n, 3)), frame by frame
    u = np.random.default_rng(3).random((n, 3))
    np.testing.assert_array_equal(np.isnan(d), u[:, 2] < 0.25)
    drawn = 0.008 + 0.004 * u[:, 0] + 0.006 * u[:, 1]
    np.testing.assert_array_equal(kept, drawn[u[:, 2] >= 0.25])
    again = frame_delays(n, 0.005, 0.004, 0.003, 0.006, 0.25, np.random.default_rng(3))
    np.testing.assert_array_equal(d, again)
    other = frame_delays(n, 0.005, 0.004, 0.003, 0.006, 0.25, np.random.default_rng(4))
    assert not np.array_equal(np.isnan(d), np.isnan(other))
    # a value changed leaves the others' draws: the same frames are lost without the jitter
    steady = frame_delays(n, 0.005, 0.0, 0.003, 0.0, 0.25, np.random.default_rng(3))
    np.testing.assert_array_equal(np.isnan(steady), np.isnan(d))
    np.testing.assert_array_equal(steady[~np.isnan(steady)], 0.005 + 0.003)
    np.testing.assert_array_equal(frame_delays(4, 0.005, network_latency_s=0.003), [0.008] * 4)


def test_in_order_arrivals_never_overtake() -> None:
    t = np.array([0.0, 0.005, 0.010, 0.015, 0.020])
    d = np.array([0.012, 0.001, np.nan, 0.002, 0.0])
    arrive = in_order_arrivals(t, d)
    np.testing.assert_array_equal(arrive[[0, 1, 3, 4]], [0.012, 0.012, 0.017, 0.020])
    assert math.isnan(arrive[2])


def test_the_controller_gets_each_frame_within_its_bounds_in_capture_order(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """One flight with the feed's four values: the kernel queues the frames not lost, in
    capture order, each arriving at max(capture + its delay, the previous arrival) (to the bit)
    and so within [latency + network latency, the largest delay] of its capture; the frames the
    controller took are those arrived by its last tick; the lost ones are counted."""
    sc = with_sensor("sim1_group1", noise_std_m=0.0, **FEED)
    r, q = fly_and_keep_queue(monkeypatch, sc, seed=5)
    assert r.status is RunStatus.COMPLETE
    spf, h = q["spf"], q["h"]
    n_frames = q["n_steps_total"] // spf + 1
    f_delay = q["f_delay"]
    np.testing.assert_array_equal(f_delay, kernel.frame_delays(sc, n_frames, 5))
    kept = ~np.isnan(f_delay)
    n_taken = int(q["LI"][kernel.LI_FTAIL])
    assert n_taken == kept.sum()
    assert r.counts["frame_dropped"] == n_frames - n_taken
    assert sum(e.kind == "frame_dropped" for e in r.events) == 1  # logged once, then counted
    t_capture = (np.arange(n_frames) * spf) * h
    arrive = q["f_arrive"][:n_taken]
    np.testing.assert_array_equal(arrive, in_order_arrivals(t_capture, f_delay)[kept])
    assert np.all(np.diff(arrive) >= 0.0)  # in capture order
    delay = arrive - t_capture[kept]
    s = sc.sensor
    lo = s.latency_s + s.network_latency_s
    hi = s.latency_s + s.jitter_s + s.network_latency_s + s.network_jitter_s
    assert delay.min() >= lo - 1e-12 and delay.max() <= hi + 1e-12
    assert delay.max() - delay.min() > 0.8 * (hi - lo)  # the jitter is there
    held = arrive > t_capture[kept] + f_delay[kept]  # waited behind an earlier frame
    assert 0 < held.sum() < n_taken
    # the controller took every frame arrived by its last tick (the last before the end), none
    # later
    t_last_tick = ((q["n_steps_total"] - 1) // q["spt"] * q["spt"]) * h
    assert int(q["LI"][kernel.LI_FHEAD]) == np.sum(arrive <= t_last_tick + 1e-12)


def test_the_recorded_measurement_is_the_last_frame_taken_with_the_noise_as_before() -> None:
    """Frames at the record rate (100 Hz), noise, jitter and losses: each row's measurement is
    the truth at the last frame not lost plus that frame's noise, the noise of the generator's
    draws as without the feed's values (frame k has draw k, lost or not). With the winch model:
    without it these delays slacken the cable within a second."""
    seed = 4
    sc = with_sensor("exp2_landing", winch=True, rate_hz=100.0, noise_std_m=0.001, **FEED)
    r = simulate(sc, seed=seed)
    assert r.status is RunStatus.COMPLETE and r.landing()["released"]
    n = len(r.columns["t"])
    z = np.random.default_rng(seed).standard_normal((n, 6))
    kept = ~np.isnan(kernel.frame_delays(sc, n, seed))
    assert 0 < (~kept).sum() < n and kept[0]
    last = np.maximum.accumulate(np.where(kept, np.arange(n), -1))  # last frame taken by row k
    for j, (meas, truth) in enumerate(
        [("x_meas", "x"), ("y_meas", "y"), ("z_meas", "z"), ("x_p_meas", "x_p"),
         ("y_p_meas", "y_p"), ("z_p_meas", "z_p")]
    ):  # fmt: skip
        expected = r.columns[truth][last] + (0.0 + 0.001 * z[last, j])
        np.testing.assert_array_equal(r.columns[meas], expected, err_msg=meas)


def test_same_seed_same_flight_another_seed_another() -> None:
    """Without marker noise the feed's draws alone make flights differ by seed."""
    sc = with_sensor("sim1_group1", noise_std_m=0.0, **FEED)
    a, b, c = simulate(sc, seed=1), simulate(sc, seed=1), simulate(sc, seed=2)
    assert_same_flight(a, b)
    assert not np.array_equal(a.columns["x"], c.columns["x"])
    assert a.counts["frame_dropped"] != c.counts["frame_dropped"]
    steady = simulate(with_sensor("sim1_group1", noise_std_m=0.0), seed=1)
    assert_same_flight(steady, simulate(with_sensor("sim1_group1", noise_std_m=0.0), seed=2))
    assert not np.array_equal(a.columns["x"], steady.columns["x"])


# --- lost frames --------------------------------------------------------------------------------


@pytest.mark.parametrize("dropout", [0.05, 0.3])
def test_lost_frames_are_counted_as_often_as_the_dropout_says(dropout: float) -> None:
    """80 s at 200 Hz (16001 frames): frame_dropped within 5 binomial standard deviations of
    dropout x frames, one event (the first lost frame), the count in hil sim's counts."""
    r = simulate(with_sensor("sim2_robustness", dropout=dropout), seed=2)
    assert r.status is RunStatus.COMPLETE
    n = 80 * 200 + 1
    k = r.counts["frame_dropped"]
    assert abs(k - dropout * n) < 5 * math.sqrt(n * dropout * (1 - dropout)), k
    (first,) = [e for e in r.events if e.kind == "frame_dropped"]
    frame = first.values[0]
    assert first.detail == f"motion-capture frame {frame:.0f} lost on its way (never delivered)"
    assert first.t == pytest.approx(frame / 200.0, abs=1e-12)


def test_half_the_frames_lost_still_lands() -> None:
    r = simulate(with_sensor("exp2_landing", dropout=0.5))
    assert r.status is RunStatus.COMPLETE
    assert r.landing()["landed_on_platform"]
    n = 15 * 200 + 1
    assert abs(r.counts["frame_dropped"] - 0.5 * n) < 5 * math.sqrt(n * 0.25)
    # x, y back on the reference (z: once the payload is off, the throttle mapping's G_s still
    # counts its weight, and the rotor model leaves the vehicle ~0.37 m high)
    assert np.max(np.abs(r.final_error[0:2])) < 0.1


# --- bad values ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"dropout": 1.0}, "sensor.dropout: must be a probability in [0, 1), got 1.0"),
        ({"dropout": -0.1}, "sensor.dropout: must be a probability in [0, 1), got -0.1"),
        ({"dropout": math.nan}, "sensor.dropout: must be a probability in [0, 1), got nan"),
        ({"jitter_s": -0.001}, "sensor.jitter_s: must be >= 0, got -0.001"),
        ({"network_latency_s": -1.0}, "sensor.network_latency_s: must be >= 0, got -1.0"),
        ({"network_jitter_s": -0.5}, "sensor.network_jitter_s: must be >= 0, got -0.5"),
        ({"jitter_s": 1.0}, "sensor.jitter_s: a frame's largest delay (latency_s + jitter_s + "),
        ({"latency_s": 0.5, "network_latency_s": 0.3, "network_jitter_s": 0.3},
         "sensor.network_jitter_s: a frame's largest delay"),
        ({"network_latency_s": 0.6, "network_jitter_s": 0.6}, "must be < 1 s, got 1.205 s"),
        ({"jitter_s": True}, "sensor.jitter_s: expected a number, got true"),
        ({"dropout": "often"}, 'sensor.dropout: expected a number, got "often"'),
    ],
)  # fmt: skip
def test_bad_feed_values_name_the_key(values: dict[str, Any], message: str) -> None:
    raw = copy.deepcopy(scenario("exp2_landing").raw)
    raw["sensor"] = {**raw["sensor"], **values}
    with pytest.raises(ValueError) as info:
        scenario_from_dict(raw, "feed.toml")
    text = str(info.value)
    assert message in text and "\n" not in text, text


def test_a_bad_feed_value_in_a_file_names_the_file(tmp_path: Path) -> None:
    text = (SCENARIO_DIR / "exp2_landing.toml").read_text()
    assert "\nrate_filter_s = 0.01" in text
    path = tmp_path / "lossy.toml"
    path.write_text(text.replace("\nrate_filter_s = 0.01", "\nrate_filter_s = 0.01\ndropout = 1.0"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert str(path) in message and "sensor.dropout: must be a probability in [0, 1)" in message


def test_the_record_checks_its_values_too() -> None:
    with pytest.raises(ValueError, match="dropout: must be a probability"):
        SensorSettings(dropout=1.5)
    with pytest.raises(ValueError, match="network_jitter_s: must be >= 0"):
        dataclasses.replace(SensorSettings(), network_jitter_s=-1.0)
