"""Message types and topics of the flight recordings.

The ROS 2 message definitions live as ``.msg`` text in ``hil/recording/msg/`` (package
``hil_msgs``); this module is the only place that reads them. Five of them are fixed-layout
messages (a ``builtin_interfaces/Time stamp`` followed by flat float64 fields named like the
canonical frame columns of :mod:`hil.recording.schema`); ``Event`` is variable length.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from hil.recording.cdr import FixedLayout
from hil.recording.schema import (
    CONTROL_COLUMNS,
    ESTIMATE_COLUMNS,
    MEASUREMENT_COLUMNS,
    PLATFORM_COLUMNS,
    REFERENCE_COLUMNS,
    STATE_COLUMNS,
)

MSG_DIR = Path(__file__).parent / "msg"
PACKAGE = "hil_msgs"
TIME_TYPE = "builtin_interfaces/Time"
TIME_TYPE_FULL = "builtin_interfaces/msg/Time"
TIME_MSG = "int32 sec\nuint32 nanosec\n"
# Separator of the concatenated ros2msg schema text (as written by rosbag2 and rosbags).
SEPARATOR = "=" * 80

STATE_TOPIC = "/hil/state"
REFERENCE_TOPIC = "/hil/reference"
CONTROL_TOPIC = "/hil/control"
ESTIMATES_TOPIC = "/hil/estimates"
MOCAP_TOPIC = "/hil/mocap"
PLATFORM_TOPIC = "/hil/platform"
EVENTS_TOPIC = "/hil/events"

EVENT_MSG = "Event"


@dataclass(frozen=True)
class Event:
    """A discrete event of a flight; ``t`` in seconds since the start of the flight."""

    t: float
    kind: str
    detail: str = ""
    values: tuple[float, ...] = ()


def ros_type(msg_name: str) -> str:
    """Full ROS 2 type name, e.g. ``hil_msgs/msg/PlantState``."""
    return f"{PACKAGE}/msg/{msg_name}"


def msg_names() -> list[str]:
    """Names of all our message definitions (the ``.msg`` file stems)."""
    return sorted(p.stem for p in MSG_DIR.glob("*.msg"))


def msg_text(msg_name: str) -> str:
    """The ``.msg`` text of one of our messages."""
    path = MSG_DIR / f"{msg_name}.msg"
    if not path.is_file():
        raise KeyError(f"no message definition {path}; have: {', '.join(msg_names())}")
    return path.read_text(encoding="utf-8")


def schema_text(msg_name: str) -> str:
    """ros2msg schema text: the definition, then builtin_interfaces/Time (its only dependency).

    The standard concatenated form: each dependency follows a line of 80 ``=`` and ``MSG: <type>``.
    """
    main = msg_text(msg_name).rstrip("\n") + "\n"
    return f"{main}{SEPARATOR}\nMSG: {TIME_TYPE}\n{TIME_MSG}"


def msg_fields(text: str) -> list[tuple[str, str]]:
    """(type, name) of each field of the main definition in ros2msg text; constants skipped."""
    main = text.split(f"\n{SEPARATOR}\n", 1)[0]
    fields = []
    for raw in main.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line or line.startswith(SEPARATOR):
            continue
        parts = line.split()
        if len(parts) < 2 or "=" in parts[1] or (len(parts) > 2 and parts[2].startswith("=")):
            continue  # a constant, or not a field
        fields.append((parts[0], parts[1]))
    return fields


def layout_from_text(type_name: str, text: str) -> FixedLayout | None:
    """The fixed layout of a definition ``stamp + float64 fields``, or None if it is not one."""
    fields = msg_fields(text)
    if not fields or fields[0] not in ((TIME_TYPE, "stamp"), (TIME_TYPE_FULL, "stamp")):
        return None
    rest = fields[1:]
    if any(ftype != "float64" for ftype, _ in rest):
        return None
    return FixedLayout(type_name, tuple(name for _, name in rest))


def _checked_layout(msg_name: str, columns: tuple[str, ...]) -> FixedLayout:
    layout = layout_from_text(ros_type(msg_name), msg_text(msg_name))
    if layout is None or layout.fields != columns:
        raise RuntimeError(
            f"{MSG_DIR / (msg_name + '.msg')} does not match hil/recording/schema.py: "
            "expected builtin_interfaces/Time stamp then float64 " + ", ".join(columns)
        )
    return layout


# Fixed-layout topics: topic -> layout, in canonical column order.
FIXED_TOPICS: dict[str, FixedLayout] = {
    STATE_TOPIC: _checked_layout("PlantState", STATE_COLUMNS),
    REFERENCE_TOPIC: _checked_layout("Reference", REFERENCE_COLUMNS),
    CONTROL_TOPIC: _checked_layout("ControlInput", CONTROL_COLUMNS),
    ESTIMATES_TOPIC: _checked_layout("AdaptiveEstimates", ESTIMATE_COLUMNS),
    MOCAP_TOPIC: _checked_layout("MocapMeasurement", MEASUREMENT_COLUMNS),
    PLATFORM_TOPIC: _checked_layout("PlatformState", PLATFORM_COLUMNS),
}
ALL_TOPICS = (*FIXED_TOPICS, EVENTS_TOPIC)


def _with_hil_msgs(store: Typestore) -> Typestore:
    """``store`` with every hil_msgs type registered."""
    for name in msg_names():
        store.register(get_types_from_msg(msg_text(name), ros_type(name)))
    return store


@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """The one rosbags typestore of the bus: the standard ROS 2 (Humble) messages it carries
    (geometry_msgs, sensor_msgs, std_msgs, builtin_interfaces ...) plus every hil_msgs type;
    the bus codec and a bench recording's bus samples serialize through it."""
    return _with_hil_msgs(get_typestore(Stores.ROS2_HUMBLE))


@lru_cache(maxsize=1)
def _event_typestore() -> Typestore:
    """builtin_interfaces/Time and the hil_msgs types alone: all that a recording's events
    need, built in a third of the time of the bus's whole store (which ``hil sim`` has no
    other use for)."""
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(TIME_MSG, TIME_TYPE_FULL))
    return _with_hil_msgs(store)


def encode_event(t_ns: int, kind: str, detail: str, values: tuple[float, ...]) -> bytes:
    """CDR payload of a hil_msgs/msg/Event (through rosbags' serializer)."""
    store = _event_typestore()
    time_cls = store.types[TIME_TYPE_FULL]
    event_cls = store.types[ros_type(EVENT_MSG)]
    sec, nanosec = divmod(int(t_ns), 1_000_000_000)
    msg = event_cls(
        stamp=time_cls(sec=sec, nanosec=nanosec),
        kind=kind,
        detail=detail,
        values=np.asarray(values, dtype=np.float64),
    )
    return bytes(store.serialize_cdr(msg, ros_type(EVENT_MSG)))


def decode_event(payload: bytes) -> tuple[int, str, str, tuple[float, ...]]:
    """(stamp ns, kind, detail, values) of a hil_msgs/msg/Event CDR payload."""
    msg: Any = _event_typestore().deserialize_cdr(payload, ros_type(EVENT_MSG))
    t_ns = int(msg.stamp.sec) * 1_000_000_000 + int(msg.stamp.nanosec)
    return t_ns, str(msg.kind), str(msg.detail), tuple(float(v) for v in msg.values)
