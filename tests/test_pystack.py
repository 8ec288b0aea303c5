"""hil.pystack: a call inside it never lands on a boundary of CPython's frame-stack chunks.

The probe recurses to each depth in turn and calls a leaf function there many times, counting
the process's minor page faults: at a depth where the leaf's frame does not fit in the chunk
its caller is in, CPython 3.11/3.12 maps a fresh chunk for every call (at least one fault
each). A count, not a timing."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from hil.pystack import call_in_roomy_chunk

REPO = Path(__file__).resolve().parents[1]
CALLS = 2000

PROBE = f"""
import resource, sys
from hil.pystack import call_in_roomy_chunk

def leaf():
    a = b = c = d = e = f = g = h = 0.0
    return a + b + c + d + e + f + g + h

def at_depth(n):
    if n:
        return at_depth(n - 1)
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range({CALLS}):
        leaf()
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults

def worst(run):
    return max(run(at_depth, n) for n in range(400))

plain = worst(lambda fn, n: fn(n))
roomy = worst(call_in_roomy_chunk)
print(plain, roomy)
"""


def test_returns_the_value_and_passes_arguments_and_exceptions() -> None:
    assert call_in_roomy_chunk(divmod, 17, 5) == (3, 2)
    assert call_in_roomy_chunk(sorted, [3, 1, 2], reverse=True) == [3, 2, 1]
    with pytest.raises(ZeroDivisionError):
        call_in_roomy_chunk(divmod, 1, 0)


@pytest.mark.skipif(
    not (3, 11) <= sys.version_info[:2] <= (3, 12), reason="the chunked frame stack of 3.11-3.12"
)
def test_no_depth_inside_the_call_maps_a_chunk_per_call() -> None:
    out = subprocess.run(
        [sys.executable, "-c", PROBE], capture_output=True, text=True, check=True, cwd=REPO
    ).stdout
    plain, roomy = (int(v) for v in out.split())
    assert plain >= CALLS  # the probe finds a boundary on the plain stack: it can fail
    assert roomy < CALLS // 20
