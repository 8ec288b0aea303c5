"""The paper's mapping from the controller's (f, tau) to PX4's offboard setpoint (Section IV-B).

* thrust: ``throttle = k_f (f - G_s) + u_h`` clipped to [0, 1], with ``u_h = 0.56`` the hover
  throttle, ``k_f = 0.2 / G_s`` and ``G_s = (M + m) g``;
* torque: ``rate = k_o * tau / fre`` ("integral approximation" over one inner-loop period) with
  ``k_o = 250`` and ``fre = 100 Hz``. The controller's torque is in our body frame FLU; PX4 takes
  body rates in FRD, so the result goes through :func:`hil.frames.frd_from_flu`.

The rate clip (``max_rate``, PX4's default MC_ROLLRATE_MAX of 220 deg/s) is a bench safety limit
the paper does not state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hil.frames import frd_from_flu
from hil.model.params import PlantParams


@dataclass(frozen=True)
class Px4Mapping:
    """Constants of the (f, tau) -> (throttle, FRD body rates) mapping."""

    G_s: float
    u_h: float = 0.56
    k_f_gain: float = 0.2  # k_f = k_f_gain / G_s
    k_o: float = 250.0
    fre: float = 100.0  # Hz
    max_rate: float = math.radians(220.0)  # rad/s

    def __post_init__(self) -> None:
        checks = {
            "G_s": self.G_s > 0.0,
            "u_h": 0.0 < self.u_h < 1.0,
            "k_f_gain": self.k_f_gain > 0.0,
            "k_o": self.k_o > 0.0,
            "fre": self.fre > 0.0,
            "max_rate": self.max_rate > 0.0,
        }
        for name, ok in checks.items():
            if not (ok and math.isfinite(getattr(self, name))):
                raise ValueError(f"Px4Mapping.{name}: out of range ({getattr(self, name)})")

    @classmethod
    def from_params(cls, params: PlantParams) -> Px4Mapping:
        """The paper's constants for a plant: G_s = (M + m) g."""
        return cls(G_s=(params.M + params.m) * params.g)

    @property
    def k_f(self) -> float:
        return self.k_f_gain / self.G_s

    def throttle(self, f: float) -> float:
        """Normalized collective throttle for the thrust f (N)."""
        return float(np.clip(self.k_f * (f - self.G_s) + self.u_h, 0.0, 1.0))

    def body_rates_frd(self, tau_flu: np.ndarray) -> np.ndarray:
        """PX4 body-rate setpoint (FRD, rad/s) for the body torque tau (FLU, N m)."""
        rates_flu = self.k_o * np.asarray(tau_flu, dtype=float) / self.fre
        return np.clip(np.asarray(frd_from_flu(rates_flu)), -self.max_rate, self.max_rate)
