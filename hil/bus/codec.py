"""CDR encoding of bus payloads through the rosbags typestore, and a decoder that refuses bad ones.

The bus typestore holds the standard ROS 2 (Humble) messages plus our own ``hil_msgs`` types
from ``hil/recording/msg/`` (the one place for their definitions). A payload is accepted only if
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
  state may carry NaN for "no reading", a winch command may not).
"""

from __future__ import annotations

import dataclasses
import math
import threading
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from hil.bus import keys
from hil.recording.messages import msg_names, msg_text, ros_type

TIME_TYPE = "builtin_interfaces/msg/Time"
NS_PER_S = 1_000_000_000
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


class MalformedPayload(ValueError):  # noqa: N818 (a payload, not an error of ours)
    """A payload that is not a valid CDR message of the expected type; says which and why."""


@lru_cache(maxsize=1)
def bus_typestore() -> Typestore:
    """rosbags typestore: ROS 2 Humble standard messages plus every ``hil_msgs`` type."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    for name in msg_names():
        store.register(get_types_from_msg(msg_text(name), ros_type(name)))
    return store


def message_class(type_name: str) -> Any:
    """The rosbags dataclass of a ROS 2 type, e.g. ``geometry_msgs/msg/Twist``."""
    try:
        return bus_typestore().types[type_name]
    except KeyError:
        raise KeyError(f"unknown message type {type_name!r} (not in the bus typestore)") from None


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
    return bytes(bus_typestore().serialize_cdr(msg, actual))


def decode(payload: bytes, type_name: str) -> Any:
    """The message in ``payload``, or MalformedPayload naming the type and the defect."""
    raw = bytes(payload)
    message_class(type_name)  # KeyError for a type the store does not know
    try:
        msg = bus_typestore().deserialize_cdr(raw, type_name)
    except Exception as exc:  # any failure to parse is a malformed payload
        raise MalformedPayload(f"{type_name}: {exc}") from exc
    _check(msg, raw, type_name)
    return msg


def _check(msg: Any, raw: bytes, type_name: str) -> None:
    if type_name == keys.BOOL and raw[4] not in (0, 1):
        raise MalformedPayload(f"{type_name}: data byte {raw[4]:#04x} is neither 0 nor 1")
    _walk(msg, type_name, type_name in FINITE_TYPES, "")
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


def _walk(value: Any, type_name: str, finite: bool, path: str) -> None:
    """Recursive checks of Time stamps and (if ``finite``) float fields."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        if getattr(value, "__msgtype__", None) == TIME_TYPE:
            stamp: Any = value
            nanosec = int(stamp.nanosec)
            if not 0 <= nanosec < NS_PER_S:
                raise MalformedPayload(f"{type_name}: {path or 'stamp'}.nanosec = {nanosec}")
        for f in dataclasses.fields(value):
            if f.name == "__msgtype__":
                continue
            _walk(getattr(value, f.name), type_name, finite, f"{path}.{f.name}".lstrip("."))
    elif isinstance(value, list | tuple):
        for i, item in enumerate(value):
            _walk(item, type_name, finite, f"{path}[{i}]")
    elif finite and isinstance(value, float) and not math.isfinite(value):
        raise MalformedPayload(f"{type_name}: {path} = {value} is not finite")
    elif (
        finite
        and isinstance(value, np.ndarray)
        and value.dtype.kind == "f"
        and not np.all(np.isfinite(value))
    ):
        raise MalformedPayload(f"{type_name}: {path} has non-finite entries")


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
            msg = decode(payload, actual)
            if key.startswith(keys.COMMAND_PREFIX) and actual not in FINITE_TYPES:
                _walk(msg, actual, True, "")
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
