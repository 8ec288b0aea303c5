"""The reader decodes chunk by chunk into columns: the same columns as mcap's own reader finds,
only the columns asked for, and the same one-line errors for payloads it cannot decode."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from hil.recording import (
    CONTROL_TOPIC,
    EVENTS_TOPIC,
    FIXED_TOPICS,
    MOCAP_TOPIC,
    REFERENCE_TOPIC,
    STATE_TOPIC,
    Event,
    FlightWriter,
    RecordingError,
    RecordingWarning,
    read_flight,
    read_topic,
)
from hil.recording.cdr import NS_PER_S, decode, encode_payloads
from hil.recording.messages import ros_type, schema_text
from hil.recording.writer import CHUNK_SIZE_BYTES
from tests.recording.conftest import random_columns

STATE_BYTES = FIXED_TOPICS[STATE_TOPIC].size  # one /hil/state payload


def _bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype=np.float64).tobytes()


def _mixed_recording(path: Path) -> None:
    """Many chunks: five topics at 1 kHz, a 100 Hz one beside them, events, raw bus samples of
    changing sizes, flushes at odd places (chunks of several shapes)."""
    rng = np.random.default_rng(3)
    stamps = np.arange(6000, dtype=np.int64) * 1_000_000
    with FlightWriter(path, {"scenario": "chunked"}, start_ns=5_000) as writer:
        for i0 in range(0, stamps.size, 37):
            t = stamps[i0 : i0 + 37]
            for topic in (STATE_TOPIC, REFERENCE_TOPIC, MOCAP_TOPIC):
                n_fields = len(FIXED_TOPICS[topic].fields)
                writer.write_rows(topic, t, rng.standard_normal((t.size, n_fields)))
            slow = t[t % 10_000_000 == 0]
            if slow.size:
                n_fields = len(FIXED_TOPICS[CONTROL_TOPIC].fields)
                writer.write_rows(CONTROL_TOPIC, slow, rng.standard_normal((slow.size, n_fields)))
            if i0 % 5 == 0:
                writer.write_event(int(t[0]), "note", f"at {i0}", (float(i0),))
                payload = b"\x00\x01\x00\x00" + bytes(int(rng.integers(1, 30)))
                writer.write_message("/bus/raw", "std_msgs/msg/String", "string data\n", 0, payload)
            if i0 % 7 == 0:
                writer.flush()
        writer.write_outcome("OK")


def _mcap_columns(path: Path, topic: str) -> tuple[np.ndarray, np.ndarray]:
    """Stamps and values of a topic as mcap's own (indexed) reader finds them."""
    with open(path, "rb") as f:
        payloads = [m.data for _, _, m in make_reader(f).iter_messages(topics=[topic])]
    return decode(FIXED_TOPICS[topic], payloads)


def test_chunked_decode_gives_what_mcaps_reader_finds(tmp_path: Path) -> None:
    path = tmp_path / "mixed.mcap"
    _mixed_recording(path)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) > 50  # many chunks
    flight = read_flight(path)
    t_state, _ = _mcap_columns(path, STATE_TOPIC)
    assert _bits(flight.frame["t"].to_numpy()) == _bits((t_state - 5_000) / NS_PER_S)
    for topic in (STATE_TOPIC, REFERENCE_TOPIC, MOCAP_TOPIC, CONTROL_TOPIC):
        t_ns, values = _mcap_columns(path, topic)
        alone = read_topic(path, topic)
        assert _bits(alone["t"].to_numpy()) == _bits((t_ns - 5_000) / NS_PER_S), topic
        for k, name in enumerate(FIXED_TOPICS[topic].fields):
            assert _bits(alone[name].to_numpy()) == _bits(values[:, k]), (topic, name)
            if topic != CONTROL_TOPIC:  # same stamps as the state: side by side
                assert _bits(flight.frame[name].to_numpy()) == _bits(values[:, k]), name
    # the 100 Hz control is held backward onto the 1 kHz rows
    t_ctrl, ctrl = _mcap_columns(path, CONTROL_TOPIC)
    held = np.searchsorted(t_ctrl, t_state, side="right") - 1
    f_name = FIXED_TOPICS[CONTROL_TOPIC].fields[0]
    assert _bits(flight.frame[f_name].to_numpy()) == _bits(ctrl[held, 0])
    assert [e.detail for e in flight.events] == [
        f"at {i}" for i in range(0, 6000, 37) if i % 5 == 0
    ]
    assert summary.statistics is not None
    assert flight.channel_messages == summary.statistics.channel_message_counts


def test_only_the_columns_asked_for(tmp_path: Path) -> None:
    path = tmp_path / "mixed.mcap"
    _mixed_recording(path)
    whole = read_flight(path).frame
    asked = ["x", "theta_y", FIXED_TOPICS[CONTROL_TOPIC].fields[1], "nonexistent"]
    some = read_flight(path, columns=asked).frame
    assert some.columns == ["t", "x", "theta_y", FIXED_TOPICS[CONTROL_TOPIC].fields[1]]
    assert some.equals(whole.select(some.columns))
    assert read_flight(path, columns=()).frame.columns == ["t"]


def test_a_file_without_summary_grows_its_columns(tmp_path: Path) -> None:
    """No statistics to size the columns (the writer was killed): the same rows all the same."""
    path = tmp_path / "mixed.mcap"
    _mixed_recording(path)
    whole = read_flight(path)
    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    summary_start = int.from_bytes(data[-8 - 20 : -8 - 12], "little")  # from the footer
    cut.write_bytes(data[: summary_start - 13])  # every chunk; no data end, summary, footer
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordingWarning)
        salvaged = read_flight(cut)
    assert not salvaged.salvage.complete
    assert salvaged.frame.equals(whole.frame)
    assert salvaged.channel_messages == whole.channel_messages


def _foreign_recording(path: Path, payloads: list[bytes]) -> None:
    """A /hil/state topic written by mcap's own writer, small chunks, the payloads given."""
    with open(path, "wb") as f:
        writer = Writer(f, chunk_size=CHUNK_SIZE_BYTES // 8, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="test")
        text = schema_text("PlantState").encode()
        schema_id = writer.register_schema(ros_type("PlantState"), "ros2msg", text)
        channel_id = writer.register_channel(STATE_TOPIC, "cdr", schema_id)
        for i, payload in enumerate(payloads):
            writer.add_message(channel_id, i * 1_000_000, payload, i * 1_000_000, i)
        writer.finish()


def _state_payloads(n: int) -> list[bytes]:
    columns = random_columns(n)
    layout = FIXED_TOPICS[STATE_TOPIC]
    t_ns = np.round(columns["t"] * NS_PER_S).astype(np.int64)
    values = np.column_stack([columns[name] for name in layout.fields])
    return encode_payloads(layout, t_ns, values)


def test_a_foreign_writers_file_reads_the_same(tmp_path: Path) -> None:
    path = tmp_path / "foreign.mcap"
    payloads = _state_payloads(3000)
    _foreign_recording(path, payloads)
    t_ns, values = decode(FIXED_TOPICS[STATE_TOPIC], payloads)
    frame = read_flight(path).frame
    assert _bits(frame["t"].to_numpy()) == _bits(t_ns / NS_PER_S)
    for k, name in enumerate(FIXED_TOPICS[STATE_TOPIC].fields):
        assert _bits(frame[name].to_numpy()) == _bits(values[:, k]), name


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda p: b"\x01\x00\x00\x00" + p[4:], "payloads are not all little-endian CDR"),
        (lambda p: p + b"\x00" * 8, f"payloads are not all {STATE_BYTES} bytes"),
    ],
)
def test_undecodable_payloads_in_one_chunk_are_one_clear_error(
    tmp_path: Path, damage: object, message: str
) -> None:
    payloads = _state_payloads(3000)
    assert len(payloads[0]) == STATE_BYTES
    payloads[1500:1510] = [damage(p) for p in payloads[1500:1510]]  # type: ignore[operator]
    path = tmp_path / "damaged.mcap"
    _foreign_recording(path, payloads)
    pattern = f"topic '/hil/state': (hil_msgs/msg/PlantState: )?{message}"
    with pytest.raises(RecordingError, match=pattern) as info:
        read_flight(path)
    assert "\n" not in str(info.value)


def test_events_and_bus_samples_are_kept_as_bytes(tmp_path: Path) -> None:
    path = tmp_path / "mixed.mcap"
    _mixed_recording(path)
    events = read_topic(path, EVENTS_TOPIC)
    assert events["kind"].to_list() == ["note"] * events.height
    assert isinstance(read_flight(path).events[0], Event)


def test_a_read_of_some_columns_counts_the_raw_bus_samples_without_keeping_them(
    tmp_path: Path,
) -> None:
    """Reading columns (what ``hil analyze`` does) keeps the events' payloads but not the raw
    bus samples (a long bench recording's largest part): the frame, the events and every
    channel's message count are those of the read of everything."""
    from hil.recording.reader import _scan

    path = tmp_path / "mixed.mcap"
    _mixed_recording(path)
    everything = read_flight(path)
    some = read_flight(path, ["x", "x_d", "thrust"])
    assert some.channel_messages == everything.channel_messages
    assert some.events == everything.events
    for name in some.frame.columns:
        assert _bits(some.frame[name].to_numpy()) == _bits(everything.frame[name].to_numpy())
    bus = [cid for cid, topics in everything.channel_topics.items() if "/bus/raw" in topics]
    assert bus and all(everything.channel_messages[cid] > 0 for cid in bus)
    kept = _scan(path, frozenset(["x"])).payloads
    assert not any(cid in kept for cid in bus)
    assert any(cid in _scan(path).payloads for cid in bus)
