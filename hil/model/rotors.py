"""The vehicle below the controller: PX4's rate loop, its quad-X allocation, each motor's thrust
curve and lag, from the throttle and body torque PX4 is asked for to the thrust f (N) and body
torque (FRD, N m) on the plant.

One implementation for the simulator (compiled into :func:`hil.sim.kernel.fly`) and the bench's
PX4 stand-ins (:mod:`hil.emulator.px4.coupling`, :mod:`hil.emulator.px4_hitl`).

The controller believes the paper's linear mapping (Section IV-B), ``u = k_f (f - G_s) + u_h``
(:class:`hil.model.params.Px4Params`). PX4 takes ``u`` as its normalised collective thrust:
motor i is asked for the fraction ``n_i = T_i / T_max`` of the demand
``T = B^-1 [4 T_max u, tau_frd]`` (clipped to [0, T_max]) and drives the output
``o_i = c_px4^-1(n_i)`` by its own thrust model (THR_MDL_FAC, ``px4_thrust_model``; PX4's
default 0 believes thrust linear in the output). The real motors make

    T_i = T_max c(o_i),  c(o) = (1 - a) o + a o^2                 (PX4's thrust model form)

with ``a = thrust_curve``. ``T_max`` is set so that the measured hover throttle ``u_h`` holds
the vehicle: ``4 T_max c(c_px4^-1(u_h)) = G_s``. So hover is exact, and what differs from the
paper's belief is the slope: with PX4's model equal to the motors' a change of f asked for
becomes ``0.2 / u_h`` of it (0.357 at u_h = 0.56), with PX4's default and the motors at a,
``0.2 c'(u_h) / c(u_h)`` (0.714 at a = 1), because the paper's k_f = 0.2 / G_s puts f = 0 at
u = 0.36 while a real rotor stops at u = 0. Each motor's thrust follows its target through a
first-order lag (``motor_tau_s``, exact discretisation).

With ``rate_loop`` the body torque of (19) goes to PX4 as the paper sends it, a body-rate
setpoint ``k_o tau / fre`` (clipped to PX4's rate limit, :mod:`drivers.px4.mapping`), and PX4's
rate PID (:func:`rate_pid_step`, the gains of :class:`RateGains`) makes the torque demand
from the rate error; without, the demand is the torque of (19) itself.

With ``enabled = false`` (the default, the idealised simulations) the simulator applies the
controller's (f, tau) unchanged and the PX4 stand-ins keep the paper's mapping as the thrust
(``f = G_s + (u - u_h) / k_f``) through their rate loop, the same allocation and lag.

This module imports no numba; the functions below are plain float and array arithmetic that the
kernel compiles as they stand.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from hil.records import record_from_mapping

N_ROTORS = 4

# The rotor vector ``R`` of one flight (:meth:`RotorParams.pack`): its values, then the state the
# plant step carries (the command held since the last controller tick, the motors' thrusts, the
# rate loop's state). The simulator's plant step (:func:`hil.model.dynamics.advance_rotors_using`)
# runs :func:`hil.model.dynamics.rotor_substep` (the functions below, compiled) before each RK4
# step; the controller tick writes :func:`hold`.
R_ON, R_TAU, R_CURVE, R_PX4FAC, R_TMAX = 0, 1, 2, 3, 4
R_UH, R_KF, R_GS = 5, 6, 7  # the paper's mapping u = k_f (f - G_s) + u_h
R_RATE_ON, R_RATE_K, R_RATE_MAX = 8, 9, 10  # rate loop: on, k_o / fre, PX4's rate limit (rad/s)
R_KP, R_KI, R_KD, R_ILIM, R_J = 11, 14, 17, 20, 23  # its PID gains per FRD axis (3 each), J
R_B, R_BINV = 26, 42  # the allocation B and its inverse, 4 x 4 row-major
R_U = 58  # state: the throttle held
R_HELD = 59  # the torque demand held (FRD, N m), or the body-rate setpoint with the rate loop (3)
R_T = 62  # the motors' thrusts (4, N)
R_RATE_STATE = 66  # the rate loop's state (RATE_STATE_SIZE)
R_SPUN = 73  # 1 once the motors are spun up (they start at their first target)
R_SIZE = 74
ROTOR_WORK_ROWS = 5  # rotor_substep's scratch: 5 x 4


class RotorError(ValueError):
    """A rotor value is unknown or out of range; the message names the key and the bound."""


@dataclass(frozen=True)
class RotorParams:
    """The vehicle's rotors, the scenario's ``[rotors]`` table, with the source of each value.

    thrust_curve 0.0 (choice): ``a`` of the motors' curve above. Thrust grows with the square
      of rotor speed, so real motors lie between 0 and 1 (PX4's Gazebo models: 1).
    px4_thrust_model 0.0: PX4's THR_MDL_FAC, its default (the paper flew "the basic PX4
      code").
    rate_loop false (choice): the torque of (19) straight to the allocation; true: through
      the paper's body-rate mapping and PX4's rate PID, as on the bench.
    motor_tau_s 0.03 s (choice): the time constant of an F450-class motor with 10-inch props.
    arm_length 0.225 m (choice: F450, 450 mm motor to motor); km 0.016 m (choice): rotor drag
      torque per newton of thrust.
    """

    enabled: bool = False
    thrust_curve: float = 0.0
    px4_thrust_model: float = 0.0
    rate_loop: bool = False
    motor_tau_s: float = 0.03
    arm_length: float = 0.225
    km: float = 0.016

    def __post_init__(self) -> None:
        for name in ("enabled", "rate_loop"):
            if not isinstance(getattr(self, name), bool):
                raise RotorError(f"{name}: must be true or false, got {getattr(self, name)!r}")
        for f in fields(self):
            if f.name in ("enabled", "rate_loop"):
                continue
            value = float(getattr(self, f.name))
            object.__setattr__(self, f.name, value)
            if not math.isfinite(value):
                raise RotorError(f"{f.name}: must be finite, got {value}")
        for name in ("thrust_curve", "px4_thrust_model"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise RotorError(f"{name}: must be in [0, 1], got {getattr(self, name)}")
        if not self.motor_tau_s >= 0.0:
            raise RotorError(f"motor_tau_s: must be >= 0, got {self.motor_tau_s}")
        if not self.arm_length > 0.0:
            raise RotorError(f"arm_length: must be > 0, got {self.arm_length}")
        if not self.km >= 0.0:
            raise RotorError(f"km: must be >= 0, got {self.km}")

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "rotors") -> RotorParams:
        """Build from a mapping, rejecting unknown keys with a message naming them."""
        return record_from_mapping(cls, data, where, RotorError)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def positions_frd(self) -> np.ndarray:
        """Motor positions (x, y) in FRD, PX4's order: 1 front-right, 2 rear-left, 3 front-left,
        4 rear-right, at 45 degrees."""
        a = self.arm_length / math.sqrt(2.0)
        return np.array([[a, a], [-a, -a], [a, -a], [-a, a]])

    def allocation(self) -> np.ndarray:
        """B: [f, tau_x, tau_y, tau_z] (N, FRD N m) = B @ rotor thrusts. Thrust T_i along -z_FRD
        at (x_i, y_i) has the moment (-y_i T_i, x_i T_i, 0), plus the rotor drag +-km T_i about
        z (motors 1, 2 CCW push the body to positive FRD yaw; PX4 ActuatorEffectivenessRotors)."""
        pos = self.positions_frd()
        km = self.km * np.array([1.0, 1.0, -1.0, -1.0])
        return np.vstack([np.ones(N_ROTORS), -pos[:, 1], pos[:, 0], km])

    def pack(
        self, G_s: float, u_h: float, k_f: float, rate_k: float, max_rate: float,
        J: tuple[float, float, float], gains: RateGains | None = None,
    ) -> np.ndarray:  # fmt: skip
        """The rotor vector R (layout above) for a vehicle of hover thrust G_s (N) on the paper's
        mapping (u_h, k_f in 1/N), the rate mapping ``rate = rate_k tau`` clipped to
        ``max_rate`` (rad/s), inertia J and PX4's rate gains; its state zero."""
        g = gains or RateGains()
        R = np.zeros(R_SIZE)
        R[R_ON], R[R_TAU], R[R_CURVE] = float(self.enabled), self.motor_tau_s, self.thrust_curve
        R[R_PX4FAC], R[R_TMAX] = self.px4_thrust_model, self.motor_thrust_max(G_s, u_h)
        R[R_UH], R[R_KF], R[R_GS] = u_h, k_f, G_s
        R[R_RATE_ON], R[R_RATE_K], R[R_RATE_MAX] = float(self.rate_loop), rate_k, max_rate
        R[R_KP : R_KP + 3], R[R_KI : R_KI + 3], R[R_KD : R_KD + 3] = g.kp, g.ki, g.kd
        R[R_ILIM : R_ILIM + 3], R[R_J : R_J + 3] = g.i_limit, J
        B = self.allocation()
        R[R_B : R_B + 16] = B.ravel()
        R[R_BINV : R_BINV + 16] = np.linalg.inv(B).ravel()
        return R

    def motor_thrust_max(self, G_s: float, u_h: float) -> float:
        """T_max (N) of one motor: the real curve holds the vehicle at the hover throttle,
        ``4 T_max c(c_px4^-1(u_h)) = G_s`` (module doc)."""
        o_h = output_of_thrust(u_h, self.px4_thrust_model)
        return G_s / (N_ROTORS * thrust_of_output(o_h, self.thrust_curve))


@dataclass(frozen=True)
class RateGains:
    """PX4's body-rate PID per FRD axis: torque = J (kp e + ki int(e) - kd d(omega)/dt), the
    integral clipped to +-i_limit (rad). Choice: P of PX4's MC_*RATE_P scaled by J, small I."""

    kp: tuple[float, float, float] = (20.0, 20.0, 10.0)
    ki: tuple[float, float, float] = (5.0, 5.0, 2.0)
    kd: tuple[float, float, float] = (0.0, 0.0, 0.0)
    i_limit: tuple[float, float, float] = (0.3, 0.3, 0.3)  # rad


# The rate loop's state (rate_pid_step): the integral (3), the last rate (3), whether it is set.
RATE_INTEGRAL, RATE_OMEGA_PREV, RATE_HAS_PREV = 0, 3, 6
RATE_STATE_SIZE = 7


def rate_pid_step(
    rate_sp: np.ndarray, omega: np.ndarray, state: np.ndarray, dt: float, kp: np.ndarray,
    ki: np.ndarray, kd: np.ndarray, i_limit: np.ndarray, J: np.ndarray, out: np.ndarray,
) -> None:  # fmt: skip
    """One step of PX4's rate loop (:class:`RateGains`, FRD rad/s in, N m out into ``out``),
    derivative on the measurement; ``state`` carries the integral and the last rate."""
    for i in range(3):
        err = rate_sp[i] - omega[i]
        d_omega = 0.0
        if dt > 0.0:
            v = state[RATE_INTEGRAL + i] + err * dt
            state[RATE_INTEGRAL + i] = min(max(v, -i_limit[i]), i_limit[i])
            if state[RATE_HAS_PREV] > 0.5:
                d_omega = (omega[i] - state[RATE_OMEGA_PREV + i]) / dt
        state[RATE_OMEGA_PREV + i] = omega[i]
        out[i] = J[i] * (kp[i] * err + ki[i] * state[RATE_INTEGRAL + i] - kd[i] * d_omega)
    state[RATE_HAS_PREV] = 1.0


def thrust_of_output(o: float, a: float) -> float:
    """c(o) = (1 - a) o + a o^2: a motor's thrust per T_max at output o in [0, 1] (PX4's
    THR_MDL_FAC model)."""
    return (1.0 - a) * o + a * o * o


def output_of_thrust(n: float, a: float) -> float:
    """c^-1(n): the output in [0, 1] at which c(o) = (1 - a) o + a o^2 gives the thrust
    fraction n in [0, 1] (PX4's inversion by THR_MDL_FAC)."""
    if a <= 0.0:
        return n
    b = 1.0 - a
    return (-b + math.sqrt(b * b + 4.0 * a * n)) / (2.0 * a)


def allocate(
    f: float, tau_x: float, tau_y: float, tau_z: float, B_inv: np.ndarray, T_max: float,
    out: np.ndarray,
) -> bool:  # fmt: skip
    """Rotor thrusts (N) of the demand (f, tau_frd) into ``out``, each clipped to [0, T_max];
    returns whether any was clipped (a saturated motor)."""
    saturated = False
    for i in range(N_ROTORS):
        t = B_inv[i, 0] * f + B_inv[i, 1] * tau_x + B_inv[i, 2] * tau_y + B_inv[i, 3] * tau_z
        if t < 0.0:
            t = 0.0
            saturated = True
        elif t > T_max:
            t = T_max
            saturated = True
        out[i] = t
    return saturated


def real_thrusts(demand: np.ndarray, T_max: float, a: float, a_px4: float, out: np.ndarray) -> None:
    """The thrusts (N) the real motors settle to for PX4's demand: PX4 drives the output
    ``o = c_px4^-1(demand / T_max)``, the motors make ``T_max c(o)`` (module doc)."""
    for i in range(N_ROTORS):
        n = demand[i] / T_max
        o = n
        if a_px4 > 0.0:  # output_of_thrust, inline for numba
            b = 1.0 - a_px4
            o = (-b + math.sqrt(b * b + 4.0 * a_px4 * n)) / (2.0 * a_px4)
        out[i] = T_max * ((1.0 - a) * o + a * o * o)  # thrust_of_output


def lag_step(thrust: np.ndarray, target: np.ndarray, dt: float, tau_s: float) -> None:
    """Advance each motor's thrust by dt (s) towards its target, in place: the exact step of the
    first-order lag ``T += (T_target - T) (1 - exp(-dt / tau))``; no lag with tau = 0."""
    if tau_s <= 0.0:
        for i in range(N_ROTORS):
            thrust[i] = target[i]
    elif dt > 0.0:
        k = 1.0 - math.exp(-dt / tau_s)
        for i in range(N_ROTORS):
            thrust[i] = thrust[i] + (target[i] - thrust[i]) * k


def wrench(thrust: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """[f, tau_x, tau_y, tau_z] (N, FRD N m) of the rotor thrusts into ``out``: B @ thrust."""
    for r in range(4):
        out[r] = (
            B[r, 0] * thrust[0] + B[r, 1] * thrust[1] + B[r, 2] * thrust[2] + B[r, 3] * thrust[3]
        )


def hold(R: np.ndarray, f: float, tau_x: float, tau_y: float, tau_z: float) -> None:
    """A controller tick's output into the rotor vector: what the PX4 driver sends, the paper's
    throttle of f (clipped to [0, 1]) and the torque (FLU -> FRD), or with the rate loop its
    body-rate setpoint ``rate_k tau`` clipped to PX4's limit (:mod:`drivers.px4.mapping`)."""
    u = R[R_KF] * (f - R[R_GS]) + R[R_UH]
    R[R_U] = min(max(u, 0.0), 1.0)
    R[R_HELD], R[R_HELD + 1], R[R_HELD + 2] = tau_x, -tau_y, -tau_z
    if R[R_RATE_ON] > 0.5:
        lim = R[R_RATE_MAX]
        for j in range(3):
            r = R[R_RATE_K] * R[R_HELD + j]
            R[R_HELD + j] = min(max(r, -lim), lim)
