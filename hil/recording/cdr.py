"""Bulk CDR codec for fixed-layout messages: ``builtin_interfaces/Time stamp`` + N float64.

A payload is the 4-byte encapsulation header ``00 01 00 00`` (CDR, little endian), then the
message body. CDR aligns each primitive to its size, counted from the first byte after the
encapsulation header: ``int32 sec`` at body offset 0, ``uint32 nanosec`` at 4, and the float64
fields from offset 8, which is already 8-aligned. So the layout has no padding and a payload is
exactly ``12 + 8 N`` bytes, which a numpy structured dtype describes one to one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache

import numpy as np
import numpy.typing as npt

ENCAPSULATION_CDR_LE = b"\x00\x01\x00\x00"
NS_PER_S = 1_000_000_000
_INT32_MIN = -(2**31)
_INT32_MAX = 2**31 - 1
STAMP_NS_MAX = _INT32_MAX * NS_PER_S + NS_PER_S - 1  # the last stamp builtin_interfaces/Time holds


@cache
def payload_dtype(n_fields: int) -> np.dtype:
    """Structured dtype of one CDR payload of ``stamp + n_fields float64`` (packed, 12 + 8 N)."""
    return np.dtype(
        [
            ("encapsulation", np.uint8, (4,)),
            ("sec", "<i4"),
            ("nanosec", "<u4"),
            ("values", "<f8", (n_fields,)),
        ]
    )


@dataclass(frozen=True)
class FixedLayout:
    """A fixed-layout message type: its ROS 2 type name and its float64 field names in order."""

    type_name: str
    fields: tuple[str, ...]

    @property
    def dtype(self) -> np.dtype:
        """Structured dtype of one payload."""
        return payload_dtype(len(self.fields))

    @property
    def size(self) -> int:
        """Bytes per payload."""
        return int(self.dtype.itemsize)


def split_stamps(t_ns: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(sec int32, nanosec uint32) of integer nanosecond stamps, as builtin_interfaces/Time."""
    t = np.asarray(t_ns)
    if t.dtype.kind not in "iu":
        raise TypeError(f"stamps must be integer nanoseconds, got dtype {t.dtype}")
    t = t.astype(np.int64)
    sec, nanosec = np.divmod(t, NS_PER_S)
    if t.size and (sec.min() < _INT32_MIN or sec.max() > _INT32_MAX):
        raise ValueError("stamp out of the int32 seconds range of builtin_interfaces/Time")
    return sec.astype(np.int32), nanosec.astype(np.uint32)


def encode_into(
    out: np.ndarray,
    layout: FixedLayout,
    t_ns: npt.ArrayLike,
    values: np.ndarray,
    stamps: tuple[np.ndarray, np.ndarray] | None = None,
) -> None:
    """Fill ``out`` (structured array of ``layout.dtype``) with the payloads of the rows;
    ``stamps``: ``split_stamps(t_ns)`` already made (topics sharing their stamps)."""
    sec, nanosec = split_stamps(t_ns) if stamps is None else stamps
    out["encapsulation"] = np.frombuffer(ENCAPSULATION_CDR_LE, dtype=np.uint8)
    out["sec"] = sec
    out["nanosec"] = nanosec
    out["values"] = values


def check_rows(
    layout: FixedLayout, t_ns: npt.ArrayLike, values: npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """Stamps as int64 (n,) and values as float64 (n, N), or ValueError naming the layout."""
    t = np.asarray(t_ns)
    v = np.asarray(values, dtype=np.float64)
    n_fields = len(layout.fields)
    if t.ndim != 1:
        raise ValueError(f"{layout.type_name}: stamps must be 1-D, got shape {t.shape}")
    if t.dtype.kind not in "iu":
        raise TypeError(f"{layout.type_name}: stamps must be integer nanoseconds, got {t.dtype}")
    if v.shape != (t.shape[0], n_fields):
        raise ValueError(
            f"{layout.type_name}: values must have shape ({t.shape[0]}, {n_fields}) "
            f"for fields {', '.join(layout.fields)}; got {v.shape}"
        )
    return t.astype(np.int64), v


def encode(layout: FixedLayout, t_ns: npt.ArrayLike, values: npt.ArrayLike) -> np.ndarray:
    """Payloads of n rows as a structured array (one element = one payload's bytes)."""
    t, v = check_rows(layout, t_ns, values)
    out = np.empty(t.shape[0], dtype=layout.dtype)
    encode_into(out, layout, t, v)
    return out


def encode_payloads(layout: FixedLayout, t_ns: npt.ArrayLike, values: npt.ArrayLike) -> list[bytes]:
    """Payloads of n rows as a list of ``bytes``."""
    buf = encode(layout, t_ns, values).tobytes()
    size = layout.size
    return [buf[i : i + size] for i in range(0, len(buf), size)]


def decode(layout: FixedLayout, payloads: Sequence[bytes] | bytes) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (int64 ns, (n,)) and values (float64, (n, N)) of many payloads at once.

    ``payloads`` is a sequence of payloads, or their concatenation as one ``bytes``.
    """
    size = layout.size
    if isinstance(payloads, bytes | bytearray | memoryview):
        buf = bytes(payloads)
    else:
        bad = next((i for i, p in enumerate(payloads) if len(p) != size), None)
        if bad is not None:
            raise ValueError(
                f"{layout.type_name}: payload {bad} has {len(payloads[bad])} bytes, "
                f"expected {size} (stamp + {len(layout.fields)} float64)"
            )
        buf = b"".join(payloads)
    if len(buf) % size:
        raise ValueError(f"{layout.type_name}: {len(buf)} bytes is not a multiple of {size}")
    arr = np.frombuffer(buf, dtype=layout.dtype)
    header = np.frombuffer(ENCAPSULATION_CDR_LE, dtype=np.uint8)
    if arr.size and not np.array_equal(
        arr["encapsulation"], np.broadcast_to(header, (arr.size, 4))
    ):
        raise ValueError(
            f"{layout.type_name}: payloads are not all little-endian CDR "
            f"(encapsulation header {ENCAPSULATION_CDR_LE.hex(' ')})"
        )
    t_ns = arr["sec"].astype(np.int64) * NS_PER_S + arr["nanosec"].astype(np.int64)
    values = np.array(arr["values"], dtype=np.float64, order="C")
    return t_ns, values
