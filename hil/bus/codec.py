"""CDR encoding of bus payloads through the rosbags typestore, and a decoder that refuses bad ones.

The typestore (:func:`hil.recording.messages.typestore`, the one the recordings use too) holds
the standard ROS 2 (Humble) messages plus our own ``hil_msgs`` types from ``hil/recording/msg/``
(the one place for their definitions). A payload is accepted only if
it decodes as its key's type and passes the structural checks below; otherwise the decoder counts
it (per key, with the reason) and hands nothing on, so a consumer never acts on it:

* rosbags' own checks: encapsulation header, buffer long enough for every field and sequence,
  no trailing bytes beyond the final alignment padding (at most 3);
* every ``builtin_interfaces/Time`` has ``nanosec < 1e9``;
* ``std_msgs/Bool``: the data byte is exactly 0 or 1 (rosbags would read any byte as a bool);
* float fields of the command, pose and fixed-layout types are finite; a pose quaternion has
  unit norm (within ``QUAT_NORM_TOL``);
* ``sensor_msgs/JointState``: position, velocity and effort are each empty or one per name;
* on a command key (``hil/cmd/...``) every float is finite, whatever the type (a JointState
  state may carry NaN for "no reading", a winch command may not);
* shape and range per key (:data:`KEY_CHECKS`): the winch command is exactly one joint
  ``winch`` with one effort, commands lie within ``THRUST_MAX_N`` ... ``RATE_MAX_RAD_S``
  (beyond anything the bench commands: a value outside is not a command but an attack or a
  bug), a release arm
  carries a token, poses are in the world frame within ``POSITION_LIMIT_M``, a heartbeat names
  the process of its key, strings are bounded (``STRING_MAX``, events' detail
  ``DETAIL_MAX``). So nothing the decoder hands on can crash a consumer (an empty effort list
  once ended a run on an IndexError); the drivers still clamp to their devices' own limits.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.bus import keys
from hil.recording.cdr import NS_PER_S
from hil.recording.messages import typestore

TIME_TYPE = "builtin_interfaces/msg/Time"
QUAT_NORM_TOL = 1e-3
# Types whose float fields must all be finite.
FINITE_TYPES = frozenset(
    {
        keys.POSE_STAMPED,
        keys.TWIST,
        keys.CONTROL_INPUT,
        keys.PLATFORM_STATE,
        keys.RELAY_STATE,
        # not PlantState: NaN is its "no value" (the cable's geometry once the payload is off)
        "hil_msgs/msg/Reference",
        "hil_msgs/msg/MocapMeasurement",
        "hil_msgs/msg/AdaptiveEstimates",
    }
)


STRING_MAX = 1024  # characters of a string field (an event's detail: DETAIL_MAX)
DETAIL_MAX = 65536  # the emulator's summary is JSON of a few kB
POSITION_LIMIT_M = 1000.0  # |x|, |y|, |z| of a pose: the lab is smaller
# Bounds of the command keys: far beyond what any controller of the bench asks (hover thrust
# ~13 N, torques below 0.1 N m, f_l ~ -1.5 N, the platform ~1 m/s), yet finite and physical.
THRUST_MAX_N = 200.0  # |ControlInput.f| (a diverging law may ask below 0: PX4's mapping clips)
TORQUE_MAX_NM = 20.0  # |tau_x|, |tau_y|, |tau_z|
FORCE_MAX_N = 200.0  # |f_l|, |f_xi_*| (ControlInput) and the winch's effort
SPEED_MAX_M_S = 10.0  # cmd_vel linear
RATE_MAX_RAD_S = 20.0  # cmd_vel angular


class MalformedPayload(ValueError):  # noqa: N818 (a payload, not an error of ours)
    """A payload that is not a valid CDR message of the expected type; says which and why."""


def message_class(type_name: str) -> Any:
    """The rosbags dataclass of a ROS 2 type, e.g. ``geometry_msgs/msg/Twist``."""
    try:
        return typestore().types[type_name]
    except KeyError:
        raise KeyError(f"unknown message type {type_name!r} (not in the typestore)") from None


def type_name_of(msg: Any) -> str:
    """The ROS 2 type name of a rosbags message object."""
    name = getattr(msg, "__msgtype__", None)
    if not isinstance(name, str):
        raise TypeError(f"{type(msg).__name__} is not a rosbags message (no __msgtype__)")
    return name


def encode(msg: Any, type_name: str | None = None) -> bytes:
    """Little-endian CDR of ``msg`` (with the encapsulation header); checks the type if given."""
    actual = type_name_of(msg)
    if type_name is not None and actual != type_name:
        raise TypeError(f"expected a {type_name} message, got {actual}")
    return bytes(typestore().serialize_cdr(msg, actual))


def decode(
    payload: bytes, type_name: str, *, finite: bool | None = None, strings: bool = False
) -> Any:
    """The message in ``payload``, or MalformedPayload naming the type and the defect.

    Every Time field is checked; float fields must be finite if ``finite`` (default: the
    types of ``FINITE_TYPES``); with ``strings`` every string and list is bounded too
    (STRING_MAX, an event's detail DETAIL_MAX)."""
    raw = bytes(payload)
    message_class(type_name)  # KeyError for a type the store does not know
    try:
        msg = typestore().deserialize_cdr(raw, type_name)
    except Exception as exc:  # any failure to parse is a malformed payload
        raise MalformedPayload(f"{type_name}: {exc}") from exc
    _check(msg, raw, type_name, type_name in FINITE_TYPES if finite is None else finite, strings)
    return msg


def _check(msg: Any, raw: bytes, type_name: str, finite: bool, strings: bool) -> None:
    if type_name == keys.BOOL and raw[4] not in (0, 1):
        raise MalformedPayload(f"{type_name}: data byte {raw[4]:#04x} is neither 0 nor 1")
    _walk(msg, type_name, finite, strings, ())
    if type_name == keys.POSE_STAMPED:
        q = msg.pose.orientation
        norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
        if abs(norm - 1.0) > QUAT_NORM_TOL:
            raise MalformedPayload(f"{type_name}: orientation norm {norm:.6g} is not 1")
    if type_name == keys.JOINT_STATE:
        n = len(msg.name)
        for field in ("position", "velocity", "effort"):
            size = len(getattr(msg, field))
            if size not in (0, n):
                raise MalformedPayload(
                    f"{type_name}: {field} has {size} entries for {n} names (must be 0 or {n})"
                )


_FIELDS: dict[type, tuple[str, ...] | None] = {}  # message class -> its field names


def _fields_of(cls: type) -> tuple[str, ...] | None:
    """The field names of a rosbags message class (None for anything else), cached: the
    checks below run on every sample of the bus."""
    names = _FIELDS.get(cls, ())
    if names == ():
        names = None
        if dataclasses.is_dataclass(cls):
            names = tuple(f.name for f in dataclasses.fields(cls) if f.name != "__msgtype__")
        _FIELDS[cls] = names
    return names


def _path(parts: tuple[str, ...]) -> str:
    return "".join(p if p.startswith("[") else f".{p}" for p in parts).lstrip(".")


def _walk(value: Any, type_name: str, finite: bool, strings: bool, at: tuple[str, ...]) -> None:
    """Recursive checks of Time stamps, (if ``finite``) float fields and (if ``strings``) the
    lengths of strings and lists; ``at`` is the path, formatted only for an error."""
    names = _fields_of(type(value))
    if names is not None:
        if value.__msgtype__ == TIME_TYPE:
            nanosec = int(value.nanosec)
            if not 0 <= nanosec < NS_PER_S:
                raise MalformedPayload(f"{type_name}: {_path(at) or 'stamp'}.nanosec = {nanosec}")
        for name in names:
            _walk(getattr(value, name), type_name, finite, strings, (*at, name))
    elif isinstance(value, float):
        if finite and not math.isfinite(value):
            raise MalformedPayload(f"{type_name}: {_path(at)} = {value} is not finite")
    elif isinstance(value, str):
        limit = DETAIL_MAX if at == ("detail",) else STRING_MAX
        if strings and len(value) > limit:
            raise MalformedPayload(
                f"{type_name}: {_path(at)} has {len(value)} characters (> {limit})"
            )
    elif isinstance(value, np.ndarray):
        if finite and value.dtype.kind == "f" and not np.all(np.isfinite(value)):
            raise MalformedPayload(f"{type_name}: {_path(at)} has non-finite entries")
    elif isinstance(value, list | tuple):
        if strings and len(value) > STRING_MAX:
            raise MalformedPayload(f"{type_name}: {_path(at)} has {len(value)} entries")
        for i, item in enumerate(value):
            _walk(item, type_name, finite, strings, (*at, f"[{i}]"))


def _bounded(type_name: str, name: str, value: float, low: float, high: float) -> None:
    if not low <= value <= high:
        raise MalformedPayload(f"{type_name}: {name} = {value:.6g} outside [{low:g}, {high:g}]")


def _check_control_input(msg: Any) -> None:
    t = keys.CONTROL_INPUT
    _bounded(t, "f", msg.f, -THRUST_MAX_N, THRUST_MAX_N)
    for name in ("tau_x", "tau_y", "tau_z"):
        _bounded(t, name, getattr(msg, name), -TORQUE_MAX_NM, TORQUE_MAX_NM)
    for name in ("f_l", "f_xi_x", "f_xi_y", "f_xi_z"):
        _bounded(t, name, getattr(msg, name), -FORCE_MAX_N, FORCE_MAX_N)


def _check_winch_command(msg: Any) -> None:
    t = f"{keys.CMD_WINCH} {keys.JOINT_STATE}"
    if list(msg.name) != [keys.WINCH_JOINT] or len(msg.effort) != 1:
        raise MalformedPayload(
            f"{t}: must be the one joint {keys.WINCH_JOINT!r} with one effort, got names "
            f"{list(msg.name)[:3]} and {len(msg.effort)} efforts"
        )
    _bounded(t, "effort[0]", float(msg.effort[0]), -FORCE_MAX_N, FORCE_MAX_N)


def _check_winch_state(msg: Any) -> None:
    names = list(msg.name)
    allowed = {keys.WINCH_JOINT, keys.WINCH_MOTOR_JOINT}
    if not names or len(set(names)) != len(names) or not set(names) <= allowed:
        raise MalformedPayload(f"{keys.STATE_WINCH}: joints {names[:3]} (known: {sorted(allowed)})")


def _check_release_arm(msg: Any) -> None:
    if int(msg.token) == 0:
        raise MalformedPayload(f"{keys.RELEASE_ARM}: token 0 (never a challenge)")


def _check_twist(msg: Any) -> None:
    for part, bound in (("linear", SPEED_MAX_M_S), ("angular", RATE_MAX_RAD_S)):
        vec = getattr(msg, part)
        for axis in ("x", "y", "z"):
            _bounded(keys.TWIST, f"{part}.{axis}", getattr(vec, axis), -bound, bound)


def _check_pose(msg: Any) -> None:
    if msg.header.frame_id != "world":
        raise MalformedPayload(f"{keys.POSE_STAMPED}: frame {msg.header.frame_id!r}, not 'world'")
    p = msg.pose.position
    for axis in ("x", "y", "z"):
        lim = POSITION_LIMIT_M
        _bounded(keys.POSE_STAMPED, f"position.{axis}", getattr(p, axis), -lim, lim)


def _check_event(msg: Any) -> None:
    if not msg.kind or len(msg.kind) > 64:
        raise MalformedPayload(f"{keys.EVENT}: kind must be 1 to 64 characters")


def _check_clock(msg: Any) -> None:
    if int(msg.clock.sec) < 0:
        raise MalformedPayload(f"{keys.CLOCK_TYPE}: negative time")


KEY_CHECKS: dict[str, Any] = {
    keys.CMD_PX4: _check_control_input,
    keys.CMD_WINCH: _check_winch_command,
    keys.CMD_RELEASE_ARM: _check_release_arm,
    keys.CMD_PLATFORM_VEL: _check_twist,
    keys.STATE_WINCH: _check_winch_state,
    keys.MOCAP_QUADROTOR: _check_pose,
    keys.MOCAP_PAYLOAD: _check_pose,
    keys.MOCAP_PLATFORM: _check_pose,
    keys.EVENTS: _check_event,
    keys.CLOCK: _check_clock,
}


def check_key(key: str, msg: Any, type_name: str) -> None:
    """The per-key shape and range checks of a decoded message (MalformedPayload); its
    strings and lists are bounded by :func:`decode` with ``strings``."""
    check = KEY_CHECKS.get(key)
    if check is not None:
        check(msg)
    if type_name == keys.HEARTBEAT_TYPE and key.startswith(keys.HEARTBEAT_PREFIX + "/"):
        if msg.process != key.rsplit("/", 1)[-1]:
            raise MalformedPayload(f"{key}: heartbeat of {msg.process!r}, not of its key")


@dataclass
class KeyStats:
    """Decoder counts of one key."""

    accepted: int = 0
    rejected: int = 0
    last_error: str = ""


class Decoder:
    """Decodes payloads by key type; counts (never returns) malformed ones. Thread safe.

    A :class:`hil.bus.Bus` decodes each sample once per subscription that receives it, so a key
    covered by two subscriptions of one session counts each of its payloads twice here; the
    per-subscription counts (``Subscription.malformed``) count each payload once.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._stats: dict[str, KeyStats] = {}

    def decode(self, key: str, payload: bytes, type_name: str | None = None) -> Any | None:
        """The message, or None for a malformed payload (counted under ``key``)."""
        return self.try_decode(key, payload, type_name)[0]

    def try_decode(
        self, key: str, payload: bytes, type_name: str | None = None
    ) -> tuple[Any | None, str]:
        """(message, "") or, for a malformed payload (counted under ``key``), (None, why)."""
        try:
            actual = type_name or keys.type_of(key)
            own = type_name is None  # our own keys: their shapes and ranges
            finite = actual in FINITE_TYPES or key.startswith(keys.COMMAND_PREFIX)
            msg = decode(payload, actual, finite=finite, strings=own)
            if own:
                check_key(key, msg, actual)
        except (ValueError, KeyError) as exc:  # MalformedPayload, or a key without a type
            error = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
            with self._lock:
                stats = self._stats.setdefault(key, KeyStats())
                stats.rejected += 1
                stats.last_error = error
            return None, error
        with self._lock:
            self._stats.setdefault(key, KeyStats()).accepted += 1
        return msg, ""

    def stats(self, key: str) -> KeyStats:
        """A copy of the counts of one key (zeros if it never received anything)."""
        with self._lock:
            return dataclasses.replace(self._stats.get(key, KeyStats()))

    def all_stats(self) -> dict[str, KeyStats]:
        with self._lock:
            return {k: dataclasses.replace(v) for k, v in self._stats.items()}

    @property
    def rejected(self) -> int:
        """Malformed payloads over all keys."""
        with self._lock:
            return sum(s.rejected for s in self._stats.values())
