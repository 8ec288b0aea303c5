"""Hardware profiles: which devices the bench's drivers talk to (``scenarios/bench/*.toml``).

The plant is always the emulator's: a profile chooses, device by device, whether a driver talks
to the emulator's stand-in (the default) or to the real electronics, and where the run's router
listens. The emulator couples to a real device through the state its driver puts on the bus.

* ``[relay] pin, pin_factory``: a real GPIO (gpiozero's lgpio / rpigpio / pigpio / native pin
  factories on the Pi that drives the relay). The emulated magnet follows the relay state the
  driver reports, so the real relay board releases the emulated payload.
* ``[bus] listen / connect``: a multi-machine bench; with ``[relay] remote = true`` the runner
  does not start the relay driver but waits for the one on the relay's Pi to join the router.
* ``[px4] url, baud, sim_link``: a real PX4 flies the emulated plant. ``url`` is the PX4
  driver's MAVLink link to it (a Pixhawk's TELEM port, e.g. ``/dev/serial0`` with ``baud``, or
  ``udpin:0.0.0.0:14540`` for SITL); ``sim_link`` is where the emulator serves PX4's simulator
  link (:mod:`hil.emulator.px4_hitl`): ``serial:/dev/ttyACM0:921600`` for a Pixhawk's USB port
  in HITL, ``tcpin:0.0.0.0:4560`` for SITL. Both or neither; real time only.
* ``[mocap] qtm``: the frames go out as Qualisys QTM's real-time stream (the emulator's
  stand-in, :mod:`hil.emulator.qtm`) and the mocap driver (qtm-rt) puts them on the bus, the
  path they take from a real QTM; ``port`` fixes the stand-in's TCP port (default: a free one;
  QTM's own is 22223). Real time only.
* ``[winch] port, baud, id, latency_timer_ms``: a real MX-64 on its serial adapter. Its spool
  turns unloaded on the bench; the emulator drives the emulated spool and cable with the torque
  the servo produces (``Kt * Present Current`` from the driver's state,
  :class:`hil.emulator.dynamixel.MeasuredWinch`), and holds the cable while the driver holds
  the servo. Real time only. ``latency_timer_ms`` alone applies to the emulated servo too.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.bus.config import check_endpoint
from hil.emulator.px4_hitl import parse_sim_url

PIN_FACTORIES = ("mock", "lgpio", "rpigpio", "pigpio", "native")
_KEYS: dict[str, tuple[str, ...]] = {
    "bus": ("connect", "listen"),
    "px4": ("url", "baud", "sim_link"),
    "winch": ("port", "baud", "id", "latency_timer_ms"),
    "relay": ("pin", "pin_factory", "remote"),
    "mocap": ("qtm", "port"),
}


class ProfileError(ValueError):
    """A profile file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class BenchProfile:
    connect: str = ""  # join this router instead of opening one
    listen: str = ""  # where the run's own router listens (default: a free loopback port)
    px4_url: str = ""  # empty: the emulator's PX4 stand-in
    px4_baud: int = 921600  # a serial px4_url
    px4_sim_link: str = ""  # where the emulator serves a real PX4's simulator link
    winch_port: str = ""  # empty: the emulator's MX-64 pseudo-terminal
    winch_baud: int = 57600
    winch_id: int = 1
    # The SDK's packet timeout is 2 x this + 2 ms. A pseudo-terminal has no latency timer, but a
    # lockstep run saturates both cores and can leave the emulator unscheduled for ~100 ms
    # (seen): the emulated profile waits 302 ms; a real FTDI adapter's default is 16 ms.
    winch_latency_timer_ms: float = 150.0
    relay_pin: int | str = 17
    relay_pin_factory: str = "mock"
    relay_remote: bool = False  # the relay driver runs on another machine and joins the router
    mocap_qtm: bool = False  # frames as QTM RT through the mocap driver instead of on the bus
    mocap_qtm_port: int = 0  # the QTM stand-in's TCP port (0: a free one)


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
        connect=get("bus", "connect", "", str),
        listen=get("bus", "listen", "", str),
        px4_url=get("px4", "url", "", str),
        px4_baud=get("px4", "baud", 921600, int),
        px4_sim_link=get("px4", "sim_link", "", str),
        winch_port=get("winch", "port", "", str),
        winch_baud=get("winch", "baud", 57600, int),
        winch_id=get("winch", "id", 1, int),
        winch_latency_timer_ms=float(get("winch", "latency_timer_ms", 150.0, (int, float))),
        relay_pin=get("relay", "pin", 17, (int, str)),
        relay_pin_factory=get("relay", "pin_factory", "mock", str),
        relay_remote=get("relay", "remote", False, bool),
        mocap_qtm=get("mocap", "qtm", False, bool),
        mocap_qtm_port=get("mocap", "port", 0, int),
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
    if profile.px4_sim_link:
        try:
            parse_sim_url(profile.px4_sim_link)
        except ValueError as exc:
            raise ProfileError(f"{path}: px4.sim_link: {exc}") from exc
    if not 0 <= profile.mocap_qtm_port <= 65535:
        raise ProfileError(f"{path}: mocap.port must be in 0..65535, got {profile.mocap_qtm_port}")
    if not 0 <= profile.winch_id <= 252:
        raise ProfileError(f"{path}: winch.id must be in 0..252, got {profile.winch_id}")
    return profile


def check_supported(profile: BenchProfile, where: str = "profile", lockstep: bool = False) -> None:
    """ProfileError for what the emulator cannot couple to (module docstring)."""
    if bool(profile.px4_url) != bool(profile.px4_sim_link):
        key, other = ("px4.url", "px4.sim_link") if profile.px4_url else ("px4.sim_link", "px4.url")
        raise ProfileError(
            f"{where}: {key} without {other}: a real PX4 needs both its MAVLink link (url) and "
            "the simulator link the emulator serves it (sim_link)"
        )
    if profile.mocap_qtm and lockstep:
        raise ProfileError(
            f"{where}: mocap.qtm: frames through QTM's stream and the mocap driver are served in "
            "real time only; use --realtime"
        )
    if profile.px4_url and lockstep:
        raise ProfileError(
            f"{where}: px4.url: a real PX4 runs on its own clock and cannot fly in lockstep; "
            "use --realtime"
        )
    if profile.winch_port and lockstep:
        raise ProfileError(
            f"{where}: winch.port: a real winch servo runs on its own clock and cannot follow "
            "the lockstep clock; use --realtime"
        )
