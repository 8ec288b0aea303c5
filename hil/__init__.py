"""cablebench: the physics, the simulator and the bench of the variable-length-cable quadrotor."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("cablebench")
except PackageNotFoundError:  # running from a source tree without an install
    __version__ = "0.0.0"
