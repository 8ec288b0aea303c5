"""``hil bench``: fly a scenario over the bus with every part in its own OS process.

The runner opens the run's Zenoh router on loopback (or joins ``--connect``), records the bus
(:mod:`hil.bench.recorder`), starts the emulator, then the drivers and the controller
(:mod:`hil.bench.nodes`), waits for the end of the flight and shuts everything down in the
order that keeps the bench safe: controller first, then the drivers (each reaches its safe
state), then the emulator, then the router. Ctrl-C does the same.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.bench.profile import BenchProfile, check_security, check_supported, insecure_endpoint
from hil.bench.realtime import cpu_wakeup_latency, pinned_for_run
from hil.bench.supervision import (
    Interrupted,
    check_connect_reachable,
    check_listen_free,
    child_environment,
    interrupt_on_signals,
    signals_deferred,
)
from hil.bus import Bus, BusConfig, ClockSource, keys
from hil.bus.config import free_tcp_port, loopback_endpoint
from hil.bus.roles import ROLES
from hil.bus.security import BusSecurity, SecurityError
from hil.errors import UserError
from hil.recording.messages import Event
from hil.recording.paths import recording_path
from hil.scenario.loader import Scenario, load_scenario, resolve_scenario_path
from hil.sim.flight import RunStatus, landing_line, landing_summary

DRIVER_ROLES = ("px4", "winch", "relay", "platform", "mocap")
KILL_GRACE_S = 4.0  # after the emulator is killed: longer than the PX4 driver's link timeout
# Ordered shutdown: how long each stage may take after its SIGINT before SIGTERM, then SIGKILL.
STOP_CONTROLLER_S = 1.0
STOP_DRIVERS_S = 2.0
STOP_EMULATOR_S = 1.0
STOP_ESCALATE_S = 0.5
# One worker thread per Zenoh runtime (the default is one per core for each of several runtimes):
# measured on 2 cores, 100 samples/s cost a subscriber 1.8 % CPU instead of 3.1 % and the router
# 7 % instead of 12 %, and the bench's seven processes share those two cores.
ZENOH_RUNTIME = (
    "(app: (worker_threads: 1), acc: (worker_threads: 1), tx: (worker_threads: 1), "
    "rx: (worker_threads: 1), net: (worker_threads: 1))"
)


class BenchError(RuntimeError):
    """The bench could not run; the message names the process and what it printed."""


class BenchSetupError(BenchError, UserError):
    """The run's set-up cannot work (an endpoint, an output path): found before anything flies."""


@dataclass
class BenchOptions:
    lockstep: bool = True
    controller: str | None = None
    out: Path | None = None  # recording path (default: logs/NAME_CTRL_bench[_k].mcap)
    force: bool = False  # replace an existing ``out``
    faults: dict[str, Any] = field(default_factory=dict)  # hil.emulator.plant.EmulatorFaults
    mocap: dict[str, Any] = field(default_factory=dict)  # hil.emulator.plant.MocapOptions
    profile: BenchProfile = field(default_factory=BenchProfile)
    kill_emulator_at_s: float | None = None  # fault test: SIGKILL the emulator mid-flight
    timeout_s: float | None = None  # wall limit (default: 120 s + 4 x the duration)
    realtime_priority: bool = True  # real time: SCHED_FIFO where the OS permits (nodes.py)
    insecure: bool = False  # accept plain links beyond loopback (an event in the recording)


class Process:
    """One child: ``python -m hil.bench.nodes ROLE ...`` with its output in the run directory."""

    def __init__(self, role: str, argv: list[str], run_dir: Path) -> None:
        self.role = role
        self.log_path = run_dir / f"{role}.log"
        self._log = open(self.log_path, "wb")  # noqa: SIM115 - closed in wait()
        env = dict(os.environ, PYTHONUNBUFFERED="1", **child_environment())
        env.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME)
        self.popen = subprocess.Popen(
            [sys.executable, "-m", "hil.bench.nodes", role, *argv],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            # its own process group: Ctrl-C reaches the runner only, which stops us in order;
            # the child asks for SIGTERM when the runner dies (hil.bench.supervision)
            start_new_session=True,
            env=env,
        )

    @property
    def alive(self) -> bool:
        return self.popen.poll() is None

    def signal(self, sig: int) -> None:
        """Send ``sig`` to the child's process group (the child and anything it started)."""
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.popen.pid, sig)

    def stop(self, timeout_s: float = 10.0) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL; returns the exit code."""
        return stop_all([self], timeout_s)[self.role]

    def output_tail(self, lines: int = 5) -> str:
        try:
            text = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(text[-lines:])


def stop_all(procs: list[Process], timeout_s: float) -> dict[str, int | None]:
    """Stop these processes together: SIGINT, after ``timeout_s`` SIGTERM, then SIGKILL (each
    to the whole process group); returns each role's exit code."""
    stages = ((signal.SIGINT, timeout_s), (signal.SIGTERM, STOP_ESCALATE_S))
    for sig, wait in (*stages, (signal.SIGKILL, STOP_ESCALATE_S)):
        alive = [p for p in procs if p.alive]
        if not alive:
            break
        for p in alive:
            p.signal(sig)
        deadline = time.monotonic() + wait
        for p in alive:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.popen.wait(max(0.0, deadline - time.monotonic()))
    codes = {}
    for p in procs:
        if p.alive:  # even SIGKILL did not end it within the grace: reap it later
            p.signal(signal.SIGKILL)
        p._log.close()
        codes[p.role] = p.popen.poll()
    return codes


def drivers_for(scenario: Scenario, profile: BenchProfile) -> tuple[str, ...]:
    """The driver processes a flight of ``scenario`` needs: the vehicle and the winch always,
    the relay for a release, the platform where there is one, the mocap driver when the frames
    come as QTM's stream."""
    needed = {
        "px4": True,
        "winch": True,
        "relay": scenario.release.enabled,
        "platform": scenario.platform.enabled,
        "mocap": profile.mocap_qtm,
    }
    return tuple(role for role in DRIVER_ROLES if needed[role])


def bench_events(
    events: list[tuple[int, str, str, tuple[float, ...]]], start_ns: int
) -> list[Event]:
    """The recorder's (stamp, kind, detail, values) tuples as Events on the flight clock."""
    return [Event((t - start_ns) / 1e9, kind, detail, values) for t, kind, detail, values in events]


def run_status(
    events: list[Event], emulator_status: str | None, failure: tuple[RunStatus, str] | None
) -> tuple[RunStatus, str]:
    """The run's outcome: a failure the runner saw (a process died, the wall-clock limit, a
    signal) first; else the controller's abort (a device fault if a driver reported one before
    it); else how the emulator's flight ended."""
    if failure is not None:
        return failure
    aborts = [e for e in events if e.kind == "abort"]
    if aborts:
        abort = aborts[0]
        faults = [e for e in events if e.kind.endswith("_fault") and e.t <= abort.t]
        if faults:
            return RunStatus.DEVICE_FAULT, f"{faults[0].kind}: {faults[0].detail}"
        return RunStatus.ABORTED, abort.detail
    if emulator_status is None:
        return RunStatus.PROCESS_FAILED, "the emulator sent no summary"
    status = RunStatus.parse(emulator_status)
    stops = [e.detail for e in events if e.kind == "stop"]
    return status, stops[0] if stops and status is not RunStatus.COMPLETE else ""


def check_bus_security(profile: BenchProfile, insecure: bool) -> None:
    """BenchSetupError (one line naming the key) for a bus anyone on the network could join:
    an endpoint beyond loopback on plain links, unless ``insecure``; or keys that are not the
    bench's."""
    try:
        check_security(profile)
    except ValueError as exc:
        raise BenchSetupError(f"profile: {exc}") from None
    key = insecure_endpoint(profile)
    if key and not insecure:
        raise BenchSetupError(
            f"profile: bus.{key} = {getattr(profile, key)!r} is beyond loopback without "
            'security: set [bus] security = "mtls" and keys = DIR (hil bench keys --out DIR) '
            "with a tls/ endpoint, or pass --insecure to let anyone on the network join"
        )
    if profile.security == "mtls":
        try:
            BusSecurity(profile.keys, "recorder").check()
        except SecurityError as exc:
            raise BenchSetupError(f"profile: bus.keys: {exc}") from None


def run_roles(drivers: tuple[str, ...]) -> tuple[str, ...]:
    """The roles whose policies the run's router carries: the run's processes, the recorder
    (the runner) and a viewer (read only)."""
    present = {"emulator", "controller", "recorder", "viewer", *drivers}
    return tuple(r for r in ROLES if r in present)


def run_bench(
    scenario_path: str | Path,
    options: BenchOptions | None = None,
    progress: Callable[[str], None] | None = None,
    on_bus: Callable[[Bus], None] | None = None,
) -> dict[str, Any]:
    """Fly the scenario on the bench; returns the ``--json`` object of ``hil bench``."""
    from analysis.metrics import flight_metrics
    from hil.recording import read_flight

    opts = options or BenchOptions()
    check_supported(opts.profile, lockstep=opts.lockstep)
    check_bus_security(opts.profile, opts.insecure)
    say = _never_failing(progress)
    scenario_path = resolve_scenario_path(scenario_path)
    scenario = load_scenario(scenario_path)
    controller = opts.controller or scenario.default_controller
    if controller not in scenario.controllers:
        raise BenchSetupError(
            f"controller {controller!r} not in scenario {scenario.name!r} "
            f"(it has: {', '.join(scenario.controllers)})"
        )
    if not opts.mocap and scenario.sensor.enabled:  # the emulator's feed: the scenario's model
        from hil.emulator.plant import MocapOptions

        try:
            feed = MocapOptions.of_sensor(scenario.sensor, scenario.sim.seed)
        except ValueError as exc:
            raise BenchSetupError(f"{scenario_path}: [sensor] on the bench: {exc}") from None
        opts = dataclasses.replace(opts, mocap=dataclasses.asdict(feed))
    default_log = Path("logs") / f"{scenario.name}_{controller}_bench.mcap"
    log_path = recording_path(opts.out, default_log, force=opts.force)  # before anything flies
    run_dir = Path(tempfile.mkdtemp(prefix=f"hil-bench-{scenario.name}-"))
    timeout_s = opts.timeout_s or 120.0 + 4.0 * scenario.duration_s
    profile = opts.profile
    try:  # before anything starts: a busy --listen, an unreachable --connect
        if profile.connect:
            check_connect_reachable(_client_endpoint(profile.connect).replace("tls/", "tcp/", 1))
        elif profile.listen:
            check_listen_free(profile.listen.replace("tls/", "tcp/", 1))
    except ValueError as exc:
        raise BenchSetupError(str(exc)) from None

    os.environ.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME)  # before this process's first session
    run_dir.mkdir(parents=True, exist_ok=True)
    # What the run holds until its end, released in reverse: the real-time settings, the router.
    held = contextlib.ExitStack()
    drivers = drivers_for(scenario, profile)
    try:
        bus, recorder, common, cpu_wakeup = _set_up(
            held, opts, profile, scenario, scenario_path, controller, log_path, run_dir, on_bus,
            drivers,
        )  # fmt: skip
    except BaseException:
        held.close()  # nothing may outlive a failed start (the router first of all)
        raise
    procs: dict[str, Process] = {}
    denials = DenialWatch(run_dir / "router-denials.json", recorder)
    failure: tuple[RunStatus, str] | None = None
    summary: dict[str, Any] = {}
    stop_signal: str | None = None
    try:
        with interrupt_on_signals():
            failure, summary = _fly(
                opts, profile, scenario, controller, drivers, common, run_dir, bus, recorder,
                procs, timeout_s, say, denials,
            )  # fmt: skip
    except (Interrupted, KeyboardInterrupt) as exc:
        stop_signal = exc.signal_name if isinstance(exc, Interrupted) else "SIGINT"
        failure = (RunStatus.INTERRUPTED, f"{stop_signal} to the runner")
    finally:
        with signals_deferred():  # a second Ctrl-C must not cut the way to the safe states
            say("shutting down")
            try:
                exit_codes = _shut_down(procs, clean=failure is None)
                denials.poll()
                start_ns = _start(recorder)
                events = bench_events(list(recorder.events), start_ns)
                status, reason = run_status(events, summary.get("status"), failure)
                extra = {"exit_codes": json.dumps(exit_codes)}
                counts = recorder.close(status.value, reason, extra)
                last_relay = bus.latest(keys.STATE_RELAY)
                forged = dict(bus.forged)
                last_forged = bus.last_forged
            finally:  # whatever failed above (the recording's disk full): no session left open
                bus.close()
                held.close()  # stops the router, releases the real-time settings
            denials.poll()  # the router's last count, written as it stopped
    relay = (
        {}
        if last_relay is None
        else {
            "energized": bool(last_relay.msg.energized),
            "state": str(last_relay.msg.state),
            "rejected": int(last_relay.msg.rejected),
        }
    )
    result: dict[str, Any] = {
        "status": status.value,
        "reason": reason,
        "log": str(log_path),
        "scenario": scenario.name,
        "controller": controller,
        "mode": "lockstep" if opts.lockstep else "realtime",
        "drivers": list(drivers),
        "signal": stop_signal,
        "run_dir": str(run_dir),
        "exit_codes": exit_codes,
        "recorder": counts,
        "late": summary.get("late", {}),
        "events": [
            {"t": e.t, "kind": e.kind, "detail": e.detail}
            for e in events
            if e.kind != "emulator_summary"
        ],
        "landing": landing_summary(events),
        "relay": relay,
        "security": {
            "bus": _bus_mode(profile, opts.insecure),
            "denied": denials.counts.get("denied", {}),
            "tls_refused": denials.counts.get("tls_refused", {}),
            "sessions": sorted(denials.counts.get("sessions", {})),
            "forged": forged,
            "last_forged": last_forged,
        },
        "metrics": {},
    }
    if log_path.exists() and recorder.writer is not None:
        result["metrics"] = flight_metrics(read_flight(log_path).frame)
    if not opts.lockstep and "timing" in summary:
        # NaN (no sample: a real PX4's setpoints never reach the emulator) is null in JSON
        timing = {
            k: None if isinstance(v, float) and math.isnan(v) else v
            for k, v in summary["timing"].items()
        }
        result["timing"] = {**timing, "cpu_wakeup": cpu_wakeup}
    return result


# The events ``hil bench`` names in its summary (up to flight_end: after it, the drivers' own
# end-of-flight holds).
SUMMARY_EVENTS = (
    "abort",
    "fault",
    "px4_fault",
    "winch_fault",
    "winch_hold",
    "driver_late",
    "mocap_stale",
    "stop",
    "platform_stop",
)


def bench_summary_text(result: dict[str, Any]) -> str:
    """What ``hil bench`` prints of :func:`run_bench`'s result: status, recording, process
    logs, Table II / III, landing, real-time latency, the faults and safety reactions."""
    from analysis.metrics import metrics_lines

    reason = f" ({result['reason']})" if result["reason"] else ""
    lines = [
        f"{result['scenario']} / {result['controller']} on the bench ({result['mode']}): "
        f"{result['status']}{reason}",
        f"  recording      {result['log']}",
        f"  process logs   {result['run_dir']}",
        *metrics_lines(result["metrics"]),
    ]
    if result["landing"]["released"]:
        lines.append(landing_line(result["landing"]))
    if "timing" in result:
        tm = result["timing"]
        lines.append(
            f"  timing         mocap -> vehicle p50 {tm['latency_p50_ms']:.2f} ms, "
            f"p99 {tm['latency_p99_ms']:.2f} ms, deadline misses {tm['deadline_miss_ratio']:.4%}"
        )
    for e in result["events"]:
        if e["kind"] == "flight_end":
            break
        if e["kind"] in SUMMARY_EVENTS:
            lines.append(f"  event {e['t']:7.3f} s  {e['kind']}: {e['detail']}")
    return "\n".join(lines)


def _fly(
    opts: BenchOptions,
    profile: BenchProfile,
    scenario: Scenario,
    controller: str,
    drivers: tuple[str, ...],
    common: list[str],
    run_dir: Path,
    bus: Bus,
    recorder: Any,
    procs: dict[str, Process],
    timeout_s: float,
    say: Callable[[str], None],
    denials: DenialWatch,
) -> tuple[tuple[RunStatus, str] | None, dict[str, Any]]:
    """Start the emulator, the drivers and the controller (into ``procs``) and watch the flight
    to its end; returns the failure the runner saw (None: the flight ended by itself) and the
    emulator's summary."""
    ready_file = run_dir / "emulator.json"
    emu_args = [*common, "--ready-file", str(ready_file), "--drivers", ",".join(drivers)]
    if opts.faults:
        emu_args += ["--faults", json.dumps(opts.faults)]
    if opts.mocap:
        emu_args += ["--mocap", json.dumps(opts.mocap)]
    if profile.px4_sim_link:
        emu_args += ["--px4-sim-link", profile.px4_sim_link]
    if profile.mocap_qtm:
        emu_args += ["--qtm-port", str(profile.mocap_qtm_port)]
    if profile.winch_backend == "hardware":
        emu_args += ["--real-winch"]
    emu_args += ["--relay-wiring", profile.relay_wiring]
    say("starting the emulator, the drivers and the controller")
    procs["emulator"] = Process("emulator", emu_args, run_dir)
    # The drivers start beside the emulator (their imports and bus sessions overlap its start)
    # and wait for its ready file, where an emulated device's address comes from.
    from_emulator = ["--endpoints-file", str(ready_file)]
    px4_url = ["--url", profile.px4_url] if profile.px4_backend == "hardware" else []
    winch_port = ["--port", profile.winch_port] if profile.winch_backend == "hardware" else []
    driver_args = {
        "px4": [*px4_url, "--px4-baud", str(profile.px4_baud)],
        "winch": [
            *winch_port,
            "--baud",
            str(profile.winch_baud),
            "--dxl-id",
            str(profile.winch_id),
            "--latency-timer-ms",
            str(profile.winch_latency_timer_ms),
        ],
        "relay": ["--pin", str(profile.relay_pin), "--pin-factory", profile.relay_pin_factory],
        "platform": [],
        "mocap": [],
    }
    for role in drivers:
        if role == "relay" and profile.relay_remote:
            continue
        procs[role] = Process(role, [*common, *from_emulator, *driver_args[role]], run_dir)
    procs["controller"] = Process("controller", [*common, "--controller", controller], run_dir)
    _wait_ready(ready_file, procs["emulator"], 60.0)
    if "relay" in drivers and profile.relay_remote:
        say("the relay driver is remote: waiting for it to join the router")
    started = time.monotonic()
    killed = False
    summary: dict[str, Any] = {}
    while True:
        denials.poll()
        kinds = [kind for _, kind, _, _ in recorder.events]
        if "emulator_summary" in kinds:
            break
        if "flight_start" in kinds and opts.kill_emulator_at_s is not None and not killed:
            t_flight = _flight_time(bus, recorder)
            if t_flight >= opts.kill_emulator_at_s:
                procs["emulator"].popen.kill()
                killed = True
                say(f"fault: emulator killed at t = {t_flight:.2f} s")
        # A node other than the emulator exits 0 only when the flight is over by its own view
        # (flight_end or the emulator's stop; a driver that its device ended exits with
        # EXIT_DEVICE_ENDED). It may do so before the emulator's summary, and before the
        # recorder, which decodes every sample, has handed the runner the flight_end the node
        # saw (seconds behind when the CPUs are busy): not a failure, the summary decides.
        dead = [
            p
            for p in procs.values()
            if not p.alive and (p.role == "emulator" or p.popen.returncode != 0)
        ]
        if dead:
            p = dead[0]
            reason = f"{p.role} exited with {p.popen.returncode}: {p.output_tail()}"
            if killed and p.role == "emulator":
                reason = "the emulator was killed mid-flight"
                time.sleep(KILL_GRACE_S)  # the drivers' own watchdogs see it and go safe
            return (RunStatus.PROCESS_FAILED, reason), summary
        if time.monotonic() - started > timeout_s:
            return (RunStatus.TIMEOUT, f"no end of flight within {timeout_s:.0f} s"), summary
        time.sleep(0.05)
    for _, kind, detail, _ in recorder.events:
        if kind == "emulator_summary":
            summary = json.loads(detail)
    return None, summary


def _shut_down(procs: dict[str, Process], clean: bool) -> dict[str, int | None]:
    """Stop the run's processes in the order that keeps the bench safe: the controller (after a
    clean flight it ends by itself), then every driver together (each reaches its safe state),
    then the emulator. Returns each role's exit code."""
    codes: dict[str, int | None] = {}
    if "controller" in procs:
        if clean:
            with contextlib.suppress(subprocess.TimeoutExpired):
                procs["controller"].popen.wait(STOP_CONTROLLER_S)
        codes.update(stop_all([procs["controller"]], STOP_CONTROLLER_S))
    drivers = [procs[role] for role in DRIVER_ROLES if role in procs]
    codes.update(stop_all(drivers, STOP_DRIVERS_S))
    if "emulator" in procs:
        codes.update(stop_all([procs["emulator"]], STOP_EMULATOR_S))
    return codes


def _set_up(
    held: contextlib.ExitStack,
    opts: BenchOptions,
    profile: BenchProfile,
    scenario: Scenario,
    scenario_path: Path,
    controller: str,
    log_path: Path,
    run_dir: Path,
    on_bus: Callable[[Bus], None] | None,
    drivers: tuple[str, ...] = (),
) -> tuple[Bus, Any, list[str], str]:
    """Real-time settings, the run's router, the runner's bus and recorder; whatever is held
    until the end of the run goes on ``held``. Returns (bus, recorder, common node arguments,
    the idle-CPU setting in effect)."""
    from hil.bench.recorder import BusRecorder
    from hil.sim.record import flight_metadata

    clock = ClockSource.LOCKSTEP if opts.lockstep else ClockSource.WALL
    cpu_wakeup = "default"
    if not opts.lockstep and opts.realtime_priority:
        cpu_wakeup = held.enter_context(cpu_wakeup_latency())
        held.enter_context(pinned_for_run())  # off the emulator's CPU (realtime.cpu_plan)
    secured = profile.security == "mtls"
    keys_args = ["--keys", profile.keys] if secured else []
    if opts.insecure:
        keys_args.append("--insecure")
    if profile.connect:
        endpoint = profile.connect
    else:
        endpoint = profile.listen or loopback_endpoint(free_tcp_port())
        if secured:
            endpoint = endpoint.replace("tcp/", "tls/", 1)
        rt = ["--realtime-priority"] if not opts.lockstep and opts.realtime_priority else []
        router_ready = run_dir / "router.json"
        router_args = ["--listen", endpoint, "--ready-file", str(router_ready), *rt, *keys_args]
        if secured:
            roles = run_roles(drivers)
            router_args += ["--roles", ",".join(roles)]
            router_args += ["--denials", str(run_dir / "router-denials.json")]
            if opts.lockstep:  # the ACL's drops counted (in real time at a cost: opt-in)
                router_args.append("--acl-log")
        router = Process("router", router_args, run_dir)
        held.callback(router.stop)
        _wait_ready(router_ready, router, 30.0)
    common = ["--scenario", str(scenario_path), "--connect", _client_endpoint(endpoint)]
    common += keys_args
    if opts.lockstep:
        common.append("--lockstep")
    elif opts.realtime_priority:
        common.append("--realtime-priority")
    security = BusSecurity(profile.keys, "recorder") if secured else None
    bus = Bus(
        BusConfig(
            mode="client",
            connect=(_client_endpoint(endpoint),),
            process="runner",
            clock=clock,
            security=security,
        )
    ).open()
    held.callback(bus.close)  # (closed before the router; closing twice is harmless)
    source = "hil bench " + ("lockstep" if opts.lockstep else "realtime")
    metadata = flight_metadata(scenario, controller, scenario.sim.seed, source)
    recorder = BusRecorder(bus, log_path, metadata, overwrite=opts.force)
    if opts.insecure:
        recorder.note(
            "insecure_bus",
            f"--insecure: plain links on {endpoint}; anyone who reaches it may join the bus",
        )
    bus.subscribe(keys.STATE_RELAY)  # the payload's hold, for the result
    if on_bus is not None:
        on_bus(bus)  # e.g. the live viewer subscribes
    return bus, recorder, common, cpu_wakeup


def _never_failing(progress: Callable[[str], None] | None) -> Callable[[str], None]:
    """The progress callback, whose own failure cannot cut the run short: a closed stderr
    (``hil bench ... 2>&1 | head``) raised at "shutting down", before the processes were
    stopped, and the runner hung on its open bus with the emulator still up."""

    def say(msg: str) -> None:
        if progress is not None:
            with contextlib.suppress(OSError):  # BrokenPipeError among them
                progress(msg)

    return say


def _bus_mode(profile: BenchProfile, insecure: bool) -> str:
    if profile.security == "mtls":
        return "mtls"
    return "insecure" if insecure and insecure_endpoint(profile) else "loopback"


class DenialWatch:
    """The router's counts of what it refused (``--denials``, :class:`hil.bus.router.
    DenialMonitor`): each new (subject, action, key) and TLS refusal becomes a ``bus_denied``
    event of the recording, stamped when the runner saw it."""

    def __init__(self, path: Path, recorder: Any) -> None:
        self.path = path
        self.recorder = recorder
        self.counts: dict[str, dict[str, int]] = {}
        self._mtime = 0.0

    def poll(self) -> None:
        try:
            mtime = self.path.stat().st_mtime
            if mtime == self._mtime:
                return
            self._mtime = mtime
            counts = json.loads(self.path.read_text())
        except (OSError, ValueError):
            return
        groups = (
            ("denied", "bus_denied", "refused by the router's ACL"),
            ("tls_refused", "bus_denied", "TLS handshake refused"),
            ("sessions", "bus_session", "joined the router"),
        )
        for group, kind, what in groups:
            seen = self.counts.get(group, {})
            for item, n in counts.get(group, {}).items():
                if item not in seen:
                    self.recorder.note(kind, f"{what}: {item}", (float(n),))
        self.counts = counts


def _start(recorder: Any) -> int:
    return recorder.writer.start_ns if recorder.writer is not None else 0


def _flight_time(bus: Bus, recorder: Any) -> float:
    received = bus.latest(keys.TRUTH_STATE)
    if received is None or recorder.writer is None:
        return 0.0
    from hil.bus import msgs

    return (msgs.stamp_ns(received.msg) - recorder.writer.start_ns) / 1e9


def _client_endpoint(endpoint: str) -> str:
    return endpoint.replace("0.0.0.0", "127.0.0.1")


def _wait_ready(path: Path, proc: Process, timeout_s: float) -> dict[str, str]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists():  # written whole (supervision.write_ready_file)
            return dict(json.loads(path.read_text()))
        if not proc.alive:
            raise BenchError(
                f"{proc.role} exited with {proc.popen.returncode}: {proc.output_tail()}"
            )
        time.sleep(0.01)
    raise BenchError(f"{proc.role} not ready within {timeout_s:.0f} s: {proc.output_tail()}")
