"""The mobile ground platform (Section IV-C-2): a speed-commanded base and its mocap body.

Choice: a **holonomic** base (four DC motors, mecanum-style), because in Exp II the platform
follows the quadrotor's x-y trajectory, which moves in x and y at once; a unicycle would have to
turn onto the path first. It takes ROS ``cmd_vel`` Twists in its body frame (REP 103: linear.x
forward, linear.y left, angular.z yaw rate) and its wheel-speed loop is modelled as a first-order
response of the body velocity to the command with time constant ``tau_s``, with the change of
velocity limited by ``max_accel`` / ``max_yaw_accel`` and the command clipped to
``max_speed`` / ``max_yaw_rate``. Like a real base controller it stops (target zero) when no
command came for ``cmd_timeout_s``. Values marked "choice" are ours, not the paper's.

State ``[x, y, yaw, vx_b, vy_b, wz]`` (m, m, rad, body-frame m/s, m/s, rad/s); the body origin is
the centre of the top surface at height ``height`` (the scenario's platform height).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from hil.bus import keys, msgs
from hil.bus.session import Bus, BusError
from hil.frames import q_wxyz_from_yaw
from hil.recording.cdr import NS_PER_S


@dataclass(frozen=True)
class PlatformParams:
    tau_s: float = 0.15  # choice: wheel-speed loop time constant
    max_speed: float = 1.0  # choice: m/s, norm of the planar velocity
    max_accel: float = 1.5  # choice: m/s^2
    max_yaw_rate: float = 1.5  # choice: rad/s
    max_yaw_accel: float = 4.0  # choice: rad/s^2
    height: float = 0.2  # m, top surface above the ground (exp2_landing platform.height)
    cmd_timeout_s: float = 0.5  # choice: the base's own command watchdog

    def __post_init__(self) -> None:
        for name in ("tau_s", "max_speed", "max_accel", "max_yaw_rate", "max_yaw_accel"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"PlatformParams.{name}: must be > 0, got {getattr(self, name)}")
        if not self.cmd_timeout_s > 0.0 or not self.height >= 0.0:
            raise ValueError("PlatformParams: cmd_timeout_s must be > 0 and height >= 0")


def wrap_angle(a: float) -> float:
    """Angle in [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def limit_norm(v: np.ndarray, bound: float) -> np.ndarray:
    """``v`` scaled down to norm ``bound`` if it is longer."""
    n = float(np.linalg.norm(v))
    return v * (bound / n) if n > bound else v


# PlatformModel.state: the base's pose in the world (m, m, rad) and its body-frame velocity.
I_X, I_Y, I_YAW, I_VX, I_VY, I_WZ = range(6)


class PlatformModel:
    """The base's kinematics with a first-order, acceleration-limited velocity response."""

    def __init__(
        self, params: PlatformParams | None = None, x: float = 0.0, y: float = 0.0, yaw: float = 0.0
    ) -> None:
        self.params = params or PlatformParams()
        self.state = np.array([x, y, yaw, 0.0, 0.0, 0.0])

    @property
    def position(self) -> np.ndarray:
        """Centre of the top surface, world frame (m)."""
        return np.array([self.state[I_X], self.state[I_Y], self.params.height])

    @property
    def yaw(self) -> float:
        return float(self.state[I_YAW])

    @property
    def world_velocity(self) -> np.ndarray:
        """Planar velocity in the world frame (m/s)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        vx, vy = self.state[I_VX], self.state[I_VY]
        return np.array([c * vx - s * vy, s * vx + c * vy])

    def step(self, dt: float, cmd: tuple[float, float, float] | None) -> None:
        """Advance ``dt`` s under the body-frame command (vx, vy, wz); None means stop."""
        p = self.params
        tx, ty, tw = (0.0, 0.0, 0.0) if cmd is None else (float(c) for c in cmd)
        if not (math.isfinite(tx) and math.isfinite(ty) and math.isfinite(tw)):
            tx = ty = tw = 0.0
        speed = math.hypot(tx, ty)
        if speed > p.max_speed:  # limit the planar speed (norm)
            tx, ty = tx * p.max_speed / speed, ty * p.max_speed / speed
        tw = min(max(tw, -p.max_yaw_rate), p.max_yaw_rate)
        vx, vy, vw = (float(self.state[i]) for i in (I_VX, I_VY, I_WZ))
        a = 1.0 - math.exp(-dt / p.tau_s)
        dvx, dvy, dvw = (tx - vx) * a, (ty - vy) * a, (tw - vw) * a
        dv = math.hypot(dvx, dvy)
        if dv > p.max_accel * dt:  # limit the planar acceleration (norm)
            dvx, dvy = dvx * p.max_accel * dt / dv, dvy * p.max_accel * dt / dv
        dvw = min(max(dvw, -p.max_yaw_accel * dt), p.max_yaw_accel * dt)
        mx, my, mw = vx + 0.5 * dvx, vy + 0.5 * dvy, vw + 0.5 * dvw
        yaw_mid = float(self.state[I_YAW]) + 0.5 * mw * dt
        c, s = math.cos(yaw_mid), math.sin(yaw_mid)
        self.state[I_X] += (c * mx - s * my) * dt
        self.state[I_Y] += (s * mx + c * my) * dt
        self.state[I_YAW] = wrap_angle(float(self.state[I_YAW]) + mw * dt)
        self.state[I_VX], self.state[I_VY], self.state[I_WZ] = vx + dvx, vy + dvy, vw + dvw


class PlatformEmulator:
    """Bus node: ``cmd_vel`` in, the platform's mocap body (PoseStamped) out.

    ``step_to(t_ns)`` integrates the model to bus time ``t_ns`` in sub-steps of at most
    ``max_step_s`` under the latest accepted command (stop once it is older than the base's
    ``cmd_timeout_s`` in bus time) and publishes the pose every ``1 / mocap_rate_hz``. A lockstep
    run calls it from its loop; ``start()`` runs it on the wall clock in a thread.
    """

    def __init__(
        self,
        bus: Bus,
        model: PlatformModel | None = None,
        mocap_rate_hz: float = 100.0,
        max_step_s: float = 0.002,
        cmd_key: str = keys.CMD_PLATFORM_VEL,
        mocap_key: str = keys.MOCAP_PLATFORM,
    ) -> None:
        if not mocap_rate_hz > 0.0 or not max_step_s > 0.0:
            raise ValueError("PlatformEmulator: mocap_rate_hz and max_step_s must be > 0")
        self.bus = bus
        self.model = model or PlatformModel()
        self.mocap_period_ns = round(NS_PER_S / mocap_rate_hz)
        self.max_step_s = max_step_s
        self.cmd_key = cmd_key
        self.mocap_key = mocap_key
        self._sub = bus.subscribe(cmd_key)
        self._t_ns: int | None = None
        self._next_mocap_ns = 0
        self.mocap_sent = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def command(self, t_ns: int) -> tuple[float, float, float] | None:
        """The command in force at bus time ``t_ns`` (None: none, or older than the timeout)."""
        received = self.bus.latest(self.cmd_key)
        if received is None:
            return None
        timeout_ns = self.model.params.cmd_timeout_s * NS_PER_S
        if t_ns - received.t_ns > timeout_ns:
            return None
        return msgs.planar_of(received.msg)

    def step_to(self, t_ns: int) -> None:
        if self._t_ns is None:
            self._t_ns = int(t_ns)
            self._next_mocap_ns = int(t_ns)
        while self._t_ns < t_ns:
            dt_ns = min(int(t_ns) - self._t_ns, round(self.max_step_s * NS_PER_S))
            self.model.step(dt_ns / NS_PER_S, self.command(self._t_ns))
            self._t_ns += dt_ns
        if self._t_ns >= self._next_mocap_ns:
            self.publish_mocap(self._t_ns)
            self._next_mocap_ns += self.mocap_period_ns * max(
                1, (self._t_ns - self._next_mocap_ns) // self.mocap_period_ns + 1
            )

    def publish_mocap(self, t_ns: int) -> None:
        pose = msgs.pose_stamped(t_ns, self.model.position, q_wxyz_from_yaw(self.model.yaw))
        try:
            self.bus.publish(self.mocap_key, pose)
            self.mocap_sent += 1
        except BusError:
            pass  # the bus is down: the mocap stream stops, as a real one would

    def start(self, period_s: float = 0.002) -> PlatformEmulator:
        """Run ``step_to(bus.now_ns())`` every ``period_s`` of wall time in a thread."""
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(
                target=self._run, args=(period_s,), name="platform-emulator", daemon=True
            )
            self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
            self._thread = None

    def close(self) -> None:
        self.stop()
        self._sub.close()

    def _run(self, period_s: float) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            self.step_to(self.bus.now_ns())
            next_t += period_s
            self._stop.wait(max(0.0, next_t - time.monotonic()))
