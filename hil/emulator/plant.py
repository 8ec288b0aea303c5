"""The plant emulator: the model of :mod:`hil.model` in place of the vehicle, winch, magnet,
platform and motion capture, hosting the device stand-ins (DESIGN.md §3, §6).

Per 1 ms plant step: the PX4 stand-in (:mod:`hil.emulator.px4`) turns the setpoints it received
over MAVLink into thrust and body torque (with a real PX4, ``px4_sim_link``: its motor outputs
over PX4's simulator link, :mod:`hil.emulator.px4_hitl`, in real time only); the emulated MX-64
(:mod:`hil.emulator.dynamixel`) turns its Goal Current into the cable force f_l against the
plant's tension; the electromagnet (:mod:`hil.emulator.electromagnet`) holds or lets go by the
relay line; the platform model (:mod:`hil.emulator.platform`) follows ``cmd_vel``; the plant
integrates one RK4 step. Motion capture frames (quadrotor and platform 6-DOF, payload marker) go
out at ``mocap.rate_hz`` with the configured latency, per-frame jitter and network delay (in
capture order), noise and dropout.

Two clocks:

* **lockstep**: the emulator owns bus time (``hil/clock``). At every controller tick it publishes
  the frames and waits until each driver in ``acks`` has answered that frame (its state message
  stamped with the frame's time, published after its command reached the device), then steps the
  plant to the next tick. A driver that does not answer within ``ack_timeout_s`` (wall) is
  recorded as late and the plant goes on with the device's last command, as it would in real
  time. Deterministic up to the relay's asynchronous release.
* **realtime**: 1 kHz on the wall clock; input is handled as it arrives (select on the UDP
  socket and the pseudo-terminal between steps). The latency of each PX4 setpoint from the
  publication of the frame it answers, and the steps that started later than one period after
  their deadline, are measured.

Before the flight (``preflight``) the plant is held still at the scenario's start state (as on a
test stand) while the drivers configure and activate against the stand-ins in real time; the
flight starts when every process in ``ready`` beats with state ``active``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import select
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hil.bus import Bus, keys, msgs
from hil.bus.codec import message_class
from hil.emulator.dynamixel import MODE_CURRENT, EmulatedMX64, MeasuredWinch, WinchParams
from hil.emulator.electromagnet import Electromagnet, ElectromagnetParams
from hil.emulator.platform import PlatformModel, PlatformParams
from hil.emulator.px4 import Px4Standin, Px4StandinConfig, SetpointRecord
from hil.emulator.px4_hitl import Px4SimLink, SimLinkConfig
from hil.emulator.qtm import QtmStandin, QtmStandinConfig
from hil.emulator.winch_coupling import coupled_winch_force
from hil.frames import q_wxyz_from_yaw
from hil.model import dynamics as dyn
from hil.model.disturbances import pack_gusts, pack_impulses
from hil.model.state import (
    C_F,
    C_FL,
    C_TAU,
    COMMAND_SIZE,
    IL,
    IL_DOT,
    IP_PAYLOAD,
    IQW,
    IX,
    IY,
    P_PAYLOAD,
    P_QUAD,
    PAYLOAD_FREE,
    PAYLOAD_MODE,
)
from hil.model.winch import MX64_WINCH
from hil.recording.cdr import NS_PER_S
from hil.scenario.loader import Scenario, SensorSettings
from hil.sim.flight import FlightMonitor, RunStatus, truth_row
from hil.sim.reference import start_state
from hil.sim.sensors import frame_delays

RELAY_PIN = 17
# The relay's wiring (the profile's [relay] wiring, drivers.relay.RelayWiring): the level its IN
# line takes when nobody drives it (the driver's process died, the Pi lost power): LOW keeps the
# magnet energized, HIGH (the module's pull-up) opens the relay and drops the payload.
RELAY_UNDRIVEN_LEVEL = {"hold_when_undriven": False, "release_when_undriven": True}
RELAY_HEARTBEAT_LOSS_S = 1.0  # no beat (or RelayState) from the relay driver this long: undriven
WINCH_SUBSTEPS = 4
LOCKSTEP_T0_NS = NS_PER_S  # bus time of flight t = 0 in lockstep runs
# The truth (for the recorder) goes out this many steps after the frame it belongs to, so that
# it does not queue in front of the frame on its way to the controller.
TRUTH_DELAY_STEPS = 2
SPIN_S = 0.0003
# Preflight: how long the plant stays held once every driver is active (the motors' spin-up after
# arming, many motor time constants)
PREFLIGHT_SETTLE_S = 0.5
IDENTITY_Q = np.array([1.0, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class MocapOptions:
    """The emulated Qualisys feed.

    A frame's delay from capture to publication is ``latency_s + network_latency_s`` plus
    uniform parts on ``[0, jitter_s]`` and ``[0, network_jitter_s]`` drawn per frame (the
    simulator's model, :func:`hil.sim.sensors.frame_delays`, from a generator of its own seeded
    by ``seed``, so the noise and dropout draws stay those of a feed without them), rounded to
    plant steps; frames go out at frame instants only (the lockstep controller takes the frame
    stamped at its tick), so a delay counts in whole frame periods, rounded down, as
    ``latency_s`` alone always has. Frames go out in capture order: one never overtakes an
    earlier one (several due at one instant go out together, in order, with that stamp).
    """

    rate_hz: float = 100.0  # a multiple of the controller rate, at most 300 Hz
    latency_s: float = 0.0  # capture to publication (rounded to plant steps)
    noise_std_m: float = 0.0  # white noise on every marker position
    dropout: float = 0.0  # probability that a frame is lost
    seed: int = 0
    jitter_s: float = 0.0  # random extra delay per frame, uniform on [0, jitter_s]
    network_latency_s: float = 0.0  # the hop to the onboard computer: fixed part
    network_jitter_s: float = 0.0  # and random part per frame, uniform on [0, network_jitter_s]

    def __post_init__(self) -> None:
        if not 0.0 < self.rate_hz <= 300.0:
            raise ValueError(f"mocap rate_hz: must be in (0, 300], got {self.rate_hz}")
        if not 0.0 <= self.latency_s <= 0.1:
            raise ValueError(f"mocap latency_s: must be in [0, 0.1], got {self.latency_s}")
        if not self.noise_std_m >= 0.0 or not 0.0 <= self.dropout < 1.0:
            raise ValueError("mocap: noise_std_m must be >= 0 and dropout in [0, 1)")
        for name in ("jitter_s", "network_latency_s", "network_jitter_s"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"mocap {name}: must be >= 0, got {getattr(self, name)}")
        total = self.latency_s + self.jitter_s + self.network_latency_s + self.network_jitter_s
        if not total < 1.0:
            raise ValueError(
                "mocap: latency_s + jitter_s + network_latency_s + network_jitter_s must be "
                f"< 1 s, got {total:g} s"
            )

    @classmethod
    def of_sensor(cls, sensor: SensorSettings, seed: int) -> MocapOptions:
        """The feed of a scenario's motion-capture model (its ``[sensor]`` table): rate,
        latency, noise, lost frames, jitter and the network hop; ``seed`` the scenario's."""
        return cls(
            rate_hz=sensor.rate_hz,
            latency_s=sensor.latency_s,
            noise_std_m=sensor.noise_std_m,
            dropout=sensor.dropout,
            seed=seed,
            jitter_s=sensor.jitter_s,
            network_latency_s=sensor.network_latency_s,
            network_jitter_s=sensor.network_jitter_s,
        )


@dataclass(frozen=True)
class EmulatorFaults:
    """Faults injected at flight times (s); None: off."""

    mocap_blackout: tuple[float, float] | None = None  # (start, duration): no frames
    px4_link_cut_at: float | None = None  # every datagram towards the vehicle is lost from then
    winch_overload_at: float | None = None  # the servo latches its overload error


# Bench winch: the gear-train friction of the plant's winch model (hil.model.winch, a choice
# given there). The stand-in's own defaults (0.03 N m Coulomb, 0.01 N m s/rad viscous) are 2 N and
# 44 N s/m on the cable at r = 15 mm, far more than the 0.168 kg payload's weight, which no
# flight of the paper shows.
# the values the emulated servo takes from a scenario's [winch] table
SHARED_WINCH_VALUES = (
    "torque_constant",
    "spool_radius",
    "inertia",
    "viscous_friction",
    "coulomb_friction",
    "stall_current",
    "no_load_speed",
)
BENCH_WINCH = WinchParams(
    coulomb_friction=MX64_WINCH.coulomb_friction, viscous_friction=MX64_WINCH.viscous_friction
)


@dataclass
class Timing:
    """Real-time measurements of one run."""

    latencies_s: list[float] = field(default_factory=list)  # frame publication -> setpoint in
    steps: int = 0
    misses: int = 0  # steps that started more than one period after their deadline
    step_cost_ns: list[int] = field(default_factory=list)  # CPU of each plant step (wall)
    lateness_ns: list[int] = field(default_factory=list)  # start of each step after its deadline

    def summary(self) -> dict[str, float]:
        lat = np.asarray(self.latencies_s) * 1e3
        cost = np.asarray(self.step_cost_ns) / 1e3
        late = np.asarray(self.lateness_ns) / 1e6
        missed = late > 1.0
        # a stall shows as a run of consecutive misses: count the runs
        stalls = int(np.count_nonzero(missed[1:] & ~missed[:-1]) + (missed[:1].sum()))
        pct = (lambda q: float(np.percentile(lat, q))) if lat.size else (lambda q: math.nan)
        return {
            "latency_p50_ms": pct(50),
            "latency_p99_ms": pct(99),
            "latency_max_ms": float(lat.max()) if lat.size else math.nan,
            "samples": float(lat.size),
            "steps": float(self.steps),
            "deadline_miss_ratio": self.misses / self.steps if self.steps else math.nan,
            "step_cost_mean_us": float(np.mean(cost)) if cost.size else math.nan,
            "step_cost_p99_us": float(np.percentile(cost, 99)) if cost.size else math.nan,
            "lateness_p99_ms": float(np.percentile(late, 99)) if late.size else math.nan,
            "lateness_max_ms": float(late.max()) if late.size else math.nan,
            "stalls": float(stalls),
        }


class RelayLine:
    """The relay's IN line as the emulated magnet reads it (the ``state`` and ``function`` of a
    gpiozero pin, and ``pin()`` of a pin factory, which :class:`Electromagnet` uses).

    Driven, at the level the relay driver reports, while its process shows signs of life
    (``beat``: its heartbeat, its RelayState); undriven once it has been silent for
    ``timeout_s`` (the process was killed or stopped: gpiozero releases its pins at exit; the Pi
    lost power), and then the magnet takes the wiring's ``undriven_level``. Before the driver's
    first sign of life the line is held LOW (the operator's hold). ``on_undriven`` is called
    when the line becomes undriven, from the magnet's read (the plant step).
    """

    def __init__(self, timeout_s: float, on_undriven: Callable[[], None]) -> None:
        self.state = False  # LOW: relay closed, payload held
        self.timeout_s = timeout_s
        self.on_undriven = on_undriven
        self._last_beat: float | None = None
        self._undriven = False

    def pin(self, spec: object) -> RelayLine:
        return self

    def beat(self, _received: object = None) -> None:
        self._last_beat = time.monotonic()

    @property
    def function(self) -> str:
        beat = self._last_beat
        undriven = beat is not None and time.monotonic() - beat > self.timeout_s
        if undriven and not self._undriven:
            self.on_undriven()
        self._undriven = undriven
        return "input" if undriven else "output"


class PlantEmulator:
    """The emulated plant and its devices on one bus session (see the module docstring).

    ``relay_wiring`` (:data:`RELAY_UNDRIVEN_LEVEL`): what the magnet does once the relay
    driver's process is gone (:class:`RelayLine`).
    """

    def __init__(
        self,
        scenario: Scenario,
        bus: Bus,
        *,
        lockstep: bool = True,
        mocap: MocapOptions | None = None,
        faults: EmulatorFaults | None = None,
        winch: WinchParams = BENCH_WINCH,
        acks: tuple[str, ...] = ("px4", "winch", "platform"),
        ready: tuple[str, ...] = ("px4", "winch", "relay", "platform", "controller"),
        ack_timeout_s: float = 0.5,
        dxl_id: int = 1,
        px4_sim_link: str = "",
        qtm_port: int | None = None,
        real_winch: bool = False,
        relay_wiring: str = "hold_when_undriven",
    ) -> None:
        self.scenario = scenario
        self.bus = bus
        self.lockstep = lockstep
        self.mocap = mocap or MocapOptions()
        self.faults = faults or EmulatorFaults()
        self.acks = acks
        self.ready = ready
        self.ack_timeout_s = ack_timeout_s
        sim = scenario.sim
        self.h = 1.0 / sim.plant_hz
        self.steps_per_tick = round(sim.plant_hz / sim.control_hz)
        self.steps_per_frame = round(sim.plant_hz / self.mocap.rate_hz)
        if self.steps_per_tick % self.steps_per_frame:
            raise ValueError(
                f"mocap rate {self.mocap.rate_hz} Hz must be a multiple of the controller rate "
                f"{sim.control_hz} Hz"
            )
        self.latency_steps = round(self.mocap.latency_s / self.h)
        self.n_steps = round(scenario.duration_s * sim.plant_hz)
        self.rng = np.random.default_rng(self.mocap.seed)
        # each frame's delay in plant steps (all latency_steps without jitter and network)
        m = self.mocap
        delays = frame_delays(
            self.n_steps // self.steps_per_frame + 2, m.latency_s, m.jitter_s,
            m.network_latency_s, m.network_jitter_s,
            rng=np.random.default_rng(np.random.SeedSequence(m.seed, spawn_key=(1,))),
        )  # fmt: skip
        self.frame_delay_steps = np.rint(delays / self.h).astype(np.int64)

        self.x = start_state(scenario)
        self.p = scenario.plant.to_array()
        self.env = np.zeros(dyn.E_SIZE)
        # The emulated servo computes its own force (its current loop, limits and friction);
        # with a scenario's winch model on, the plant adds the winch's inertia to the cable axis.
        self.env[dyn.E_WINCH_SOURCE] = dyn.WINCH_FORCE_GIVEN
        if scenario.plant.winch.enabled:  # the stand-in's servo is the scenario's winch
            w = scenario.plant.winch
            winch = dataclasses.replace(winch, **{k: getattr(w, k) for k in SHARED_WINCH_VALUES})
        self.env[dyn.E_GROUND_Z] = scenario.ground_z
        self.impulses = pack_impulses(scenario.impulses)
        self.gusts = pack_gusts(scenario.gusts)
        self.wind = np.asarray(scenario.wind, dtype=float)
        self.cmd = np.zeros(COMMAND_SIZE)
        self.tension = scenario.plant.m * scenario.plant.g

        # The vehicle: the PX4 stand-in, or a real PX4 flying the plant over its simulator link
        self.px4: Px4Standin | Px4SimLink
        if px4_sim_link:
            if lockstep:
                raise ValueError(
                    "emulator: a real PX4 runs on its own clock; its simulator link "
                    f"({px4_sim_link}) is served in real time only (fly --realtime)"
                )
            if self.faults.px4_link_cut_at is not None:
                raise ValueError(
                    "emulator: px4_link_cut_at cuts the stand-in's offboard link; with a real "
                    "PX4 that link does not pass through the emulator"
                )
            self.px4 = Px4SimLink(
                SimLinkConfig(url=px4_sim_link), scenario.plant, scenario.px4, scenario.rotors
            )
            self.px4.on_event = self.event
        else:
            config = Px4StandinConfig(heartbeat_hz=2.0)
            self.px4 = Px4Standin(config, scenario.plant, scenario.px4, scenario.rotors)
            self.px4.on_setpoint = self._on_setpoint
        # The winch: the emulated MX-64 on a pseudo-terminal, or a real servo whose measured
        # torque drives the emulated spool (its driver's state on the bus)
        self.servo: EmulatedMX64 | MeasuredWinch
        if real_winch:
            if lockstep:
                raise ValueError(
                    "emulator: a real winch servo runs on its own clock; fly --realtime"
                )
            if self.faults.winch_overload_at is not None:
                raise ValueError("emulator: winch_overload_at injects into the emulated servo")
            self.servo = MeasuredWinch(winch, l0=float(self.x[IL]))
        else:
            self.servo = EmulatedMX64(dxl_id=dxl_id, params=winch, l0=float(self.x[IL]))
        # The mocap frames: on the bus, or served as Qualisys QTM's real-time stream (port 0: a
        # free one) for the mocap driver, which puts them on the bus
        self.qtm: QtmStandin | None = None
        if qtm_port is not None:
            if lockstep:
                raise ValueError(
                    "emulator: frames through the QTM stand-in and the mocap driver are served "
                    "in real time only (the lockstep clock would overtake them; fly --realtime)"
                )
            qtm = QtmStandinConfig(port=qtm_port, frequency_hz=self.mocap.rate_hz)
            self.qtm = QtmStandin(qtm).start()
        if relay_wiring not in RELAY_UNDRIVEN_LEVEL:
            raise ValueError(
                f"emulator: relay_wiring must be one of {', '.join(RELAY_UNDRIVEN_LEVEL)}, "
                f"got {relay_wiring!r}"
            )
        self.relay_wiring = relay_wiring
        self._relay_warned = False
        self._relay_line = RelayLine(RELAY_HEARTBEAT_LOSS_S, self._on_relay_undriven)
        self.magnet = Electromagnet(
            ElectromagnetParams(pin=RELAY_PIN, undriven_level=RELAY_UNDRIVEN_LEVEL[relay_wiring]),
            pin_factory=self._relay_line,
        )
        pf = scenario.platform
        self.platform: PlatformModel | None = None
        if pf.enabled:
            self.env[dyn.E_PLAT_HALF] = 0.5 * pf.size[0]
            self.env[dyn.E_PLAT_HALF + 1] = 0.5 * pf.size[1]
            x0 = self.x[IX : IY + 1] if pf.follow_trajectory else np.asarray(pf.position[0:2])
            self.platform = PlatformModel(
                PlatformParams(height=pf.height), x=float(x0[0]), y=float(x0[1])
            )

        self._captures: deque[tuple[np.ndarray, np.ndarray, np.ndarray, float]] = deque()
        self._plat_captures: deque[np.ndarray | None] = deque()
        self._due: deque[int] = deque()  # the frame instant each capture goes out at
        self._n_captured = 0
        self._streaming = False  # a frame has come due (from then on the truth goes every frame)
        self._truth: deque[tuple[int, str, object]] = deque()  # (due step, key, message)
        self._preflight_end = 0.0
        self._idle_s = 0.0
        self._frame_mono: dict[int, int] = {}  # stamp (ms) -> monotonic ns of publication
        self.timing = Timing()
        self.late: dict[str, int] = {}  # frames each driver did not answer in time
        self._behind: set[str] = set()  # drivers that missed the last frame
        self.frames_sent = 0
        self.t0_ns = 0  # bus time of flight t = 0
        self.step_index = 0
        self.done = False
        self.status = "preflight"  # then "flying", then a RunStatus value
        self.winch_saturated_steps = 0  # plant steps with the servo's current at its limit
        self.monitor = FlightMonitor()  # events from step flags, the stop decision (hil.sim.flight)
        # the reference position at every controller tick, for the divergence check
        t_ticks = np.arange(self.n_steps // self.steps_per_tick + 2) * (
            self.steps_per_tick * self.h
        )
        self._alpha_d = scenario.trajectory.sample(t_ticks).pos[:, 0:3].copy()
        self._faults_applied: set[str] = set()
        self._should_stop: Callable[[], bool] = lambda: False
        bus.subscribe(keys.STATE_RELAY, self._on_relay)
        bus.subscribe(keys.heartbeat("relay"), self._relay_line.beat)  # the line is driven
        if isinstance(self.servo, MeasuredWinch):
            bus.subscribe(keys.STATE_WINCH, self._on_winch_state)
        bus.subscribe(keys.CMD_PLATFORM_VEL)
        # An answer's arrival (on a Zenoh thread) writes a byte here, which wakes the lockstep
        # loop's select(): it sleeps until an answer or a device packet comes, without polling.
        self._answer_r, self._answer_w = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
        if lockstep:  # the drivers' answers to each frame
            for key in (keys.STATE_PX4, keys.STATE_WINCH, keys.STATE_PLATFORM):
                bus.subscribe(key, self._on_answer)
        self._heartbeats = bus.subscribe(keys.HEARTBEAT_ALL)  # closed after the preflight
        bus.subscribe(keys.EVENTS, self._on_event)
        self.aborted = False

    def _on_event(self, received: object) -> None:
        if received.msg.kind == "abort":  # type: ignore[attr-defined]
            self.aborted = True  # nobody commands any more: stop waiting for answers

    # --- endpoints the drivers need -------------------------------------------------------
    def endpoints(self) -> dict[str, str]:
        """Where the drivers find the stand-ins (``px4_url`` empty: the PX4 is real and its
        simulator link is at ``px4_sim_link``)."""
        if isinstance(self.px4, Px4SimLink):
            px4 = {"px4_url": "", "px4_sim_link": self.px4.url}
        else:
            px4 = {"px4_url": f"udpout:127.0.0.1:{self.px4.port}"}
        qtm = {"qtm_port": str(self.qtm.port)} if self.qtm is not None else {}
        return {**px4, **qtm, "winch_port": self.servo.port_path}

    def close(self) -> None:
        for fd in (self._answer_r, self._answer_w):
            with contextlib.suppress(OSError):  # closed already
                os.close(fd)
        self.px4.close()
        self.servo.close()
        if self.qtm is not None:
            self.qtm.stop()

    # --- inputs ---------------------------------------------------------------------------
    def _on_relay(self, received: object) -> None:
        msg = received.msg  # type: ignore[attr-defined]
        self._relay_line.state = not bool(msg.energized)  # active-low line: closed = LOW
        self._relay_line.beat()
        if self.relay_wiring == "release_when_undriven" and not self._relay_warned:
            self._relay_warned = True
            self.event(
                "relay_wiring",
                "warning: relay wiring release_when_undriven: if the relay driver's process "
                "dies or its Pi loses power, the relay opens and the payload drops",
            )

    def _on_relay_undriven(self) -> None:
        """The relay driver went silent: its line is undriven, the wiring decides."""
        if self.relay_wiring == "release_when_undriven":
            what = "the relay opens (the module's pull-up): the magnet lets go"
        else:
            what = "the magnet stays energized: the payload stays held"
        self.event(
            "relay_undriven",
            f"no sign of life from the relay driver for {RELAY_HEARTBEAT_LOSS_S:g} s: its "
            f"line is undriven; wiring {self.relay_wiring}: {what}",
        )

    def _on_winch_state(self, received: object) -> None:
        msg = received.msg  # type: ignore[attr-defined]
        names = list(msg.name)
        torque = None
        if keys.WINCH_MOTOR_JOINT in names and len(msg.effort) == len(names):
            torque = float(msg.effort[names.index(keys.WINCH_MOTOR_JOINT)])
        assert isinstance(self.servo, MeasuredWinch)
        self.servo.on_state(torque)

    def _on_setpoint(self, record: SetpointRecord) -> None:
        if self.lockstep:
            return
        sent = self._frame_mono.pop(record.time_boot_ms, None)
        if sent is not None:
            self.timing.latencies_s.append((time.monotonic_ns() - sent) / NS_PER_S)

    def _on_answer(self, _received: object) -> None:
        with contextlib.suppress(BlockingIOError):  # a byte is already waiting: enough
            os.write(self._answer_w, b"\0")

    def poll_devices(self, timeout_s: float = 0.0, until_answer: bool = False) -> None:
        """Handle what the drivers sent (MAVLink and Protocol 2.0), waiting up to timeout_s
        (``until_answer``: or until a driver's answer arrives on the bus)."""
        px4_fd, servo_fd = self.px4.fileno(), self.servo.fileno()
        fds = [px4_fd] if servo_fd is None else [px4_fd, servo_fd]
        if until_answer:
            fds.append(self._answer_r)
        try:
            ready = select.select(fds, [], [], max(0.0, timeout_s))[0]
        except (OSError, ValueError):
            ready = list(fds)
        if self._answer_r in ready:
            with contextlib.suppress(BlockingIOError):
                os.read(self._answer_r, 4096)  # drained before the answers are looked at
        if px4_fd in ready:
            self.px4.poll()
        deadline = self.servo.next_deadline()
        if servo_fd in ready or (deadline is not None and deadline <= time.monotonic()):
            self.servo.poll()

    def ready_processes(self) -> list[str]:
        """The processes of ``ready`` that beat with state ``active``."""
        beats = self.bus.latest_matching(keys.HEARTBEAT_ALL)
        out = []
        for key, received in beats.items():
            if received.age_s() < 1.0 and received.msg.state == "active":
                out.append(keys.process_of(key))
        return [p for p in self.ready if p in out]

    # --- time -----------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Flight time (s)."""
        return self.step_index * self.h

    def t_ns(self, step: int | None = None) -> int:
        k = self.step_index if step is None else step
        return self.t0_ns + round(k * self.h * NS_PER_S)

    def _vehicle_time(self) -> float:
        """The PX4 stand-in's clock: real time before the flight, then flight time after it."""
        return self._preflight_end + self.t

    # --- the flight -----------------------------------------------------------------------
    def warm_up(self) -> None:
        """Load the compiled plant kernels now, not in the middle of the first step."""
        x = self.x.copy()
        dyn.advance(
            x, self.cmd, self.p, self.env, self.h, 1, 0.0, self.impulses, self.gusts, self.wind
        )

    def preflight(self, timeout_s: float = 60.0) -> None:
        """Hold the plant while the drivers come up; return when every ``ready`` one is active."""
        self.warm_up()
        self.bus.declare_publishers(
            keys.MOCAP_QUADROTOR,
            keys.MOCAP_PAYLOAD,
            keys.MOCAP_PLATFORM,
            keys.TRUTH_STATE,
            keys.TRUTH_PLATFORM,
            keys.EVENTS,
        )
        # The first sample on a key costs milliseconds (Zenoh computes its route): send the
        # held start state once now, not in the flight's first steps.
        self._publish_truth(self.bus.now_ns())
        self._flush_truth(everything=True)
        start = time.monotonic()
        next_frame = start
        ready_since: float | None = None
        while True:
            now = time.monotonic()
            self.px4.step(now - start, self.x)
            self.servo.set_cable_state(float(self.x[IL]), 0.0)
            self.servo.poll()
            if now >= next_frame:
                self._publish_bodies(self.bus.now_ns(), self.x[P_QUAD], self.x[P_PAYLOAD])
                next_frame = now + 0.02
            if set(self.ready_processes()) == set(self.ready):
                # Every driver is active: the vehicle has just been armed, its motors are still
                # spinning up. Hold the plant until they have settled on the hover command,
                # else the flight's first steps depend on how soon the last driver came up.
                if ready_since is None:
                    ready_since = now
                if now - ready_since >= PREFLIGHT_SETTLE_S:
                    break
            else:
                ready_since = None
            if now - start > timeout_s:
                missing = sorted(set(self.ready) - set(self.ready_processes()))
                beats = {
                    keys.process_of(k): f"{r.msg.state} {r.age_s():.1f} s ago"
                    for k, r in self.bus.latest_matching(keys.HEARTBEAT_ALL).items()
                }
                raise TimeoutError(
                    f"emulator: not active after {timeout_s:.0f} s: {missing} (heartbeats: {beats})"
                )
            self.poll_devices(0.002)
        self._preflight_end = time.monotonic() - start
        if self.lockstep:  # preflight traffic is stamped 0; the flight starts at LOCKSTEP_T0_NS
            self.t0_ns = LOCKSTEP_T0_NS  # the first frame's hil/clock message moves bus time there
        else:
            self.t0_ns = self.bus.now_ns()
        self.status = "flying"
        self._heartbeats.close()  # only the preflight needs them (fewer callbacks in flight)
        # stamped t0 itself: t = 0 of every process (the recording's, the controller's), so
        # that the frames' times, t0 + k h, are on the plant's step grid in real time too
        self.event(
            "flight_start",
            f"{'lockstep' if self.lockstep else 'realtime'} flight starts",
            t_ns=self.t0_ns,
        )

    def run(self, should_stop: Callable[[], bool] | None = None) -> None:
        """Fly the scenario's duration (after :meth:`preflight`); ``should_stop`` (checked every
        step) ends the flight early with status ``interrupted``."""
        self._should_stop = should_stop or (lambda: False)
        if self.lockstep:
            self._run_lockstep()
        else:
            self._run_realtime()
        self._flush_truth(everything=True)
        if not self.done and self.step_index < self.n_steps:
            self.done = True
            self.status = RunStatus.INTERRUPTED.value
            self.event(
                "stop",
                f"{self.status}: stopped at {self.t:.3f} s, the bench is shutting down",
            )
        if not self.done:
            self.done = True
            self.status = RunStatus.COMPLETE.value
            self.event("flight_end", f"ran {self.t:g} s")

    def _run_lockstep(self) -> None:
        paced_from: tuple[float, float] | None = None  # (wall, flight time) of the abort
        while self.step_index < self.n_steps and not self.done and not self._should_stop():
            k = self.step_index
            if k % self.steps_per_frame == 0:
                since_ns = time.monotonic_ns()  # answers older than the frame do not count
                sent = self._frame()
                self.bus.advance_clock(self.t_ns())  # after the frame: the controller's tick
                if k % self.steps_per_tick == 0 and not self.aborted:
                    # PX4 and winch answer the controller's command, which comes every tick;
                    # the platform answers frames only
                    acks = [a for a in self.acks if sent or a != "platform"]
                    self._wait_acks(self.t_ns(), since_ns, acks)
                elif self.aborted:
                    # Nobody commands any more; the devices act on their own clocks (PX4's
                    # failsafe, the winch's hold), so the plant goes on in real time.
                    if paced_from is None:
                        paced_from = (time.monotonic(), self.t)
                    due = paced_from[0] + (self.t - paced_from[1])
                    while (left := due - time.monotonic()) > 0.0:
                        self.poll_devices(left)
            self._physics_step()

    def _run_realtime(self) -> None:
        period_ns = round(self.h * NS_PER_S)
        start = time.monotonic_ns()
        while self.step_index < self.n_steps and not self.done and not self._should_stop():
            k = self.step_index
            due = start + k * period_ns
            now = time.monotonic_ns()
            # Sleep in select() until SPIN_S before the step is due, then poll without
            # blocking: a wake-up from select() on a virtual machine comes late by up to
            # milliseconds, a spinning loop is on time.
            while now < due:
                self.poll_devices(max(0.0, (due - now) / NS_PER_S - SPIN_S))
                now = time.monotonic_ns()
            self.timing.steps += 1
            self.timing.lateness_ns.append(now - due)
            if now - due > period_ns:
                self.timing.misses += 1
            if k % self.steps_per_frame == 0:
                self._frame()
            self.poll_devices()
            self._physics_step()
            self.timing.step_cost_ns.append(time.monotonic_ns() - now)

    def _wait_acks(self, t_ns: int, since_ns: int, acks: list[str]) -> None:
        """Wait for the drivers' answers to the frame at ``t_ns``.

        A driver that missed the previous frame is waited for one controller period only: while
        it is busy with something on its own clock (a servo reboot, a hold settling), the plant
        goes on in real time instead of freezing under it.
        """
        period_s = self.steps_per_tick * self.h
        busy = any(a in self._behind for a in acks)
        deadline = time.monotonic() + (period_s if busy else self.ack_timeout_s)
        keys_of = {
            "px4": keys.STATE_PX4,
            "winch": keys.STATE_WINCH,
            "platform": keys.STATE_PLATFORM,
        }
        pending = [a for a in acks if a in keys_of]
        while pending:
            # sleep until an answer, a device packet, the servo's next due reply or the deadline
            now = time.monotonic()
            wake = deadline
            servo_due = self.servo.next_deadline()
            if servo_due is not None:
                wake = min(wake, servo_due)
            self.poll_devices(wake - now, until_answer=True)
            pending = [a for a in pending if not self._answered(keys_of[a], t_ns, since_ns)]
            if pending and time.monotonic() > deadline:
                for a in pending:
                    self.late[a] = self.late.get(a, 0) + 1
                    if a not in self._behind:
                        self._behind.add(a)
                        last = self.bus.latest(keys_of[a])
                        seen = "nothing"
                        if last is not None:
                            stamp_s = (msgs.stamp_ns(last.msg) - self.t0_ns) / 1e9
                            seen = f"answer to {stamp_s:.3f} s, {last.age_s():.2f} s ago"
                        self.event(
                            "driver_late",
                            f"{a} did not answer the frame at {self.t:.3f} s (last: {seen}); "
                            "the plant runs in real time until it does",
                        )
                break
        for a in acks:
            if a not in pending and a in self._behind:
                self._behind.discard(a)
                self.event("driver_back", f"{a} answers frames again at {self.t:.3f} s")
        self.poll_devices()

    def _answered(self, key: str, t_ns: int, since_ns: int) -> bool:
        received = self.bus.latest(key)
        return (
            received is not None
            and received.mono_ns >= since_ns
            and msgs.stamp_ns(received.msg) >= t_ns
        )

    def _physics_step(self) -> None:
        self._flush_truth()
        t = self.t
        self._apply_faults(t)
        f, tau = self.px4.step(self._vehicle_time(), self.x, receive=False)
        self.cmd[C_F] = f
        self.cmd[C_TAU : C_TAU + 3] = tau
        if self.platform is not None:
            cmd = self._platform_command()
            self.platform.step(self.h, cmd)
            self.env[dyn.E_PLAT : dyn.E_PLAT + 3] = self.platform.position
            self.env[dyn.E_PLAT_V : dyn.E_PLAT_V + 2] = self.platform.world_velocity
        t_ns = self.t_ns()
        if self.x[PAYLOAD_MODE] == 0.0 and not self.magnet.update(t_ns):
            self.x[PAYLOAD_MODE] = PAYLOAD_FREE
            p_pay = tuple(self.x[IP_PAYLOAD : IP_PAYLOAD + 3])
            self.event("release", "the electromagnet let go", p_pay)
        # The servo's position hold is stiff (~65 kN/m on the cable): its force is coupled to the
        # plant every WINCH_SUBSTEPS-th of a step, which keeps that coupling stable.
        n_sub = 1 if self.servo.operating_mode == MODE_CURRENT else WINCH_SUBSTEPS
        hs = self.h / n_sub
        flags = 0
        td = np.zeros(dyn.TD_SIZE)
        for i in range(n_sub):
            self.servo.set_cable_state(float(self.x[IL]), float(self.x[IL_DOT]))
            self.cmd[C_FL] = self._winch_force(hs)
            step_flags, self.tension, step_td = dyn.advance(
                self.x,
                self.cmd,
                self.p,
                self.env,
                hs,
                1,
                t + i * hs,
                self.impulses,
                self.gusts,
                self.wind,
            )
            if step_flags & (dyn.FLAG_TOUCHDOWN_PLATFORM | dyn.FLAG_TOUCHDOWN_GROUND):
                td = np.array(step_td)
            flags |= int(step_flags)
        self.step_index += 1
        self._flag_events(int(flags), td)

    def _winch_force(self, hs: float) -> float:
        """The winch's force on l (f_l) for the next ``hs`` of plant time; the emulated servo is
        coupled implicitly (:mod:`hil.emulator.winch_coupling`) and its supply limit reported."""
        servo = self.servo
        tension = max(0.0, self.tension)
        if not isinstance(servo, EmulatedMX64) or self.x[PAYLOAD_MODE] != 0.0:
            return servo.step(hs, tension, max_substep_s=hs).f_l
        out = coupled_winch_force(servo, self.x, self.cmd, self.p, self.env, hs, tension)
        if out.saturated:
            self.winch_saturated_steps += 1
            if self.winch_saturated_steps == 1:
                p = servo.params
                l_dot = float(self.x[IL_DOT])
                self.event(
                    "winch_limit",
                    f"the winch servo at its supply limit: {out.current:+.2f} A at l_dot "
                    f"{l_dot:+.3f} m/s (no-load {p.no_load_speed * p.spool_radius:.3f} m/s)",
                    (out.current, l_dot),
                )
        return out.f_l

    def _platform_command(self) -> tuple[float, float, float] | None:
        assert self.platform is not None
        received = self.bus.latest(keys.CMD_PLATFORM_VEL)
        if received is None:
            return None
        # In lockstep the platform driver answered this frame after sending its command (and a
        # Twist has no stamp): the command is current whatever the wall clock says, unless the
        # driver stopped answering. In real time, an old command means a dead driver.
        in_step = self.lockstep and "platform" not in self._behind and not self.aborted
        if not in_step and received.age_s() > self.platform.params.cmd_timeout_s:
            return None
        return msgs.planar_of(received.msg)

    def _flag_events(self, flags: int, td: np.ndarray) -> None:
        """Events of the step just taken and the stop decision: the flight core's."""
        alpha_d = self._alpha_d[min(self.step_index // self.steps_per_tick, len(self._alpha_d) - 1)]
        events, stop = self.monitor.after_step(self.t, self.x, flags, self.tension, td, alpha_d)
        for e in events:
            self.event(e.kind, e.detail, e.values)
        if stop is not None:
            self.done = True
            self.status = stop[0].value

    def _apply_faults(self, t: float) -> None:
        f = self.faults
        if (
            f.px4_link_cut_at is not None
            and t >= f.px4_link_cut_at
            and "px4" not in self._faults_applied
        ):
            self._faults_applied.add("px4")
            self.px4.faults.drop_input = True
            self.event("fault", "injected: the link towards the vehicle is cut")
        servo = self.servo
        if not isinstance(servo, EmulatedMX64):
            return  # a real servo: nothing to inject (refused at construction)
        if (
            f.winch_overload_at is not None
            and t >= f.winch_overload_at
            and "winch" not in self._faults_applied
        ):
            self._faults_applied.add("winch")
            with servo.lock:
                servo.faults.overload = True
            self.event("fault", "injected: the winch servo reports overload")
        elif "winch" in self._faults_applied and servo.faults.overload:
            # a transient overload (a snag): once latched, the load is gone again, so the
            # servo holds after the driver's reboot
            with servo.lock:
                if servo.hardware_error:
                    servo.faults.overload = False

    # --- output ---------------------------------------------------------------------------
    def _frame(self) -> bool:
        """Capture the markers now, publish the frames due now; False if none went out."""
        quad = self.x[P_QUAD].copy()
        pay = self.x[IP_PAYLOAD : IP_PAYLOAD + 3].copy()
        if self.mocap.noise_std_m:
            quad += self.rng.normal(0.0, self.mocap.noise_std_m, 3)
            pay += self.rng.normal(0.0, self.mocap.noise_std_m, 3)
        plat = self.platform.position.copy() if self.platform is not None else None
        yaw = self.platform.yaw if self.platform is not None else 0.0
        self._captures.append((quad, pay, self.x[IQW : IQW + 4].copy(), yaw))
        self._plat_captures.append(plat)
        # this capture's frame instant: its delay in whole frames, not before the one ahead
        k = self._n_captured
        self._n_captured += 1
        delay = self.latency_steps
        if k < self.frame_delay_steps.shape[0]:
            delay = int(self.frame_delay_steps[k])
        due = k + delay // self.steps_per_frame
        if self._due and due < self._due[-1]:
            due = self._due[-1]
        self._due.append(due)
        frames = []
        while self._due and self._due[0] <= k:
            self._due.popleft()
            frames.append((self._captures.popleft(), self._plat_captures.popleft()))
        if not frames and not self._streaming:
            return False
        self._streaming = True
        t_ns = self.t_ns()
        blackout = self.faults.mocap_blackout
        if blackout is not None and blackout[0] <= self.t < blackout[0] + blackout[1]:
            if "blackout" not in self._faults_applied:
                self._faults_applied.add("blackout")
                self.event("fault", f"injected: motion capture stops for {blackout[1]:g} s")
            self._publish_truth(t_ns)
            return False
        sent = False
        for frame, plat_frame in frames:
            if self.mocap.dropout and self.rng.random() < self.mocap.dropout:
                continue
            quad, pay, q_wxyz, yaw = frame
            self._frame_mono[int(t_ns // 1_000_000) & 0xFFFFFFFF] = time.monotonic_ns()
            if len(self._frame_mono) > 1000:
                self._frame_mono.pop(next(iter(self._frame_mono)))
            self._publish_bodies(t_ns, quad, pay, q_wxyz, plat_frame, yaw)
            self.frames_sent += 1
            sent = True
        self._publish_truth(t_ns)  # goes out TRUTH_DELAY_STEPS later
        return sent

    def _publish_bodies(
        self,
        t_ns: int,
        quad: np.ndarray,
        pay: np.ndarray,
        q_wxyz: np.ndarray | None = None,
        plat: np.ndarray | None = None,
        yaw: float = 0.0,
    ) -> None:
        q = self.x[IQW : IQW + 4] if q_wxyz is None else q_wxyz
        if plat is None and self.platform is not None:
            plat = self.platform.position
        if self.qtm is not None:  # the payload marker as a 6D body with identity rotation
            plat_pose = None if plat is None else (plat, q_wxyz_from_yaw(yaw))
            bodies = {"quadrotor": (quad, q), "payload": (pay, IDENTITY_Q), "platform": plat_pose}
            self.qtm.publish_frame(t_ns // 1000, bodies)
            return
        self.bus.publish(keys.MOCAP_QUADROTOR, msgs.pose_stamped(t_ns, quad, q))
        self.bus.publish(keys.MOCAP_PAYLOAD, msgs.pose_stamped(t_ns, pay))
        if plat is not None:
            self.bus.publish(
                keys.MOCAP_PLATFORM, msgs.pose_stamped(t_ns, plat, q_wxyz_from_yaw(yaw))
            )

    def _publish_truth(self, t_ns: int) -> None:
        row = truth_row(self.x, self.tension)
        due = self.step_index + TRUTH_DELAY_STEPS
        self._truth.append((due, keys.TRUTH_STATE, msgs.fixed(keys.PLANT_STATE, t_ns, row)))
        if self.platform is not None:
            v = self.platform.world_velocity
            pos = self.platform.position
            values = (pos[0], pos[1], pos[2], v[0], v[1])
            platform = msgs.fixed(keys.PLATFORM_STATE, t_ns, values)
            self._truth.append((due, keys.TRUTH_PLATFORM, platform))

    def _flush_truth(self, everything: bool = False) -> None:
        """Publish the truth messages whose step has come (all of them with ``everything``)."""
        while self._truth and (everything or self._truth[0][0] <= self.step_index):
            _, key, msg = self._truth.popleft()
            self.bus.publish(key, msg)

    def event(
        self, kind: str, detail: str = "", values: tuple[float, ...] = (), t_ns: int | None = None
    ) -> None:
        """Publish an Event stamped on the flight clock: the plant's time in lockstep (the bus
        clock), the bus's wall clock in real time (every other process stamps its events with
        it, so a cause is never stamped after its effect because the plant's step count lags
        the wall by a late step); or at ``t_ns`` (bus time, not later than now)."""
        cls = message_class(keys.EVENT)
        flying = self.status != "preflight"
        if t_ns is None:
            t_ns = self.t_ns() if flying and self.lockstep else self.bus.now_ns()
        msg = cls(
            stamp=msgs.time_msg(t_ns),
            kind=kind,
            detail=detail,
            values=np.asarray(values, dtype=np.float64),
        )
        self.bus.publish(keys.EVENTS, msg)

    def idle(self, seconds: float) -> None:
        """Serve the devices in real time with the plant held (after the flight, for shutdown)."""
        start = time.monotonic()
        t_vehicle = self._vehicle_time() + self._idle_s
        while (elapsed := time.monotonic() - start) < seconds:
            self.px4.step(t_vehicle + elapsed, self.x)
            self.poll_devices(0.002)
        self._idle_s += elapsed
