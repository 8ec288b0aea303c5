"""Every key expression of the bench bus, and the ROS 2 message type each one carries.

This is the one module that spells key expressions (DESIGN.md §7); everything else imports the
constants. A key is the ROS 2 topic name without its leading slash, which is the mapping a
zenoh-bridge-ros2dds applies, so a ROS 2 node on ``/hil/cmd/platform/cmd_vel`` meets our key
``hil/cmd/platform/cmd_vel`` through a bridge with the default namespace. A platform whose ROS
stack listens on plain ``/cmd_vel`` joins through a bridge started with
``namespace: "/hil/cmd/platform"`` (the bridge then prefixes all of its topics).

Payloads are CDR with the 4-byte encapsulation header, as the bridge forwards them.
"""

from __future__ import annotations

# mocap bodies (geometry_msgs/PoseStamped, world frame z up, metres, q as ROS xyzw)
MOCAP_QUADROTOR = "hil/mocap/quadrotor"
MOCAP_PAYLOAD = "hil/mocap/payload"
MOCAP_PLATFORM = "hil/mocap/platform"

# commands to the drivers (every float of a command must be finite: hil.bus.codec)
COMMAND_PREFIX = "hil/cmd/"
CMD_PX4 = "hil/cmd/px4"  # thrust and body torque from the controller
CMD_WINCH = "hil/cmd/winch"  # spool set-point
CMD_RELEASE_ARM = "hil/cmd/release/arm"  # step 1 of the release: arm with the relay's challenge
CMD_RELEASE = "hil/cmd/release"  # step 2: Bool true opens the relay (only while armed)
CMD_PLATFORM_VEL = "hil/cmd/platform/cmd_vel"  # ROS cmd_vel: body-frame speed of the platform

# what the drivers report
STATE_PX4 = "hil/state/px4"
STATE_WINCH = "hil/state/winch"
# the joints of STATE_WINCH: the cable (l m, l_dot m/s, tension N) and, only while the driver
# drives the servo in current mode, its motor (angle rad, rate rad/s, torque Kt * I N m)
WINCH_JOINT = "winch"
WINCH_MOTOR_JOINT = "winch_motor"
STATE_RELAY = "hil/state/relay"
STATE_PLATFORM = "hil/state/platform"

# the bench's own traffic: ground truth from the emulator, the controller's internals, events
TRUTH_STATE = "hil/truth/state"  # PlantState of the emulated plant (for the recorder)
TRUTH_PLATFORM = "hil/truth/platform"  # PlatformState of the emulated platform
CTRL_REFERENCE = "hil/controller/reference"  # Reference alpha_d and its derivatives
CTRL_ESTIMATES = "hil/controller/estimates"  # AdaptiveEstimates omega_hat
EVENTS = "hil/events"  # Event: release, touchdown, faults, safety reactions, end of flight

# run-wide
CLOCK = "hil/clock"  # lockstep bus time (rosgraph_msgs/Clock), only in lockstep runs
HEARTBEAT_PREFIX = "hil/heartbeat"
HEARTBEAT_ALL = f"{HEARTBEAT_PREFIX}/*"
EVERYTHING = "hil/**"  # every key above (the recorder's subscription)

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TWIST = "geometry_msgs/msg/Twist"
JOINT_STATE = "sensor_msgs/msg/JointState"
BOOL = "std_msgs/msg/Bool"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
CONTROL_INPUT = "hil_msgs/msg/ControlInput"
PX4_STATUS = "hil_msgs/msg/Px4Status"
RELAY_STATE = "hil_msgs/msg/RelayState"
RELEASE_ARM = "hil_msgs/msg/ReleaseArm"
PLATFORM_STATE = "hil_msgs/msg/PlatformState"
HEARTBEAT_TYPE = "hil_msgs/msg/Heartbeat"
PLANT_STATE = "hil_msgs/msg/PlantState"
REFERENCE = "hil_msgs/msg/Reference"
ADAPTIVE_ESTIMATES = "hil_msgs/msg/AdaptiveEstimates"
EVENT = "hil_msgs/msg/Event"

# key -> ROS 2 type of its payload
TYPES: dict[str, str] = {
    MOCAP_QUADROTOR: POSE_STAMPED,
    MOCAP_PAYLOAD: POSE_STAMPED,
    MOCAP_PLATFORM: POSE_STAMPED,
    CMD_PX4: CONTROL_INPUT,
    CMD_WINCH: JOINT_STATE,
    CMD_RELEASE_ARM: RELEASE_ARM,
    CMD_RELEASE: BOOL,
    CMD_PLATFORM_VEL: TWIST,
    STATE_PX4: PX4_STATUS,
    STATE_WINCH: JOINT_STATE,
    STATE_RELAY: RELAY_STATE,
    STATE_PLATFORM: PLATFORM_STATE,
    CLOCK: CLOCK_TYPE,
    TRUTH_STATE: PLANT_STATE,
    TRUTH_PLATFORM: PLATFORM_STATE,
    CTRL_REFERENCE: REFERENCE,
    CTRL_ESTIMATES: ADAPTIVE_ESTIMATES,
    EVENTS: EVENT,
}

_FORBIDDEN = set("/*$?#")


def _valid_process(process: str) -> bool:
    return bool(process) and not _FORBIDDEN & set(process) and process == process.strip()


def heartbeat(process: str) -> str:
    """The heartbeat key of one process, e.g. ``hil/heartbeat/controller``."""
    if not isinstance(process, str) or not _valid_process(process):
        raise ValueError(
            f"heartbeat: process name {process!r} must be one non-empty key chunk "
            "(no '/', '*', '$', '?', '#' or surrounding blanks)"
        )
    return f"{HEARTBEAT_PREFIX}/{process}"


def process_of(key: str) -> str:
    """The process name of a concrete heartbeat key (inverse of :func:`heartbeat`)."""
    prefix = HEARTBEAT_PREFIX + "/"
    if not key.startswith(prefix) or not _valid_process(key[len(prefix) :]):
        raise ValueError(f"{key!r} is not the heartbeat key of one process ({HEARTBEAT_ALL})")
    return key[len(prefix) :]


def type_of(key: str) -> str:
    """ROS 2 type carried by a concrete key; KeyError naming the known keys otherwise."""
    if key in TYPES:
        return TYPES[key]
    try:
        process_of(key)
    except ValueError:
        known = ", ".join([*TYPES, HEARTBEAT_ALL])
        raise KeyError(f"no message type for key {key!r}; known keys: {known}") from None
    return HEARTBEAT_TYPE
