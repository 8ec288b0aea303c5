"""The bulk CDR codec against rosbags' serializer, and the message definitions."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from hil.bus import keys as bus_keys
from hil.recording import cdr
from hil.recording.messages import (
    ALL_TOPICS,
    EVENT_MSG,
    FIXED_TOPICS,
    SEPARATOR,
    decode_event,
    encode_event,
    msg_fields,
    msg_names,
    ros_type,
    schema_text,
    typestore,
)
from hil.recording.schema import (
    CONTROL_COLUMNS,
    ESTIMATE_COLUMNS,
    MEASUREMENT_COLUMNS,
    PLATFORM_COLUMNS,
    REFERENCE_COLUMNS,
    STATE_COLUMNS,
)

LAYOUTS = list(FIXED_TOPICS.values())


def _stamps(rng: np.random.Generator, n: int) -> np.ndarray:
    """Stamps over the whole builtin_interfaces/Time range, edges included."""
    t = rng.integers(-(2**31) * cdr.NS_PER_S, (2**31 - 1) * cdr.NS_PER_S, n, dtype=np.int64)
    t[:4] = [0, 999_999_999, -1, (2**31 - 1) * cdr.NS_PER_S + 999_999_999]
    return t


def _values(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    v = rng.standard_normal((n, k)) * 10.0 ** rng.integers(-300, 300, (n, k))
    v[0, 0], v[1 % n, -1], v[2 % n, 0] = np.nan, -np.inf, -0.0
    return v


def _rosbags_message(layout: cdr.FixedLayout, t_ns: int, row: np.ndarray) -> Any:
    store = typestore()
    time_cls = store.types["builtin_interfaces/msg/Time"]
    sec, nanosec = divmod(int(t_ns), cdr.NS_PER_S)
    fields = {name: float(x) for name, x in zip(layout.fields, row, strict=True)}
    return store.types[layout.type_name](stamp=time_cls(sec=sec, nanosec=nanosec), **fields)


def _same_floats(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit-for-bit equality (NaN payloads and the sign of zero included)."""
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def test_msg_files_match_schema_columns() -> None:
    expected = {
        "PlantState": STATE_COLUMNS,
        "Reference": REFERENCE_COLUMNS,
        "ControlInput": CONTROL_COLUMNS,
        "AdaptiveEstimates": ESTIMATE_COLUMNS,
        "MocapMeasurement": MEASUREMENT_COLUMNS,
        "PlatformState": PLATFORM_COLUMNS,
    }
    # The one msg directory also holds the bus-only types (commands, driver states,
    # heartbeats); those are carried by bus keys and never written as recording topics.
    bus_only = {"Heartbeat", "Px4Status", "RelayState", "ReleaseArm"}
    assert set(msg_names()) == {*expected, EVENT_MSG, *bus_only}
    for name, columns in expected.items():
        fields = msg_fields(schema_text(name))
        assert fields[0] == ("builtin_interfaces/Time", "stamp")
        assert fields[1:] == [("float64", c) for c in columns]
    recorded = {layout.type_name for layout in FIXED_TOPICS.values()} | {ros_type(EVENT_MSG)}
    assert recorded == {ros_type(n) for n in (*expected, EVENT_MSG)}
    carried = {*bus_keys.TYPES.values(), bus_keys.HEARTBEAT_TYPE}
    for name in bus_only:
        assert ros_type(name) in carried and ros_type(name) not in recorded, name
        assert msg_fields(schema_text(name))[0] == ("builtin_interfaces/Time", "stamp"), name
    assert len(ALL_TOPICS) == 7


@pytest.mark.parametrize("name", ["PlantState", "Event"])
def test_schema_text_is_standard_concatenated_ros2msg(name: str) -> None:
    text = schema_text(name)
    main, dep = text.split(f"\n{SEPARATOR}\n")
    assert SEPARATOR == "=" * 80
    assert main.startswith("#") and "builtin_interfaces/Time stamp" in main
    assert dep == "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
    # rosbags parses the concatenated text the way it parses a schema read from a bag
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(text, ros_type(name)))
    names = [f for f, _ in store.fielddefs[ros_type(name)][1]]
    assert names == [f for _, f in msg_fields(text)]


def test_layout_has_no_padding() -> None:
    for layout in LAYOUTS:
        assert layout.size == 4 + 4 + 4 + 8 * len(layout.fields)
        assert layout.dtype.fields is not None
        assert layout.dtype.fields["values"][1] == 12


@pytest.mark.parametrize("layout", LAYOUTS, ids=lambda x: x.type_name)
def test_encode_matches_rosbags_serializer(layout: cdr.FixedLayout) -> None:
    rng = np.random.default_rng(1)
    n = 50
    t, v = _stamps(rng, n), _values(rng, n, len(layout.fields))
    ours = cdr.encode_payloads(layout, t, v)
    store = typestore()
    for i in range(n):
        theirs = bytes(store.serialize_cdr(_rosbags_message(layout, t[i], v[i]), layout.type_name))
        assert ours[i] == theirs
    assert ours[0][:4] == cdr.ENCAPSULATION_CDR_LE


@pytest.mark.parametrize("layout", LAYOUTS, ids=lambda x: x.type_name)
def test_decode_matches_rosbags_deserializer(layout: cdr.FixedLayout) -> None:
    rng = np.random.default_rng(2)
    n = 50
    t, v = _stamps(rng, n), _values(rng, n, len(layout.fields))
    store = typestore()
    payloads = [
        bytes(store.serialize_cdr(_rosbags_message(layout, t[i], v[i]), layout.type_name))
        for i in range(n)
    ]
    t_ours, v_ours = cdr.decode(layout, payloads)
    assert np.array_equal(t_ours, t)
    assert _same_floats(v_ours, v)
    for i in range(n):
        msg: Any = store.deserialize_cdr(payloads[i], layout.type_name)
        assert msg.stamp.sec * cdr.NS_PER_S + msg.stamp.nanosec == t_ours[i]
        theirs = np.array([getattr(msg, name) for name in layout.fields])
        assert _same_floats(theirs, v_ours[i])


def test_bulk_round_trip_and_concatenated_input() -> None:
    layout = FIXED_TOPICS["/hil/state"]
    rng = np.random.default_rng(3)
    t, v = _stamps(rng, 1000), _values(rng, 1000, len(layout.fields))
    arr = cdr.encode(layout, t, v)
    t2, v2 = cdr.decode(layout, arr.tobytes())
    assert np.array_equal(t2, t) and _same_floats(v2, v)
    assert v2.flags.c_contiguous and v2.flags.writeable


def test_decode_rejects_bad_payloads() -> None:
    layout = FIXED_TOPICS["/hil/control"]
    good = cdr.encode_payloads(layout, [0], np.zeros((1, len(layout.fields))))[0]
    with pytest.raises(ValueError, match="payload 1 has"):
        cdr.decode(layout, [good, good[:-1]])
    with pytest.raises(ValueError, match="little-endian"):
        cdr.decode(layout, [b"\x00\x00\x00\x00" + good[4:]])


def test_encode_rejects_bad_rows() -> None:
    layout = FIXED_TOPICS["/hil/mocap"]
    with pytest.raises(ValueError, match=r"shape \(2, 6\)"):
        cdr.encode(layout, [0, 1], np.zeros((2, 5)))
    with pytest.raises(TypeError, match="integer nanoseconds"):
        cdr.encode(layout, [0.5], np.zeros((1, 6)))
    with pytest.raises(ValueError, match="int32"):
        cdr.encode(layout, [2**31 * cdr.NS_PER_S], np.zeros((1, 6)))


def test_event_codec_is_rosbags() -> None:
    payload = encode_event(1_500_000_000, "release", "magnet off", (1.0, np.nan))
    store = typestore()
    msg: Any = store.deserialize_cdr(payload, ros_type(EVENT_MSG))
    assert (msg.stamp.sec, msg.stamp.nanosec, msg.kind, msg.detail) == (
        1,
        500_000_000,
        "release",
        "magnet off",
    )
    t, kind, detail, values = decode_event(payload)
    assert (t, kind, detail, values[0]) == (1_500_000_000, "release", "magnet off", 1.0)
    assert np.isnan(values[1])
