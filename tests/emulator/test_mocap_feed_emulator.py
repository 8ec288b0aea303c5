"""The bench emulator's motion-capture feed (:class:`hil.emulator.plant.MocapOptions`): per-frame
jitter and the network hop as the simulator draws them, counted in whole frames (rounded down,
as ``latency_s`` always has been), published in capture order, seeded apart from the noise and
dropout draws.

Frames are captured and published by :meth:`PlantEmulator._frame` alone (no bus, no flight):
each capture carries its number in its quadrotor marker, so what goes out says which capture
went out at which frame instant.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from hil.emulator.plant import MocapOptions, PlantEmulator
from hil.model.state import IX
from hil.sim.sensors import frame_delays
from tests.conftest import scenario


class _NoBus:
    """Enough of a bus session for the emulator's constructor."""

    def subscribe(self, *args: Any, **kwargs: Any) -> None:
        return None


NO_BUS: Any = _NoBus()
N_FRAMES = 600


def published(options: MocapOptions, n_frames: int = N_FRAMES) -> list[tuple[int, int]]:
    """(frame instant, capture) of every frame the emulator publishes over ``n_frames``."""
    emu = PlantEmulator(scenario("exp1_t1"), NO_BUS, mocap=options)
    try:
        out: list[tuple[int, int]] = []
        now = [0]

        def publish(t_ns: int, quad: np.ndarray, *rest: Any) -> None:
            out.append((now[0], int(quad[0])))

        setattr(emu, "_publish_bodies", publish)  # noqa: B010 - this instance only
        setattr(emu, "_publish_truth", lambda t_ns: None)  # noqa: B010
        for k in range(n_frames):
            now[0] = k
            emu.step_index = k * emu.steps_per_frame
            emu.x[IX] = float(k)
            emu._frame()
        return out
    finally:
        emu.close()


def test_without_jitter_a_frame_goes_out_whole_frames_later_as_before() -> None:
    """25 ms at 100 Hz: two frames later, every capture once (the emulator's latency as it was:
    latency steps // steps per frame), with or without the new keys at 0."""
    out = published(MocapOptions(latency_s=0.025))
    assert out == [(c + 2, c) for c in range(N_FRAMES - 2)]
    zeros = MocapOptions(latency_s=0.025, jitter_s=0.0, network_latency_s=0.0, network_jitter_s=0)
    assert published(zeros) == out
    assert published(MocapOptions()) == [(c, c) for c in range(N_FRAMES)]


def test_jitter_and_network_delay_each_frame_in_capture_order() -> None:
    """Each capture's delay is its drawn delay in plant steps, in whole frames rounded down, or
    later where an earlier capture is still on its way (in order); all within the bounds."""
    options = MocapOptions(
        latency_s=0.005, jitter_s=0.02, network_latency_s=0.01, network_jitter_s=0.02, seed=3
    )
    out = published(options)
    instants = np.array([k for k, _ in out])
    captures = np.array([c for _, c in out])
    # the model: the simulator's delays (their own generator), to plant steps, to whole frames
    rng = np.random.default_rng(np.random.SeedSequence(3, spawn_key=(1,)))
    d = frame_delays(N_FRAMES + 2, 0.005, 0.02, 0.01, 0.02, rng=rng)
    due = np.maximum.accumulate(np.arange(N_FRAMES) + np.rint(d[:N_FRAMES] / 0.001) // 10)
    expected = [(int(k), c) for c, k in enumerate(due) if k < N_FRAMES]
    assert out == expected
    assert np.all(np.diff(captures) == 1)  # every capture, in capture order
    delay = instants - captures
    assert delay.min() >= (0.005 + 0.01) // 0.01 and delay.max() <= 0.055 // 0.01
    assert len(set(delay)) >= 4  # jitter spread over several frame periods
    assert np.any(np.diff(instants) == 0) and np.any(np.diff(instants) > 1)  # bunched, gaps
    assert published(options) == out
    assert published(MocapOptions(jitter_s=0.02, network_jitter_s=0.02, seed=4)) != out


def test_the_noise_and_dropout_draws_stay_as_without_jitter() -> None:
    """Dropout is decided per frame in capture order from the noise's generator: with jitter
    the same captures are lost as without it."""
    lossy = MocapOptions(dropout=0.3, noise_std_m=0.0, seed=7)
    jittery = MocapOptions(dropout=0.3, noise_std_m=0.0, seed=7, jitter_s=0.02)
    kept = [c for _, c in published(lossy)]
    kept_jittery = [c for _, c in published(jittery)]
    assert 0.6 * N_FRAMES < len(kept) < 0.8 * N_FRAMES
    n = len(kept_jittery)
    assert kept_jittery == kept[:n] and n >= len(kept) - 3  # the last few still on their way


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"jitter_s": -0.01}, "mocap jitter_s: must be >= 0"),
        ({"network_latency_s": -1.0}, "mocap network_latency_s: must be >= 0"),
        ({"network_jitter_s": float("nan")}, "mocap network_jitter_s: must be >= 0"),
        ({"network_latency_s": 0.6, "jitter_s": 0.5}, "must be < 1 s, got 1.1 s"),
    ],
)
def test_bad_feed_options_are_refused(values: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        MocapOptions(**values)
