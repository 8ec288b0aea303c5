"""Mobile-platform driver: speed commands (ROS ``cmd_vel`` Twist) and a trajectory follower that
keeps the platform under the quadrotor's x-y trajectory (Exp II, Section IV-C-2).

The same driver talks to the real platform (its ROS stack on ``cmd_vel`` through a
zenoh-bridge-ros2dds, see :mod:`hil.bus.keys`) and to :class:`hil.emulator.platform.
PlatformEmulator`; both are fed Twists on ``hil/cmd/platform/cmd_vel`` and seen through the
platform's mocap body on ``hil/mocap/platform``. Those keys are the bench node's
(:mod:`hil.bench.driver_node`): the driver takes poses by :meth:`PlatformDriver.on_mocap` and
hands each speed command to ``sink`` (without one, a lockstep loop reads ``last_command``).

Follower (world frame, planar): ``v = v_ref + k_p (p_ref - p) + k_d (v_ref - v_hat)``: feed-forward
of the reference velocity plus PD feedback on the mocap pose, ``v_hat`` being the velocity
differentiated from the mocap poses and low-passed. The command is clipped to ``max_speed`` and
its change per cycle to ``max_accel * dt``, then turned into the body frame with the measured yaw;
the yaw is held at ``yaw_ref`` by a P loop limited to ``max_yaw_rate``.

Lifecycle (:class:`drivers.base.Driver`): ``configure`` has no link of its own to open;
``activate`` needs a fresh pose and starts the reference clock; ``step()`` is one follower cycle
(a :class:`PlatformCommand` to the sink); ``write(PlatformCommand)`` sends a speed command of
the caller's instead (finite, clipped to the follower's limits); ``read()`` fills ``reading``
(:class:`PlatformReading`: the pose, the last command, the tracking error). A pose older than
``mocap_timeout_s`` makes the cycle STALE and commands zero speed, where old means received
that long ago (local monotonic time; not in a lockstep run, ``lockstep=True``, where only bus
time counts) *or* stamped that long before the bus time of the cycle (a mocap stream that
keeps repeating a frozen frame), or stamped that far ahead of it (the clocks disagree); a
non-finite command is never sent (zero instead, FAULT);
``deactivate`` sends zero speed (``stop_repeats`` times). ``step()`` must be called at a steady
rate (``start_thread`` does): a driver that is only stepped from mocap callbacks sends nothing
when the mocap stream stops, and the base then relies on its own command timeout (the bench's
node stops it when the poses stop, and so does the emulated base).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from drivers.base import CycleStatus, Driver, DriverError, DriverState
from hil.emulator.platform import limit_norm, wrap_angle
from hil.frames import yaw_from_q_wxyz
from hil.model.state import R_ALPHA, R_ALPHA_DOT
from hil.recording.cdr import NS_PER_S
from hil.sim.reference import ReferenceTable
from hil.trajectory.base import Trajectory


@dataclass(frozen=True)
class FollowerGains:
    kp: float = 2.0  # 1/s, position error to velocity
    kd: float = 0.3  # 1, velocity error to velocity
    max_speed: float = 0.8  # m/s
    max_accel: float = 1.2  # m/s^2, on the commanded velocity
    k_yaw: float = 2.0  # 1/s
    max_yaw_rate: float = 1.0  # rad/s
    yaw_ref: float = 0.0  # rad, heading held during the follow

    def __post_init__(self) -> None:
        for name in ("kp", "kd", "k_yaw"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"FollowerGains.{name}: must be >= 0, got {getattr(self, name)}")
        for name in ("max_speed", "max_accel", "max_yaw_rate"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"FollowerGains.{name}: must be > 0, got {getattr(self, name)}")


class PlatformFollower:
    """Feed-forward + PD velocity command with speed and acceleration limits (pure)."""

    def __init__(self, gains: FollowerGains | None = None) -> None:
        self.gains = gains or FollowerGains()
        self.v_cmd = np.zeros(2)  # last world-frame command, for the acceleration limit

    def reset(self, v0: np.ndarray | None = None) -> None:
        self.v_cmd = np.zeros(2) if v0 is None else np.asarray(v0, dtype=float).copy()

    def world_command(
        self, dt: float, p_ref: np.ndarray, v_ref: np.ndarray, p: np.ndarray, v: np.ndarray
    ) -> np.ndarray:
        """Limited world-frame planar velocity command (m/s)."""
        g = self.gains
        v_des = v_ref + g.kp * (p_ref - p) + g.kd * (v_ref - v)
        v_des = limit_norm(v_des, g.max_speed)
        self.v_cmd = self.v_cmd + limit_norm(v_des - self.v_cmd, g.max_accel * dt)
        return self.v_cmd.copy()

    def command(
        self,
        dt: float,
        p_ref: np.ndarray,
        v_ref: np.ndarray,
        p: np.ndarray,
        v: np.ndarray,
        yaw: float,
    ) -> tuple[float, float, float]:
        """Body-frame Twist (vx, vy, wz) for the base."""
        g = self.gains
        vw = self.world_command(dt, p_ref, v_ref, p, v)
        c, s = math.cos(yaw), math.sin(yaw)
        wz = float(np.clip(-g.k_yaw * wrap_angle(yaw - g.yaw_ref), -g.max_yaw_rate, g.max_yaw_rate))
        return c * vw[0] + s * vw[1], -s * vw[0] + c * vw[1], wz


class MocapVelocity:
    """Planar velocity from successive mocap poses: finite difference, first-order low-pass."""

    def __init__(self, filter_s: float = 0.03) -> None:
        self.filter_s = filter_s
        self.v = np.zeros(2)
        self._last: tuple[int, np.ndarray] | None = None

    def reset(self) -> None:
        self.v = np.zeros(2)
        self._last = None

    def update(self, t_ns: int, p_xy: np.ndarray) -> np.ndarray:
        if self._last is not None:
            dt = (t_ns - self._last[0]) / NS_PER_S
            if dt > 0.0:
                raw = (p_xy - self._last[1]) / dt
                alpha = dt / (self.filter_s + dt)
                self.v = self.v + alpha * (raw - self.v)
            elif dt < 0.0:
                return self.v  # out of order: ignore
        self._last = (int(t_ns), np.asarray(p_xy, dtype=float).copy())
        return self.v


@dataclass(frozen=True)
class PlatformDriverConfig:
    rate_hz: float = 50.0
    mocap_timeout_s: float = 0.1
    velocity_filter_s: float = 0.03
    offset_xy: tuple[float, float] = (0.0, 0.0)  # platform centre minus the quadrotor's x-y ref
    stop_repeats: int = 3
    gains: FollowerGains = field(default_factory=FollowerGains)

    def __post_init__(self) -> None:
        if not self.rate_hz > 0.0 or not self.mocap_timeout_s > 0.0:
            raise ValueError("PlatformDriverConfig: rate_hz and mocap_timeout_s must be > 0")
        if not self.velocity_filter_s >= 0.0 or self.stop_repeats < 1:
            raise ValueError("PlatformDriverConfig: velocity_filter_s >= 0, stop_repeats >= 1")


class PlatformCommand(NamedTuple):
    """Speed command of the base in its body frame (ROS ``cmd_vel``: forward, left, yaw rate)."""

    vx: float  # m/s
    vy: float  # m/s
    wz: float  # rad/s


STOP = PlatformCommand(0.0, 0.0, 0.0)


@dataclass(frozen=True)
class PlatformPose:
    """The platform as its mocap body shows it."""

    t_ns: int  # mocap stamp (bus time)
    position: np.ndarray  # (3,) m
    yaw: float  # rad
    velocity: np.ndarray  # (2,) m/s, estimated
    mono_ns: int  # local receipt time


@dataclass(frozen=True)
class PlatformReading:
    """One read cycle: the newest pose, the last command sent, the follower's x-y error."""

    pose: PlatformPose | None
    command: PlatformCommand
    error_xy: np.ndarray  # (2,) m, reference minus pose at the last step (NaN before one)


class PlatformDriver(Driver[PlatformCommand, PlatformReading]):
    """The platform follows ``trajectory``'s x-y (or a reference set by ``set_reference``).

    ``sink`` takes each speed command to the base (the bench: a Twist on ``cmd_vel``); an
    exception from it is a TIMEOUT cycle. ``clock_ns`` is the run's time (bus time in the
    bench); ``lockstep`` says it is a simulated clock, so that only stamps count.
    ``reference_step_ns``: the grid the steps' times lie on from ``t0_ns`` (the bench's poses,
    stamped on the plant's steps), whose references are then sampled a block at a time
    (:class:`hil.sim.reference.ReferenceTable`, the same bits; ~100 us a step otherwise).
    """

    name = "platform"

    def __init__(
        self,
        config: PlatformDriverConfig | None = None,
        trajectory: Trajectory | None = None,
        t0_ns: int | None = None,
        sink: Callable[[PlatformCommand], None] | None = None,
        clock_ns: Callable[[], int] = time.time_ns,
        lockstep: bool = False,
        reference_step_ns: int | None = None,
    ) -> None:
        super().__init__()
        self.config = config or PlatformDriverConfig()
        self.sink = sink
        self.clock_ns = clock_ns
        self.lockstep = lockstep
        self.trajectory = trajectory
        self._table = None
        if trajectory is not None and reference_step_ns is not None:
            self._table = ReferenceTable(trajectory, reference_step_ns)
        self.t0_ns = t0_ns
        self.follower = PlatformFollower(self.config.gains)
        self._velocity = MocapVelocity(self.config.velocity_filter_s)
        self._lock = threading.Lock()
        self._pose: PlatformPose | None = None
        self._reference: tuple[np.ndarray, np.ndarray] | None = None
        self._last_step_ns: int | None = None
        self.last_command = STOP
        self.stepped_pose: PlatformPose | None = None  # the pose the last step followed from
        self.last_error_xy = np.full(2, np.nan)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        # called after each accepted pose (e.g. to step on every frame, as the bench does)
        self.on_pose: Callable[[PlatformPose], None] | None = None

    # lifecycle ---------------------------------------------------------------------------
    def _on_configure(self) -> None:
        pass  # the poses come by on_mocap, the commands go to the sink

    def _on_activate(self) -> None:
        if self.pose_age_s() > self.config.mocap_timeout_s:
            raise DriverError(
                f"platform: no mocap pose of the platform within {self.config.mocap_timeout_s} s"
            )
        pose = self.pose
        assert pose is not None
        self.follower.reset(pose.velocity)
        if self.t0_ns is None:
            self.t0_ns = self._now()
        self._last_step_ns = None

    def _on_deactivate(self) -> None:
        self.stop_thread()
        self.follower.reset()
        for _ in range(self.config.stop_repeats):
            self._send(STOP)

    # inputs ------------------------------------------------------------------------------
    def on_mocap(
        self,
        t_ns: int,
        position: np.ndarray,
        q_wxyz: np.ndarray,
        mono_ns: int | None = None,
    ) -> PlatformPose | None:
        """A mocap pose of the platform stamped ``t_ns`` (run time), received at local
        ``mono_ns`` (default now); returns the pose, or None if it is older than the newest."""
        position = np.asarray(position, dtype=float)
        mono = time.monotonic_ns() if mono_ns is None else int(mono_ns)
        with self._lock:
            if self._pose is not None and t_ns < self._pose.t_ns:
                return None  # out of order: keep the newer pose
            v = self._velocity.update(t_ns, position[0:2]).copy()
            pose = PlatformPose(int(t_ns), position, yaw_from_q_wxyz(q_wxyz), v, mono)
            self._pose = pose
        if self.on_pose is not None:
            self.on_pose(pose)
        return pose

    @property
    def pose(self) -> PlatformPose | None:
        with self._lock:
            return self._pose

    def pose_age_s(self) -> float:
        pose = self.pose
        return math.inf if pose is None else (time.monotonic_ns() - pose.mono_ns) / 1e9

    def stale_reason(self, now_ns: int) -> str | None:
        """Why the pose must not be used at bus time ``now_ns``, or None if it is fresh."""
        pose = self.pose
        if pose is None:
            return "no mocap pose yet"
        limit = self.config.mocap_timeout_s
        received_s = self.pose_age_s()
        # In a lockstep run time is bus time: a stall of the wall clock between receipt and
        # step says nothing about the pose (the stamp check below still applies).
        if received_s > limit and not self.lockstep:
            return f"mocap stale: last pose received {received_s:.3f} s ago"
        stamp_s = (int(now_ns) - pose.t_ns) / NS_PER_S
        if stamp_s > limit:
            return f"mocap stale: newest pose stamped {stamp_s:.3f} s before bus time"
        if stamp_s < -limit:
            return f"mocap pose stamped {-stamp_s:.3f} s after bus time (clocks disagree)"
        return None

    def set_reference(self, p_xy: np.ndarray, v_xy: np.ndarray) -> None:
        """Follow this point instead of the trajectory (until ``clear_reference``)."""
        self._reference = (np.asarray(p_xy, dtype=float), np.asarray(v_xy, dtype=float))

    def clear_reference(self) -> None:
        self._reference = None

    def reference(self, now_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """(p_ref, v_ref) in x-y at bus time ``now_ns``."""
        if self._reference is not None:
            return self._reference
        if self.trajectory is None or self.t0_ns is None:
            pose = self.pose
            hold = pose.position[0:2] if pose is not None else np.zeros(2)
            return hold, np.zeros(2)
        dt_ns = max(0, now_ns - self.t0_ns)
        offset = np.asarray(self.config.offset_xy, dtype=float)
        if self._table is not None:
            row = self._table.at(dt_ns)
            return row[R_ALPHA : R_ALPHA + 2] + offset, row[R_ALPHA_DOT : R_ALPHA_DOT + 2]
        sample = self.trajectory.sample(np.array([dt_ns / NS_PER_S]))
        return sample.pos[0, 0:2] + offset, sample.vel[0, 0:2]

    # cycle -------------------------------------------------------------------------------
    def _on_write(self, command: PlatformCommand) -> CycleStatus:
        """A speed command of the caller's (not the follower's), clipped to its limits."""
        vx, vy, wz = (float(c) for c in command)
        if not all(math.isfinite(c) for c in (vx, vy, wz)):
            self._send(STOP)
            return self._cycle(CycleStatus.REJECTED, f"non-finite command {command}: stopped")
        g = self.config.gains
        v = limit_norm(np.array([vx, vy]), g.max_speed)
        wz = min(max(wz, -g.max_yaw_rate), g.max_yaw_rate)
        sent = self._send(PlatformCommand(float(v[0]), float(v[1]), wz))
        return CycleStatus.OK if sent else CycleStatus.TIMEOUT

    def _on_read(self) -> CycleStatus:
        """The newest pose, judged at the run's time now: OK if fresh, STALE if not."""
        self.reading = PlatformReading(self.pose, self.last_command, self.last_error_xy.copy())
        stale = self.stale_reason(self._now())
        if stale is not None:
            return self._cycle(CycleStatus.STALE, stale)
        return CycleStatus.OK

    def step(self, now_ns: int | None = None) -> CycleStatus:
        """One follower cycle at run time ``now_ns``: the follower's command to the sink."""
        self.stepped_pose = None
        if self.state is not DriverState.ACTIVE:
            self.status.last_cycle = CycleStatus.REJECTED
            return CycleStatus.REJECTED
        now = self._now(now_ns)
        dt = 1.0 / self.config.rate_hz
        if self._last_step_ns is not None and now > self._last_step_ns:
            dt = min((now - self._last_step_ns) / NS_PER_S, 5.0 / self.config.rate_hz)
        self._last_step_ns = now
        pose = self.pose
        stale = self.stale_reason(now)
        if stale is not None or pose is None:
            self.follower.reset()
            self._send(STOP)
            self.status.detail = f"{stale}: stopped"
            self.status.last_cycle = CycleStatus.STALE
            return CycleStatus.STALE
        p_ref, v_ref = self.reference(now)
        cmd = PlatformCommand(
            *self.follower.command(dt, p_ref, v_ref, pose.position[0:2], pose.velocity, pose.yaw)
        )
        self.last_error_xy = p_ref - pose.position[0:2]
        if not all(math.isfinite(c) for c in cmd):
            self.follower.reset()
            self._send(STOP)
            self.status.detail = f"non-finite command {cmd} (reference {p_ref}, {v_ref}): stopped"
            self.status.last_cycle = CycleStatus.FAULT
            return CycleStatus.FAULT
        sent = self._send(cmd)
        self.stepped_pose = pose
        self.status.last_cycle = CycleStatus.OK if sent else CycleStatus.TIMEOUT
        return self.status.last_cycle

    def start_thread(self) -> PlatformDriver:
        """Run ``step()`` at ``rate_hz`` on the wall clock in a thread."""
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="platform-driver", daemon=True)
            self._thread.start()
        return self

    def stop_thread(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=timeout_s)
        self._thread = None

    # internals ---------------------------------------------------------------------------
    def _run(self) -> None:
        period = 1.0 / self.config.rate_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                self.step()
            except Exception as exc:  # stop the base rather than die silently
                self._fail(f"step: {exc}")
                return
            next_t += period
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def _now(self, now_ns: int | None = None) -> int:
        return int(now_ns) if now_ns is not None else int(self.clock_ns())

    def _send(self, cmd: PlatformCommand) -> bool:
        """Hand the command to the sink; without one (lockstep sim) the caller reads
        ``last_command``."""
        self.last_command = cmd
        if self.sink is None:
            return True
        try:
            self.sink(cmd)
        except Exception as exc:  # the link's error (the bus is down): a TIMEOUT cycle
            self.status.detail = f"{type(exc).__name__}: {exc}"
            return False
        return True
