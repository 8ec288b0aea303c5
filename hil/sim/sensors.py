"""Motion-capture sensor model: rate, latency and white noise on the marker positions.

The quadrotor and payload markers are sampled at ``rate_hz``, delayed by ``latency_s``, corrupted
by Gaussian noise drawn from the injected generator. The controller's q is rebuilt from the two
markers (l = |xi_p - xi|, theta_y = asin(dy/l), theta_x = atan2(dx, -dz)) and qdot comes from a
first-order filtered difference (time constant ``rate_filter_s``): the smoothing differentiator
``v_k = a v_(k-1) + (1 - a) (q_k - q_(k-1)) / dt`` with ``a = tau / (tau + dt)``.
Attitude and body rates come from the autopilot's estimate and are passed through exact.
"""

from __future__ import annotations

import collections
import math

import numpy as np

from hil.model.state import IP_PAYLOAD


def q_from_markers(p_quad: np.ndarray, p_payload: np.ndarray) -> np.ndarray:
    """q = [x, y, z, l, theta_x, theta_y] from the quadrotor and payload positions."""
    d = p_payload - p_quad
    l = float(np.linalg.norm(d))
    theta_y = math.asin(max(-1.0, min(1.0, d[1] / l)))
    theta_x = math.atan2(d[0], -d[2])
    return np.array([p_quad[0], p_quad[1], p_quad[2], l, theta_x, theta_y])


class MarkerEstimator:
    """q from each marker frame and qdot from the first-order filtered difference (module doc)."""

    def __init__(self, rate_filter_s: float) -> None:
        self.tau = rate_filter_s
        self.q: np.ndarray | None = None  # None until the first frame
        self.qd = np.zeros(6)
        self.t_last = 0.0

    def update(self, t_frame: float, p_quad: np.ndarray, p_payload: np.ndarray) -> None:
        """Take the frame captured at ``t_frame`` (s)."""
        q_new = q_from_markers(p_quad, p_payload)
        if self.q is not None:
            dt = t_frame - self.t_last
            if dt > 0:
                a = self.tau / (self.tau + dt)
                self.qd = a * self.qd + (1.0 - a) * (q_new - self.q) / dt
        self.q = q_new
        self.t_last = t_frame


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
        self.estimator = MarkerEstimator(rate_filter_s)
        self.last_markers = (np.full(3, np.nan), np.full(3, np.nan))  # last delivered frame
        self.last_captured = self.last_markers  # last frame taken

    def capture(self, t: float, x: np.ndarray) -> None:
        """Take one frame of the true state at time t (the simulator calls this at rate_hz)."""
        quad = x[0:3].copy()
        pay = x[IP_PAYLOAD : IP_PAYLOAD + 3].copy()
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
            self.estimator.update(t_frame, quad, pay)
            self.last_markers = (quad, pay)
        y = np.empty(19)
        est = self.estimator
        if est.q is None:  # nothing arrived yet: hold the true initial state
            y[0:12] = x[0:12]
        else:
            y[0:6] = est.q
            y[6:12] = est.qd
        y[12:19] = x[12:19]
        return y
