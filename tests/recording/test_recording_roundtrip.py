"""Write-then-read round trips of flight recordings, and what other readers see in them."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest
from mcap.reader import make_reader
from mcap.records import Footer, Header
from mcap.stream_reader import StreamReader
from rosbags.highlevel import AnyReader

from hil.recording import (
    CONTROL_TOPIC,
    EVENTS_TOPIC,
    FIXED_TOPICS,
    REFERENCE_TOPIC,
    STATE_TOPIC,
    Event,
    FlightWriter,
    RecordingError,
    available_topics,
    read_flight,
    read_topic,
    write_flight,
)
from hil.recording.messages import typestore
from hil.recording.schema import COLUMNS, CONTROL_COLUMNS, STATE_COLUMNS
from hil.recording.writer import CHUNK_SIZE_BYTES, METADATA_NAME

MakeColumns = Callable[..., dict[str, np.ndarray]]
METADATA = {
    "scenario": "fig5_circle",
    "scenario_file": '[trajectory]\nkind = "circle"\nradius = 1.0  # m\n\u00e9t\u00e9 \u2713\n',
    "controller": "adaptive",
    "seed": "42",
    "version": "0.1.0",
    "params": json.dumps({"M": 1.5, "m": 0.2, "d": [0.1, 0.2]}),
    "empty": "",
}
EVENTS = [
    Event(0.25, "release", "electromagnet off", (1.0, -2.5)),
    Event(0.5, "touchdown", "", ()),
    Event(0.5, "fault", "winch stall \u26a0", (np.nan,)),
]


def _bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype=np.float64).tobytes()


def test_round_trip_is_bit_exact(tmp_path: Path, columns: dict[str, np.ndarray]) -> None:
    path = tmp_path / "flight.mcap"
    write_flight(path, columns, EVENTS, METADATA)
    flight = read_flight(path)
    assert flight.frame.columns == list(COLUMNS)
    for name, values in columns.items():
        assert flight.frame[name].dtype == pl.Float64
        assert _bits(flight.frame[name].to_numpy()) == _bits(values), name
    assert flight.frame["x"].is_nan().sum() >= 1
    assert flight.metadata == METADATA
    assert flight.salvage.complete and flight.salvage.lost_bytes == 0
    assert [(e.t, e.kind, e.detail) for e in flight.events] == [
        (e.t, e.kind, e.detail) for e in EVENTS
    ]
    assert flight.events[0].values == (1.0, -2.5) and np.isnan(flight.events[2].values[0])


def test_start_ns_offsets_stamps_not_t(tmp_path: Path, columns: dict[str, np.ndarray]) -> None:
    path = tmp_path / "wall.mcap"
    start = 1_765_000_000_123_456_789  # a wall-clock epoch stamp
    write_flight(path, columns, EVENTS[:1], start_ns=start)
    flight = read_flight(path)
    assert flight.start_ns == start
    assert _bits(flight.frame["t"].to_numpy()) == _bits(columns["t"])
    assert flight.events[0].t == EVENTS[0].t
    with open(path, "rb") as f:
        _, _, message = next(make_reader(f).iter_messages(topics=[STATE_TOPIC]))
    assert message.log_time == start + round(columns["t"][0] * 1e9)


def test_absent_topics_are_absent_columns(tmp_path: Path, columns: dict[str, np.ndarray]) -> None:
    path = tmp_path / "state_only.mcap"
    state = {k: columns[k] for k in ("t", *STATE_COLUMNS)}
    write_flight(path, state)
    flight = read_flight(path)
    assert flight.frame.columns == ["t", *STATE_COLUMNS]
    assert flight.events == [] and flight.metadata == {}
    assert available_topics(path) == [STATE_TOPIC]


def test_partial_topic_or_unknown_column_is_refused(
    tmp_path: Path, columns: dict[str, np.ndarray]
) -> None:
    partial = {k: v for k, v in columns.items() if k != "tau_z"}
    with pytest.raises(ValueError, match=r"/hil/control.*tau_z missing"):
        write_flight(tmp_path / "a.mcap", partial)
    with pytest.raises(ValueError, match="not carried by any topic: speed"):
        write_flight(tmp_path / "b.mcap", {**columns, "speed": columns["x"]})
    with pytest.raises(ValueError, match="'t'"):
        write_flight(tmp_path / "c.mcap", {"x": columns["x"]})


def test_slower_topic_is_held_backward(tmp_path: Path) -> None:
    """A topic with its own stamps joins as the latest sample at or before each state row."""
    path = tmp_path / "rates.mcap"
    n = 100
    t_state = np.arange(n, dtype=np.int64) * 1_000_000  # 1 kHz
    state = np.tile(np.arange(n, dtype=np.float64)[:, None], (1, len(STATE_COLUMNS)))
    t_ctrl = np.arange(5, n, 10, dtype=np.int64) * 1_000_000 + 500_000  # 100 Hz, offset
    ctrl = np.tile(np.arange(t_ctrl.size, dtype=np.float64)[:, None], (1, len(CONTROL_COLUMNS)))
    with FlightWriter(path, {}) as writer:
        writer.write_rows(STATE_TOPIC, t_state, state)
        writer.write_rows(CONTROL_TOPIC, t_ctrl, ctrl)
    frame = read_flight(path).frame
    assert frame.height == n
    f = frame["f"].to_numpy()
    assert frame["f"].null_count() == 6  # state rows before the first control sample
    expected = np.floor((np.arange(6, n) - 5.5) / 10.0)
    assert np.array_equal(f[6:], expected)
    assert read_topic(path, CONTROL_TOPIC)["f"].to_list() == ctrl[:, 0].tolist()


def test_streaming_writer_interleaved_batches(tmp_path: Path, make_columns: MakeColumns) -> None:
    path = tmp_path / "stream.mcap"
    cols = make_columns(3000, seed=5)
    stamps = np.round(cols["t"] * 1e9).astype(np.int64)
    topics = {
        topic: np.column_stack([cols[c] for c in layout.fields])
        for topic, layout in FIXED_TOPICS.items()
    }
    with FlightWriter(path, {"controller": "pd"}) as writer:
        for i0 in range(0, 3000, 7):
            for topic, values in topics.items():
                writer.write_rows(topic, stamps[i0 : i0 + 7], values[i0 : i0 + 7])
            if i0 % 700 == 0:
                writer.write_event(int(stamps[i0]), "mark", str(i0), (float(i0),))
    flight = read_flight(path)
    for name in COLUMNS:
        assert _bits(flight.frame[name].to_numpy()) == _bits(cols[name]), name
    assert [e.detail for e in flight.events] == [str(i) for i in range(0, 3000, 700)]


def test_writer_rejects_bad_input(tmp_path: Path) -> None:
    with pytest.raises(TypeError, match="str to str"):
        FlightWriter(tmp_path / "m.mcap", {"seed": 42})  # type: ignore[dict-item]
    with FlightWriter(tmp_path / "w.mcap", {}) as writer:
        with pytest.raises(ValueError, match="no fixed-layout topic '/hil/nope'"):
            writer.write_rows("/hil/nope", [0], np.zeros((1, 3)))
        with pytest.raises(ValueError, match=r"shape \(1, 8\)"):
            writer.write_rows(CONTROL_TOPIC, [0], np.zeros((1, 7)))
        writer.write_rows(CONTROL_TOPIC, [10, 20], np.zeros((2, 8)))
        with pytest.raises(ValueError, match="before the previous one"):
            writer.write_rows(CONTROL_TOPIC, [15], np.zeros((1, 8)))
        with pytest.raises(ValueError, match="non-decreasing"):
            writer.write_rows(CONTROL_TOPIC, [40, 30], np.zeros((2, 8)))
        with pytest.raises(ValueError, match=">= 0"):
            writer.write_rows(REFERENCE_TOPIC, [-1], np.zeros((1, 12)))
    with pytest.raises(ValueError, match="closed"):
        writer.write_rows(CONTROL_TOPIC, [50], np.zeros((1, 8)))


def test_missing_topic_names_it_and_lists_available(
    tmp_path: Path, columns: dict[str, np.ndarray]
) -> None:
    path = tmp_path / "ctrl.mcap"
    write_flight(path, {k: columns[k] for k in ("t", *CONTROL_COLUMNS)}, EVENTS)
    with pytest.raises(RecordingError) as info:
        read_flight(path)
    message = str(info.value)
    assert str(path) in message and "'/hil/state'" in message
    assert "available topics: /hil/control, /hil/events" in message
    with pytest.raises(RecordingError, match="no topic '/hil/mocap'"):
        read_topic(path, "/hil/mocap")
    events = read_topic(path, EVENTS_TOPIC)
    assert events["kind"].to_list() == ["release", "touchdown", "fault"]


def test_mcap_reader_and_rosbags_decode_the_file(
    tmp_path: Path, columns: dict[str, np.ndarray]
) -> None:
    """mcap's indexed reader finds every message; rosbags decodes the raw bytes."""
    path = tmp_path / "interop.mcap"
    n = len(columns["t"])
    write_flight(path, columns, EVENTS, METADATA)
    store = typestore()
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == len(FIXED_TOPICS) * n + len(EVENTS)
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        assert all(c.uncompressed_size <= CHUNK_SIZE_BYTES + 512 for c in summary.chunk_indexes)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta[METADATA_NAME] == METADATA
        rows: dict[str, list[Any]] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            assert schema is not None
            msg: Any = store.deserialize_cdr(message.data, schema.name)
            assert message.log_time == msg.stamp.sec * 10**9 + msg.stamp.nanosec
            rows.setdefault(channel.topic, []).append(msg)
    with open(path, "rb") as f:  # chunk and data-section CRCs as mcap checks them
        records = list(StreamReader(f, validate_crcs=True).records)
    assert isinstance(records[0], Header) and isinstance(records[-1], Footer)
    assert len(rows[STATE_TOPIC]) == n
    for name in STATE_COLUMNS:
        theirs = np.array([getattr(m, name) for m in rows[STATE_TOPIC]])
        assert _bits(theirs) == _bits(columns[name]), name
    assert [m.kind for m in rows[EVENTS_TOPIC]] == [e.kind for e in EVENTS]


def test_rosbags_reader_opens_the_file_with_its_own_schemas(
    tmp_path: Path, columns: dict[str, np.ndarray]
) -> None:
    """rosbags' MCAP storage reads the file and builds its types from the stored schemas."""
    path = tmp_path / "bag.mcap"
    write_flight(path, columns, EVENTS, METADATA)
    with AnyReader([path]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts[STATE_TOPIC] == len(columns["t"]) and counts[EVENTS_TOPIC] == 3
        state = [c for c in reader.connections if c.topic == REFERENCE_TOPIC]
        values = []
        for connection, _, raw in reader.messages(connections=state):
            values.append(reader.deserialize(raw, connection.msgtype).z_d_ddot)
    assert _bits(np.array(values)) == _bits(columns["z_d_ddot"])


def test_write_flight_is_fast(tmp_path: Path, make_columns: MakeColumns) -> None:
    cols = make_columns(20_000, seed=9)
    start = time.perf_counter()
    write_flight(tmp_path / "big.mcap", cols)
    elapsed = time.perf_counter() - start
    assert elapsed < 1.0, f"20,000 rows x {len(FIXED_TOPICS)} topics took {elapsed:.2f} s"


def test_any_ros2_message_beside_the_flight_topics(tmp_path: Path) -> None:
    """write_message: a bus sample of a standard type (its rosbags msgdef as the schema) reads
    back with the mcap library and rosbags' AnyReader, and read_flight ignores the channel."""
    from hil.bus import keys, msgs
    from hil.bus.codec import encode

    store = typestore()
    type_name = keys.type_of(keys.STATE_WINCH)
    msgdef, _ = store.generate_msgdef(type_name, ros_version=2)
    path = tmp_path / "bus.mcap"
    sent = [msgs.joint_state(1_000_000 * k, ["winch"], [0.5 + k], [0.1], [1.6]) for k in range(5)]
    with FlightWriter(path, {"scenario": "x"}) as writer:
        writer.write_rows(STATE_TOPIC, np.array([0, 1_000_000]), np.zeros((2, 27)))
        for k, msg in enumerate(sent):
            writer.write_message(
                "/bus/hil/state/winch", type_name, msgdef, 1_000_000 * k, encode(msg)
            )
        with pytest.raises(ValueError, match="flight topic"):
            writer.write_message(STATE_TOPIC, type_name, msgdef, 0, encode(sent[0]))
    with open(path, "rb") as f:
        got = [
            (m.log_time, store.deserialize_cdr(m.data, s.name).position[0])
            for s, c, m in make_reader(f).iter_messages(topics=["/bus/hil/state/winch"])
        ]
    assert got == [(1_000_000 * k, 0.5 + k) for k in range(5)]
    with AnyReader([path]) as reader:  # rosbags reads the schema from the file
        conns = [c for c in reader.connections if c.topic == "/bus/hil/state/winch"]
        assert [
            reader.deserialize(raw, c.msgtype).position[0] for c, _, raw in reader.messages(conns)
        ] == [0.5 + k for k in range(5)]
    assert len(read_flight(path).frame) == 2


def test_batched_bus_samples_write_the_file_one_by_one_would(tmp_path: Path) -> None:
    """write_messages (the bench recorder's batches) writes the very bytes that write_message
    called once per sample writes, for payloads of changing sizes; bad stamps are refused."""
    from hil.bus import keys, msgs
    from hil.bus.codec import encode

    type_name = keys.type_of(keys.STATE_WINCH)
    msgdef, _ = typestore().generate_msgdef(type_name, ros_version=2)
    names = [["winch"], ["winch"], ["a", "b"], ["winch"], ["a", "b", "c"], ["a", "b", "c"]]
    stamps = [1_000_000 * k for k in range(len(names))]
    payloads = [
        encode(msgs.joint_state(t, n, [0.1] * len(n), [0.2] * len(n), [0.3] * len(n)))
        for t, n in zip(stamps, names, strict=True)
    ]
    assert len({len(p) for p in payloads}) == 3
    files = []
    for batched in (False, True):
        path = tmp_path / f"bus_{batched}.mcap"
        with FlightWriter(path, {"scenario": "x"}, start_ns=0) as writer:
            if batched:
                writer.write_messages("/bus/w", type_name, msgdef, stamps, payloads)
            else:
                for t, payload in zip(stamps, payloads, strict=True):
                    writer.write_message("/bus/w", type_name, msgdef, t, payload)
            with pytest.raises(ValueError, match="before the previous one"):
                writer.write_messages("/bus/w", type_name, msgdef, [0], payloads[:1])
            with pytest.raises(ValueError, match="2 stamps for 1 payloads"):
                writer.write_messages(
                    "/bus/w", type_name, msgdef, [9_000_000_000] * 2, payloads[:1]
                )
        files.append(path.read_bytes())
    assert files[0] == files[1]
    with open(tmp_path / "bus_True.mcap", "rb") as f:
        got = [(m.log_time, m.sequence, m.data) for _, _, m in make_reader(f).iter_messages()]
    assert got == [(t, k, p) for k, (t, p) in enumerate(zip(stamps, payloads, strict=True))]


def test_few_rows_per_call_write_the_bytes_of_one_call(tmp_path: Path) -> None:
    """A call of up to ``_SMALL_RUN`` rows or messages is framed with ``struct`` (a bench's
    flushes), a larger one by numpy: the file is the same either way, across the chunks'
    size and time bounds; a small run's bad stamps get the large run's errors."""
    from hil.bus import keys, msgs
    from hil.bus.codec import encode
    from hil.recording.writer import _SMALL_RUN

    n = 200  # 52 kB of state records, 1 ms apart: chunks cut by size and by time
    stamps = 5_000_000 + 1_000_000 * np.arange(n, dtype=np.int64)
    values = np.random.default_rng(4).standard_normal((n, len(STATE_COLUMNS)))
    values[7, 3] = np.nan
    type_name = keys.type_of(keys.STATE_WINCH)
    msgdef, _ = typestore().generate_msgdef(type_name, ros_version=2)
    payloads = [encode(msgs.joint_state(int(t), ["winch"], [0.1], [0.2], [0.3])) for t in stamps]
    files = []
    for per_call in (n, 1, 5, _SMALL_RUN):
        path = tmp_path / f"calls_of_{per_call}.mcap"
        with FlightWriter(path, {"scenario": "x"}) as writer:
            for i in range(0, n, per_call):
                writer.write_rows(STATE_TOPIC, stamps[i : i + per_call], values[i : i + per_call])
            for i in range(0, n, per_call):
                part = stamps[i : i + per_call]
                writer.write_messages("/bus/w", type_name, msgdef, part, payloads[i : i + per_call])
        files.append(path.read_bytes())
    assert all(f == files[0] for f in files[1:])
    back = read_flight(tmp_path / "calls_of_1.mcap").frame
    np.testing.assert_array_equal(back.select(STATE_COLUMNS).to_numpy(), values)
    with FlightWriter(tmp_path / "bad.mcap") as writer:
        with pytest.raises(ValueError, match="int32 seconds range"):
            writer.write_rows(STATE_TOPIC, np.array([2**31 * 10**9]), values[:1])
        with pytest.raises(ValueError, match="non-decreasing"):
            writer.write_messages("/bus/w", type_name, msgdef, [5, 4], payloads[:2])
        with pytest.raises(ValueError, match=">= 0 ns"):
            writer.write_rows(STATE_TOPIC, np.array([-1, 0]), values[:2])
