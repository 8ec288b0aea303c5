"""PX4 stand-in: the autopilot on its offboard/API MAVLink link, for :mod:`drivers.px4`.

* :mod:`~hil.emulator.px4.mavlink`: the codec and links (MAVLink 2 over UDP, a TCP or serial
  byte stream), pymavlink's encoder and robust parser, signing;
* :mod:`~hil.emulator.px4.standin`: the device's behaviour (modes, arming, offboard rules and
  failsafes, commands and acks, telemetry streams), clocked from outside;
* :mod:`~hil.emulator.px4.coupling`: the vehicle's coupling to the plant (rate loop, quad-X
  mixer, motor lag, the thrust of a throttle by the paper's mapping; IMU readings of the state);
* :mod:`~hil.emulator.px4.config`: configuration, fault options, counters;
* :mod:`~hil.emulator.px4.runner`: the stand-in in real time on a thread.

PX4's and MAVLink's numbers are :mod:`drivers.px4.spec`'s, the thrust mapping
:class:`drivers.px4.mapping.Px4Mapping`, both shared with the driver. PX4's simulator link (a
real PX4 flying the plant) is :mod:`hil.emulator.px4_hitl`.
"""

from drivers.px4.signing import setup_signing
from drivers.px4.spec import (
    CMD_ARM_DISARM,
    CMD_DO_SET_MODE,
    CMD_SET_MESSAGE_INTERVAL,
    MAIN_OFFBOARD,
    MAV_AUTOPILOT_PX4,
    MAV_TYPE_QUADROTOR,
    RESULT_ACCEPTED,
    RESULT_DENIED,
    custom_mode_word,
)
from hil.emulator.px4.config import Px4StandinConfig, SetpointRecord
from hil.emulator.px4.coupling import (
    ImuModel,
    InnerLoop,
    MotorLag,
    QuadXMixer,
)
from hil.emulator.px4.mavlink import PacketSink
from hil.emulator.px4.runner import Px4StandinRunner
from hil.emulator.px4.standin import Px4Standin
from hil.model.rotors import RateGains

__all__ = [
    "CMD_ARM_DISARM",
    "CMD_DO_SET_MODE",
    "CMD_SET_MESSAGE_INTERVAL",
    "MAIN_OFFBOARD",
    "MAV_AUTOPILOT_PX4",
    "MAV_TYPE_QUADROTOR",
    "RESULT_ACCEPTED",
    "RESULT_DENIED",
    "ImuModel",
    "InnerLoop",
    "MotorLag",
    "PacketSink",
    "Px4Standin",
    "Px4StandinConfig",
    "Px4StandinRunner",
    "QuadXMixer",
    "RateGains",
    "SetpointRecord",
    "custom_mode_word",
    "setup_signing",
]
