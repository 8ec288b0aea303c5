"""Hardware profiles: which devices the bench talks to (``scenarios/bench/*.toml``).

The default profile is the emulated one: every device is the emulator's stand-in, found through
the endpoints the emulator announces. A profile for real electronics names the serial ports,
baud rates, the Dynamixel ID, the GPIO pin, the MAVLink URL and the router endpoint; a device
left out stays emulated only if the whole profile is (``emulated = true``).

Example (``scenarios/bench/lab_example.toml``)::

    [bench]
    emulated = false
    [bus]
    listen = "tcp/0.0.0.0:7447"
    [px4]
    url = "/dev/ttyACM0"
    [winch]
    port = "/dev/ttyUSB0"
    baud = 57600
    id = 1
    [relay]
    pin = 17
    pin_factory = "lgpio"
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.bus.config import check_endpoint

PIN_FACTORIES = ("mock", "lgpio", "rpigpio", "pigpio", "native")
_KEYS: dict[str, tuple[str, ...]] = {
    "bench": ("emulated",),
    "bus": ("connect", "listen"),
    "px4": ("url",),
    "winch": ("port", "baud", "id", "latency_timer_ms"),
    "relay": ("pin", "pin_factory"),
}


class ProfileError(ValueError):
    """A profile file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class BenchProfile:
    emulated: bool = True
    connect: str = ""  # join this router instead of opening one
    listen: str = ""  # where the run's own router listens (default: a free loopback port)
    px4_url: str = ""  # empty: the emulator's PX4 stand-in
    winch_port: str = ""  # empty: the emulator's MX-64 pseudo-terminal
    winch_baud: int = 57600
    winch_id: int = 1
    # The SDK's packet timeout is 2 x this + 2 ms. A pseudo-terminal has no latency timer, but a
    # lockstep run saturates both cores and can leave the emulator unscheduled for ~100 ms
    # (seen): the emulated profile waits 302 ms; a real FTDI adapter's default is 16 ms.
    winch_latency_timer_ms: float = 150.0
    relay_pin: int | str = 17
    relay_pin_factory: str = "mock"


def load_profile(path: str | Path) -> BenchProfile:
    """Read and check a profile; ProfileError names the file and the offending key."""
    path = Path(path)
    try:
        data: dict[str, Any] = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ProfileError(f"{path}: cannot read ({exc.strerror})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{path}: not valid TOML ({exc})") from exc
    for section, table in data.items():
        if section not in _KEYS or not isinstance(table, dict):
            raise ProfileError(f"{path}: unknown section [{section}] (known: {', '.join(_KEYS)})")
        for key in table:
            if key not in _KEYS[section]:
                raise ProfileError(
                    f"{path}: unknown key {section}.{key} (known: {', '.join(_KEYS[section])})"
                )

    def get(section: str, key: str, default: Any, kind: type | tuple[type, ...]) -> Any:
        value = data.get(section, {}).get(key, default)
        if not isinstance(value, kind) or (isinstance(value, bool) and kind is int):
            raise ProfileError(f"{path}: {section}.{key} must be {kind}, got {value!r}")
        return value

    profile = BenchProfile(
        emulated=get("bench", "emulated", True, bool),
        connect=get("bus", "connect", "", str),
        listen=get("bus", "listen", "", str),
        px4_url=get("px4", "url", "", str),
        winch_port=get("winch", "port", "", str),
        winch_baud=get("winch", "baud", 57600, int),
        winch_id=get("winch", "id", 1, int),
        winch_latency_timer_ms=float(get("winch", "latency_timer_ms", 16.0, (int, float))),
        relay_pin=get("relay", "pin", 17, (int, str)),
        relay_pin_factory=get("relay", "pin_factory", "mock", str),
    )
    for key in ("connect", "listen"):
        value = getattr(profile, key)
        if value:
            try:
                check_endpoint(value)
            except ValueError as exc:
                raise ProfileError(f"{path}: bus.{key}: {exc}") from exc
    if profile.relay_pin_factory not in PIN_FACTORIES:
        raise ProfileError(
            f"{path}: relay.pin_factory must be one of {', '.join(PIN_FACTORIES)}, "
            f"got {profile.relay_pin_factory!r}"
        )
    if not 0 <= profile.winch_id <= 252:
        raise ProfileError(f"{path}: winch.id must be in 0..252, got {profile.winch_id}")
    if not profile.emulated:
        missing = [
            name
            for name, value in (("px4.url", profile.px4_url), ("winch.port", profile.winch_port))
            if not value
        ]
        if missing:
            raise ProfileError(f"{path}: a real-device profile needs {', '.join(missing)}")
    return profile
