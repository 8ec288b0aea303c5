"""Ingest profiles: which recorded topic (or motion-capture body) is what, in a TOML file.

Example (every table and key optional; unknown ones are rejected)::

    # which ROS topic carries what (ROS 1 bags, rosbag2, ROS 2 MCAP)
    [topics]
    quadrotor_pose = "/vrpn/quad/pose"        # PoseStamped, TransformStamped, Odometry, ...
    payload = "/vrpn/payload/pose"            # payload position (PointStamped also accepted)
    platform_pose = "/vrpn/platform/pose"     # mobile platform
    winch_joint = "/winch/joint_states"       # sensor_msgs/JointState of the spool
    release = "/magnet/release"               # std_msgs/Bool, True once the payload is let go
    setpoint = "/quad/setpoint"               # desired position (pose-like or Odometry)

    # which QTM rigid body (6D) or marker (3D) is what
    [bodies]
    quadrotor_pose = "quad"
    payload = "payload"
    platform_pose = "platform"

    # cable length from the spool joint: l = length_at_zero_m + radius_m * angle
    [winch]
    joint = "spool"          # joint name in the JointState (default: its first joint)
    radius_m = 0.015
    length_at_zero_m = 0.0

    # Savitzky-Golay differentiator for the derived rates
    [derivative]
    window_s = 0.1
    polyorder = 3

Without ``[bodies]``, QTM bodies/markers named ``quad``/``quadrotor``/``drone``/``uav``,
``payload``/``load`` and ``platform`` are recognised, and a lone body is the quadrotor.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from analysis.ingest.errors import IngestError

TOPIC_ROLES = ("quadrotor_pose", "payload", "platform_pose", "winch_joint", "release", "setpoint")
BODY_ROLES = ("quadrotor_pose", "payload", "platform_pose")
DEFAULT_BODY_NAMES = {
    "quadrotor_pose": ("quad", "quadrotor", "drone", "uav"),
    "payload": ("payload", "load"),
    "platform_pose": ("platform", "mobile_platform", "ugv"),
}
SAVGOL_WINDOW_S = 0.1  # a 1 Hz swing at 100 Hz: rate within 0.2 % (tested); noise averaged
SAVGOL_POLYORDER = 3
POLYORDER_RANGE = (1, 6)


@dataclass(frozen=True)
class DerivativeSettings:
    """Savitzky-Golay differentiator: window length in seconds, polynomial order."""

    window_s: float = SAVGOL_WINDOW_S
    polyorder: int = SAVGOL_POLYORDER


@dataclass(frozen=True)
class WinchSettings:
    """Spool joint to cable length: ``l = length_at_zero_m + radius_m * angle``."""

    joint: str | None = None
    radius_m: float | None = None
    length_at_zero_m: float = 0.0


@dataclass(frozen=True)
class Profile:
    """A validated ingest profile (see the module docstring)."""

    topics: dict[str, str] = field(default_factory=dict)
    bodies: dict[str, str] = field(default_factory=dict)
    winch: WinchSettings = WinchSettings()
    derivative: DerivativeSettings = DerivativeSettings()
    source: str = "<default>"


def _check_keys(where: str, table: dict[str, Any], allowed: tuple[str, ...]) -> None:
    for key in table:
        if key not in allowed:
            raise IngestError(f"{where}: unknown key {key!r}; allowed: {', '.join(allowed)}")


def _names(where: str, table: Any, roles: tuple[str, ...]) -> dict[str, str]:
    if not isinstance(table, dict):
        raise IngestError(f"{where}: must be a table")
    _check_keys(where, table, roles)
    for key, value in table.items():
        if not isinstance(value, str) or not value:
            raise IngestError(f"{where}.{key}: must be a non-empty string, got {value!r}")
    return dict(table)


def _number(where: str, value: Any, low: float, high: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise IngestError(f"{where}: must be a number, got {value!r}")
    if not low <= float(value) <= high:
        raise IngestError(f"{where}: {value} is outside [{low}, {high}]")
    return float(value)


def profile_from_dict(data: dict[str, Any], source: str = "<dict>") -> Profile:
    """Validate a parsed profile mapping (unknown tables/keys and bad values are rejected)."""
    _check_keys(source, data, ("topics", "bodies", "winch", "derivative"))
    topics = _names(f"{source}: [topics]", data.get("topics", {}), TOPIC_ROLES)
    bodies = _names(f"{source}: [bodies]", data.get("bodies", {}), BODY_ROLES)
    w = data.get("winch", {})
    if not isinstance(w, dict):
        raise IngestError(f"{source}: [winch] must be a table")
    _check_keys(f"{source}: [winch]", w, ("joint", "radius_m", "length_at_zero_m"))
    joint = w.get("joint")
    if joint is not None and not isinstance(joint, str):
        raise IngestError(f"{source}: [winch].joint must be a string, got {joint!r}")
    radius = w.get("radius_m")
    winch = WinchSettings(
        joint=joint,
        radius_m=None
        if radius is None
        else _number(f"{source}: [winch].radius_m", radius, 1e-4, 1.0),
        length_at_zero_m=_number(
            f"{source}: [winch].length_at_zero_m", w.get("length_at_zero_m", 0.0), -10.0, 10.0
        ),
    )
    d = data.get("derivative", {})
    if not isinstance(d, dict):
        raise IngestError(f"{source}: [derivative] must be a table")
    _check_keys(f"{source}: [derivative]", d, ("window_s", "polyorder"))
    polyorder = d.get("polyorder", SAVGOL_POLYORDER)
    if isinstance(polyorder, bool) or not isinstance(polyorder, int):
        raise IngestError(f"{source}: [derivative].polyorder must be an integer, got {polyorder!r}")
    if not POLYORDER_RANGE[0] <= polyorder <= POLYORDER_RANGE[1]:
        raise IngestError(
            f"{source}: [derivative].polyorder {polyorder} is outside "
            f"[{POLYORDER_RANGE[0]}, {POLYORDER_RANGE[1]}]"
        )
    derivative = DerivativeSettings(
        window_s=_number(
            f"{source}: [derivative].window_s", d.get("window_s", SAVGOL_WINDOW_S), 1e-3, 10.0
        ),
        polyorder=polyorder,
    )
    return Profile(topics=topics, bodies=bodies, winch=winch, derivative=derivative, source=source)


def load_profile(path: str | os.PathLike[str]) -> Profile:
    """Read and validate a TOML ingest profile."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise IngestError(f"{path}: not valid TOML ({exc})") from exc
    return profile_from_dict(data, str(path))
