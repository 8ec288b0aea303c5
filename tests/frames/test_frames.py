"""Frame conversions on known vectors and by round trip (the classic HIL bug)."""

from __future__ import annotations

import numpy as np

from hil import frames as fr


def test_known_vectors() -> None:
    """North in NED is +y in the ENU world; down is -z; body right (FRD +y) is FLU -y."""
    np.testing.assert_array_equal(fr.world_from_ned([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(fr.world_from_ned([0.0, 1.0, 0.0]), [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(fr.world_from_ned([0.0, 0.0, 1.0]), [0.0, 0.0, -1.0])
    np.testing.assert_array_equal(fr.frd_from_flu([0.0, 1.0, 0.0]), [0.0, -1.0, 0.0])
    np.testing.assert_array_equal(fr.wxyz_from_xyzw([1.0, 2.0, 3.0, 4.0]), [4.0, 1.0, 2.0, 3.0])


def test_round_trips() -> None:
    """Every conversion undone by its inverse, on random vectors and quaternions."""
    rng = np.random.default_rng(0)
    v = rng.normal(size=(50, 3))
    np.testing.assert_allclose(fr.ned_from_world(fr.world_from_ned(v)), v)
    np.testing.assert_allclose(fr.flu_from_frd(fr.frd_from_flu(v)), v)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.sign(q[:, :1])
    np.testing.assert_allclose(fr.xyzw_from_wxyz(fr.wxyz_from_xyzw(q)), q)
    back = fr.q_world_from_flu_from_ned_frd(fr.q_ned_from_frd_from_world_flu(q))
    np.testing.assert_allclose(back, q, atol=1e-12)
    np.testing.assert_allclose(fr.quat_from_rotation(fr.rotation_from_quat(q)), q, atol=1e-12)


def test_attitude_conversion_maps_the_same_physical_axes() -> None:
    """A PX4 attitude and ours rotate the same physical body axis to the same physical direction."""
    rng = np.random.default_rng(1)
    q_px4 = rng.normal(size=4)
    q_px4 /= np.linalg.norm(q_px4)
    q_ours = fr.q_world_from_flu_from_ned_frd(q_px4)
    forward = np.array([1.0, 0.0, 0.0])  # body x is forward in both FRD and FLU
    down_frd = np.array([0.0, 0.0, 1.0])
    d_ned = fr.rotation_from_quat(q_px4) @ forward
    d_world = fr.rotation_from_quat(q_ours) @ forward
    np.testing.assert_allclose(fr.world_from_ned(d_ned), d_world, atol=1e-12)
    g_ned = fr.rotation_from_quat(q_px4) @ down_frd
    g_world = fr.rotation_from_quat(q_ours) @ fr.flu_from_frd(down_frd)
    np.testing.assert_allclose(fr.world_from_ned(g_ned), g_world, atol=1e-12)
    # level, facing north in NED (identity) is facing +y (yaw +90 deg) in the ENU world
    q_level_north = fr.q_world_from_flu_from_ned_frd(np.array([1.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(
        fr.rotation_from_quat(q_level_north) @ forward, [0, 1, 0], atol=1e-12
    )


def test_single_quaternion_fast_paths_agree_with_the_batch_path() -> None:
    """The closed forms used for one quaternion (the 1 kHz loops) against scipy's batch path,
    and the product against composing rotation matrices."""
    rng = np.random.default_rng(1)
    a = rng.normal(size=(20, 4)) * 3.0  # not normalized: both paths normalize
    b = rng.normal(size=(20, 4))
    batch = fr.quat_multiply(a, b)
    for i in range(20):
        one = fr.quat_multiply(a[i], b[i])
        np.testing.assert_allclose(one, batch[i], atol=1e-12)
        R = fr.rotation_from_quat(a[i]) @ fr.rotation_from_quat(b[i])
        np.testing.assert_allclose(fr.rotation_from_quat(one), R, atol=1e-12)
        q_px4 = fr.q_ned_from_frd_from_world_flu(a[i] / np.linalg.norm(a[i]))
        np.testing.assert_allclose(q_px4, fr.q_ned_from_frd_from_world_flu(a[i : i + 1])[0])
