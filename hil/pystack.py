"""Run a call with room on CPython's frame stack, so that numba's compiler does not thrash it.

CPython 3.11 and 3.12 keep Python frames in 16 KiB chunks and free a chunk as soon as the frame
at its base returns (python/cpython#142183; later 3.13 and 3.14 releases keep one spare chunk).
A loop whose calls land exactly on a chunk boundary then maps and unmaps a fresh chunk on every
call. numba's compiler is deep Python code: whether one of its hot loops lands on a boundary
depends on how deep the caller was, so compiling the emulator's plant step took 31-38 s from
one call site and 87-93 s from another (``hil warm-up``), with 4.6 million mmap/munmap pairs,
9 million page faults and 50 s of system time.

:func:`call_in_roomy_chunk` calls a function from a frame whose reserved evaluation stack
(:data:`RESERVED_SLOTS`) makes CPython allocate an 8 MiB chunk for it, about half of which the
frame never uses. Every frame the call makes lives in that half, far from any boundary, whatever
the caller's depth. Its cost is one 8 MiB anonymous mapping, touched only where frames are.
"""

from __future__ import annotations

import types
from collections.abc import Callable
from typing import Any, TypeVar

T = TypeVar("T")

# CPython sizes a new chunk as the smallest power of two (from 16 KiB) holding the frame plus
# 1000 slots: 2^19 - 1000 + 8 slots of 8 bytes ask for just over 4 MiB and get 8 MiB.
RESERVED_SLOTS = (1 << 19) - 1000 + 8


def _call(fn: Callable[..., Any], args: tuple[Any, ...], kwargs: dict[str, Any]) -> Any:
    return fn(*args, **kwargs)


_call_roomy = types.FunctionType(
    _call.__code__.replace(co_stacksize=RESERVED_SLOTS), {}, "_call_roomy"
)


def call_in_roomy_chunk(fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)``, its frames in a frame-stack chunk with megabytes to spare."""
    result: T = _call_roomy(fn, args, kwargs)
    return result
