"""Streaming MCAP writer for flight recordings: ros2msg schemas, CDR payloads, one file per flight.

The file follows the MCAP ``ros2`` profile, so Foxglove, rosbags and the mcap readers open it.
Messages go into zstd-compressed chunks. A chunk is written, and the file flushed to the
operating system, when it holds ``CHUNK_SIZE_BYTES`` of message records, before a message would
make it span ``FLUSH_INTERVAL_S`` or more of stamps, and on :meth:`FlightWriter.flush`. What a
killed writer loses is the chunk in progress: messages handed to the writer and not yet
flushed, less than ``CHUNK_SIZE_BYTES`` (+ one message) whose stamps span less than
``FLUSH_INTERVAL_S``. What its caller had not yet handed over is the caller's to bound (the
bench recorder and ``hil sim`` flush at least every 0.1 s of flight time). Flushed data
survives a killed process, not a power cut (no fsync).

Records are built with numpy for whole batches of fixed-layout rows (no per-message Python).
Schemas and channels are written outside the chunks when a topic is first used; the metadata
``"hil"`` (what the flight is) and ``"hil_clock"`` at the start; the run's outcome, known only at
the end, as the metadata ``"hil_run"`` (:meth:`FlightWriter.write_outcome`) just before the
summary (schemas, channels, statistics, chunk and metadata indexes) at close. A file whose
writer was killed has no ``"hil_run"``.
"""

from __future__ import annotations

import itertools
import math
import os
import struct
import zlib
from collections.abc import Iterable, Mapping, Sequence
from functools import cache
from pathlib import Path
from typing import IO

import numpy as np
import numpy.typing as npt
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from hil.recording.cdr import (
    ENCAPSULATION_CDR_LE,
    NS_PER_S,
    STAMP_NS_MAX,
    FixedLayout,
    check_rows,
    encode_into,
    split_stamps,
)
from hil.recording.messages import (
    EVENT_MSG,
    EVENTS_TOPIC,
    FIXED_TOPICS,
    Event,
    encode_event,
    ros_type,
    schema_text,
)
from hil.recording.paths import RecordingPathError

MCAP_MAGIC = b"\x89MCAP0\r\n"
PROFILE = "ros2"
LIBRARY = "hil.recording"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
METADATA_NAME = "hil"  # the caller's metadata mapping, written first
CLOCK_METADATA_NAME = "hil_clock"  # {"start_ns": ...}: stamp of t = 0
RUN_METADATA_NAME = "hil_run"  # {"status", "reason", ...}: the run's outcome, written last

# Flush bound: a chunk is written (and the file flushed) once it holds CHUNK_SIZE_BYTES of
# message records or before it would span FLUSH_INTERVAL_S of stamps, whichever comes first.
CHUNK_SIZE_BYTES = 32 * 1024
FLUSH_INTERVAL_S = 0.1
FLUSH_INTERVAL_NS = int(FLUSH_INTERVAL_S * NS_PER_S)

ZSTD_LEVEL = 3
_MESSAGE_HEADER_BYTES = 2 + 4 + 8 + 8  # channel_id, sequence, log_time, publish_time
# A whole message record's head: opcode, record length, channel id, sequence, log and publish time
_MESSAGE_RECORD_HEAD = struct.Struct("<BQHIQQ")
# Runs of up to this many messages are framed by Python's ints, larger ones by numpy (whose cost
# per call is the larger for a bench's few samples of a key per flush)
_SMALL_RUN = 32


def _record_dtype(layout: FixedLayout) -> np.dtype:
    """Structured dtype of one whole MCAP Message record carrying a fixed-layout payload."""
    return _message_dtype(layout.dtype)


def _message_dtype(payload: npt.DTypeLike) -> np.dtype:
    """Structured dtype of one whole MCAP Message record whose payload has dtype ``payload``."""
    return np.dtype(
        [
            ("opcode", np.uint8),
            ("length", "<u8"),
            ("channel_id", "<u2"),
            ("sequence", "<u4"),
            ("log_time", "<u8"),
            ("publish_time", "<u8"),
            ("payload", payload),
        ]
    )


@cache
def _payload_struct(n_fields: int) -> struct.Struct:
    """The CDR payload of ``stamp + n_fields float64`` (:func:`hil.recording.cdr.payload_dtype`)."""
    return struct.Struct(f"<4siI{n_fields}d")


def _record_bytes(record: McapRecord) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return bytes(builder.end())


class FlightWriter:
    """Write one flight to an MCAP file, streaming; use as a context manager.

    ``metadata`` (str -> str: scenario, controller, seed, version, ...) goes into the
    metadata record ``"hil"``. ``start_ns`` is the stamp of t = 0 of the flight (bus time).
    ``overwrite=False`` creates the file exclusively: an existing file is a
    :class:`~hil.recording.paths.RecordingPathError` and stays as it was.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        metadata: Mapping[str, str] | None = None,
        *,
        start_ns: int = 0,
        overwrite: bool = True,
    ) -> None:
        meta = _str_mapping(metadata)
        self.path = Path(path)
        self.start_ns = int(start_ns)
        try:
            self._file: IO[bytes] = open(self.path, "wb" if overwrite else "xb")  # noqa: SIM115
        except FileExistsError:
            raise RecordingPathError(f"{self.path}: exists; pass --force to overwrite it") from None
        self._closed = False
        self._pos = 0
        self._crc = 0
        self._zstd = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
        self._schemas: dict[str, Schema] = {}
        self._channels: dict[str, Channel] = {}
        self._record_dtypes: dict[str, np.dtype] = {}
        self._last_stamp: dict[int, int] = {}
        self._sequence: dict[int, int] = {}
        self._counts: dict[int, int] = {}
        self._message_count = 0
        self._time_range: tuple[int, int] | None = None
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._outcome_written = False
        self._reset_chunk()

        self._write(MCAP_MAGIC)
        self._write(_record_bytes(Header(profile=PROFILE, library=LIBRARY)))
        self._write_metadata(METADATA_NAME, meta)
        self._write_metadata(CLOCK_METADATA_NAME, {"start_ns": str(self.start_ns)})
        self._file.flush()

    # -- public API --------------------------------------------------------------------

    def write_rows(self, topic: str, t_ns: npt.ArrayLike, values: npt.ArrayLike) -> None:
        """Append n rows to a fixed-layout topic: stamps int64 ns (n,), values float64 (n, N)."""
        self._check_open()
        layout = FIXED_TOPICS.get(topic)
        if layout is None:
            raise ValueError(
                f"no fixed-layout topic {topic!r}; fixed-layout topics: {', '.join(FIXED_TOPICS)}"
            )
        t, v = check_rows(layout, t_ns, values)
        n = t.shape[0]
        if n == 0:
            return
        if n <= _SMALL_RUN:  # a bench's few rows per flush: the payloads framed with struct
            channel_id = self._channel_id(topic, layout.type_name)
            body = _payload_struct(len(layout.fields)).pack
            stamps = t.tolist()
            _check_stamp_range(stamps)  # before struct packs the seconds
            payloads = [
                body(ENCAPSULATION_CDR_LE, *divmod(stamp, NS_PER_S), *row)
                for stamp, row in zip(stamps, v.tolist(), strict=True)
            ]
            self._write_small_run(topic, channel_id, stamps, payloads, layout.size)
            return
        channel_id, records = self._message_records(topic, layout, t, v)
        self._add_records(channel_id, t, records)

    def write_event(
        self, t_ns: int, kind: str, detail: str = "", values: Sequence[float] = ()
    ) -> None:
        """Append one event (mode change, release, touchdown, fault, note) at stamp ``t_ns``.

        Events, unlike rows, may come out of stamp order (from several processes, late): each
        keeps its own stamp as log time and the reader sorts them. (MCAP does not ask for
        log-time order in the file; readers that iterate in log-time order sort.)
        """
        self._check_open()
        payload = encode_event(int(t_ns), kind, detail, tuple(float(x) for x in values))
        self._write_one(EVENTS_TOPIC, ros_type(EVENT_MSG), None, t_ns, payload)

    def write_message(
        self, topic: str, type_name: str, msgdef: str, t_ns: int, payload: bytes
    ) -> None:
        """Append one CDR message of any ROS 2 type at log time ``t_ns``.

        ``msgdef`` is the type's ros2msg definition with its dependencies (what rosbags'
        ``Typestore.generate_msgdef`` returns); it becomes the topic's schema on first use.
        """
        self.write_messages(topic, type_name, msgdef, [t_ns], [payload])

    def write_messages(
        self,
        topic: str,
        type_name: str,
        msgdef: str,
        t_ns: Sequence[int] | np.ndarray,
        payloads: Sequence[bytes],
    ) -> None:
        """Append CDR messages of one topic at log times ``t_ns`` (non-decreasing), as
        :meth:`write_message` does one by one: consecutive payloads of one size go in together
        (a bench's bus samples: ~1 us each instead of ~100 us)."""
        self._check_open()
        if topic in FIXED_TOPICS or topic == EVENTS_TOPIC:
            raise ValueError(f"{topic!r} is a flight topic: use write_rows / write_event")
        if len(t_ns) != len(payloads):
            raise ValueError(f"{topic}: {len(t_ns)} stamps for {len(payloads)} payloads")
        t_all = np.asarray(t_ns, dtype=np.int64)
        start = 0
        while start < len(payloads):
            size = len(payloads[start])
            end = start + 1
            while end < len(payloads) and len(payloads[end]) == size:
                end += 1
            self._write_run(topic, type_name, msgdef, t_all[start:end], payloads[start:end])
            start = end

    def _write_run(
        self,
        topic: str,
        type_name: str,
        msgdef: str | None,
        t: np.ndarray,
        payloads: Sequence[bytes],
    ) -> None:
        """Message records of one topic whose payloads are all of one size."""
        channel_id = self._channel_id(topic, type_name, msgdef)
        n, size = len(payloads), len(payloads[0])
        if n <= _SMALL_RUN:
            self._write_small_run(topic, channel_id, t.tolist(), payloads, size)
            return
        split_stamps(t)  # in the int32 seconds range
        self._check_stamps(topic, channel_id, t)
        dtype = _message_dtype((np.uint8, (size,)))
        records = np.empty(n, dtype=dtype)
        records["opcode"] = Opcode.MESSAGE
        records["length"] = _MESSAGE_HEADER_BYTES + size
        records["channel_id"] = channel_id
        seq0 = self._sequence[channel_id]
        records["sequence"] = (seq0 + np.arange(n, dtype=np.int64)) % 2**32
        self._sequence[channel_id] = (seq0 + n) % 2**32
        records["log_time"] = t
        records["publish_time"] = t
        if size:
            records["payload"] = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(n, size)
        self._add_records(channel_id, t, records.view(np.uint8).reshape(n, dtype.itemsize))

    def _write_small_run(
        self, topic: str, channel_id: int, t: list[int], payloads: Sequence[bytes], size: int
    ) -> None:
        """:meth:`_write_run` of a few messages, the same records framed with ``struct``."""
        _check_stamp_range(t)
        self._check_stamps(topic, channel_id, t)
        length = _MESSAGE_HEADER_BYTES + size
        seq0 = self._sequence[channel_id]
        head = _MESSAGE_RECORD_HEAD.pack
        parts: list[bytes] = []
        for k, (stamp, payload) in enumerate(zip(t, payloads, strict=True)):
            parts += [head(Opcode.MESSAGE, length, channel_id, (seq0 + k) % 2**32, stamp, stamp)]
            parts.append(payload)
        self._sequence[channel_id] = (seq0 + len(t)) % 2**32
        self._add_small(channel_id, t, b"".join(parts), 9 + length)

    def _write_one(
        self, topic: str, type_name: str, msgdef: str | None, t_ns: int, payload: bytes
    ) -> None:
        """One message record of any size (events) at log time ``t_ns``."""
        self._write_run(topic, type_name, msgdef, np.array([int(t_ns)], dtype=np.int64), [payload])

    def write_columns(
        self, columns: Mapping[str, npt.ArrayLike], events: Iterable[Event] = ()
    ) -> None:
        """Append rows given as canonical columns (equal length, ``t`` in seconds) and events.

        Each topic is written when all of its columns are present; a topic with only some of
        its columns present, or a column no topic carries, is a ValueError (fill gaps with NaN).
        ``t`` is stored as integer nanoseconds ``start_ns + round(t * 1e9)``, events likewise.
        The rows go in blocks that fit one chunk (all topics of a stretch of less than
        ``FLUSH_INTERVAL_S`` together), each event in the block of its stamp.
        """
        self._check_open()
        stamps, groups = _column_groups(columns, self.start_ns)
        self._write_groups(stamps, groups, events)

    def _write_groups(
        self, stamps: np.ndarray, groups: list[tuple[str, np.ndarray]], events: Iterable[Event]
    ) -> None:
        n = stamps.shape[0]
        event_list = sorted(events, key=lambda e: e.t)
        event_stamps = [_event_stamp(e, self.start_ns) for e in event_list]
        row_bytes = sum(self._row_bytes(topic) for topic, _ in groups)
        per_chunk = max(1, CHUNK_SIZE_BYTES // max(1, row_bytes))
        # Every topic's records are made at once (the checks and the fill cost the same for 5
        # rows as for 5000), after the first block's events (so the channels are numbered in
        # the order they first appear), then cut into blocks of one chunk each.
        topics: list[tuple[int, np.ndarray]] | None = None
        k_event = 0
        i0 = 0
        while i0 < n:
            j_time = int(np.searchsorted(stamps, stamps[i0] + FLUSH_INTERVAL_NS, side="left"))
            i1 = max(i0 + 1, min(n, i0 + per_chunk, j_time))
            if i0 > 0:
                self._finish_chunk()  # the block before was one chunk's worth
            while k_event < len(event_list) and event_stamps[k_event] <= stamps[i1 - 1]:
                e = event_list[k_event]
                self.write_event(event_stamps[k_event], e.kind, e.detail, e.values)
                k_event += 1
            if n <= _SMALL_RUN:  # a few rows (a streaming recording's append): framed by struct
                for topic, values in groups:
                    self.write_rows(topic, stamps[i0:i1], values[i0:i1])
                i0 = i1
                continue
            if topics is None:
                if groups:
                    _check_order(groups[0][0], stamps, True)
                split = split_stamps(stamps)
                topics = [
                    self._message_records(topic, FIXED_TOPICS[topic], stamps, values, split)
                    for topic, values in groups
                ]
            for channel_id, records in topics:
                self._add_records(channel_id, stamps[i0:i1], records[i0:i1])
            i0 = i1
        for stamp, e in zip(event_stamps[k_event:], event_list[k_event:], strict=True):
            self.write_event(stamp, e.kind, e.detail, e.values)

    def write_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A metadata record (str -> str) after the data so far (the chunk in progress first)."""
        self._check_open()
        meta = _str_mapping(data)
        self._finish_chunk()
        self._write_metadata(name, meta)
        self._file.flush()

    def write_outcome(
        self, status: str, reason: str = "", extra: Mapping[str, str] | None = None
    ) -> None:
        """The run's outcome as the metadata ``"hil_run"``: ``status``, ``reason`` and
        ``extra``; once per file, after the last data (call :meth:`close` next)."""
        if self._outcome_written:
            raise ValueError(f"{self.path}: the run's outcome is already written")
        record = {**_str_mapping(extra), "status": str(status), "reason": str(reason)}
        self.write_metadata(RUN_METADATA_NAME, record)
        self._outcome_written = True

    def flush(self) -> None:
        """Write the chunk in progress now and flush the file."""
        self._check_open()
        self._finish_chunk()
        self._file.flush()

    def close(self) -> None:
        """Write the last chunk, the summary and the footer; close the file. Idempotent."""
        if self._closed:
            return
        try:
            self._finish_chunk()
            self._write(_record_bytes(DataEnd(data_section_crc=self._crc)))
            self._write_summary()
        finally:
            self._closed = True
            self._file.close()

    def __enter__(self) -> FlightWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- records -----------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"{self.path}: writer is closed")

    def _write(self, data: bytes) -> None:
        self._file.write(data)
        self._crc = zlib.crc32(data, self._crc)
        self._pos += len(data)

    def _write_metadata(self, name: str, data: dict[str, str]) -> None:
        record = _record_bytes(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(
            MetadataIndex(offset=self._pos, length=len(record), name=name)
        )
        self._write(record)

    def _channel_id(self, topic: str, type_name: str, msgdef: str | None = None) -> int:
        """Id of the topic's channel; writes its schema and channel records on first use.

        The schema of our own recording types comes from their .msg files; ``msgdef`` gives
        the definition of any other type.
        """
        channel = self._channels.get(topic)
        if channel is not None:
            return channel.id
        schema = self._schemas.get(type_name)
        if schema is None:
            text = msgdef if msgdef is not None else schema_text(type_name.rsplit("/", 1)[-1])
            schema = Schema(
                id=len(self._schemas) + 1,
                name=type_name,
                encoding=SCHEMA_ENCODING,
                data=text.encode("utf-8"),
            )
            self._schemas[type_name] = schema
            self._write(_record_bytes(schema))
        channel = Channel(
            id=len(self._channels) + 1,
            topic=topic,
            message_encoding=MESSAGE_ENCODING,
            schema_id=schema.id,
            metadata={},
        )
        self._channels[topic] = channel
        self._write(_record_bytes(channel))
        self._file.flush()
        if topic in FIXED_TOPICS:
            self._record_dtypes[topic] = _record_dtype(FIXED_TOPICS[topic])
        self._sequence[channel.id] = 0
        self._counts[channel.id] = 0
        return channel.id

    def _message_records(
        self,
        topic: str,
        layout: FixedLayout,
        t: np.ndarray,
        values: np.ndarray,
        stamps: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[int, np.ndarray]:
        """(channel id, the message records of n checked rows as (n, record size) bytes): the
        stamps checked and counted, the sequence numbers taken. ``stamps``: ``t`` already
        checked in order and split into (sec, nanosec), for topics that share their stamps."""
        n = t.shape[0]
        channel_id = self._channel_id(topic, layout.type_name)
        self._check_stamps(topic, channel_id, t, ordered=stamps is not None)
        dtype = self._record_dtypes[topic]
        records = np.empty(n, dtype=dtype)
        records["opcode"] = Opcode.MESSAGE
        records["length"] = dtype.itemsize - 9
        records["channel_id"] = channel_id
        seq0 = self._sequence[channel_id]
        records["sequence"] = (seq0 + np.arange(n, dtype=np.int64)) % 2**32
        records["log_time"] = t
        records["publish_time"] = t
        encode_into(records["payload"], layout, t, values, stamps)
        self._sequence[channel_id] = (seq0 + n) % 2**32
        return channel_id, records.view(np.uint8).reshape(n, dtype.itemsize)

    def _row_bytes(self, topic: str) -> int:
        return int(_record_dtype(FIXED_TOPICS[topic]).itemsize)

    def _check_stamps(
        self, topic: str, channel_id: int, t: np.ndarray | list[int], ordered: bool = False
    ) -> None:
        """Stamps >= 0; non-decreasing per topic, except for events (their own stamps).
        ``ordered``: the caller has checked that ``t`` is (:func:`_check_order`)."""
        if not ordered:
            _check_order(topic, t, topic != EVENTS_TOPIC)
        if topic != EVENTS_TOPIC:
            last = self._last_stamp.get(channel_id)
            if last is not None and t[0] < last:
                raise ValueError(f"{topic}: stamp {t[0]} ns is before the previous one, {last} ns")
            self._last_stamp[channel_id] = int(t[-1])
        n = len(t)
        self._counts[channel_id] += n
        self._message_count += n
        # in order but for events, which come one at a time
        lo, hi = (int(t[0]), int(t[-1])) if topic != EVENTS_TOPIC else (int(min(t)), int(max(t)))
        if self._time_range is not None:
            lo, hi = min(lo, self._time_range[0]), max(hi, self._time_range[1])
        self._time_range = (lo, hi)

    # -- chunks ------------------------------------------------------------------------

    def _reset_chunk(self) -> None:
        self._buf = bytearray()
        self._chunk_t: tuple[int, int] | None = None
        # per channel: (stamps, offsets in the chunk) of each run of records added
        self._index: dict[int, list[tuple[np.ndarray | list[int], np.ndarray | range]]] = {}

    def _add_records(self, channel_id: int, t: np.ndarray, records: np.ndarray) -> None:
        """Append message records (one per row, equal sizes) to chunks, splitting at the bound."""
        n, size = records.shape
        i = 0
        while i < n:
            t_first = int(t[i])
            if self._chunk_t is None:
                lo = hi = t_first
            else:
                lo, hi = min(self._chunk_t[0], t_first), max(self._chunk_t[1], t_first)
                if hi - lo >= FLUSH_INTERVAL_NS:
                    self._finish_chunk()
                    continue
            room = math.ceil((CHUNK_SIZE_BYTES - len(self._buf)) / size)  # >= 1
            j_time = int(np.searchsorted(t, lo + FLUSH_INTERVAL_NS, side="left"))  # > i
            j = max(i + 1, min(n, i + room, j_time))  # at least one record: always progress
            offsets = len(self._buf) + size * np.arange(j - i, dtype=np.uint64)
            self._buf += records[i:j].tobytes()
            self._index.setdefault(channel_id, []).append((t[i:j], offsets))
            self._chunk_t = (lo, max(hi, int(t[j - 1])))
            i = j
            if len(self._buf) >= CHUNK_SIZE_BYTES:
                self._finish_chunk()

    def _add_small(self, channel_id: int, t: list[int], blob: bytes, size: int) -> None:
        """:meth:`_add_records` of a few records (``blob``, ``size`` bytes each) when they all go
        into the chunk in progress as its loop would put them; else through it."""
        n = len(t)
        t_first = t[0]
        lo, hi = (t_first, t_first) if self._chunk_t is None else self._chunk_t
        lo, hi = min(lo, t_first), max(hi, t_first)
        fits = (
            hi - lo < FLUSH_INTERVAL_NS
            and math.ceil((CHUNK_SIZE_BYTES - len(self._buf)) / size) >= n
            and t[-1] < lo + FLUSH_INTERVAL_NS
        )
        if not fits:
            records = np.frombuffer(blob, np.uint8).reshape(n, size)
            self._add_records(channel_id, np.asarray(t, dtype=np.int64), records)
            return
        base = len(self._buf)
        self._buf += blob
        self._index.setdefault(channel_id, []).append((t, range(base, base + n * size, size)))
        self._chunk_t = (lo, max(hi, t[-1]))
        if len(self._buf) >= CHUNK_SIZE_BYTES:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        """Compress and write the chunk in progress with its message indexes; flush the file."""
        if self._chunk_t is None:
            return
        data = bytes(self._buf)
        compressed = self._zstd.compress(data)
        start, end = self._chunk_t
        chunk = _record_bytes(
            Chunk(
                compression="zstd",
                data=compressed,
                message_start_time=start,
                message_end_time=end,
                uncompressed_crc=zlib.crc32(data),
                uncompressed_size=len(data),
            )
        )
        chunk_start = self._pos
        self._write(chunk)
        index_start = self._pos
        index_offsets: dict[int, int] = {}
        parts: list[bytes] = []
        length = 0
        for channel_id, pieces in self._index.items():
            if all(isinstance(stamps, list) for stamps, _ in pieces):  # small runs only
                flat: list[int] = []
                for stamps, offsets in pieces:
                    for stamp, offset in zip(stamps, offsets, strict=True):
                        flat += (stamp, offset)
                body = struct.pack(f"<{len(flat)}Q", *flat)
            else:
                entries = np.empty((sum(len(p[0]) for p in pieces), 2), dtype="<u8")
                entries[:, 0] = np.concatenate([p[0] for p in pieces])
                entries[:, 1] = np.concatenate([p[1] for p in pieces])
                body = entries.tobytes()
            header = struct.pack(
                "<BQHI", Opcode.MESSAGE_INDEX, 2 + 4 + len(body), channel_id, len(body)
            )
            index_offsets[channel_id] = index_start + length
            parts += [header, body]
            length += len(header) + len(body)
        self._write(b"".join(parts))
        self._file.flush()
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=start,
                message_end_time=end,
                chunk_start_offset=chunk_start,
                chunk_length=len(chunk),
                message_index_offsets=index_offsets,
                message_index_length=length,
                compression="zstd",
                compressed_size=len(compressed),
                uncompressed_size=len(data),
            )
        )
        self._reset_chunk()

    def _write_summary(self) -> None:
        summary_start = self._pos
        builder = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(
            opcode: Opcode,
            records: Iterable[Schema | Channel | Statistics | ChunkIndex | MetadataIndex],
        ) -> None:
            begin = builder.count
            for record in records:
                record.write(builder)
            if builder.count > begin:
                offsets.append(
                    SummaryOffset(
                        group_opcode=opcode,
                        group_start=summary_start + begin,
                        group_length=builder.count - begin,
                    )
                )

        t0, t1 = self._time_range or (0, 0)
        statistics = Statistics(
            message_count=self._message_count,
            schema_count=len(self._schemas),
            channel_count=len(self._channels),
            attachment_count=0,
            metadata_count=len(self._metadata_indexes),
            chunk_count=len(self._chunk_indexes),
            message_start_time=t0,
            message_end_time=t1,
            channel_message_counts=dict(self._counts),
        )
        group(Opcode.SCHEMA, self._schemas.values())
        group(Opcode.CHANNEL, self._channels.values())
        group(Opcode.STATISTICS, [statistics])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = bytes(builder.end())
        footer_head = struct.pack(
            "<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start
        )
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        footer = _record_bytes(
            Footer(
                summary_start=summary_start,
                summary_offset_start=summary_offset_start,
                summary_crc=crc,
            )
        )
        self._write(summary + footer + MCAP_MAGIC)
        self._file.flush()


def _str_mapping(data: Mapping[str, str] | None) -> dict[str, str]:
    out = dict(data or {})
    for key, value in out.items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise TypeError(f"metadata must map str to str; got {key!r}: {value!r}")
    return out


def _event_stamp(event: Event, start_ns: int) -> int:
    return start_ns + round(event.t * NS_PER_S)


def _check_stamp_range(t: list[int]) -> None:
    """Stamps that builtin_interfaces/Time holds (int32 seconds), else split_stamps' error."""
    if max(t) > STAMP_NS_MAX:
        split_stamps(np.asarray(t, dtype=np.int64))  # raises, naming the range


def _check_order(topic: str, t: np.ndarray | list[int], sorted_: bool) -> None:
    """Stamps >= 0 and, if ``sorted_``, non-decreasing; else a ValueError naming the topic."""
    if t[0] < 0:
        raise ValueError(f"{topic}: stamps must be >= 0 ns (MCAP log time), got {t[0]}")
    if not sorted_ or len(t) < 2:
        return
    if isinstance(t, np.ndarray):
        backwards = bool(np.any(t[1:] < t[:-1]))
    else:
        backwards = any(b < a for a, b in itertools.pairwise(t))
    if backwards:
        raise ValueError(f"{topic}: stamps must be non-decreasing")


def _column_groups(
    columns: Mapping[str, npt.ArrayLike], start_ns: int
) -> tuple[np.ndarray, list[tuple[str, np.ndarray]]]:
    """Stamps (int64 ns) and (topic, values (n, N)) of every topic whose columns are given."""
    if "t" not in columns:
        raise ValueError("columns must include 't' (seconds since the start of the flight)")
    t = np.asarray(columns["t"], dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"column 't' must be 1-D, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("column 't' must be finite")
    n = t.shape[0]
    stamps = start_ns + np.round(t * NS_PER_S).astype(np.int64)
    groups: list[tuple[str, np.ndarray]] = []
    used = {"t"}
    for topic, layout in FIXED_TOPICS.items():
        present = [c for c in layout.fields if c in columns]
        if not present:
            continue
        missing = [c for c in layout.fields if c not in columns]
        if missing:
            raise ValueError(
                f"{topic}: columns {', '.join(present)} given but {', '.join(missing)} missing "
                "(a topic is written only whole; fill gaps with NaN)"
            )
        cols = [np.asarray(columns[name]) for name in layout.fields]
        for name, col in zip(layout.fields, cols, strict=True):
            if col.shape != (n,):
                raise ValueError(f"column {name!r} has shape {col.shape}, expected ({n},) like 't'")
        groups.append((topic, np.array(cols, dtype=np.float64).T))  # (n, N), one copy
        used.update(layout.fields)
    unknown = [c for c in columns if c not in used]
    if unknown:
        raise ValueError(f"columns not carried by any topic: {', '.join(unknown)}")
    return stamps, groups


def write_flight(
    path: str | os.PathLike[str],
    columns: Mapping[str, npt.ArrayLike],
    events: Iterable[Event] = (),
    metadata: Mapping[str, str] | None = None,
    *,
    start_ns: int = 0,
) -> None:
    """Write a whole flight from canonical columns (see :meth:`FlightWriter.write_columns`);
    the columns are checked before the file is opened."""
    stamps, groups = _column_groups(columns, start_ns)
    with FlightWriter(path, metadata, start_ns=start_ns) as writer:
        writer._write_groups(stamps, groups, events)
