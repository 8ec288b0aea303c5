"""Motion-capture sensor model: rate, latency and white noise on the marker positions.

The quadrotor and payload markers are sampled at ``rate_hz``, delayed by ``latency_s``, corrupted
by Gaussian noise drawn from the injected generator. The controller's q is rebuilt from the two
markers (:func:`hil.frames.q_from_markers`: l = |xi_p - xi|, theta_y = asin(dy/l), theta_x =
atan2(dx, -dz)) and qdot comes from a first-order filtered difference (:class:`RateFilter`, time
constant ``rate_filter_s``): the smoothing differentiator
``v_k = a v_(k-1) + (1 - a) (q_k - q_(k-1)) / dt`` with ``a = tau / (tau + dt)``.
Attitude and body rates come from the autopilot's estimate and are passed through exact.

The feed's way to the onboard computer (:class:`hil.scenario.loader.SensorSettings`: per-frame
jitter, lost frames, the network hop) is :func:`frame_delays` (each frame's delay, drawn before
the flight) and :func:`in_order_arrivals` (the in-order stream); the compiled loop
(:func:`hil.sim.kernel.fly`) queues frames by them. :class:`MocapSensor` is the fixed-latency
model only.
"""

from __future__ import annotations

import collections

import numpy as np

from hil.frames import q_from_markers
from hil.model.state import IQW, MEASUREMENT_SIZE, P_PAYLOAD, P_QUAD, QDOT, Q


def filtered_rate(
    rate_prev: np.ndarray, value_new: np.ndarray, value_prev: np.ndarray, dt: float, tau_s: float
) -> np.ndarray:
    """One step of the smoothing differentiator (module doc): ``a rate_prev + (1 - a)
    (value_new - value_prev) / dt`` with ``a = tau / (tau + dt)``.

    Plain array arithmetic that numba compiles as it stands (the batch kernel's sensor model
    calls its compiled form, :data:`hil.sim.kernel.filtered_rate_compiled`).
    """
    a = tau_s / (tau_s + dt)
    return a * rate_prev + (1.0 - a) * (value_new - value_prev) / dt


def frame_delays(
    n_frames: int,
    latency_s: float,
    jitter_s: float = 0.0,
    network_latency_s: float = 0.0,
    network_jitter_s: float = 0.0,
    dropout: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Each frame's delay from capture to arrival on the onboard computer (s), NaN for a frame
    lost on its way: ``latency_s + network_latency_s + jitter_s * u1 + network_jitter_s * u2``,
    lost where ``u3 < dropout`` (u1, u2, u3 uniform on [0, 1): the jitters uniform, a choice,
    see :class:`hil.scenario.loader.SensorSettings`).

    The three numbers of every frame are drawn (``rng.random((n_frames, 3))``, frame by frame)
    whenever one of jitter_s, network_jitter_s, dropout is not 0, so that changing one of them
    leaves the others' draws as they were; with all three 0 nothing is drawn (``rng`` may be
    None) and every frame's delay is ``latency_s + network_latency_s`` (exactly ``latency_s``
    without the network's fixed part).
    """
    fixed = latency_s + network_latency_s
    if not (jitter_s or network_jitter_s or dropout):
        return np.full(n_frames, fixed)
    if rng is None:
        raise ValueError("frame_delays: random delays or losses need a generator")
    u = rng.random((n_frames, 3))
    delays = fixed + jitter_s * u[:, 0] + network_jitter_s * u[:, 1]
    delays[u[:, 2] < dropout] = np.nan
    return delays


def in_order_arrivals(t_capture: np.ndarray, delays: np.ndarray) -> np.ndarray:
    """The arrival time of each frame of an in-order stream: ``max(t_capture + delay, the
    arrival of the previous frame delivered)``; NaN for a lost frame (``delays`` NaN).

    The compiled loop queues its frames so (the same sums, so the same bits)."""
    arrive = np.asarray(t_capture, dtype=float) + np.asarray(delays, dtype=float)
    kept = ~np.isnan(arrive)
    arrive[kept] = np.maximum.accumulate(arrive[kept])
    return arrive


class RateFilter:
    """The rate of a value sampled at successive motion-capture frames (q from the markers,
    one marker's position): :func:`filtered_rate` from the second frame on, zero before."""

    def __init__(self, tau_s: float, size: int) -> None:
        self.tau = tau_s
        self.value: np.ndarray | None = None  # the last frame's value; None until the first
        self.rate = np.zeros(size)
        self.t = 0.0  # the last frame's time (s)

    def update(self, t: float, value: np.ndarray) -> np.ndarray:
        """Take the value of the frame captured at ``t`` (s); returns the rate estimate. A
        frame not later than the last one updates the value but not the rate."""
        value = np.array(value, dtype=float)
        if self.value is not None and t > self.t:
            self.rate = filtered_rate(self.rate, value, self.value, t - self.t, self.tau)
        self.value = value
        self.t = t
        return self.rate


class MocapSensor:
    """Sampled, delayed, noisy marker positions turned into the controller's q and qdot."""

    def __init__(
        self,
        rate_hz: float,
        latency_s: float,
        noise_std_m: float,
        rate_filter_s: float,
        rng: np.random.Generator,
    ) -> None:
        self.period = 1.0 / rate_hz
        self.latency = latency_s
        self.noise = noise_std_m
        self.tau = rate_filter_s
        self.rng = rng
        self._queue: collections.deque[tuple[float, np.ndarray, np.ndarray]] = collections.deque()
        self.q_filter = RateFilter(rate_filter_s, 6)  # q from the markers and its rate
        self.last_markers = (np.full(3, np.nan), np.full(3, np.nan))  # last delivered frame
        self.last_captured = self.last_markers  # last frame taken

    def capture(self, t: float, x: np.ndarray) -> None:
        """Take one frame of the true state at time t (the simulator calls this at rate_hz)."""
        quad = x[P_QUAD].copy()
        pay = x[P_PAYLOAD].copy()
        if self.noise:
            quad += self.rng.normal(0.0, self.noise, 3)
            pay += self.rng.normal(0.0, self.noise, 3)
        self._queue.append((t + self.latency, quad, pay))
        self.last_captured = (quad, pay)

    def measure(self, t: float, x: np.ndarray) -> np.ndarray:
        """The controller's measurement y = [q, qdot, q_wxyz, Omega] at time t, from the frames
        that have arrived by t (captured at least latency_s earlier)."""
        while self._queue and self._queue[0][0] <= t + 1e-12:
            t_frame, quad, pay = self._queue.popleft()
            self.q_filter.update(t_frame, q_from_markers(quad, pay))
            self.last_markers = (quad, pay)
        y = np.empty(MEASUREMENT_SIZE)
        q_filter = self.q_filter
        if q_filter.value is None:  # nothing arrived yet: hold the true initial state
            y[Q] = x[Q]
            y[QDOT] = x[QDOT]
        else:
            y[Q] = q_filter.value
            y[QDOT] = q_filter.rate
        y[IQW:MEASUREMENT_SIZE] = x[IQW:MEASUREMENT_SIZE]  # attitude and rates: the autopilot's
        return y
