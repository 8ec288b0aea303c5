"""Helpers of the ingest tests: the third-party logs (read in place), a minimal ULog writer."""

from __future__ import annotations

import struct
from collections.abc import Sequence
from functools import cache
from pathlib import Path

import pytest

from analysis.ingest import IngestedFlight, load_flight

REPO = Path(__file__).resolve().parents[3]
REAL = REPO.parent / "shared" / "data" / "real"


def real_file(name: str) -> Path:
    """One third-party log, or skip with the reason."""
    path = REAL / name
    if not path.is_file():
        pytest.skip(f"third-party log {path} not present (a fresh clone has none)")
    return path


@cache
def real_flight(name: str) -> IngestedFlight:
    """A third-party log, ingested once and shared by the tests."""
    return load_flight(real_file(name))


# --- a minimal ULog writer (format spec: docs.px4.io "ULog File Format") ----------------------

_STRUCT = {
    "uint64_t": "Q", "int64_t": "q", "uint32_t": "I", "int32_t": "i", "uint16_t": "H",
    "int16_t": "h", "uint8_t": "B", "int8_t": "b", "float": "f", "double": "d", "bool": "?",
}  # fmt: skip


def _msg(kind: str, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def _field_struct(field_type: str) -> str:
    base, _, count = field_type.partition("[")
    code = _STRUCT[base]
    return f"{int(count.rstrip(']'))}{code}" if count else code


class Topic:
    """One topic instance of a synthetic ULog: its fields and rows (timestamp first)."""

    def __init__(
        self,
        name: str,
        fields: Sequence[tuple[str, str]],
        rows: Sequence[Sequence[float | Sequence[float]]],
        multi_id: int = 0,
    ) -> None:
        self.name = name
        self.fields = [("uint64_t", "timestamp"), *fields]
        self.rows = rows
        self.multi_id = multi_id
        self.layout = "<" + "".join(_field_struct(t) for t, _ in self.fields)
        self.codes = "".join(
            code * int(count or 1)
            for count, code in ((f[:-1], f[-1]) for f in (_field_struct(t) for t, _ in self.fields))
        )

    def pack(self, row: Sequence[float | Sequence[float]]) -> bytes:
        flat: list[float] = []
        for value in row:
            flat.extend(value if isinstance(value, (list, tuple)) else [value])
        values = [v if c in "fd" else int(v) for c, v in zip(self.codes, flat, strict=True)]
        return struct.pack(self.layout, *values)


def ulog_bytes(
    topics: Sequence[Topic],
    messages: Sequence[tuple[int, str]] = (),
    start_us: int = 1_000_000,
) -> bytes:
    """A ULog file: header, flag bits, formats, subscriptions, then data sorted by time."""
    out = bytearray(b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", start_us))
    out += _msg("B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
    key = b"char[3] sys_name"
    out += _msg("I", bytes([len(key)]) + key + b"PX4")
    for name in sorted({t.name for t in topics}):
        topic = next(t for t in topics if t.name == name)
        spec = ";".join(f"{t} {n}" for t, n in topic.fields) + ";"
        out += _msg("F", f"{name}:{spec}".encode())
    records: list[tuple[int, bytes]] = []
    for msg_id, topic in enumerate(topics):
        out += _msg("A", struct.pack("<BH", topic.multi_id, msg_id) + topic.name.encode())
        for row in topic.rows:
            payload = struct.pack("<H", msg_id) + topic.pack(row)
            records.append((int(row[0]), _msg("D", payload)))  # type: ignore[arg-type]
    for stamp, text in messages:
        records.append((stamp, _msg("L", struct.pack("<BQ", ord("6"), stamp) + text.encode())))
    for _, record in sorted(records, key=lambda r: r[0]):
        out += record
    return bytes(out)
