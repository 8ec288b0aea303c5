"""The PX4 stand-in's configuration, fault options, counters and setpoint record."""

from __future__ import annotations

from dataclasses import dataclass, field

from drivers.px4.spec import (
    GCS_SYSIDS,
    HEARTBEAT_HZ,
    LAND_SPEED,
    MAIN_POSCTL,
    MAV_COMP_ID_AUTOPILOT,
    MAX_BODY_RATE,
    OFFBOARD_LOSS_TIMEOUT_S,
    OFFBOARD_PROOF_OF_LIFE_MIN_HZ,
    OFFBOARD_PROOF_OF_LIFE_S,
    VEHICLE_SYSID,
)
from hil.model.rotors import RateGains


@dataclass
class Px4Faults:
    """Fault injection; may be changed while running."""

    drop_heartbeats: bool = False  # everything else still goes out
    stop_answering: bool = False  # commands, requests and pings are ignored (no ack, no action)
    latency_s: float = 0.0  # added one-way delay, each direction
    drop_input: bool = False  # the link is cut towards the vehicle: every datagram is lost
    # DO_SET_MODE acked ACCEPTED with the mode left as it is (what PX4 does for a main mode it does
    # not know): only the HEARTBEAT tells
    ignore_mode_changes: bool = False


@dataclass(frozen=True)
class Px4StandinConfig:
    """Identity, link, rates, failsafe timing and the rate loop of the stand-in (the thrust
    mapping and the rotors are the scenario's: :class:`hil.model.params.Px4Params`,
    :class:`hil.model.rotors.RotorParams`)."""

    host: str = "127.0.0.1"
    port: int = 0  # 0: chosen free by the OS (see ``Px4Standin.port``)
    remote: tuple[str, int] | None = None  # where to send before anyone has talked to us
    sysid: int = VEHICLE_SYSID
    compid: int = MAV_COMP_ID_AUTOPILOT
    heartbeat_hz: float = HEARTBEAT_HZ
    attitude_hz: float = 50.0  # ATTITUDE_QUATERNION; 0 disables
    imu_hz: float = 50.0  # HIGHRES_IMU; 0 disables
    extended_state_hz: float = 1.0  # EXTENDED_SYS_STATE; 0 disables
    offboard_loss_timeout_s: float = OFFBOARD_LOSS_TIMEOUT_S
    proof_of_life_min_hz: float = OFFBOARD_PROOF_OF_LIFE_MIN_HZ
    proof_of_life_s: float = OFFBOARD_PROOF_OF_LIFE_S
    failsafe_hold_s: float | None = 5.0  # then AUTO.LAND; None: hold forever
    land_speed: float = LAND_SPEED  # m/s
    land_detect_s: float = 2.0  # |vz| < 0.1 m/s this long in LAND -> landed, disarm
    initial_mode: tuple[int, int] = (MAIN_POSCTL, 0)
    hil_enabled: bool = False
    served_systems: tuple[int, ...] = (VEHICLE_SYSID, *GCS_SYSIDS)  # own (companion), GCSs
    ground_z: float = 0.0  # m, world z of the ground under the vehicle
    landed_height_m: float = 0.1  # at most this above the ground (and still): landed
    max_rate: float = MAX_BODY_RATE  # rad/s, rate setpoint clip
    attitude_gain: float = 6.5  # 1/s, hold-mode attitude P (PX4 MC_ROLL_P)
    vz_gain: float = 2.0  # 1/s, hold/land vertical speed P
    gains: RateGains = field(default_factory=RateGains)

    def __post_init__(self) -> None:
        for name in ("offboard_loss_timeout_s", "proof_of_life_min_hz", "land_speed"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"Px4StandinConfig.{name}: must be > 0, got {getattr(self, name)}")
        for name in ("heartbeat_hz", "attitude_hz", "imu_hz", "extended_state_hz"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(
                    f"Px4StandinConfig.{name}: must be >= 0, got {getattr(self, name)}"
                )


@dataclass
class Px4Counters:
    """What came in, and what was rejected and why."""

    datagrams: int = 0
    messages: int = 0
    bad_data: int = 0  # garbage, bad CRC, bad length
    truncated: int = 0  # a datagram ended inside a packet
    unknown_id: int = 0
    nonfinite: int = 0
    wrong_target: int = 0
    unsupported_setpoint: int = 0
    unsigned: int = 0  # signing on: unsigned, badly signed or replayed messages
    foreign_system: int = 0  # from a system the vehicle does not serve
    disarm_denied: int = 0  # disarm in the air without the force magic
    setpoints: int = 0
    commands: dict[int, int] = field(default_factory=dict)
    autopilot_version_sent: int = 0

    @property
    def rejected(self) -> int:
        return (
            self.bad_data
            + self.truncated
            + self.unknown_id
            + self.nonfinite
            + self.wrong_target
            + self.unsupported_setpoint
            + self.unsigned
            + self.foreign_system
        )


@dataclass(frozen=True)
class SetpointRecord:
    """One accepted SET_ATTITUDE_TARGET, stamped with the stand-in's clock."""

    t: float
    type_mask: int
    rates_frd: tuple[float, float, float]
    thrust: float
    source: tuple[int, int]
    time_boot_ms: int = 0  # the sender's stamp (the bench's drivers send the command's bus time)
