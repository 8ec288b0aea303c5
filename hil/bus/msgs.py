"""Constructors and readers of the bus messages (rosbags dataclasses of the typestore).

Stamps are integer nanoseconds of bus time (:mod:`hil.bus.clock`), carried as
``builtin_interfaces/Time``. Poses are in the world frame (z up, metres); our quaternions are
``q_wxyz`` and ROS messages store ``x, y, z, w`` fields, converted here and nowhere else.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from hil.bus import keys
from hil.bus.codec import message_class
from hil.recording.cdr import NS_PER_S

WORLD_FRAME = "world"


def time_msg(t_ns: int) -> Any:
    """``builtin_interfaces/Time`` of integer nanoseconds (floor division: sec may be < 0)."""
    sec, nanosec = divmod(int(t_ns), NS_PER_S)
    return message_class("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)


def time_ns(t: Any) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time``."""
    return int(t.sec) * NS_PER_S + int(t.nanosec)


def stamp_ns(msg: Any) -> int:
    """Bus time of a message: its ``stamp``, ``header.stamp`` or (Clock) ``clock`` field."""
    for path in (("stamp",), ("header", "stamp"), ("clock",)):
        value = msg
        for name in path:
            value = getattr(value, name, None)
        if value is not None:
            return time_ns(value)
    raise AttributeError(f"{getattr(msg, '__msgtype__', type(msg).__name__)} carries no stamp")


def header(t_ns: int, frame_id: str = WORLD_FRAME) -> Any:
    return message_class("std_msgs/msg/Header")(stamp=time_msg(t_ns), frame_id=frame_id)


def pose_stamped(
    t_ns: int,
    position: Sequence[float] | np.ndarray,
    q_wxyz: Sequence[float] | np.ndarray = (1.0, 0.0, 0.0, 0.0),
    frame_id: str = WORLD_FRAME,
) -> Any:
    """A mocap body: position (m) and attitude ``q_wxyz`` (body to world)."""
    p = [float(v) for v in position]
    w, x, y, z = (float(v) for v in q_wxyz)
    point = message_class("geometry_msgs/msg/Point")(x=p[0], y=p[1], z=p[2])
    quat = message_class("geometry_msgs/msg/Quaternion")(x=x, y=y, z=z, w=w)
    pose = message_class("geometry_msgs/msg/Pose")(position=point, orientation=quat)
    return message_class(keys.POSE_STAMPED)(header=header(t_ns, frame_id), pose=pose)


def pose_of(msg: Any) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,), q_wxyz (4,)) of a PoseStamped."""
    p, q = msg.pose.position, msg.pose.orientation
    return np.array([p.x, p.y, p.z]), np.array([q.w, q.x, q.y, q.z])


def twist(
    linear: Sequence[float] = (0.0, 0.0, 0.0), angular: Sequence[float] = (0.0, 0.0, 0.0)
) -> Any:
    """``geometry_msgs/Twist`` (m/s, rad/s); for ``cmd_vel`` both are in the body frame (FLU)."""
    vec = message_class("geometry_msgs/msg/Vector3")
    lin = [float(v) for v in linear]
    ang = [float(v) for v in angular]
    return message_class(keys.TWIST)(
        linear=vec(x=lin[0], y=lin[1], z=lin[2]), angular=vec(x=ang[0], y=ang[1], z=ang[2])
    )


def planar_twist(vx: float, vy: float, wz: float) -> Any:
    """Twist of a ground vehicle: forward, left (m/s) and yaw rate (rad/s) in its body frame."""
    return twist((vx, vy, 0.0), (0.0, 0.0, wz))


def planar_of(msg: Any) -> tuple[float, float, float]:
    """(vx, vy, wz) of a Twist."""
    return float(msg.linear.x), float(msg.linear.y), float(msg.angular.z)


def joint_state(
    t_ns: int,
    names: Sequence[str],
    position: Sequence[float] = (),
    velocity: Sequence[float] = (),
    effort: Sequence[float] = (),
) -> Any:
    """``sensor_msgs/JointState``; each of position, velocity, effort empty or one per name."""
    return message_class(keys.JOINT_STATE)(
        header=header(t_ns, ""),
        name=list(names),
        position=np.asarray(position, dtype=np.float64),
        velocity=np.asarray(velocity, dtype=np.float64),
        effort=np.asarray(effort, dtype=np.float64),
    )


def bool_msg(value: bool) -> Any:
    return message_class(keys.BOOL)(data=bool(value))


def clock_msg(t_ns: int) -> Any:
    return message_class(keys.CLOCK_TYPE)(clock=time_msg(t_ns))


def heartbeat_msg(t_ns: int, process: str, seq: int, state: str = "") -> Any:
    return message_class(keys.HEARTBEAT_TYPE)(
        stamp=time_msg(t_ns), process=process, seq=int(seq) & 0xFFFFFFFF, state=state
    )


def release_arm(t_ns: int, token: int) -> Any:
    return message_class(keys.RELEASE_ARM)(stamp=time_msg(t_ns), token=int(token))


def fixed_names(cls: Any) -> list[str]:
    """The float64 field names of a ``stamp + float64`` message class, in ``.msg`` order (the
    canonical column names, :mod:`hil.recording.schema`)."""
    return [f for f in cls.__dataclass_fields__ if f not in ("stamp", "__msgtype__")]


def fixed(type_name: str, t_ns: int, values: Sequence[float] | np.ndarray) -> Any:
    """A ``stamp + float64`` message (PlantState, PlatformState, ControlInput, ...) from values
    in the order of its ``.msg`` fields."""
    cls = message_class(type_name)
    names = fixed_names(cls)
    vals = [float(v) for v in values]
    if len(vals) != len(names):
        raise ValueError(f"{type_name}: expected {len(names)} values ({', '.join(names)})")
    return cls(stamp=time_msg(t_ns), **dict(zip(names, vals, strict=True)))


def fixed_values(msg: Any) -> np.ndarray:
    """The float64 fields of a ``stamp + float64`` message, in ``.msg`` order."""
    return np.array([float(getattr(msg, n)) for n in fixed_names(type(msg))])


def fixed_columns(msg: Any) -> dict[str, float]:
    """The float64 fields of a ``stamp + float64`` message by name (the canonical columns)."""
    return {n: float(getattr(msg, n)) for n in fixed_names(type(msg))}
