"""The HIL bench: the plant emulator, the drivers and the controller as processes on the bus."""

from hil.bench.profile import BenchProfile, ProfileError, load_profile
from hil.bench.runner import BenchError, BenchOptions, run_bench

__all__ = [
    "BenchError",
    "BenchOptions",
    "BenchProfile",
    "ProfileError",
    "load_profile",
    "run_bench",
]
