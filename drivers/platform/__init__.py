"""Mobile platform: cmd_vel speed commands and a follower of the quadrotor's x-y trajectory."""

from drivers.platform.driver import (
    FollowerGains,
    MocapVelocity,
    PlatformDriver,
    PlatformDriverConfig,
    PlatformFollower,
    PlatformPose,
)

__all__ = [
    "FollowerGains",
    "MocapVelocity",
    "PlatformDriver",
    "PlatformDriverConfig",
    "PlatformFollower",
    "PlatformPose",
]
