"""Read flight recordings (MCAP, ros2msg + CDR) into the canonical polars frame.

The file is read front to back record by record (no summary needed), so a file whose
writer was killed is salvaged: everything up to the last intact record is used, the rest is
reported in ``Flight.salvage`` and by a :class:`RecordingWarning`. One chunk is held and
decompressed at a time: the fixed-layout messages in it are decoded straight into
preallocated columns (sized from the summary's message counts when the file has one), so no
payload bytes are kept; ``columns=`` decodes only the fields asked for. Other payloads (events,
anything else) are kept as bytes and decoded per topic.

``Flight.metadata`` is the start metadata ``"hil"`` with the run's outcome ``"hil_run"``
(``status``, ``reason``, ...) written at the end merged over it; a file whose writer was killed
has no outcome, so no ``status`` (nothing is assumed).
"""

from __future__ import annotations

import mmap
import os
import struct
import tempfile
import warnings
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import cache
from io import BytesIO
from pathlib import Path
from typing import BinaryIO

import numpy as np
import polars as pl
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Header, Metadata, Schema, Statistics

from hil.recording.cdr import (
    ENCAPSULATION_CDR_LE,
    NS_PER_S,
    FixedLayout,
    decode,
    payload_dtype,
)
from hil.recording.errors import RecordingError
from hil.recording.messages import (
    EVENTS_TOPIC,
    FIXED_TOPICS,
    STATE_TOPIC,
    Event,
    decode_event,
    layout_from_text,
)
from hil.recording.schema import COLUMNS
from hil.recording.writer import (
    CHUNK_SIZE_BYTES,
    CLOCK_METADATA_NAME,
    FLUSH_INTERVAL_S,
    MCAP_MAGIC,
    METADATA_NAME,
    RUN_METADATA_NAME,
    _message_dtype,
)

_STAMP = "_stamp_ns"


__all__ = [
    "Flight",
    "RecordingError",
    "RecordingWarning",
    "Salvage",
    "available_topics",
    "read_flight",
    "read_topic",
]


class RecordingWarning(UserWarning):
    """A recording was read only in part (the writer did not close it, or data was corrupt)."""


@dataclass(frozen=True)
class Salvage:
    """How much of the file was read. ``complete``: the writer closed it (footer present)."""

    complete: bool
    file_bytes: int
    read_bytes: int  # end of the last intact record
    corrupt_chunks: int = 0  # chunks with intact framing but bad content, skipped
    note: str = ""

    @property
    def lost_bytes(self) -> int:
        """Bytes after the last intact record (a torn chunk, a missing summary)."""
        return self.file_bytes - self.read_bytes


@dataclass
class Flight:
    """One flight: the canonical frame (one row per /hil/state sample), events and metadata."""

    frame: pl.DataFrame
    events: list[Event]
    metadata: dict[str, str]
    salvage: Salvage
    start_ns: int = 0  # stamp of t = 0
    # every channel id the file names: each topic a channel record of it gave (a damaged record
    # adds a second name), and its messages read; ids with messages but no record included
    channel_topics: dict[int, set[str]] = field(default_factory=dict)
    channel_messages: dict[int, int] = field(default_factory=dict)
    topics: list[str] = field(default_factory=list)  # the topics of the file's channels
    # the temporary files the frame's decoded columns are in (read_flight's ``spill``), if any
    spill: Spill | None = None

    def release(self) -> None:
        """With ``spill``: drop the pages of the columns accessed so far from this process's
        memory (they stay in the files, read back when next accessed)."""
        if self.spill is not None:
            self.spill.release()


@cache
def _record_view_dtype(n_fields: int) -> np.dtype:
    """Structured dtype of one whole message record carrying ``stamp + n_fields float64``."""
    return _message_dtype(payload_dtype(n_fields))


_CDR_HEADER = np.frombuffer(ENCAPSULATION_CDR_LE, dtype=np.uint8)


class Spill:
    """Decoded columns kept in unlinked temporary files (in ``TMPDIR``), mapped into memory:
    :meth:`release` lets go of the pages touched so far, which stay in the files (the kernel's
    page cache) and are read back when next accessed. A long recording's columns then take
    this process's memory only while they are being used."""

    def __init__(self) -> None:
        self._maps: list[mmap.mmap] = []

    def columns(self, rows: int, count: int) -> np.ndarray:
        """A (rows, count) float64 array in Fortran order (each column contiguous, page
        aligned), zeros until written."""
        page_rows = mmap.PAGESIZE // 8
        stride = -(-max(rows, 1) // page_rows) * page_rows
        size = stride * max(count, 1) * 8
        with tempfile.TemporaryFile(prefix="hil-columns-") as f:
            try:  # the blocks reserved now: a full disk is this error, not a SIGBUS later
                os.posix_fallocate(f.fileno(), 0, size)
            except OSError as exc:
                raise RecordingError(
                    f"no room for {size / 1e6:.0f} MB of decoded columns in "
                    f"{tempfile.gettempdir()} ({exc.strerror}); set TMPDIR to a roomier folder"
                ) from None
            mapped = mmap.mmap(f.fileno(), size)
        self._maps.append(mapped)
        block = np.frombuffer(mapped, dtype=np.float64).reshape(max(count, 1), stride).T
        return block[:rows, :count]

    def release(self) -> None:
        """Drop the mapped pages from this process's memory (their data stays in the files)."""
        for mapped in self._maps:
            mapped.madvise(mmap.MADV_DONTNEED)


class _Columns:
    """One fixed-layout channel decoded chunk by chunk into preallocated columns.

    ``keep``: the indices of the float64 fields stored (the others are skipped when decoded);
    ``stamps``: whether the stamps are stored (a topic none of whose fields is wanted only
    counts its messages). The columns are one Fortran-order block, so each is contiguous;
    with ``spill``, in its temporary file.
    """

    def __init__(
        self,
        n_fields: int,
        keep: tuple[int, ...],
        stamps: bool,
        capacity: int,
        spill: Spill | None = None,
    ):
        self.n_fields = n_fields
        self.payload_size = int(payload_dtype(n_fields).itemsize)
        self.keep = keep
        self.stamps = stamps
        self.n = 0
        self._spill = spill
        self._t_ns = np.empty(capacity if stamps else 0, dtype=np.int64)
        self._values = self._block(capacity if keep else 0)
        self._capacity = capacity

    def _block(self, rows: int) -> np.ndarray:
        if self._spill is not None and rows and self.keep:
            return self._spill.columns(rows, len(self.keep))
        return np.empty((rows, len(self.keep)), dtype=np.float64, order="F")

    def append(self, records: np.ndarray) -> bool:
        """Decode message records of this channel (:func:`_record_view_dtype`); False (nothing
        taken) when their payloads are not all little-endian CDR."""
        payloads = records["payload"]
        if np.any(payloads["encapsulation"] != _CDR_HEADER):
            return False
        count = payloads.shape[0]
        self._reserve(count)
        i, j = self.n, self.n + count
        if self.stamps:
            sec = payloads["sec"].astype(np.int64)
            self._t_ns[i:j] = sec * NS_PER_S + payloads["nanosec"]
        values = payloads["values"]
        for column, k in enumerate(self.keep):
            self._values[i:j, column] = values[:, k]
        self.n = j
        return True

    def _reserve(self, count: int) -> None:
        """Room for ``count`` more messages (the capacity doubles when the hint was short)."""
        if self.n + count <= self._capacity:
            return
        capacity = max(self.n + count, 2 * self._capacity, 1024)
        if self.stamps:
            t_ns = np.empty(capacity, dtype=np.int64)
            t_ns[: self.n] = self._t_ns[: self.n]
            self._t_ns = t_ns
        if self.keep:
            values = self._block(capacity)
            values[: self.n] = self._values[: self.n]
            self._values = values
        self._capacity = capacity

    def result(self) -> tuple[np.ndarray, list[np.ndarray]]:
        """Stamps (int64 ns) and the kept columns (float64), each contiguous, in file order
        (views: capacity never written to is never resident either)."""
        return self._t_ns[: self.n], [self._values[: self.n, k] for k in range(len(self.keep))]


@dataclass
class _Scan:
    path: Path
    file_bytes: int = 0
    columns: frozenset[str] | None = None  # fixed-layout fields to decode (None: all)
    capacity: dict[int, int] = field(default_factory=dict)  # messages per channel (summary)
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)  # the last record of each id
    channel_topics: dict[int, set[str]] = field(default_factory=dict)  # every record's topic
    decoded: dict[int, _Columns] = field(default_factory=dict)  # fixed-layout channels
    # other channels (and bad runs of fixed-layout ones): blocks of payloads, each a
    # (k, payload size) uint8 array, in file order
    payloads: dict[int, list[np.ndarray]] = field(default_factory=dict)
    # runs of message records (their bytes) waiting to be decoded into ``decoded``, per channel
    pending: dict[int, list[np.ndarray]] = field(default_factory=dict)
    pending_bytes: int = 0
    counted: dict[int, int] = field(default_factory=dict)  # messages of channels not kept
    shapes: dict[int, _Shape] = field(default_factory=dict)  # chunk shapes seen, by length
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    salvage: Salvage | None = None
    spill: Spill | None = None  # the decoded columns' temporary files, if they are spilled

    def topics(self) -> list[str]:
        return sorted({c.topic for c in self.channels.values()})

    def add_channel(self, channel: Channel) -> None:
        self.channels[channel.id] = channel
        self.channel_topics.setdefault(channel.id, set()).add(channel.topic)

    def message_counts(self) -> dict[int, int]:
        counts = {cid: sink.n for cid, sink in self.decoded.items()}
        for cid, n in self.counted.items():
            counts[cid] = counts.get(cid, 0) + n
        for cid, blocks in self.payloads.items():
            counts[cid] = counts.get(cid, 0) + sum(b.shape[0] for b in blocks)
        return counts

    def add_messages(self, channel_id: int, data: bytes, pos: int, count: int, size: int) -> None:
        """``count`` message records of one channel, ``size`` bytes each, at ``data[pos:]``:
        queued for decoding into the channel's columns, or kept as payload bytes."""
        sink = self._sink(channel_id, size - 9 - _MESSAGE_HEAD_BYTES)
        if sink is None:
            self._keep_payloads(channel_id, np.frombuffer(data, np.uint8, count * size, pos))
            return
        records = np.frombuffer(data, np.uint8, count * size, pos)
        self.pending.setdefault(channel_id, []).append(records)
        self.pending_bytes += count * size
        if self.pending_bytes >= _BATCH_BYTES:
            self.decode_pending()

    def decode_pending(self) -> None:
        """Decode the queued runs: one numpy pass per channel over all of them (a run whose
        payloads are not CDR is kept as bytes, for the topic's decode to report)."""
        for channel_id, runs in self.pending.items():
            sink = self.decoded[channel_id]
            dtype = _record_view_dtype(sink.n_fields)
            joined = runs[0] if len(runs) == 1 else np.concatenate(runs)  # bytes: no promotion
            if sink.append(joined.view(dtype)):
                continue
            for records in runs:
                if not sink.append(records.view(dtype)):
                    self._keep_payloads(channel_id, records)
        self.pending.clear()
        self.pending_bytes = 0
        if self.spill is not None:
            self.spill.release()

    def _keep_payloads(self, channel_id: int, records: np.ndarray) -> None:
        """Keep the payloads of equal-size message records (their bytes, flat) as a block; of a
        channel not kept (:meth:`keeps`), only count them."""
        size = 9 + int(records[1:9].view("<u8")[0])
        if not self.keeps(channel_id):
            self.counted[channel_id] = self.counted.get(channel_id, 0) + records.size // size
            return
        block = records.reshape(-1, size)[:, 9 + _MESSAGE_HEAD_BYTES :].copy()  # not the chunk's
        self.payloads.setdefault(channel_id, []).append(block)

    def _sink(self, channel_id: int, payload_size: int) -> _Columns | None:
        """The columns a channel's messages of this payload size decode into, if any: a
        channel whose record and fixed-layout schema came before its first message."""
        sink = self.decoded.get(channel_id)
        if sink is not None:
            return sink if sink.payload_size == payload_size else None
        if channel_id in self.payloads:  # its first messages were kept as bytes: so all are
            return None
        channel = self.channels.get(channel_id)
        schema = self.schemas.get(channel.schema_id) if channel is not None else None
        if channel is None or schema is None or channel.message_encoding != "cdr":
            return None
        layout = _schema_layout(schema)
        if layout is None or layout.size != payload_size:
            return None
        fields = range(len(layout.fields))
        keep = tuple(k for k in fields if self.wants(channel.topic, layout.fields[k]))
        stamps = bool(keep) or channel.topic == STATE_TOPIC
        stamps = stamps or (channel.topic not in FIXED_TOPICS and self.columns is None)
        # the summary's count, bounded by what the file can hold (a damaged count is a hint)
        capacity = min(
            self.capacity.get(channel_id, 0),
            self.file_bytes // (9 + _MESSAGE_HEAD_BYTES + payload_size),
        )
        sink = _Columns(len(layout.fields), keep, stamps, capacity, self.spill)
        self.decoded[channel_id] = sink
        return sink

    def wants(self, topic: str, name: str) -> bool:
        """Whether a field of a topic is decoded: with ``columns``, the flight topics' fields
        asked for; without, every field of every topic."""
        if self.columns is None:
            return True
        return topic in FIXED_TOPICS and name in self.columns

    def keeps(self, channel_id: int) -> bool:
        """Whether a channel's payloads are kept: with ``columns`` (a frame is read), only the
        flight topics' and the events' (the others, a bench's raw bus samples, are counted)."""
        if self.columns is None:
            return True
        channel = self.channels.get(channel_id)
        return channel is None or channel.topic in FIXED_TOPICS or channel.topic == EVENTS_TOPIC

    def topic_ids(self, topic: str) -> list[int]:
        """The channel ids of a topic; RecordingError naming the topics there are if none."""
        ids = [c.id for c in self.channels.values() if c.topic == topic]
        if not ids:
            available = ", ".join(self.topics()) or "none"
            raise RecordingError(f"{self.path}: no topic {topic!r}; available topics: {available}")
        return ids

    def topic_payloads(self, topic: str) -> list[np.ndarray]:
        """All payload blocks kept as bytes of a topic, over its channels."""
        blocks: list[np.ndarray] = []
        for channel_id in self.topic_ids(topic):
            blocks += self.payloads.get(channel_id, [])
        return blocks


def _schema_layout(schema: Schema) -> FixedLayout | None:
    """The fixed layout a ros2msg schema describes, or None."""
    if schema.encoding != "ros2msg":
        return None
    return layout_from_text(schema.name, schema.data.decode("utf-8", "replace"))


_RECORD_HEAD = struct.Struct("<BQ")
_CHANNEL_ID = struct.Struct("<H")
_MESSAGE_HEAD_BYTES = 22  # channel_id u16, sequence u32, log_time u64, publish_time u64
_FOOTER_BYTES = 9 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc


def _stream(body: bytes) -> ReadDataStream:
    return ReadDataStream(BytesIO(body))


_ZSTD = zstandard.ZstdDecompressor()
# a chunk record's fixed fields: start and end time, uncompressed size and CRC, compression length
_CHUNK_HEAD = struct.Struct("<QQQII")


def _chunk(body: bytes) -> Chunk:
    """The chunk record in ``body``, its fields unpacked here (its data not copied); where they
    do not fit the body, by mcap's ``Chunk.read`` (~20 us slower a chunk), to fail as it does."""
    if len(body) >= _CHUNK_HEAD.size:
        start, end, size, crc, n = _CHUNK_HEAD.unpack_from(body)
        data_at = _CHUNK_HEAD.size + n + 8
        if data_at <= len(body):
            (n_data,) = struct.unpack_from("<Q", body, data_at - 8)
            if n_data and data_at + n_data <= len(body):
                try:
                    compression = str(body[_CHUNK_HEAD.size : data_at - 8], "utf-8")
                except UnicodeDecodeError:
                    pass
                else:
                    data = memoryview(body)[data_at : data_at + n_data]
                    return Chunk(
                        compression=compression,
                        data=data,  # type: ignore[arg-type]
                        message_end_time=end,
                        message_start_time=start,
                        uncompressed_crc=crc,
                        uncompressed_size=size,
                    )
    return Chunk.read(_stream(body))


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == "zstd":
        data = _ZSTD.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    elif chunk.compression == "":
        data = chunk.data
    elif chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(chunk.data)
    else:
        raise ValueError(f"unsupported chunk compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise ValueError("chunk size mismatch")
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("chunk CRC mismatch")
    return data if isinstance(data, bytes) else bytes(data)


# opcodes as plain ints for the per-record loops (an IntEnum member lookup costs ~2 us each)
_OP_MESSAGE, _OP_SCHEMA, _OP_CHANNEL = int(Opcode.MESSAGE), int(Opcode.SCHEMA), int(Opcode.CHANNEL)
_BATCH_BYTES = 4 * 1024 * 1024  # message records decoded together, over chunks


@cache
def _heads_dtype(size: int) -> np.dtype:
    """The first 11 bytes (opcode, length, channel id) of records ``size`` bytes apart."""
    return np.dtype({"names": ["head"], "formats": ["V11"], "offsets": [0], "itemsize": size})


def _run_length(data: bytes, pos: int, size: int) -> int:
    """How many whole records of ``size`` bytes from ``pos`` on share the head of the first."""
    heads = np.frombuffer(data, _heads_dtype(size), (len(data) - pos) // size, pos)["head"]
    same = heads == heads[0]
    n = int(np.argmin(same))
    return n if not same[n] else same.size


_Run = tuple[int, int, int, int]  # channel id, offset, record count, record size


@dataclass(frozen=True)
class _Shape:
    """A chunk made only of message runs: the runs, and the head (opcode, length, channel id)
    of every record by position, to recognise the next chunk of the same shape at once."""

    runs: tuple[_Run, ...]
    length: int
    index: np.ndarray  # the offsets of every head byte
    heads: bytes

    @classmethod
    def of(cls, data: bytes, runs: list[_Run]) -> _Shape:
        starts = np.concatenate([pos + size * np.arange(n) for _, pos, n, size in runs])
        index = (starts[:, None] + np.arange(11)).ravel()
        return cls(tuple(runs), len(data), index, np.frombuffer(data, np.uint8)[index].tobytes())

    def matches(self, data: bytes) -> bool:
        """Whether ``data`` is a chunk of this shape: each record's head where this one has
        it (then, from the first on, each record's length puts the next where this one is)."""
        return len(data) == self.length and (
            np.frombuffer(data, np.uint8)[self.index].tobytes() == self.heads
        )


_SHAPES_KEPT = 8  # chunk shapes remembered (by length)


def _scan_chunk(scan: _Scan, data: bytes) -> None:
    """Collect the schema, channel and message records of one decompressed chunk.

    Consecutive message records with the same head (opcode, length, channel id: what the
    writer emits per topic) are one run, taken at once; a chunk of the shape of one seen
    before (the writer's chunks mostly are) is not walked again. The messages are handed
    over only when the whole chunk parses (a chunk that does not is skipped whole).
    """
    shape = scan.shapes.get(len(data))
    if shape is not None and shape.matches(data):
        runs = list(shape.runs)
    else:
        runs, only_messages = _walk_chunk(scan, data)
        if only_messages and runs:
            if len(scan.shapes) >= _SHAPES_KEPT:
                scan.shapes.clear()
            scan.shapes[len(data)] = _Shape.of(data, runs)
    for channel_id, start, count, size in runs:
        scan.add_messages(channel_id, data, start, count, size)


def _walk_chunk(scan: _Scan, data: bytes) -> tuple[list[_Run], bool]:
    """The message runs of a chunk, record by record (schemas and channels taken on the
    way), and whether it holds nothing else; ValueError when its records do not parse."""
    runs: list[_Run] = []
    only_messages = True
    pos, end = 0, len(data)
    while pos < end:
        if pos + 9 > end:
            raise ValueError("torn record header in chunk")
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        body, stop = pos + 9, pos + 9 + length
        if stop > end:
            raise ValueError("record runs past the end of its chunk")
        if opcode == _OP_MESSAGE:
            if length < _MESSAGE_HEAD_BYTES:
                raise ValueError("message record too short")
            (channel_id,) = _CHANNEL_ID.unpack_from(data, body)
            count = _run_length(data, pos, 9 + length)
            runs.append((channel_id, pos, count, 9 + length))
            stop = pos + count * (9 + length)
        else:
            only_messages = False
            if opcode == _OP_SCHEMA:
                schema = Schema.read(_stream(data[body:stop]))
                scan.schemas[schema.id] = schema
            elif opcode == _OP_CHANNEL:
                scan.add_channel(Channel.read(_stream(data[body:stop])))
        pos = stop
    return runs, only_messages


def _summary_counts(f: BinaryIO, size: int, topics: dict[int, str] | None = None) -> dict[int, int]:
    """Messages per channel as the summary's statistics record gives them (a capacity hint);
    {} when the file has no readable summary (a writer killed before its end). ``topics``:
    filled with the summary's channel records (id: topic)."""
    try:
        if size < 2 * len(MCAP_MAGIC) + _FOOTER_BYTES:
            return {}
        f.seek(size - len(MCAP_MAGIC) - _FOOTER_BYTES)
        tail = f.read(_FOOTER_BYTES + len(MCAP_MAGIC))
        if tail[_FOOTER_BYTES:] != MCAP_MAGIC or tail[0] != Opcode.FOOTER:
            return {}
        summary_start, summary_end = struct.unpack_from("<QQ", tail, 9)
        if not len(MCAP_MAGIC) < summary_start <= summary_end <= size - len(tail):
            return {}
        f.seek(summary_start)
        pos = summary_start
        counts: dict[int, int] = {}
        while pos + 9 <= summary_end:
            opcode, length = _RECORD_HEAD.unpack(f.read(9))
            if opcode == Opcode.STATISTICS:
                counts = dict(Statistics.read(_stream(f.read(length))).channel_message_counts)
                if topics is None:
                    return counts
            elif opcode == Opcode.CHANNEL and topics is not None:
                channel = Channel.read(_stream(f.read(length)))
                topics[channel.id] = channel.topic
            else:
                f.seek(length, os.SEEK_CUR)
            pos += 9 + length
        return counts
    except Exception:  # a damaged summary: no hint, the columns grow as they fill
        pass
    return {}


def summary_rows(path: str | os.PathLike[str]) -> int | None:
    """The frame's rows (``/hil/state`` messages) as the file's summary counts them, without
    reading its chunks; None when it has no readable summary (a writer killed before its end)."""
    topics: dict[int, str] = {}
    try:
        with open(path, "rb") as f:
            counts = _summary_counts(f, os.fstat(f.fileno()).st_size, topics)
    except OSError:  # the reader names what is wrong with the file
        return None
    if not counts:
        return None
    return sum(n for cid, n in counts.items() if topics.get(cid) == STATE_TOPIC)


def _scan(
    path: str | os.PathLike[str], columns: frozenset[str] | None = None, spill: bool = False
) -> _Scan:
    """Read every intact record of the file front to back; stop at the first broken one.

    The records are framed here and parsed with mcap's record classes (a chunk's fixed fields
    by :func:`_chunk`); mcap's own stream reader would also parse every message index entry in
    Python, which we do not need.
    ``columns``: the fields of the flight topics to decode (None: all); ``spill``: decode them
    into temporary files (:class:`Spill`).
    """
    p = Path(path)
    size = p.stat().st_size
    scan = _Scan(p, size, columns, spill=Spill() if spill else None)
    header_seen = complete = False
    corrupt = 0
    failure = ""
    with open(p, "rb") as f:
        if size == 0:
            raise RecordingError(f"{p}: empty file, not an MCAP recording")
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise RecordingError(f"{p}: not an MCAP file (no MCAP magic at the start)")
        scan.capacity = _summary_counts(f, size)
        pos = len(MCAP_MAGIC)
        f.seek(pos)
        while pos < size:
            head = f.read(9)
            if len(head) < 9:
                failure = "torn record header"
                break
            opcode, length = _RECORD_HEAD.unpack(head)
            if pos + 9 + length > size:
                failure = "torn record"
                break
            if opcode not in _PARSED:
                f.seek(length, os.SEEK_CUR)
                pos += 9 + length
                continue
            body = f.read(length)
            try:
                if opcode == Opcode.HEADER:
                    Header.read(_stream(body))
                    header_seen = True
                elif opcode == Opcode.CHUNK:
                    chunk = _chunk(body)
                    try:
                        _scan_chunk(scan, _decompress(chunk))
                    except RecordingError:  # ours (no room for the spill), not the chunk's
                        raise
                    except Exception:  # framing intact, content bad: skip this chunk
                        corrupt += 1
                elif opcode == Opcode.SCHEMA:
                    schema = Schema.read(_stream(body))
                    scan.schemas[schema.id] = schema
                elif opcode == Opcode.CHANNEL:
                    scan.add_channel(Channel.read(_stream(body)))
                elif opcode == Opcode.MESSAGE:
                    if length < _MESSAGE_HEAD_BYTES:
                        raise ValueError("message record too short")
                    (channel_id,) = _CHANNEL_ID.unpack_from(body, 0)
                    scan.add_messages(channel_id, head + body, 0, 1, 9 + length)
                elif opcode == Opcode.METADATA:
                    metadata = Metadata.read(_stream(body))
                    scan.metadata[metadata.name] = dict(metadata.metadata)
                elif opcode == Opcode.FOOTER:
                    Footer.read(_stream(body))
                    pos += 9 + length
                    complete = f.read(len(MCAP_MAGIC)) == MCAP_MAGIC
                    if complete:
                        pos += len(MCAP_MAGIC)
                    break
            except RecordingError:
                raise
            except Exception as exc:  # a record that does not parse: stop before it
                failure = f"bad {Opcode(opcode).name.lower()} record ({exc})"
                break
            pos += 9 + length
    scan.decode_pending()
    if not header_seen:
        raise RecordingError(f"{p}: MCAP magic but no readable header record")
    note = ""
    if not complete or corrupt:
        parts = []
        if not complete:
            parts.append(
                f"recording was not closed by its writer; read {pos} of {size} bytes, "
                f"dropped {size - pos} bytes after the last intact record"
                + (f" ({failure})" if failure else "")
                + f"; the writer's unflushed chunk (< {CHUNK_SIZE_BYTES // 1024} KiB, "
                f"stamps spanning < {FLUSH_INTERVAL_S} s) is not in the file"
            )
        if corrupt:
            parts.append(f"skipped {corrupt} corrupt chunk(s)")
        note = f"{p}: " + "; ".join(parts)
        warnings.warn(note, RecordingWarning, stacklevel=3)
    scan.salvage = Salvage(complete, size, pos, corrupt, note)
    return scan


_PARSED = {
    Opcode.HEADER,
    Opcode.FOOTER,
    Opcode.SCHEMA,
    Opcode.CHANNEL,
    Opcode.MESSAGE,
    Opcode.CHUNK,
    Opcode.METADATA,
}


def _layout(scan: _Scan, topic: str, schema: Schema | None) -> FixedLayout:
    """The fixed layout of a topic, from the schema stored in the file."""
    encodings = {c.message_encoding for c in scan.channels.values() if c.topic == topic}
    if encodings != {"cdr"}:
        raise RecordingError(
            f"{scan.path}: topic {topic!r} has message encoding {', '.join(sorted(encodings))}, "
            "expected cdr"
        )
    layout = _schema_layout(schema) if schema is not None else None
    if layout is None:
        name = schema.name if schema is not None else "no schema"
        raise RecordingError(
            f"{scan.path}: topic {topic!r} ({name}) is not a stamp + float64 message"
        )
    return layout


_Columnar = tuple[np.ndarray, dict[str, np.ndarray]]  # stamps (int64 ns), columns by name


def _decode_topic(scan: _Scan, topic: str) -> _Columnar:
    """Stamps (int64 ns, sorted) and the fields ``scan.columns`` asks for of a fixed-layout
    topic, over its channels (nothing for a flight topic none of whose fields is asked for)."""
    ids = scan.topic_ids(topic)
    layout = _layout(scan, topic, scan.schemas.get(scan.channels[ids[0]].schema_id))
    names = [name for name in layout.fields if scan.wants(topic, name)]
    if not names and topic != STATE_TOPIC:
        return np.empty(0, dtype=np.int64), {}
    sinks = {cid: scan.decoded[cid] for cid in ids if cid in scan.decoded}
    blocks = {cid: scan.payloads.get(cid, []) for cid in ids}
    pieces: list[_Columnar] = []
    try:
        sizes = [s.payload_size for s in sinks.values()]
        sizes += [b.shape[1] for channel_blocks in blocks.values() for b in channel_blocks]
        if any(size != layout.size for size in sizes):
            raise ValueError(f"payloads are not all {layout.size} bytes")
        for cid in ids:
            if cid in sinks:
                t_ns, values = sinks[cid].result()
                kept = [layout.fields[k] for k in sinks[cid].keep]
                pieces.append((t_ns, dict(zip(kept, values, strict=True))))
            if blocks[cid]:
                t_ns, rows = decode(layout, np.concatenate(blocks[cid]).tobytes())
                columns = {n: np.ascontiguousarray(rows[:, k]) for k, n in enumerate(layout.fields)}
                pieces.append((t_ns, columns))
    except ValueError as exc:
        raise RecordingError(f"{scan.path}: topic {topic!r}: {exc}") from exc
    t_ns, columns = _joined(pieces, names)
    if t_ns.size > 1 and np.any(t_ns[1:] < t_ns[:-1]):
        order = np.argsort(t_ns, kind="stable")
        t_ns, columns = t_ns[order], {n: c[order] for n, c in columns.items()}
    return t_ns, columns


def _joined(pieces: list[_Columnar], names: list[str]) -> _Columnar:
    """One topic's pieces (per channel) end to end; a single piece as it is (no copy)."""
    if len(pieces) == 1 and all(n in pieces[0][1] for n in names):
        return pieces[0][0], {n: pieces[0][1][n] for n in names}
    t_ns = np.concatenate([t for t, _ in pieces]) if pieces else np.empty(0, dtype=np.int64)
    columns = {
        n: np.concatenate([c.get(n, np.full(t.size, np.nan)) for t, c in pieces] or [np.empty(0)])
        for n in names
    }
    return t_ns, columns


def _frame(t_ns: np.ndarray, columns: dict[str, np.ndarray]) -> pl.DataFrame:
    return pl.DataFrame({_STAMP: t_ns, **columns})


def _start_ns(scan: _Scan) -> int:
    try:
        return int(scan.metadata.get(CLOCK_METADATA_NAME, {}).get("start_ns", "0"))
    except ValueError:
        return 0


def _metadata(scan: _Scan) -> dict[str, str]:
    """The start metadata with the run's outcome (written at the end, if it was) over it."""
    return {**scan.metadata.get(METADATA_NAME, {}), **scan.metadata.get(RUN_METADATA_NAME, {})}


def _events(scan: _Scan, start_ns: int) -> list[Event]:
    if EVENTS_TOPIC not in scan.topics():
        return []
    events = []
    for block in scan.topic_payloads(EVENTS_TOPIC):
        for row in block:
            try:
                t_ns, kind, detail, values = decode_event(row.tobytes())
            except Exception as exc:  # rosbags raises several types on bad CDR
                raise RecordingError(f"{scan.path}: bad {EVENTS_TOPIC} message: {exc}") from exc
            events.append(Event((t_ns - start_ns) / NS_PER_S, kind, detail, values))
    events.sort(key=lambda e: e.t)
    return events


def read_flight(
    path: str | os.PathLike[str], columns: Iterable[str] | None = None, spill: bool = False
) -> Flight:
    """Read a recording into the canonical frame (one row per /hil/state sample).

    Other topics are joined on the stamp: exactly when their stamps are the state's, else
    with the latest sample at or before each state stamp (null before their first sample).
    A topic absent from the file is absent from the frame. Columns come in the order of
    :data:`hil.recording.schema.COLUMNS`, then any fields it does not know. ``columns``: only
    these columns (and ``t``) are decoded and framed, and only their topics are checked.
    ``spill``: the decoded columns of the flight topics live in temporary files, mapped (a
    recording too long to hold whole; :class:`Spill`, :meth:`Flight.release`).
    """
    scan = _scan(path, None if columns is None else frozenset(columns), spill)
    assert scan.salvage is not None
    start_ns = _start_ns(scan)
    t_state, state = _decode_topic(scan, STATE_TOPIC)
    if t_state.size == 0:
        hint = "" if scan.salvage.complete else " (the writer was stopped before its first chunk)"
        raise RecordingError(f"{scan.path}: topic {STATE_TOPIC!r} has no messages{hint}")
    frame = _frame(t_state, state)
    topics = scan.topics()
    for topic in FIXED_TOPICS:
        if topic == STATE_TOPIC or topic not in topics:
            continue
        t_o, values = _decode_topic(scan, topic)
        if t_o.size == 0:
            continue
        other = _frame(t_o, values)
        if np.array_equal(t_o, t_state):
            frame = frame.hstack(other.drop(_STAMP))
        else:
            frame = frame.set_sorted(_STAMP).join_asof(
                other.set_sorted(_STAMP), on=_STAMP, strategy="backward"
            )
    t = np.empty(t_state.size)  # (t_state - start_ns) / NS_PER_S, without an int64 copy
    np.subtract(t_state, start_ns, out=t, casting="unsafe")
    t /= NS_PER_S
    frame = frame.drop(_STAMP).insert_column(0, pl.Series("t", t, dtype=pl.Float64))
    known = [c for c in COLUMNS if c in frame.columns]
    frame = frame.select(known + [c for c in frame.columns if c not in COLUMNS])
    if scan.spill is not None:
        scan.spill.release()
    return Flight(
        frame=frame,
        events=_events(scan, start_ns),
        metadata=_metadata(scan),
        salvage=scan.salvage,
        start_ns=start_ns,
        channel_topics={cid: set(names) for cid, names in scan.channel_topics.items()},
        channel_messages=scan.message_counts(),
        topics=topics,
        spill=scan.spill,
    )


def read_topic(path: str | os.PathLike[str], topic: str) -> pl.DataFrame:
    """One topic alone: ``t`` plus its fields (events: ``t, kind, detail, values``)."""
    scan = _scan(path)
    start_ns = _start_ns(scan)
    if topic == EVENTS_TOPIC:
        scan.topic_payloads(topic)  # raises if absent
        events = _events(scan, start_ns)
        return pl.DataFrame(
            {
                "t": [e.t for e in events],
                "kind": [e.kind for e in events],
                "detail": [e.detail for e in events],
                "values": [list(e.values) for e in events],
            },
            schema={
                "t": pl.Float64,
                "kind": pl.String,
                "detail": pl.String,
                "values": pl.List(pl.Float64),
            },
        )
    t_ns, values = _decode_topic(scan, topic)
    frame = _frame(t_ns, values).drop(_STAMP)
    return frame.insert_column(0, pl.Series("t", (t_ns - start_ns) / NS_PER_S, dtype=pl.Float64))


def available_topics(path: str | os.PathLike[str]) -> list[str]:
    """Topics recorded in the file (salvaging a file whose writer was killed)."""
    return _scan(path, columns=frozenset()).topics()
