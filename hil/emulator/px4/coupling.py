"""The PX4 vehicle's coupling to the plant: rate loop, quad-X mixer, thrust curve and motor lag
from a throttle and a body-rate setpoint to the thrust f (N) and body torque (FLU, N m) on the
plant, and the IMU, magnetometer and barometer readings of the plant state.

Mixer, thrust curve and lag are :mod:`hil.model.rotors`'s, the simulator's own. Without the
scenario's rotor model the throttle maps to thrust by the inverse of the paper's mapping
(Section IV-B), ``f = G_s + (u - u_h) / k_f`` (:meth:`drivers.px4.mapping.Px4Mapping.thrust`);
with it, by the real motors' curve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from drivers.px4.mapping import Px4Mapping
from hil.frames import frd_from_flu, q_ned_from_frd_from_world_flu, rotation_from_quat
from hil.model import dynamics as dyn
from hil.model import rotors as rotor_model
from hil.model.rotors import RateGains, RotorParams
from hil.model.state import IOMEGA, IQDOT, IZ, QUAT_WXYZ

# Earth magnetic field used for HIGHRES_IMU (gauss, NED): a mid-latitude value, a choice.
MAG_NED_GAUSS = np.array([0.21, 0.01, 0.42])


class RateController:
    """PX4-like body-rate PID in FRD with derivative on the measurement; output in N m
    (:func:`hil.model.rotors.rate_pid_step`, the simulator's rate loop)."""

    def __init__(self, gains: RateGains, J: tuple[float, float, float]) -> None:
        self.kp = np.array(gains.kp)
        self.ki = np.array(gains.ki)
        self.kd = np.array(gains.kd)
        self.i_limit = np.array(gains.i_limit)
        self.J = np.array(J)  # diagonal inertia: the same numbers in FLU and FRD
        self.reset()

    def reset(self) -> None:
        self.state = np.zeros(rotor_model.RATE_STATE_SIZE)  # integral, last rate

    def update(self, dt: float, rate_sp_frd: np.ndarray, omega_frd: np.ndarray) -> np.ndarray:
        out = np.empty(3)
        rotor_model.rate_pid_step(
            np.asarray(rate_sp_frd, dtype=float), np.asarray(omega_frd, dtype=float),
            self.state, dt, self.kp, self.ki, self.kd, self.i_limit, self.J, out,
        )  # fmt: skip
        return out


class QuadXMixer:
    """Control allocation for the PX4 quad X (:mod:`hil.model.rotors`): (f, tau_frd) <-> four
    rotor thrusts (N), each within [0, thrust_max]."""

    def __init__(self, rotors: RotorParams, thrust_max: float) -> None:
        self.B = rotors.allocation()
        self.B_inv = np.linalg.inv(self.B)
        self.thrust_max = float(thrust_max)
        self.saturated = False  # the last allocation clipped a motor

    def allocate(self, f: float, tau_frd: np.ndarray) -> np.ndarray:
        """Rotor thrusts (N) for the demand, each saturated to [0, thrust_max]."""
        out = np.empty(rotor_model.N_ROTORS)
        self.saturated = rotor_model.allocate(
            f, tau_frd[0], tau_frd[1], tau_frd[2], self.B_inv, self.thrust_max, out
        )
        return out

    def wrench(self, thrusts: np.ndarray) -> tuple[float, np.ndarray]:
        """Collective thrust (N) and body torque (FRD, N m) of rotor thrusts."""
        w = np.empty(4)
        rotor_model.wrench(thrusts, self.B, w)
        return float(w[0]), w[1:4].copy()


class MotorLag:
    """First-order lag per motor (:func:`hil.model.rotors.lag_step`, exact discretisation)."""

    def __init__(self, tau_s: float, n: int = rotor_model.N_ROTORS) -> None:
        self.tau_s = tau_s
        self.thrust = np.zeros(n)

    def update(self, dt: float, cmd: np.ndarray) -> np.ndarray:
        rotor_model.lag_step(self.thrust, cmd, dt, self.tau_s)
        return self.thrust


def vehicle_thrust_max(mapping: Px4Mapping, rotors: RotorParams) -> float:
    """One motor's maximum thrust (N): with the rotor model, the one whose real curve holds the
    vehicle at the hover throttle; without, a quarter of the paper's thrust of throttle 1."""
    if rotors.enabled:
        return rotors.motor_thrust_max(mapping.G_s, mapping.u_h)
    return mapping.thrust(1.0) / 4.0


# InnerLoop's numbers for its compiled update (_inner_update)
_N_TMAX, _N_ROTORS, _N_CURVE, _N_PX4FAC, _N_TAU, _N_GS, _N_UH, _N_KF = range(8)


@njit(cache=True, error_model="numpy")
def _inner_update(
    dt, throttle, rate_sp_frd, omega_frd, rate_state, gains, J, B_inv, B, numbers,
    motor_command, target, thrust, work, out,
):  # pragma: no cover - compiled  # fmt: skip
    """:meth:`InnerLoop.update` of an armed vehicle in one compiled call, the same arithmetic in
    the same order: the rate loop (``gains``: kp, ki, kd, i_limit rows) on ``rate_state``, the
    mixer into ``motor_command``, the motors' curve into ``target`` (rotor model on), the lag of
    ``thrust``; ``out`` gets (f, tau FLU). Returns whether the mixer clipped a motor.
    ``numbers``: _N_* (thrust_max, the rotor model on, its curve, PX4's thrust model, the
    motors' time constant, and the paper's mapping G_s, u_h, k_f); ``work``: 2 x 4 scratch."""
    thrust_max = numbers[_N_TMAX]
    u = min(max(throttle, 0.0), 1.0)
    if numbers[_N_ROTORS] > 0.5:  # PX4's collective: u of the four motors' maximum
        f_demand = rotor_model.N_ROTORS * thrust_max * u
    else:  # Px4Mapping.thrust
        f_demand = max(0.0, numbers[_N_GS] + (u - numbers[_N_UH]) / numbers[_N_KF])
    tau = work[0]
    dyn.rotor_rate_pid_step(
        rate_sp_frd, omega_frd, rate_state, dt, gains[0], gains[1], gains[2], gains[3], J, tau
    )
    saturated = dyn.rotor_allocate(
        f_demand, tau[0], tau[1], tau[2], B_inv, thrust_max, motor_command
    )
    if numbers[_N_ROTORS] > 0.5:
        dyn.rotor_real_thrusts(
            motor_command, thrust_max, numbers[_N_CURVE], numbers[_N_PX4FAC], target
        )
    else:
        target[:] = motor_command
    dyn.rotor_lag_step(thrust, target, dt, numbers[_N_TAU])
    w = work[1]
    dyn.rotor_wrench(thrust, B, w)
    out[0] = w[0]
    out[1], out[2], out[3] = w[1], -w[2], -w[3]  # flu_from_frd
    return saturated


class InnerLoop:
    """Throttle + FRD rate setpoint -> (f, tau_flu) through rate PID, mixer, the motors' thrust
    curve (with the rotor model) and motor lag; the 1 kHz update is one compiled call."""

    def __init__(
        self,
        mapping: Px4Mapping,
        rotors: RotorParams,
        gains: RateGains,
        J: tuple[float, float, float],
    ) -> None:
        self.mapping = mapping
        self.rotors = rotors
        self.rate = RateController(gains, J)
        self.mixer = QuadXMixer(rotors, vehicle_thrust_max(mapping, rotors))
        self.motors = MotorLag(rotors.motor_tau_s)
        self.motor_command = np.zeros(4)  # rotor thrusts demanded of the motors (N), before lag
        self.saturations = 0  # updates whose allocation clipped a motor
        r = self.rate
        self._gains = np.array([r.kp, r.ki, r.kd, r.i_limit])
        self._numbers = np.array([
            self.mixer.thrust_max, float(rotors.enabled), rotors.thrust_curve,
            rotors.px4_thrust_model, rotors.motor_tau_s, mapping.G_s, mapping.u_h, mapping.k_f,
        ])  # fmt: skip
        self._target = np.zeros(rotor_model.N_ROTORS)
        self._work = np.zeros((2, 4))
        self._out = np.zeros(4)

    def reset(self) -> None:
        self.rate.reset()
        self.motors.thrust[:] = 0.0
        self.motor_command = np.zeros(4)

    @property
    def actuator_outputs(self) -> np.ndarray:
        """The motor outputs PX4 would drive, 0..1 per motor (PX4's belief: thrust linear in
        the output, THR_MDL_FAC = 0), in PX4's motor order."""
        return self.motor_command / self.mixer.thrust_max

    def update(
        self,
        dt: float,
        throttle: float,
        rate_sp_frd: np.ndarray,
        omega_frd: np.ndarray,
        armed: bool,
    ) -> tuple[float, np.ndarray]:
        if not armed:
            self.reset()
            return 0.0, np.zeros(3)
        saturated = _inner_update(
            float(dt), float(throttle), np.asarray(rate_sp_frd, dtype=float),
            np.asarray(omega_frd, dtype=float), self.rate.state, self._gains, self.rate.J,
            self.mixer.B_inv, self.mixer.B, self._numbers, self.motor_command, self._target,
            self.motors.thrust, self._work, self._out,
        )  # fmt: skip
        self.mixer.saturated = bool(saturated)
        self.saturations += int(saturated)
        return float(self._out[0]), self._out[1:4].copy()


@dataclass(frozen=True)
class ImuSample:
    """What the vehicle's IMU, magnetometer and barometer read (PX4's units and FRD body)."""

    acc_frd: np.ndarray  # specific force, m/s^2 (at rest: (0, 0, -g))
    gyro_frd: np.ndarray  # rad/s
    mag_frd: np.ndarray  # gauss
    pressure_hpa: float
    alt_m: float  # pressure altitude above the world origin
    temperature_c: float = 25.0


class ImuModel:
    """Ideal IMU of the plant state: acceleration differentiated from the velocity steps."""

    def __init__(self, g: float) -> None:
        self.g = g
        self._v_prev: np.ndarray | None = None
        self.accel_world = np.zeros(3)

    def update(self, dt: float, x: np.ndarray) -> None:
        """Advance by dt (s) to the plant state x (differentiates the world velocity)."""
        v = np.array(x[IQDOT : IQDOT + 3])
        if self._v_prev is not None and dt > 0.0:
            self.accel_world = (v - self._v_prev) / dt
        self._v_prev = v

    def sample(self, x: np.ndarray) -> ImuSample:
        """The sensor readings at plant state x (standard atmosphere for the pressure)."""
        R = rotation_from_quat(x[QUAT_WXYZ])  # world (z up) from FLU
        specific_force_world = self.accel_world + np.array([0.0, 0.0, self.g])
        R_ned_frd = rotation_from_quat(q_ned_from_frd_from_world_flu(x[QUAT_WXYZ]))
        alt = float(x[IZ])
        return ImuSample(
            acc_frd=np.asarray(frd_from_flu(R.T @ specific_force_world)),
            gyro_frd=np.asarray(frd_from_flu(x[IOMEGA : IOMEGA + 3])),
            mag_frd=R_ned_frd.T @ MAG_NED_GAUSS,
            pressure_hpa=1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588,
            alt_m=alt,
        )


def hold_setpoint(
    x: np.ndarray,
    mapping: Px4Mapping,
    total_mass: float,
    vz_sp: float,
    attitude_gain: float,
    vz_gain: float,
    max_rate: float,
) -> tuple[float, np.ndarray]:
    """Throttle and FRD rate setpoint that level the vehicle keeping its heading and track the
    vertical speed ``vz_sp`` (m/s, z up) at plant state x: PX4's Hold and Land, without sticks.

    Attitude P on the SO(3) error ``e_R = vee(R_d^T R - R^T R_d) / 2`` (1/s gain), vertical
    speed P on the collective (``vz_gain``, 1/s), rates clipped to ``max_rate`` (rad/s)."""
    R = rotation_from_quat(x[QUAT_WXYZ])  # world from FLU
    yaw = math.atan2(R[1, 0], R[0, 0])
    c, s = math.cos(yaw), math.sin(yaw)
    R_d = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    E = R_d.T @ R - R.T @ R_d
    e_R = 0.5 * np.array([E[2, 1], E[0, 2], E[1, 0]])
    rate_sp_flu = np.clip(-attitude_gain * e_R, -max_rate, max_rate)
    f = mapping.G_s + total_mass * vz_gain * (vz_sp - x[IQDOT + 2])
    return mapping.throttle(f), np.asarray(frd_from_flu(rate_sp_flu))
