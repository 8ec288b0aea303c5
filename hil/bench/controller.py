"""The controller process of the bench: the scenario's controller on motion-capture frames, the
release trigger (Algorithm 1 through the relay's two-step protocol) and the safety monitor.

It is the same :class:`hil.control.Controller` as in ``hil sim``, fed as ``hil sim --sensor``
feeds it: q from the quadrotor and payload markers (:func:`hil.frames.q_from_markers`), qdot
from the first-order filtered difference (:class:`hil.sim.sensors.RateFilter`); attitude from
the quadrotor's 6-DOF body and body rates from the difference of successive attitudes
(:func:`hil.frames.body_rate_between`; the bench's choice: the Qualisys body stands in for the
autopilot's estimate, which the paper's hardware used).

Ticks: in lockstep, every ``hil/clock`` message at a controller instant (the emulator publishes
the frame first, then the clock); in real time, the arrival of the payload marker of a frame.
Each tick publishes ``hil/cmd/px4`` (ControlInput), ``hil/cmd/winch`` (JointState effort = f_l),
the reference and the adaptive estimates, all stamped with the frame's bus time.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from typing import Any

import numpy as np

from hil.bench.common import MOCAP_ABORT_S, MOCAP_HOLD_S, publish_event
from hil.bus import Bus, Received, keys, msgs
from hil.control import laws
from hil.frames import body_rate_between, q_from_markers
from hil.model.state import ITHX, ITHY, MEASUREMENT, P_QUAD, R_ALPHA, THETA
from hil.recording.cdr import NS_PER_S
from hil.scenario.loader import Scenario
from hil.sim.flight import DIVERGENCE_ERROR_M, SWING_LIMIT_RAD
from hil.sim.reference import ReferenceTable
from hil.sim.release import release_condition
from hil.sim.sensors import RateFilter
from hil.sim.simulator import make_controller

LOCKSTEP_SILENCE_S = 2.0  # lockstep: no hil/clock this long (wall) aborts
# Lockstep: how long (wall) a tick waits for its frame. The emulator publishes the frame before
# the clock, but each subscription's callback runs on its own thread, so the clock can be handled
# first (it was, in ~25 % of the ticks); a tick without frame is a dropped frame. No frame at all
# (a blackout, a dropout) costs this wait once per tick.
LOCKSTEP_FRAME_WAIT_S = 0.02
GEOFENCE_M = 1.5  # |xi - xi_d| beyond this on any axis aborts the flight


class BenchController:
    """One flight's controller on the bus (see the module docstring)."""

    def __init__(
        self, scenario: Scenario, bus: Bus, *, lockstep: bool, controller: str | None = None
    ) -> None:
        self.scenario = scenario
        self.bus = bus
        self.lockstep = lockstep
        self.ctrl = make_controller(scenario, controller)
        self.q_filter = RateFilter(scenario.sensor.rate_filter_s, 6)  # q from the markers
        self.period_ns = round(NS_PER_S / scenario.sim.control_hz)
        # every tick's time is on the plant's step grid (the emulator's stamps)
        step_ns = round(NS_PER_S / scenario.sim.plant_hz)
        self.refs = ReferenceTable(scenario.trajectory, step_ns)
        self.t0_ns: int | None = None  # from the emulator's flight_start event
        self.state = "inactive"
        self.finished = False
        self.aborted: str | None = None
        self._lock = threading.Lock()
        self._frame_complete = threading.Condition(self._lock)  # a frame has both markers
        self._preflight_lock = threading.Lock()  # flight_start against the hover stream
        self._frames: dict[int, dict[str, Any]] = {}
        self._last_frame_t: float | None = None
        self._last_frame_mono = time.monotonic()
        self._q_prev: tuple[float, np.ndarray] | None = None
        self._out = np.zeros(8)
        self._stale_reported = False
        self._release_armed_at: float | None = None
        self._release_sent = False
        self.released = False
        self._v_pay = RateFilter(scenario.sensor.rate_filter_s, 3)  # payload marker velocity
        self._v_plat = RateFilter(scenario.sensor.rate_filter_s, 3)  # platform body velocity
        p = scenario.plant
        self._hover = np.array([(p.M + p.m) * p.g, 0.0, 0.0, 0.0, -p.m * p.g, 0.0, 0.0, 0.0])
        self.ticks = 0
        self.frames_used = 0
        self._last_clock_mono = time.monotonic()
        self._last_ref = np.zeros(12)
        self._pending_release: tuple[float, np.ndarray, np.ndarray, Any] | None = None
        self._deferred: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self.wake = threading.Event()  # set when a tick left something in _deferred
        self.tick_cost_ns: list[int] = []  # wall time from frame to commands out
        self.frame_age_ns: list[int] = []  # real time: publication of the frame to its tick
        self._warm_up()
        self.flying = False  # set by the emulator's flight_start event

    def _warm_up(self) -> None:
        """Load the compiled control law now (the first call takes ~0.5 s), then start clean."""
        from hil.sim.reference import start_state

        x = start_state(self.scenario)
        self.ctrl.update(x[MEASUREMENT].copy(), self.refs.at(0))
        self.ctrl.reset()

    def start(self) -> None:
        bus = self.bus
        bus.declare_publishers(
            keys.CMD_PX4, keys.CMD_WINCH, keys.CTRL_REFERENCE, keys.CTRL_ESTIMATES, keys.EVENTS
        )
        bus.subscribe(keys.STATE_RELAY)
        bus.subscribe(keys.EVENTS, self._on_event)
        for key in (keys.MOCAP_QUADROTOR, keys.MOCAP_PAYLOAD, keys.MOCAP_PLATFORM):
            bus.subscribe(key, self._on_body)
        if self.lockstep:
            bus.subscribe(keys.CLOCK, self._on_clock)
        self.state = "active"

    def close(self) -> None:
        self.state = "inactive"

    # --- inputs ---------------------------------------------------------------------------
    def _on_event(self, received: Received) -> None:
        kind = received.msg.kind
        if kind == "flight_start":
            with self._preflight_lock:  # after a hover command in progress has gone out
                self.t0_ns = msgs.stamp_ns(received.msg)
                self._last_clock_mono = time.monotonic()
                self.flying = True
        elif kind == "flight_end" or (kind == "stop" and received.msg.detail):
            self.finished = True
        elif kind == "px4_fault":
            self.abort(f"PX4: {received.msg.detail}")
        elif kind == "winch_fault":
            self.abort(f"winch: {received.msg.detail}")

    def _on_body(self, received: Received) -> None:
        t_ns = msgs.stamp_ns(received.msg)
        name = received.key.rsplit("/", 1)[-1]
        with self._lock:
            frame = self._frames.setdefault(t_ns, {})
            frame[name] = msgs.pose_of(received.msg)
            if len(self._frames) > 50:
                self._frames.pop(min(self._frames))
            complete = "quadrotor" in frame and "payload" in frame and name != "platform"
            if complete:
                self._frame_complete.notify_all()
        # real time: the tick runs on whichever marker of the pair arrives second (the two keys
        # are delivered by separate Zenoh callbacks, in either order)
        if not self.lockstep and complete:
            self.tick(t_ns)

    def _on_clock(self, received: Received) -> None:
        self._last_clock_mono = time.monotonic()
        t_ns = msgs.stamp_ns(received.msg)
        if t_ns % self.period_ns == 0:
            if self.flying:  # the frame at t_ns was sent before this clock: wait for it
                with self._frame_complete:
                    self._frame_complete.wait_for(
                        lambda: {"quadrotor", "payload"} <= self._frames.get(t_ns, {}).keys(),
                        timeout=LOCKSTEP_FRAME_WAIT_S,
                    )
            self.tick(t_ns)

    # --- one controller tick --------------------------------------------------------------
    def tick(self, t_ns: int) -> None:
        if self.aborted is not None or not self.flying or self.t0_ns is None:
            return
        with self._lock:
            frame = self._frames.pop(t_ns, None)
            for old in [k for k in self._frames if k < t_ns]:
                self._frames.pop(old)
        t = (t_ns - self.t0_ns) / NS_PER_S
        if t < 0.0:
            return
        self.ticks += 1
        started = time.perf_counter_ns()
        if not self.lockstep:  # bus time is the wall clock: the frame's age on arrival
            self.frame_age_ns.append(time.time_ns() - t_ns)
        ref = self.refs.at(t_ns - self.t0_ns)
        if frame is not None and "quadrotor" in frame and "payload" in frame:
            self.frames_used += 1
            out = self._control(t, frame, ref)
        else:
            out = self._without_frame(t, ref)
        if out is None:
            return
        self._publish(t_ns, t, out)
        self.tick_cost_ns.append(time.perf_counter_ns() - started)
        if self._pending_release is not None:
            t_f, y, p_pay, platform = self._pending_release
            self._pending_release = None
            if platform is None:  # real time: the platform body of this frame may come later
                latest = self.bus.latest(keys.MOCAP_PLATFORM)
                platform = msgs.pose_of(latest.msg) if latest is not None else None
            self._release_logic(t_f, y, p_pay, platform)

    def _control(self, t: float, frame: dict[str, Any], ref: np.ndarray) -> np.ndarray | None:
        p_quad, q_wxyz = frame["quadrotor"]
        p_pay, _ = frame["payload"]
        if self._last_frame_t is not None and t - self._last_frame_t >= MOCAP_HOLD_S:
            self.q_filter = RateFilter(self.scenario.sensor.rate_filter_s, 6)
            self._q_prev = None
            publish_event(
                self.bus, "mocap_back", f"frames again after {t - self._last_frame_t:.2f} s"
            )
            self._stale_reported = False
        self.q_filter.update(t, q_from_markers(p_quad, p_pay))
        omega = np.zeros(3)
        if self._q_prev is not None and t > self._q_prev[0]:
            omega = body_rate_between(self._q_prev[1], q_wxyz, t - self._q_prev[0])
        self._q_prev = (t, q_wxyz)
        self._last_frame_t = t
        self._last_frame_mono = time.monotonic()
        assert self.q_filter.value is not None
        y = np.concatenate([self.q_filter.value, self.q_filter.rate, q_wxyz, omega])
        self._last_ref = ref
        if not self.released:
            swing = max(abs(y[ITHX]), abs(y[ITHY]))
            if swing > SWING_LIMIT_RAD:
                self.abort(f"swing {math.degrees(swing):.0f} deg beyond the limit")
                return None
        err = np.abs(y[P_QUAD] - ref[R_ALPHA : R_ALPHA + 3])
        if np.max(err) > min(GEOFENCE_M, DIVERGENCE_ERROR_M):
            self.abort(f"geofence: tracking error {np.max(err):.2f} m")
            return None
        out = np.asarray(self.ctrl.update(y, ref), dtype=float)
        self._pending_release = (t, y, p_pay, frame.get("platform"))  # after the commands
        return out

    def _without_frame(self, t: float, ref: np.ndarray) -> np.ndarray | None:
        """The command at ``t`` without a frame (``ref``: the reference at ``t``)."""
        self._last_ref = ref
        gap = t if self._last_frame_t is None else t - self._last_frame_t
        if gap < MOCAP_HOLD_S:
            return self._out.copy()  # a dropped frame: hold the last command
        if gap < MOCAP_ABORT_S:
            if not self._stale_reported:
                self._stale_reported = True
                publish_event(
                    self.bus, "mocap_stale", "no frames: hover thrust, zero rates, winch hold"
                )
            return self._hover.copy()
        self.abort(f"no motion capture for {gap:.2f} s")
        return None

    def _release_logic(
        self, t: float, y: np.ndarray, p_pay: np.ndarray, platform: tuple[np.ndarray, Any] | None
    ) -> None:
        rel = self.scenario.release
        v_pay = self._v_pay.update(t, p_pay)
        if platform is None or not rel.enabled or self.released:
            return
        p_plat = platform[0]
        v_plat = self._v_plat.update(t, p_plat)
        relay = self.bus.latest(keys.STATE_RELAY)
        if relay is not None and self._release_sent and not relay.msg.energized:
            self.released = True
            self.ctrl.release()
            publish_event(self.bus, "release_seen", "the relay reports open", tuple(p_pay))
            return
        if relay is None or t < rel.earliest_s:
            return
        if self._release_armed_at is not None:
            if relay.msg.armed and not self._release_sent:
                self.bus.publish(keys.CMD_RELEASE, msgs.bool_msg(True))
                self._release_sent = True
            elif t - self._release_armed_at > 1.0:
                self._release_armed_at = None  # the arm did not take: try again
                self._release_sent = False
            return
        v_rel = v_pay - np.array([v_plat[0], v_plat[1], v_plat[2]])
        if release_condition(p_pay, p_plat, self.scenario.platform.size, rel, y[THETA], v_rel):
            self.bus.publish(
                keys.CMD_RELEASE_ARM, msgs.release_arm(self.bus.now_ns(), relay.msg.challenge)
            )
            self._release_armed_at = t
            publish_event(
                self.bus, "release_trigger", "Algorithm 1 condition met", (*p_pay, *p_plat)
            )

    # --- output ---------------------------------------------------------------------------
    def _publish(self, t_ns: int, t: float, out: np.ndarray) -> None:
        self._out = out
        bus = self.bus
        bus.publish(keys.CMD_PX4, msgs.fixed(keys.CONTROL_INPUT, t_ns, out[0:8]))
        bus.publish(keys.CMD_WINCH, msgs.joint_state(t_ns, ["winch"], effort=[float(out[4])]))
        # What only the recorder reads goes out after the commands: in real time from the
        # node's main thread (below the bus threads), so that it does not delay them.
        for_recorder = (
            (keys.CTRL_REFERENCE, msgs.fixed(keys.REFERENCE, t_ns, self._last_ref)),
            (
                keys.CTRL_ESTIMATES,
                msgs.fixed(keys.ADAPTIVE_ESTIMATES, t_ns, self.ctrl.state[laws.S_ESTIMATES]),
            ),
        )
        for item in for_recorder:
            self._deferred.put(item)
        if self.lockstep:
            self.flush_deferred()
        else:
            self.wake.set()

    def flush_deferred(self) -> None:
        """Publish what the ticks left for the recorder (the reference and the estimates)."""
        while True:
            try:
                key, msg = self._deferred.get_nowait()
            except queue.Empty:
                return
            self.bus.publish(key, msg)

    def watch(self) -> None:
        """Called at ~50 Hz: before the flight, stream the hover command (the drivers activate
        on it and their command watchdogs stay fed); in real time, the stale-mocap reactions."""
        if self.aborted is not None:
            return
        with self._preflight_lock:
            # Under the lock: a hover command must not go out after flight_start, stamped with
            # the flight's bus time (in lockstep the emulator would take it as the answer to the
            # first frame and fly the first tick on it).
            if not self.flying:
                self._out = self._hover.copy()
                self._publish(self.bus.now_ns(), 0.0, self._out)
                return
        if self.lockstep:  # bus time stopped: the emulator is gone
            silent = time.monotonic() - self._last_clock_mono
            if silent > LOCKSTEP_SILENCE_S:
                self.abort(f"no bus time from the emulator for {silent:.1f} s")
            return
        if self.t0_ns is None:
            return
        if self._last_frame_t is None:
            return
        if self._last_frame_t >= self.scenario.duration_s - MOCAP_HOLD_S:
            # the flight's last frames: the frames end with the flight, and its flight_end may
            # come later than MOCAP_HOLD_S on a loaded machine (not a stale stream)
            return
        gap = time.monotonic() - self._last_frame_mono
        if gap >= MOCAP_HOLD_S:
            t_ns = self.bus.now_ns()
            t = self._last_frame_t + gap
            out = self._without_frame(t, self.refs.at(round(t * NS_PER_S)))
            if out is not None:
                self._publish(t_ns, (t_ns - self.t0_ns) / NS_PER_S, out)

    def abort(self, reason: str) -> None:
        """Stop commanding: PX4's offboard-loss failsafe takes over, the winch driver holds."""
        if self.aborted is None:
            self.aborted = reason
            self.state = "aborted"
            publish_event(self.bus, "abort", reason)
