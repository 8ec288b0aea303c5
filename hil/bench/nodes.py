"""The bench's processes: ``python -m hil.bench.nodes ROLE ...`` (the runner starts them).

Roles: ``emulator`` (the plant and the device stand-ins), ``px4``, ``winch``, ``relay``,
``platform``, ``mocap`` (the drivers; ``mocap`` only when the frames come as QTM's stream),
``controller`` (the paper's controller, the release trigger and the safety monitor). Each joins
the run's router, beats ``hil/heartbeat/ROLE`` with its lifecycle state, and on SIGINT /
SIGTERM / SIGHUP, on a fault or at the end of the flight reaches its safe state before it exits
(DESIGN.md §6): the PX4 driver leaves offboard, the winch holds, the relay keeps the payload,
the platform stops. The five driver roles run one generic node
(:mod:`hil.bench.driver_node`: the driver's ``close()`` on every exit path); what they share
with the controller is in :mod:`hil.bench.common`.

Safe reactions (documented in the README's bench section):

* mocap stale for ``MOCAP_HOLD_S`` (controller): hover thrust and zero body rates, winch hold
  force, until frames return (the rate estimator restarts); stale for ``MOCAP_ABORT_S``: abort,
  the controller stops commanding, PX4's own offboard-loss failsafe holds then lands, the winch
  driver holds.
* commands stale for ``COMMAND_TIMEOUT_S`` (winch, platform): hold / stop.
* the vehicle leaves offboard by itself (failsafe) or its link is lost (px4 driver): reported on
  ``hil/state/px4`` and as an event; the controller aborts.
* geofence or swing limit broken (controller): abort as above.

Environment: ``HIL_DEBUG=1`` prints a failing node's traceback into its log;
``HIL_PROFILE=FILE`` writes a cProfile of the emulator's flight loop to FILE;
``HIL_BENCH_PREFLIGHT_S`` bounds the emulator's wait for the drivers (default 60 s).
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import signal
import sys
import time
from collections.abc import Callable

import numpy as np

from drivers.dynamixel.spec import FACTORY_BAUD_RATE
from hil import pystack
from hil.bench.common import (
    COMMAND_TIMEOUT_S,
    MOCAP_ABORT_S,
    MOCAP_HOLD_S,
    FlightStarted,
    Stop,
    event_msg,
    load,
    loaded,
    log,
    open_bus,
    publish_event,
)
from hil.bench.driver_node import run_driver
from hil.bench.realtime import set_realtime_priority
from hil.bench.supervision import (
    NODE_STOP_SIGNALS,
    ORPHAN_GRACE_S,
    die_with_parent,
    write_ready_file,
)
from hil.bus import BusError, HeartbeatPublisher
from hil.recording.cdr import NS_PER_S

__all__ = [  # the shared names, also importable from here
    "COMMAND_TIMEOUT_S",
    "MOCAP_ABORT_S",
    "MOCAP_HOLD_S",
    "NS_PER_S",
    "FlightStarted",
    "Stop",
    "event_msg",
    "log",
    "main",
    "open_bus",
    "publish_event",
]

ROLES = ("router", "emulator", "px4", "winch", "relay", "platform", "mocap", "controller")
READY = ("px4", "winch", "relay", "platform", "controller")  # the emulator waits for these


# --- emulator -------------------------------------------------------------------------------


def emulator_drivers(drivers: str | None) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The emulator's ``ready`` (the processes it waits for before the flight) and ``acks`` (the
    drivers that answer each lockstep frame) for the run's comma-separated driver roles."""
    roles = tuple(r for r in (drivers or ",".join(READY[:-1])).split(",") if r)
    unknown = sorted(set(roles) - set(ROLES))
    if unknown:
        raise ValueError(f"--drivers: unknown roles {unknown} (known: {', '.join(ROLES)})")
    return (*roles, "controller"), tuple(r for r in ("px4", "winch", "platform") if r in roles)


def run_emulator(args: argparse.Namespace, stop: Stop) -> int:
    from hil.emulator.plant import EmulatorFaults, MocapOptions, PlantEmulator

    ready, acks = emulator_drivers(args.drivers)

    scenario = load(args)
    faults = EmulatorFaults(**json.loads(args.faults)) if args.faults else EmulatorFaults()
    mocap = MocapOptions(**json.loads(args.mocap)) if args.mocap else MocapOptions()
    bus = open_bus(args, "emulator", clock_master=True)
    emu = PlantEmulator(
        scenario,
        bus,
        lockstep=args.lockstep,
        mocap=mocap,
        faults=faults,
        px4_sim_link=args.px4_sim_link or "",
        qtm_port=args.qtm_port,
        real_winch=args.real_winch,
        relay_wiring=args.relay_wiring,
        ready=ready,
        acks=acks,
    )
    if args.keys:  # a secured bench: the PX4 stand-in takes signed MAVLink only
        from hil.bus.security import mavlink_key
        from hil.emulator.px4 import Px4Standin

        if isinstance(emu.px4, Px4Standin):
            emu.px4.enable_signing(mavlink_key(args.keys))
    beat = HeartbeatPublisher(bus, "emulator", state=lambda: emu.status).start()
    try:
        # the compiled plant loaded before the endpoints are announced: the drivers' first
        # packets (the winch driver's ping) are answered from the first preflight step on
        emu.warm_up()
        write_ready_file(args.ready_file, emu.endpoints())
        emu.preflight(timeout_s=float(os.environ.get("HIL_BENCH_PREFLIGHT_S", "60")))
        loaded("emulator")
        if os.environ.get("HIL_PROFILE"):
            import cProfile

            cProfile.runctx("emu.run()", globals(), locals(), os.environ["HIL_PROFILE"])
        else:
            emu.run(should_stop=lambda: bool(stop))
        summary = {
            "status": emu.status,
            "late": emu.late,
            "frames": emu.frames_sent,
            "winch_saturated_steps": emu.winch_saturated_steps,
        }
        if not args.lockstep:
            summary["timing"] = emu.timing.summary()
        try:
            publish_event(bus, "emulator_summary", json.dumps(summary))
        except BusError as exc:
            if not stop.orphaned:
                raise
            log("emulator", f"the runner is gone, no summary sent: {exc}")
        while not stop:  # keep serving the devices while the drivers shut down
            emu.idle(0.1)
        if stop.orphaned:
            # The runner died: every process of the run got its SIGTERM at once. Serve the
            # devices a little longer so that the drivers reach their safe states against them.
            log("emulator", f"the runner is gone: serving the devices {ORPHAN_GRACE_S:g} s more")
            emu.idle(ORPHAN_GRACE_S)
    finally:
        beat.stop()
        emu.close()
        bus.close()
    return 0


def run_controller(args: argparse.Namespace, stop: Stop) -> int:
    from hil.bench.controller import BenchController

    scenario = load(args)
    bus = open_bus(args, "controller")
    node = BenchController(scenario, bus, lockstep=args.lockstep, controller=args.controller)
    beat = HeartbeatPublisher(bus, "controller", state=lambda: node.state).start()
    try:
        node.start()
        beat.beat_soon()  # active: the emulator waits for this beat
        loaded("controller")
        next_watch = time.monotonic()
        while not stop and not node.finished:
            if time.monotonic() >= next_watch:
                node.watch()
                next_watch = time.monotonic() + 0.02
            node.wake.wait(max(0.0, next_watch - time.monotonic()))
            node.wake.clear()  # before the flush: a tick after it wakes the next wait
            node.flush_deferred()
    finally:
        cost = np.asarray(node.tick_cost_ns) / 1e3
        age = np.asarray(node.frame_age_ns) / 1e3
        if age.size:
            log(
                "controller",
                f"frame age at its tick p50 {np.percentile(age, 50):.0f} us, "
                f"p99 {np.percentile(age, 99):.0f} us",
            )
        if cost.size:
            log(
                "controller",
                f"ticks {node.ticks}, frames used {node.frames_used}, tick cost "
                f"p50 {np.percentile(cost, 50):.0f} us, p99 {np.percentile(cost, 99):.0f} us",
            )
        node.flush_deferred()
        node.close()
        beat.stop()
        bus.close()
    return 0


def run_router(args: argparse.Namespace, stop: Stop) -> int:
    from hil.bench.common import node_security
    from hil.bus import Router
    from hil.bus.router import DenialMonitor
    from hil.bus.security import BusSecurity

    security = node_security(args, "router")
    monitor = None
    if security is not None:
        roles = tuple(r for r in (args.roles or "").split(",") if r) or None
        security = BusSecurity(security.keys_dir, "router", roles=roles)
        # what the ACL and the TLS layer refuse, counted from Zenoh's log (README, "Securing
        # a networked bench"); the runner turns the counts into events of the recording
        monitor = DenialMonitor(args.denials).start(trace=args.acl_log)
    with Router(listen=[args.listen], security=security) as router:
        write_ready_file(args.ready_file, {"endpoint": router.endpoint})
        next_watch = 0.0
        while not stop:
            stop.wait(0.1)
            if monitor is not None and time.monotonic() >= next_watch:
                monitor.watch_sessions(router.session)
                monitor.write_status()
                next_watch = time.monotonic() + 0.5
        if stop.orphaned:  # every process of the run is stopping at once: stay for their goodbyes
            time.sleep(ORPHAN_GRACE_S + 0.5)
    if monitor is not None:
        monitor.write_status(force=True)
        log("router", f"refused: {json.dumps(monitor.counts())}")
    return 0


RUNNERS: dict[str, Callable[[argparse.Namespace, Stop], int]] = {
    "router": run_router,
    "emulator": run_emulator,
    "px4": run_driver,  # the driver roles: one generic node (hil.bench.driver_node)
    "winch": run_driver,
    "relay": run_driver,
    "platform": run_driver,
    "mocap": run_driver,
    "controller": run_controller,
}


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m hil.bench.nodes")
    p.add_argument("role", choices=ROLES)
    p.add_argument("--scenario", default=None)
    p.add_argument("--connect", default=None, help="the run's router endpoint")
    p.add_argument("--listen", default=None, help="router: where it listens")
    p.add_argument("--lockstep", action="store_true")
    p.add_argument(
        "--realtime-priority",
        action="store_true",
        help="real time only: SCHED_FIFO for the processes on the latency path",
    )
    p.add_argument(
        "--keys",
        default=None,
        metavar="DIR",
        help="the bench's keys (hil bench keys --out DIR): mTLS with this role's certificate",
    )
    p.add_argument(
        "--insecure",
        action="store_true",
        help="allow plain links to a router beyond loopback (anyone on the network may join)",
    )
    p.add_argument("--roles", default=None, help="router: the run's roles, comma-separated")
    p.add_argument("--denials", default=None, help="router: write what it refused here (JSON)")
    p.add_argument(
        "--acl-log",
        action="store_true",
        help="router: count each message its ACL drops (Zenoh's trace log; costs latency)",
    )
    p.add_argument("--controller", default=None)
    p.add_argument("--ready-file", default=None)
    p.add_argument(
        "--drivers",
        default=None,
        help="emulator: the run's driver roles, comma-separated (default px4,winch,relay,platform)",
    )
    p.add_argument("--faults", default=None, help="emulator faults as JSON")
    p.add_argument("--mocap", default=None, help="emulator mocap options as JSON")
    p.add_argument(
        "--endpoints-file",
        default=None,
        help="driver: the emulator's ready file; wait for it and take the device's address "
        "from it where none is given (--url, --port, --qtm-port)",
    )
    p.add_argument("--url", default=None, help="px4: MAVLink URL")
    p.add_argument("--px4-baud", type=int, default=921600, help="px4: baud of a serial link")
    p.add_argument(
        "--px4-sim-link",
        default=None,
        help="emulator: serve PX4's simulator link here (a real PX4) instead of the stand-in",
    )
    p.add_argument("--port", default=None, help="winch: serial device")
    p.add_argument("--baud", type=int, default=FACTORY_BAUD_RATE)
    p.add_argument("--dxl-id", type=int, default=1)
    p.add_argument(
        "--latency-timer-ms",
        type=float,
        default=16.0,
        help="winch: the USB adapter's latency timer (sets the SDK's packet timeout)",
    )
    p.add_argument(
        "--qtm-port",
        type=int,
        default=None,
        help="emulator: serve the frames as QTM RT on this port (0: free); mocap: QTM's port",
    )
    p.add_argument(
        "--real-winch",
        action="store_true",
        help="emulator: the winch servo is real; its measured torque drives the emulated spool",
    )
    p.add_argument("--qtm-host", default="127.0.0.1", help="mocap: QTM's address")
    p.add_argument(
        "--qtm-stamp",
        choices=("frame", "receipt"),
        default="frame",
        help="mocap: stamp poses with QTM's frame time (the emulator's, which is bus time) or "
        "with the bus time of receipt (a real QTM's clock is not the bus clock)",
    )
    p.add_argument("--pin", default="17")
    p.add_argument("--pin-factory", default="mock")
    p.add_argument(
        "--relay-wiring",
        choices=("hold_when_undriven", "release_when_undriven"),
        default="hold_when_undriven",
        help="emulator: what the relay does when its driver's process dies (the profile's "
        "[relay] wiring): the emulated magnet follows it once the relay's heartbeat stops",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    die_with_parent()  # SIGTERM (and so the safe state) if the runner dies, even by SIGKILL
    args = parser().parse_args(argv)
    # Python's default GIL switch interval (5 ms) lets a Zenoh callback thread hold up the 1 kHz
    # loop by milliseconds; 0.1 ms keeps the hand-over below the loop's period.
    sys.setswitchinterval(1e-4)
    if isinstance(args.pin, str) and args.pin.isdigit():
        args.pin = int(args.pin)
    stop = Stop()
    if args.realtime_priority and not args.lockstep:
        # the router has little to load; the others take SCHED_FIFO once loaded (enter_realtime)
        now = args.role == "router"
        log(args.role, f"scheduler: {set_realtime_priority(args.role, now=now)}")
    try:  # the emulator compiles its plant step on an empty numba cache (hil.pystack)
        return pystack.call_in_roomy_chunk(RUNNERS[args.role], args, stop)
    except Exception as exc:
        print(f"hil bench {args.role}: {type(exc).__name__}: {exc}", file=sys.stderr)
        if os.environ.get("HIL_DEBUG"):
            raise
        return 1
    finally:
        # The node's work is done (its device is in its safe state): a stop signal that comes
        # now, while the interpreter shuts down and has put back the default handlers, must not
        # kill it with a signal's exit code. SIGKILL still ends a shutdown that hangs.
        for sig in NODE_STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)
        gc.freeze()  # a quicker teardown, as hil.cli.console_main's


if __name__ == "__main__":
    sys.exit(main())
