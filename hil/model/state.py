"""The one flat state layout of the plant (DESIGN.md §4).

The plant state is a float64 vector ``x`` of length ``STATE_SIZE``:

==========  =========================================================================
index       meaning (SI units, world frame z up unless noted)
==========  =========================================================================
0..5        q = [x, y, z, l, theta_x, theta_y]   (m, m, m, m, rad, rad)
6..11       qdot                                  (m/s, rad/s)
12..15      attitude quaternion q_wxyz, body (FLU) to world
16..18      Omega, body angular rate in the body frame (rad/s)
19..21      payload position xi_p (m); follows q while the payload hangs on the cable
22..24      payload velocity (m/s)
25          payload mode, one of the PAYLOAD_* codes below (stored as float)
==========  =========================================================================
"""

from __future__ import annotations

import numpy as np

Q = slice(0, 6)
QDOT = slice(6, 12)
ALPHA = slice(0, 4)
ALPHA_DOT = slice(6, 10)
QUAT_WXYZ = slice(12, 16)
OMEGA_BODY = slice(16, 19)
P_PAYLOAD = slice(19, 22)
V_PAYLOAD = slice(22, 25)
PAYLOAD_MODE = 25
STATE_SIZE = 26

# Scalar indices, for the compiled kernels.
IX, IY, IZ, IL, ITHX, ITHY = 0, 1, 2, 3, 4, 5
IQDOT = 6
IQW = 12
IOMEGA = 16
IP_PAYLOAD = 19
IV_PAYLOAD = 22

# Payload modes.
PAYLOAD_ON_CABLE = 0.0  # hanging on the cable, electromagnet holding: the 6-DOF outer loop (7)
PAYLOAD_FREE = 1.0  # released, flying freely with drag d_p
PAYLOAD_ON_PLATFORM = 2.0  # touched down inside the platform footprint, moves with it
PAYLOAD_ON_GROUND = 3.0  # touched the ground (outside the platform)


def payload_position(q: np.ndarray) -> np.ndarray:
    """xi_p = xi + l * [Sx*Cy, Sy, -Cx*Cy] (Section II-A)."""
    sx, cx = np.sin(q[4]), np.cos(q[4])
    sy, cy = np.sin(q[5]), np.cos(q[5])
    return np.asarray(q[0:3], dtype=float) + q[3] * np.array([sx * cy, sy, -cx * cy])


def initial_state(p0: np.ndarray, theta0: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Hover state at alpha = p0 = [x, y, z, l] with level attitude and the payload attached."""
    x = np.zeros(STATE_SIZE)
    x[0:4] = p0
    x[4], x[5] = theta0
    x[IQW] = 1.0
    x[P_PAYLOAD] = payload_position(x[Q])
    x[PAYLOAD_MODE] = PAYLOAD_ON_CABLE
    return x
