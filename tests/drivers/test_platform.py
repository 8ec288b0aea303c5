"""The mobile-platform driver: its follower keeps the emulated platform under a moving x-y
reference over the real bus (Zenoh on loopback, through the platform node's adapter,
:class:`hil.bench.driver_node.PlatformAdapter`), and it commands zero speed on stale mocap."""

from __future__ import annotations

import contextlib
import math
import queue
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from numpy.typing import ArrayLike

from drivers.base import CycleStatus, DriverError, DriverState
from drivers.platform import (
    FollowerGains,
    PlatformCommand,
    PlatformDriver,
    PlatformDriverConfig,
    PlatformFollower,
)
from hil import frames
from hil.bench.driver_node import PlatformAdapter
from hil.bus import Bus, ClockSource, Received, Router, keys, msgs
from hil.emulator.platform import PlatformEmulator, PlatformModel
from hil.trajectory.base import TrajectorySample
from tests.support import until

NS = 1_000_000_000
MS = 1_000_000
T0 = 1_000 * NS  # bus time at which the follow starts


class Circle:
    """A quadrotor x-y reference going round a circle (z and l constant)."""

    def __init__(
        self, center: tuple[float, float] = (0.0, 0.0), radius: float = 0.6, period: float = 6.0
    ) -> None:
        self.c = np.array(center)
        self.r = radius
        self.w = 2.0 * math.pi / period

    @property
    def initial(self) -> np.ndarray:
        return self.sample(0.0).pos[0]

    @property
    def final(self) -> np.ndarray:
        return self.initial

    def settle_time(self, tol: float) -> float:
        return math.inf

    def sample(self, t: ArrayLike) -> TrajectorySample:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        r, w = self.r, self.w
        c, s = np.cos(w * t), np.sin(w * t)
        zero, one = np.zeros_like(t), np.ones_like(t)

        def axes(x: np.ndarray, y: np.ndarray, z: np.ndarray, l: np.ndarray) -> np.ndarray:
            return np.stack([x, y, z, l], axis=1)

        return TrajectorySample(
            pos=axes(self.c[0] + r * c, self.c[1] + r * s, 1.5 * one, 0.8 * one),
            vel=axes(-r * w * s, r * w * c, zero, zero),
            acc=axes(-r * w**2 * c, -r * w**2 * s, zero, zero),
            jerk=axes(r * w**3 * s, -r * w**3 * c, zero, zero),
            snap=axes(r * w**4 * c, r * w**4 * s, zero, zero),
        )


@pytest.fixture(scope="module")
def router() -> Iterator[Router]:
    with Router() as r:
        yield r


class Lockstep:
    """Emulator (owner of bus time) and driver on their own sessions; the test steps both and
    waits for every sample to arrive, so a run is the same every time."""

    def __init__(
        self,
        router: Router,
        gains: FollowerGains | None = None,
        start_xy: tuple[float, float] = (0.0, 0.0),
        trajectory: Any = None,
    ) -> None:
        self.emu_bus = Bus(
            router.client_config("emulator", clock=ClockSource.LOCKSTEP, clock_master=True)
        ).open()
        self.drv_bus = Bus(router.client_config("platform", clock=ClockSource.LOCKSTEP)).open()
        self.cmds = self.emu_bus.subscribe(keys.CMD_PLATFORM_VEL)
        self.emu_bus.subscribe(keys.STATE_PLATFORM)
        self.emu = PlatformEmulator(self.emu_bus, PlatformModel(x=start_xy[0], y=start_xy[1]))
        self.trajectory = trajectory if trajectory is not None else Circle()
        self.driver = PlatformDriver(
            PlatformDriverConfig(gains=gains or FollowerGains()),
            trajectory=self.trajectory,
            t0_ns=T0,
            clock_ns=self.drv_bus.now_ns,
            lockstep=True,
        )
        self.link = PlatformAdapter(self.driver, self.drv_bus)
        self.drv_bus.subscribe(keys.MOCAP_PLATFORM, self.link.feed)  # poses only: the test steps
        self.driver.configure()
        self.t = T0
        self.last_pose: Any = None
        self.tick(send=False)
        self.driver.activate()

    def tick(self, send: bool = True, freeze: bool = False) -> CycleStatus | None:
        """10 ms of bus time: clock, emulator step + mocap (or the frozen last frame again),
        and (if ``send``) one driver cycle whose Twist the emulator has before the next tick."""
        self.emu_bus.advance_clock(self.t)
        # the first clock sample after the driver's bus subscribed can find no route yet, as
        # the first frame can (below; a CI run under load lost one): send it again until seen
        for _ in range(10):
            if until(lambda: self.drv_bus.now_ns() == self.t, 0.5):
                break
            self.emu_bus.advance_clock(self.t)
        if freeze:
            self.emu_bus.publish(keys.MOCAP_PLATFORM, self.last_pose)
        else:
            self.emu.step_to(self.t)
            self.last_pose = msgs.pose_stamped(
                self.t, self.emu.model.position, frames.q_wxyz_from_yaw(self.emu.model.yaw)
            )
        assert until(lambda: self.drv_bus.now_ns() == self.t)
        if not freeze:
            # A subscription reaches the router asynchronously: a frame published right after
            # the driver subscribed can find no route yet (seen under CPU load). Send the same
            # frame again until it arrives; later frames find the route at once.
            for _ in range(10):
                if until(lambda: (p := self.driver.pose) is not None and p.t_ns == self.t, 0.5):
                    break
                self.emu_bus.publish(keys.MOCAP_PLATFORM, self.last_pose)
            else:
                raise AssertionError(f"the frame at {self.t} ns never reached the driver")
        status = None
        if send:
            n = self.cmds.delivered
            status = self.link.step()
            assert until(lambda: self.cmds.delivered > n)
        self.t += 10 * MS
        return status

    def error(self) -> float:
        """Distance of the emulated platform from the reference at the current bus time."""
        p_ref, _ = self.driver.reference(self.t - 10 * MS)
        return float(np.linalg.norm(p_ref - self.emu.model.position[0:2]))

    def last_cmd(self) -> tuple[float, float, float]:
        got = self.emu_bus.latest(keys.CMD_PLATFORM_VEL)
        assert got is not None
        return msgs.planar_of(got.msg)

    def close(self) -> None:
        self.driver.close()
        self.emu.close()
        self.drv_bus.close()
        self.emu_bus.close()


def follow(loop: Lockstep, seconds: float) -> np.ndarray:
    """(t - T0, error) at every 50 Hz driver cycle."""
    out = []
    for k in range(round(seconds / 0.01)):
        status = loop.tick(send=k % 2 == 0)
        if status is not None:
            assert status is CycleStatus.OK, loop.driver.status.detail
            out.append(((loop.t - T0) / NS, loop.error()))
    return np.array(out)


# follower ------------------------------------------------------------------------------------
def test_follower_keeps_the_platform_under_a_moving_reference(router: Router) -> None:
    """Circle of 0.6 m radius in 6 s (0.63 m/s, 0.66 m/s^2), the platform starting at rest at
    its centre, 0.6 m off the reference.

    Measured (lockstep, the same every run): the error falls from 0.6 m to 6 cm in 1.5 s,
    swings back to ~20 cm while the speed- and acceleration-limited command turns onto the
    circle, and settles by ~4.5 s at 4.3 cm. That steady error is the base's velocity lag
    (tau = 0.15 s) acting on the centripetal acceleration, which the feed-forward of the
    reference velocity does not cover: tau * a / |kp - tau w^2 + j (1 + kd) w| = 4.33 cm."""
    loop = Lockstep(router, start_xy=(0.0, 0.0))
    try:
        err = follow(loop, 8.0)
        assert err[0, 1] == pytest.approx(0.6, abs=0.02)
        assert err[(err[:, 0] > 1.0) & (err[:, 0] < 3.0), 1].max() < 0.3
        settled = err[err[:, 0] >= 5.0, 1]
        assert settled.max() < 0.05
        g, circle, tau = FollowerGains(), loop.trajectory, loop.emu.model.params.tau_s
        w, a = circle.w, circle.r * circle.w**2
        lag_error = tau * a / abs(complex(g.kp - tau * w**2, (1.0 + g.kd) * w))
        assert settled.mean() == pytest.approx(lag_error, abs=0.004)
        # the driver's own view through the mocap agrees with the truth
        assert float(np.linalg.norm(loop.driver.last_error_xy)) < 0.05
        state = loop.emu_bus.latest(keys.STATE_PLATFORM)
        assert state is not None and msgs.fixed_values(state.msg)[2] == pytest.approx(0.2)
    finally:
        loop.close()


def test_without_feedback_the_bound_above_fails(router: Router) -> None:
    loop = Lockstep(router, gains=FollowerGains(kp=0.0, kd=0.0), start_xy=(0.0, 0.0))
    try:
        err = follow(loop, 6.0)
        assert err[err[:, 0] >= 5.0, 1].min() > 0.3  # feed-forward alone keeps the offset
    finally:
        loop.close()


def test_follower_on_the_wall_clock_with_threads(router: Router) -> None:
    """Driver thread at 50 Hz and emulator thread at 500 Hz on the wall clock.

    Measured over the last second (after the start transient): median 4.5 cm (the lag error
    of the lockstep test), worst 5 to 7.5 cm on a host loaded to 3x its cores. The mocap
    timeout is raised to 0.3 s so that a stall of the test host does not stop the platform."""
    with Bus(router.client_config("emulator")) as emu_bus, Bus(router.client_config("pf")) as b:
        twists: queue.Queue[Received] = queue.Queue()
        emu_bus.subscribe(keys.CMD_PLATFORM_VEL, twists)
        emu = PlatformEmulator(emu_bus, PlatformModel(x=0.6, y=0.0)).start()
        config = PlatformDriverConfig(mocap_timeout_s=0.3)
        driver = PlatformDriver(config, trajectory=Circle(), clock_ns=b.now_ns)
        b.subscribe(keys.MOCAP_PLATFORM, PlatformAdapter(driver, b).feed)
        try:
            driver.configure()
            assert until(lambda: driver.pose_age_s() < 0.05)
            driver.activate()
            driver.start_thread()
            errors = []
            t_end = time.monotonic() + 4.5  # the start transient is over after ~3.5 s
            while time.monotonic() < t_end:
                time.sleep(0.02)
                if time.monotonic() > t_end - 1.0:
                    p_ref, _ = driver.reference(b.now_ns())
                    errors.append(float(np.linalg.norm(p_ref - emu.model.position[0:2])))
            assert driver.status.last_cycle is CycleStatus.OK
            # 4.3 cm of lag error plus the scheduling jitter of two threads
            assert np.median(errors) < 0.06 and max(errors) < 0.2, errors
        finally:
            driver.close()
            emu.close()
        assert driver.state is DriverState.UNCONFIGURED  # closed
        got = []
        with contextlib.suppress(queue.Empty):
            while True:
                got.append(msgs.planar_of(twists.get(timeout=0.3).msg))
        assert len(got) > 100 and got[-3:] == [(0.0, 0.0, 0.0)] * 3  # stopped on the way out


def test_follower_command_limits_and_body_frame() -> None:
    g = FollowerGains(kp=2.0, kd=0.0, max_speed=0.8, max_accel=1.2, yaw_ref=0.0)
    f = PlatformFollower(g)
    zero = np.zeros(2)
    v = f.world_command(0.02, np.array([10.0, 0.0]), zero, zero, zero)
    assert np.linalg.norm(v) == pytest.approx(1.2 * 0.02)  # acceleration limited
    for _ in range(200):
        v = f.world_command(0.02, np.array([10.0, 10.0]), zero, zero, zero)
    assert np.linalg.norm(v) == pytest.approx(0.8)  # speed limited
    f.reset(np.array([0.0, 0.5]))
    vx, vy, wz = f.command(0.02, zero, np.array([0.0, 0.5]), zero, zero, yaw=math.pi / 2)
    assert (vx, vy) == pytest.approx((0.5, 0.0))  # world +y is forward when facing +y
    assert wz == pytest.approx(-1.0)  # back to yaw_ref, at most max_yaw_rate
    with pytest.raises(ValueError, match="max_speed"):
        FollowerGains(max_speed=0.0)


def test_reference_sampled_a_block_at_a_time_is_the_same_bits() -> None:
    """The follower's reference from the table on the poses' grid (the bench's, 1 ms steps)
    equals the trajectory sampled at each time, on the grid and off it, and before t0."""
    from hil.scenario import load_scenario

    traj = load_scenario("exp2_landing").trajectory
    config = PlatformDriverConfig(offset_xy=(0.1, -0.2))
    tabled = PlatformDriver(config, trajectory=traj, t0_ns=T0, reference_step_ns=MS)
    sampled = PlatformDriver(config, trajectory=traj, t0_ns=T0)
    times = [T0 - 5 * MS, T0, T0 + 10 * MS, T0 + 999 * MS, T0 + 1000 * MS, T0 + 7_345 * MS]
    times += [T0 + 10 * MS + 1, T0 + 2_500_123_456]  # off the grid: sampled as asked
    for now_ns in times:
        p_t, v_t = tabled.reference(now_ns)
        p_s, v_s = sampled.reference(now_ns)
        assert p_t.tobytes() == p_s.tobytes() and v_t.tobytes() == v_s.tobytes(), now_ns
    assert np.any(tabled.reference(T0 + 7_345 * MS)[1] != 0.0)  # a moving reference


# stale mocap --------------------------------------------------------------------------------
def test_frozen_mocap_stream_commands_zero_speed(router: Router) -> None:
    """The mocap keeps arriving but repeats one old frame: fresh receipt, stale stamp."""
    loop = Lockstep(router, start_xy=(0.6, 0.0))
    try:
        follow(loop, 1.0)
        assert np.hypot(*loop.last_cmd()[0:2]) > 0.3
        frozen_at = loop.t - 10 * MS
        statuses = [
            (loop.t - frozen_at, loop.tick(send=k % 2 == 0, freeze=True)) for k in range(30)
        ]
        stepped = [(dt, s) for dt, s in statuses if s is not None]
        assert sum(dt <= 100 * MS for dt, _ in stepped) == 5  # 10, 30, ... 90 ms after
        assert all(s is CycleStatus.OK for dt, s in stepped if dt <= 100 * MS)
        assert all(s is CycleStatus.STALE for dt, s in stepped if dt > 100 * MS)
        assert loop.last_cmd() == (0.0, 0.0, 0.0)
        assert "stamped" in loop.driver.status.detail
        v_at_stop = np.hypot(*loop.emu.model.world_velocity)
        for _ in range(100):  # the platform itself stops under the zero command
            loop.emu.step_to(loop.t)
            loop.t += 10 * MS
        assert v_at_stop > 0.1 and np.hypot(*loop.emu.model.world_velocity) < 1e-3
    finally:
        loop.close()


def test_lockstep_cycles_judge_the_pose_by_bus_time_only(router: Router) -> None:
    """A stalled test host (wall clock) between receipt and cycle is not a stale pose."""
    loop = Lockstep(router, start_xy=(0.6, 0.0))
    try:
        follow(loop, 0.2)
        loop.tick(send=False)
        time.sleep(0.15)  # > mocap_timeout_s of wall time since the pose arrived
        assert loop.driver.pose_age_s() > loop.driver.config.mocap_timeout_s
        assert loop.link.step() is CycleStatus.OK
    finally:
        loop.close()


def test_mocap_stream_that_stops_commands_zero_speed(router: Router) -> None:
    with Bus(router.client_config("emulator")) as emu_bus, Bus(router.client_config("pf")) as b:
        twists: queue.Queue[Received] = queue.Queue()
        emu_bus.subscribe(keys.CMD_PLATFORM_VEL, twists)
        emu = PlatformEmulator(emu_bus, PlatformModel(x=0.0, y=0.0)).start()
        driver = PlatformDriver(trajectory=Circle(), clock_ns=b.now_ns)
        b.subscribe(keys.MOCAP_PLATFORM, PlatformAdapter(driver, b).feed)
        try:
            driver.configure()
            assert until(lambda: driver.pose_age_s() < 0.05)
            driver.activate()
            driver.start_thread()
            time.sleep(0.5)
            emu.stop()  # the mocap goes silent (the model is frozen with it)
            t_stop = time.monotonic()
            assert until(lambda: driver.status.last_cycle is CycleStatus.STALE, 2.0)
            t_stale = time.monotonic() - t_stop
            assert "mocap stale" in driver.status.detail  # by receipt or by stamp age
            while not twists.empty():
                twists.get_nowait()
            for _ in range(5):  # and keeps sending zero while it stays stale
                assert msgs.planar_of(twists.get(timeout=1.0).msg) == (0.0, 0.0, 0.0)
            # 0.1 s timeout + one 20 ms cycle + scheduling (not early: the lockstep test)
            assert t_stale < 0.5, t_stale
        finally:
            driver.close()
            emu.close()


def _pose(t_ns: int, xy: tuple[float, float] = (0.0, 0.0)) -> tuple[int, np.ndarray, np.ndarray]:
    """(stamp, position, q_wxyz) of a platform pose, as ``on_mocap`` takes them."""
    return t_ns, np.array([xy[0], xy[1], 0.2]), np.array([1.0, 0.0, 0.0, 0.0])


def test_without_a_bus_stale_and_future_stamps_stop_the_platform() -> None:
    driver = PlatformDriver(trajectory=Circle())
    driver.configure()
    with pytest.raises(DriverError, match="no mocap pose"):
        driver.activate()
    assert driver.state is DriverState.ERROR
    driver = PlatformDriver(trajectory=Circle(), t0_ns=T0)
    driver.configure()
    driver.on_mocap(*_pose(T0))
    driver.activate()
    assert driver.step(T0 + 20 * MS) is CycleStatus.OK and driver.last_command != (0, 0, 0)
    assert driver.step(T0 + 150 * MS) is CycleStatus.STALE  # stamp 0.15 s old
    assert driver.last_command == (0.0, 0.0, 0.0)
    driver.on_mocap(*_pose(T0 + 400 * MS))
    assert driver.step(T0 + 200 * MS) is CycleStatus.STALE  # from 0.2 s in the future
    assert "clocks disagree" in driver.status.detail and driver.last_command == (0.0, 0.0, 0.0)
    driver.on_mocap(*_pose(T0 + 300 * MS, (5.0, 5.0)))  # older than the pose it has: ignored
    assert driver.pose is not None and driver.pose.t_ns == T0 + 400 * MS
    assert driver.pose.position[0] == 0.0
    assert driver.step(T0 + 420 * MS) is CycleStatus.OK


def test_non_finite_command_is_never_sent() -> None:
    class Broken(Circle):
        def sample(self, t: ArrayLike) -> TrajectorySample:
            s = super().sample(t)
            s.pos[:, 0] = np.nan
            return s

    driver = PlatformDriver(trajectory=Broken(), t0_ns=T0)
    driver.configure()
    driver.on_mocap(*_pose(T0))
    driver.activate()
    assert driver.step(T0 + 20 * MS) is CycleStatus.FAULT
    assert driver.last_command == (0.0, 0.0, 0.0) and "non-finite" in driver.status.detail


def test_deactivate_sends_zero_and_inactive_steps_are_refused(router: Router) -> None:
    with Bus(router.client_config("emu")) as emu_bus, Bus(router.client_config("pf")) as b:
        twists: queue.Queue[Received] = queue.Queue()
        emu_bus.subscribe(keys.CMD_PLATFORM_VEL, twists)
        time.sleep(0.1)  # the subscription reaches the router
        driver = PlatformDriver(PlatformDriverConfig(stop_repeats=3), clock_ns=b.now_ns)
        b.subscribe(keys.MOCAP_PLATFORM, PlatformAdapter(driver, b).feed)
        driver.configure()
        assert driver.step() is CycleStatus.REJECTED
        b.publish(keys.MOCAP_PLATFORM, msgs.pose_stamped(b.now_ns(), [1.0, 2.0, 0.2]))
        assert until(lambda: driver.pose_age_s() < 0.05)
        driver.activate()
        driver.set_reference(np.array([1.5, 2.0]), np.zeros(2))
        assert driver.step() is CycleStatus.OK
        assert msgs.planar_of(twists.get(timeout=2.0).msg)[0] > 0.0
        assert driver.write(PlatformCommand(5.0, 0.0, 0.0)) is CycleStatus.OK  # clipped
        assert msgs.planar_of(twists.get(timeout=2.0).msg)[0] == pytest.approx(0.8)
        driver.close()
        got = [msgs.planar_of(twists.get(timeout=2.0).msg) for _ in range(3)]
        assert got == [(0.0, 0.0, 0.0)] * 3
        assert driver.step() is CycleStatus.REJECTED
