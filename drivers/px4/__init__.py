"""PX4 over MAVLink: offboard body-rate + thrust control with the paper's mapping.

The names below load on first use: :mod:`drivers.px4.mapping` (the paper's thrust and rate
mapping, which the compiled flight loop shares) imports without pymavlink.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from hil.lazy import lazy_exports

if TYPE_CHECKING:
    from drivers.px4.driver import (
        Px4Command,
        Px4Driver,
        Px4DriverConfig,
        Px4VehicleState,
        px4_mode_name,
    )
    from drivers.px4.mapping import Px4Mapping

_HOME = {
    "Px4Command": "driver",
    "Px4Driver": "driver",
    "Px4DriverConfig": "driver",
    "Px4VehicleState": "driver",
    "px4_mode_name": "driver",
    "Px4Mapping": "mapping",
}

__all__ = [
    "Px4Command",
    "Px4Driver",
    "Px4DriverConfig",
    "Px4Mapping",
    "Px4VehicleState",
    "px4_mode_name",
]

__getattr__ = lazy_exports(__name__, _HOME)
