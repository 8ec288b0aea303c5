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

import math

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
    if v.shape == (3,):  # the 1 kHz loops' case, without np.stack's overhead
        return np.array([v[0], -v[1], -v[2]])
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


flu_from_frd = frd_from_flu


def wxyz_from_xyzw(q_xyzw: np.ndarray) -> np.ndarray:
    q = np.asarray(q_xyzw, dtype=float)
    return np.concatenate([q[..., 3:4], q[..., 0:3]], axis=-1)


def xyzw_from_wxyz(q_wxyz: np.ndarray) -> np.ndarray:
    q = np.asarray(q_wxyz, dtype=float)
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def _qmul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    """Hamilton product of two quaternions given as float tuples (w, x, y, z), not normalized."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _unit(q: tuple[float, ...], positive_w: bool = False) -> np.ndarray:
    """q normalized (and with w >= 0 if asked), as an array."""
    scale = 1.0 / math.sqrt(sum(v * v for v in q))
    if positive_w and q[0] < 0.0:
        scale = -scale
    return np.array([v * scale for v in q])


def quat_multiply(a_wxyz: np.ndarray, b_wxyz: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (..., 4) quaternions, scalar first (composition a after b);
    the inputs are normalized first."""
    if np.shape(a_wxyz) == (4,) and np.shape(b_wxyz) == (4,):
        # one pair: plain floats, ~10x faster than Rotation (the 1 kHz loops call this)
        return _unit(_qmul(tuple(map(float, a_wxyz)), tuple(map(float, b_wxyz))))
    a = Rotation.from_quat(np.asarray(a_wxyz, dtype=float), scalar_first=True)
    b = Rotation.from_quat(np.asarray(b_wxyz, dtype=float), scalar_first=True)
    return np.asarray((a * b).as_quat(scalar_first=True))


def rotation_from_quat(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4), scalar first."""
    q = np.asarray(q_wxyz, dtype=float)
    if q.shape == (4,):  # one quaternion: the closed form, ~10x faster than Rotation
        n2 = float(q @ q)
        if n2 > 0.0:
            w, x, y, z = q / np.sqrt(n2)
            return np.array(
                [
                    [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
                ]
            )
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


def _convert(q_wxyz: np.ndarray, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """left * q * right, normalized, w >= 0; one quaternion in plain floats."""
    if np.shape(q_wxyz) == (4,):
        l_t, r_t = tuple(map(float, left)), tuple(map(float, right))
        return _unit(_qmul(l_t, _qmul(tuple(map(float, q_wxyz)), r_t)), positive_w=True)
    q = quat_multiply(left, quat_multiply(q_wxyz, right))
    return q * np.where(q[..., 0:1] < 0, -1.0, 1.0)


def q_world_from_flu_from_ned_frd(q_ned_from_frd_wxyz: np.ndarray) -> np.ndarray:
    """PX4 attitude (NED from FRD, wxyz) to ours (world from FLU, wxyz)."""
    return _convert(q_ned_from_frd_wxyz, _Q_WORLD_FROM_NED, _Q_FRD_FROM_FLU)


def q_ned_from_frd_from_world_flu(q_world_from_flu_wxyz: np.ndarray) -> np.ndarray:
    """Our attitude (world from FLU, wxyz) to PX4's (NED from FRD, wxyz)."""
    return _convert(q_world_from_flu_wxyz, _Q_NED_FROM_WORLD, _Q_FLU_FROM_FRD)


def q_wxyz_from_euler_zyx(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Aerospace Euler angles (rad) to q_wxyz: R = Rz(yaw) Ry(pitch) Rx(roll).

    Yaw about z, then pitch about the new y, then roll about the newest x (intrinsic z-y'-x''),
    as ArduPilot's ATT / MAVLink ATTITUDE give the NED-from-FRD attitude.
    """
    angles = np.stack(np.broadcast_arrays(yaw, pitch, roll), axis=-1).astype(float)
    q = np.asarray(Rotation.from_euler("ZYX", angles).as_quat(scalar_first=True))
    return q * np.where(q[..., 0:1] < 0, -1.0, 1.0)


def q_wxyz_from_qtm_euler(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Qualisys standard rotation angles (rad) to q_wxyz: R = Rx(roll) Ry(pitch) Rz(yaw).

    QTM applies roll about the body x, then pitch about the new y, then yaw about the newest z
    (intrinsic x-y'-z''), positive right-handed; R maps body to the QTM global frame.
    """
    angles = np.stack(np.broadcast_arrays(roll, pitch, yaw), axis=-1).astype(float)
    q = np.asarray(Rotation.from_euler("XYZ", angles).as_quat(scalar_first=True))
    return q * np.where(q[..., 0:1] < 0, -1.0, 1.0)


def rotation_from_qtm_rot(rot: np.ndarray) -> np.ndarray:
    """QTM 6D export ``Rot[0]..Rot[8]`` (..., 9) to matrices (..., 3, 3).

    QTM writes the body-to-global matrix column by column: Rot[0..2] is its first column.
    """
    r = np.asarray(rot, dtype=float)
    return np.swapaxes(r.reshape(*r.shape[:-1], 3, 3), -1, -2)


# WGS84 ellipsoid, for the local tangent-plane approximation below
WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3


def _radii(lat0_deg: float) -> tuple[float, float]:
    """(meridional, prime-vertical) radii of curvature at latitude lat0, metres."""
    s2 = np.sin(np.radians(lat0_deg)) ** 2
    meridional = WGS84_A * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * s2) ** 1.5
    prime = WGS84_A / np.sqrt(1.0 - WGS84_E2 * s2)
    return float(meridional), float(prime)


def world_from_geodetic(
    lat_deg: np.ndarray,
    lon_deg: np.ndarray,
    alt_m: np.ndarray,
    origin: tuple[float, float, float],
) -> np.ndarray:
    """Latitude, longitude (deg) and altitude (m) to world (ENU) metres about ``origin``.

    ``origin = (lat0_deg, lon0_deg, alt0_m)``. Local tangent plane with the WGS84 radii at the
    origin (equirectangular): error below 1 cm per km of distance, fine for a flight area.
    """
    lat0, lon0, alt0 = origin
    meridional, prime = _radii(lat0)
    east = np.radians(np.asarray(lon_deg, dtype=float) - lon0) * prime * np.cos(np.radians(lat0))
    north = np.radians(np.asarray(lat_deg, dtype=float) - lat0) * meridional
    up = np.asarray(alt_m, dtype=float) - alt0
    return np.stack(np.broadcast_arrays(east, north, up), axis=-1)


def geodetic_from_world(
    p_world: np.ndarray, origin: tuple[float, float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`world_from_geodetic`: (lat_deg, lon_deg, alt_m) of world points."""
    lat0, lon0, alt0 = origin
    meridional, prime = _radii(lat0)
    p = np.asarray(p_world, dtype=float)
    lat = lat0 + np.degrees(p[..., 1] / meridional)
    lon = lon0 + np.degrees(p[..., 0] / (prime * np.cos(np.radians(lat0))))
    return lat, lon, alt0 + p[..., 2]
