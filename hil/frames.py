"""Every frame and quaternion conversion of the project, in one place (DESIGN.md §4).

Frames:
* ``world``: the paper's inertial frame, z up. Where it meets PX4 it is ENU (ROS REP 103):
  x east, y north, z up.
* ``ned``: PX4's local frame, x north, y east, z down.
* ``flu``: our body frame, x forward, y left, z up (the paper's body frame {B}).
* ``frd``: PX4's body frame, x forward, y right, z down.

Quaternions are named by their component order: ``q_wxyz`` (scalar first, ours and PX4's) or
``q_xyzw`` (scalar last, ROS messages and Qualisys exports). ``q_a_from_b`` rotates vectors given
in frame b into frame a.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

# Fixed rotations (proper, det +1) between the frame conventions.
WORLD_FROM_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
NED_FROM_WORLD = WORLD_FROM_NED.T
FLU_FROM_FRD = np.diag([1.0, -1.0, -1.0])
FRD_FROM_FLU = FLU_FROM_FRD.T


def world_from_ned(v_ned: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) from NED to the z-up world (ENU): (x, y, z) = (e, n, -d)."""
    v = np.asarray(v_ned, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def ned_from_world(v_world: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) from the z-up world (ENU) to NED."""
    v = np.asarray(v_world, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def frd_from_flu(v_flu: np.ndarray) -> np.ndarray:
    """Body vectors (..., 3) from FLU to FRD: (x, -y, -z). Its own inverse."""
    v = np.asarray(v_flu, dtype=float)
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


flu_from_frd = frd_from_flu


def wxyz_from_xyzw(q_xyzw: np.ndarray) -> np.ndarray:
    q = np.asarray(q_xyzw, dtype=float)
    return np.concatenate([q[..., 3:4], q[..., 0:3]], axis=-1)


def xyzw_from_wxyz(q_wxyz: np.ndarray) -> np.ndarray:
    q = np.asarray(q_wxyz, dtype=float)
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def quat_multiply(a_wxyz: np.ndarray, b_wxyz: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (..., 4) quaternions, scalar first (composition a after b)."""
    a = Rotation.from_quat(np.asarray(a_wxyz, dtype=float), scalar_first=True)
    b = Rotation.from_quat(np.asarray(b_wxyz, dtype=float), scalar_first=True)
    return np.asarray((a * b).as_quat(scalar_first=True))


def rotation_from_quat(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4), scalar first."""
    return np.asarray(
        Rotation.from_quat(np.asarray(q_wxyz, dtype=float), scalar_first=True).as_matrix()
    )


def quat_from_rotation(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4), scalar first with w >= 0, of rotation matrices (..., 3, 3)."""
    q = np.asarray(Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat(scalar_first=True))
    return q * np.where(q[..., 0:1] < 0, -1.0, 1.0)


_Q_WORLD_FROM_NED = quat_from_rotation(WORLD_FROM_NED)
_Q_NED_FROM_WORLD = quat_from_rotation(NED_FROM_WORLD)
_Q_FRD_FROM_FLU = quat_from_rotation(FRD_FROM_FLU)
_Q_FLU_FROM_FRD = quat_from_rotation(FLU_FROM_FRD)


def q_world_from_flu_from_ned_frd(q_ned_from_frd_wxyz: np.ndarray) -> np.ndarray:
    """PX4 attitude (NED from FRD, wxyz) to ours (world from FLU, wxyz)."""
    q = quat_multiply(_Q_WORLD_FROM_NED, quat_multiply(q_ned_from_frd_wxyz, _Q_FRD_FROM_FLU))
    return q * np.where(q[..., 0:1] < 0, -1.0, 1.0)


def q_ned_from_frd_from_world_flu(q_world_from_flu_wxyz: np.ndarray) -> np.ndarray:
    """Our attitude (world from FLU, wxyz) to PX4's (NED from FRD, wxyz)."""
    q = quat_multiply(_Q_NED_FROM_WORLD, quat_multiply(q_world_from_flu_wxyz, _Q_FLU_FROM_FRD))
    return q * np.where(q[..., 0:1] < 0, -1.0, 1.0)
