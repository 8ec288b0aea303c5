"""ArduPilot DataFlash (.bin) and MAVLink telemetry log (.tlog) parsers (pymavlink).

Each message type becomes a polars frame of its fields, with the names and units of the
format (DataFlash multipliers applied by pymavlink, as its ``getattr`` does). Array fields are
spread into ``name[i]`` columns. Parser-made columns start with ``_``:

DataFlash field units, when the log states them (FMTU messages, ArduPilot 3.5 and later), are
in ``info["units"]`` (message -> field -> unit); older logs do not state them.

* ``_timestamp``: pymavlink's clock in seconds since the Unix epoch. For a tlog this is the
  8-byte big-endian microsecond stamp in front of each frame (the ground station's receive
  time); for DataFlash it is pymavlink's reconstruction from GPS time.
* tlog only: ``_src_system``, ``_src_component`` (who sent the frame).

The framing is walked independently of pymavlink to report what could not be read: bytes
skipped between frames and a frame cut by the end of the file.
"""

from __future__ import annotations

import contextlib
import io
import os
import struct
from collections.abc import Collection, Iterable
from pathlib import Path
from typing import Any

import polars as pl
from pymavlink import DFReader, mavutil

from analysis.ingest.errors import IngestError, warn
from analysis.ingest.raw import RawLog

DATAFLASH_HEAD = b"\xa3\x95"
MAVLINK_V1 = 0xFE
MAVLINK_V2 = 0xFD
MAVLINK_SIGNED = 0x01  # incompat flag: 13-byte signature after the checksum
TLOG_STAMP_BYTES = 8


def tlog_frame_length(data: bytes, pos: int) -> int | None:
    """Length of the tlog record (stamp + MAVLink frame) at ``pos``; None if none starts there."""
    if pos + TLOG_STAMP_BYTES + 3 > len(data):
        return None
    marker = data[pos + TLOG_STAMP_BYTES]
    payload = data[pos + TLOG_STAMP_BYTES + 1]
    if marker == MAVLINK_V1:
        return TLOG_STAMP_BYTES + 6 + payload + 2
    if marker == MAVLINK_V2:
        signed = data[pos + TLOG_STAMP_BYTES + 2] & MAVLINK_SIGNED
        return TLOG_STAMP_BYTES + 10 + payload + 2 + (13 if signed else 0)
    return None


def tlog_stamp_us(data: bytes, pos: int) -> int:
    """The big-endian microsecond stamp of the tlog record at ``pos``."""
    return int(struct.unpack_from(">Q", data, pos)[0])


def _walk_tlog(data: bytes) -> tuple[int, int]:
    """(end of the last whole record, bytes skipped between records)."""
    pos = 0
    skipped = 0
    while pos < len(data):
        length = tlog_frame_length(data, pos)
        if length is None:
            if pos + TLOG_STAMP_BYTES + 3 > len(data):
                break
            pos += 1
            skipped += 1
            continue
        if pos + length > len(data):
            break
        pos += length
    return pos, skipped


def _walk_dataflash(data: bytes, lengths: dict[int, int]) -> tuple[int, int]:
    """(end of the last whole message, bytes skipped between messages)."""
    pos = 0
    skipped = 0
    n = len(data)
    while pos + 3 <= n:
        if data[pos : pos + 2] == DATAFLASH_HEAD and data[pos + 2] in lengths:
            length = lengths[data[pos + 2]]
            if pos + length > n:
                break
            pos += length
            continue
        nxt = data.find(DATAFLASH_HEAD, pos + 1)
        if nxt < 0:
            skipped += n - pos
            return n, skipped
        skipped += nxt - pos
        pos = nxt
    return pos, skipped


def _flat(names: Iterable[str], values: Iterable[Any]) -> dict[str, Any]:
    row: dict[str, Any] = {}
    for name, value in zip(names, values, strict=True):
        if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
            seq = list(value.tolist() if hasattr(value, "tolist") else value)
            for i, v in enumerate(seq):
                row[f"{name}[{i}]"] = v
        elif isinstance(value, bytes):
            row[name] = value.decode("utf-8", errors="replace")
        else:
            row[name] = value
    return row


def _tables(rows: dict[str, list[dict[str, Any]]]) -> dict[str, pl.DataFrame]:
    tables = {}
    for name, items in rows.items():
        tables[name] = pl.DataFrame(items, infer_schema_length=None, strict=False)
    return tables


def _report(path: Path, log: RawLog, end: int, skipped: int, size: int, what: str) -> None:
    if skipped:
        warn(
            path, f"skipped {skipped} bytes of unframed data between {what}s (corrupt?)", log.notes
        )
    if end < size:
        lost = size - end
        message = f"the last {lost} bytes do not hold a whole {what} (file truncated?)"
        warn(path, message, log.notes)


def read_dataflash(path: str | os.PathLike[str], types: Collection[str] | None = None) -> RawLog:
    """Parse an ArduPilot DataFlash ``.bin`` log; ``types`` limits the message types loaded."""
    path = Path(path)
    data = path.read_bytes()
    if not data.startswith(DATAFLASH_HEAD):
        raise IngestError(f"{path}: not a DataFlash log (no 0xA3 0x95 head bytes)")
    log = RawLog(path=path, format="dataflash")
    captured = io.StringIO()
    rows: dict[str, list[dict[str, Any]]] = {}
    reader: DFReader.DFReader_binary | None = None
    try:
        with contextlib.redirect_stdout(captured), contextlib.redirect_stderr(captured):
            reader = DFReader.DFReader_binary(str(path), zero_time_base=False)
            wanted = list(types) if types is not None else None
            while True:
                msg = reader.recv_match(type=wanted)
                if msg is None:
                    break
                name = msg.get_type()
                if name == "BAD_DATA":
                    continue
                fields = list(msg._fieldnames)
                row = _flat(fields, (getattr(msg, f) for f in fields))
                row["_timestamp"] = float(msg._timestamp)
                rows.setdefault(name, []).append(row)
    except Exception as exc:  # pymavlink raises several types on broken data
        if not rows:
            raise IngestError(f"{path}: unreadable DataFlash log ({exc})") from exc
        warn(path, f"reading stopped early ({type(exc).__name__}: {exc})", log.notes)
    finally:
        if reader is not None:
            reader.close()
    lengths = {num: fmt.len for num, fmt in reader.formats.items()} if reader else {}
    if lengths:
        end, skipped = _walk_dataflash(data, lengths)
        _report(path, log, end, skipped, len(data), "message")
    log.tables = _tables(rows)
    units: dict[str, dict[str, str]] = {}
    for fmt in reader.formats.values() if reader else ():
        if fmt.units:
            units[fmt.name] = {c: u for c, u in zip(fmt.columns, fmt.units, strict=False) if u}
    log.info.update(
        {
            "units": units,
            "file_bytes": len(data),
            "mav_type": getattr(reader, "mav_type", None) if reader else None,
            "parameters": dict(reader.params) if reader else {},
        }
    )
    return log


def read_tlog(path: str | os.PathLike[str], types: Collection[str] | None = None) -> RawLog:
    """Parse a MAVLink telemetry log; ``types`` limits the message types loaded."""
    path = Path(path)
    data = path.read_bytes()
    if tlog_frame_length(data, 0) is None:
        raise IngestError(f"{path}: not a MAVLink tlog (no MAVLink frame after an 8-byte stamp)")
    log = RawLog(path=path, format="tlog")
    rows: dict[str, list[dict[str, Any]]] = {}
    bad = 0
    captured = io.StringIO()
    reader: mavutil.mavmmaplog | None = None
    try:
        with contextlib.redirect_stdout(captured), contextlib.redirect_stderr(captured):
            reader = mavutil.mavmmaplog(str(path))
            wanted = list(types) if types is not None else None
            while True:
                msg = reader.recv_match(type=wanted)
                if msg is None:
                    break
                name = msg.get_type()
                if name == "BAD_DATA":
                    bad += 1
                    continue
                fields = list(msg.get_fieldnames())
                row = _flat(fields, (getattr(msg, f) for f in fields))
                row["_timestamp"] = float(msg._timestamp)
                row["_src_system"] = int(msg.get_srcSystem())
                row["_src_component"] = int(msg.get_srcComponent())
                rows.setdefault(name, []).append(row)
    except Exception as exc:  # pymavlink raises several types on broken data
        if not rows:
            raise IngestError(f"{path}: unreadable MAVLink tlog ({exc})") from exc
        warn(path, f"reading stopped early ({type(exc).__name__}: {exc})", log.notes)
    finally:
        if reader is not None:
            reader.close()
    end, skipped = _walk_tlog(data)
    _report(path, log, end, skipped, len(data), "frame")
    if bad:
        warn(path, f"{bad} frames failed their checksum and were skipped", log.notes)
    log.tables = _tables(rows)
    log.info["file_bytes"] = len(data)
    return log
