"""Algorithm 1 (payload release trigger) with the bench's optional refusals."""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np


class ReleaseLimits(Protocol):
    @property
    def d_r(self) -> float: ...
    @property
    def max_swing_deg(self) -> float: ...
    @property
    def max_relative_speed(self) -> float: ...


def release_condition(
    p_payload: np.ndarray,
    p_platform: np.ndarray,
    size_xy: tuple[float, float],
    limits: ReleaseLimits,
    theta: np.ndarray | None = None,
    v_relative: np.ndarray | None = None,
) -> bool:
    """Algorithm 1: ``0 < z_p - z_m <= d_r`` and ``|x_p - x_m| < s_mx/2``, ``|y_p - y_m| < s_my/2``.

    Refuses (returns False) while the swing exceeds ``max_swing_deg`` or the payload-platform
    speed exceeds ``max_relative_speed`` (each check off when its limit is 0).
    """
    dz = p_payload[2] - p_platform[2]
    if not (0.0 < dz <= limits.d_r):
        return False
    if not (
        abs(p_payload[0] - p_platform[0]) < 0.5 * size_xy[0]
        and abs(p_payload[1] - p_platform[1]) < 0.5 * size_xy[1]
    ):
        return False
    if limits.max_swing_deg > 0 and theta is not None:
        if max(abs(theta[0]), abs(theta[1])) > math.radians(limits.max_swing_deg):
            return False
    if limits.max_relative_speed > 0 and v_relative is not None:
        if float(np.linalg.norm(v_relative)) > limits.max_relative_speed:
            return False
    return True
