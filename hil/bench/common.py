"""What every bench process shares: its stop signals, its log line, the run's events, the bus
session it opens, and the timing constants of the safe reactions (README, "Faults and safe
reactions"). The nodes (:mod:`hil.bench.nodes`, :mod:`hil.bench.driver_node`) and the
controller (:mod:`hil.bench.controller`) import it; it imports none of them.
"""

from __future__ import annotations

import argparse
import signal
import time
from typing import Any

import numpy as np

from hil.bench.realtime import enter_realtime, freeze_heap, threads_started_above
from hil.bench.supervision import NODE_STOP_SIGNALS, PARENT_DEATH_SIGNAL, SignalFlag
from hil.bus import Bus, BusConfig, ClockSource, Received, keys, msgs
from hil.bus.codec import message_class
from hil.bus.config import is_loopback
from hil.bus.security import BusSecurity

COMMAND_TIMEOUT_S = 0.5  # winch, platform: no input this long -> hold / stop
MOCAP_HOLD_S = 0.1  # controller: no frames this long -> hover thrust, winch hold force
MOCAP_ABORT_S = 1.0  # controller: no frames this long -> abort
# A node exits 0 only when the flight is over (it saw flight_end or the emulator's stop) or it
# was told to stop; a driver whose device ended it mid-flight (a lost link) exits with this.
EXIT_DEVICE_ENDED = 3


class Stop:
    """Set by SIGINT, SIGTERM or SIGHUP (a closed terminal), or by the runner's death
    (``PARENT_DEATH_SIGNAL``); nodes poll it and then reach their safe state. Install it in the
    main thread, before anything slow."""

    @property
    def orphaned(self) -> bool:
        """The stop came from the runner's death."""
        return self.signal == PARENT_DEATH_SIGNAL.name

    def __init__(self) -> None:
        self.event = SignalFlag()  # set by the handler: a threading.Event could deadlock there
        self.signal: str | None = None  # the name of the first signal received
        for sig in NODE_STOP_SIGNALS:
            signal.signal(sig, self._handler)

    def _handler(self, signum: int, _frame: object) -> None:
        if self.signal is None:
            self.signal = signal.Signals(signum).name
        self.event.set()

    def __bool__(self) -> bool:
        return self.event.is_set()

    def wait(self, seconds: float) -> bool:
        return self.event.wait(seconds)


class FlightStarted:
    """True once the emulator's ``flight_start`` event has arrived; ``ended`` once
    ``flight_end`` has.

    Before the start, a driver that went to its safe state for lack of input (a start-up that
    kept the CPUs busy for half a second) may resume when the input comes back; after it, never.
    ``t0_ns`` is the start's stamp (flight t = 0 in bus time).
    """

    def __init__(self, bus: Bus) -> None:
        self.started = False
        self.ended = False
        self.t0_ns: int | None = None
        bus.subscribe(keys.EVENTS, self._on_event)

    def _on_event(self, received: Received) -> None:
        kind = received.msg.kind
        if kind == "flight_start":
            self.t0_ns = msgs.stamp_ns(received.msg)
            self.started = True
        elif kind == "flight_end":
            self.ended = True

    def __bool__(self) -> bool:
        return self.started


def log(role: str, text: str) -> None:
    """One line on the process's output (the runner keeps it in the run directory), stamped
    to the millisecond: the order of a shutdown across processes is read from these."""
    now = time.time()
    stamp = f"{time.strftime('%H:%M:%S', time.localtime(now))}.{int(now % 1 * 1000):03d}"
    print(f"{stamp} {role}: {text}", flush=True)


def loaded(role: str) -> None:
    """The process has loaded everything it flies with: freeze the heap out of the garbage
    collector's reach, take the deferred real-time priority, and log it."""
    freeze_heap()
    got = enter_realtime()
    if got is not None:
        log(role, f"scheduler: {got}")


def event_msg(t_ns: int, kind: str, detail: str = "", values: tuple[float, ...] = ()) -> Any:
    return message_class(keys.EVENT)(
        stamp=msgs.time_msg(t_ns), kind=kind, detail=detail, values=np.asarray(values, float)
    )


def publish_event(bus: Bus, kind: str, detail: str = "", values: tuple[float, ...] = ()) -> None:
    bus.publish(keys.EVENTS, event_msg(bus.now_ns(), kind, detail, values))


class InsecureBusError(ValueError):
    """A node asked to join a router beyond loopback over plain links."""


def node_security(args: argparse.Namespace, role: str) -> BusSecurity | None:
    """The node's identity (``--keys DIR``: its role's certificate), or None on plain links,
    which only a loopback router or ``--insecure`` allows."""
    keys_dir = getattr(args, "keys", None)
    if keys_dir:
        return BusSecurity(keys_dir, role)
    endpoint = args.connect or args.listen or ""
    if endpoint and not is_loopback(endpoint) and not getattr(args, "insecure", False):
        raise InsecureBusError(
            f"--connect/--listen {endpoint}: beyond loopback without security; give --keys DIR "
            "(hil bench keys --out DIR) and a tls/ endpoint, or --insecure"
        )
    return None


def open_bus(args: argparse.Namespace, role: str, clock_master: bool = False) -> Bus:
    """The node's bus session, a client of the run's router (mTLS with ``--keys``)."""
    clock = ClockSource.LOCKSTEP if args.lockstep else ClockSource.WALL
    config = BusConfig(
        mode="client",
        connect=(args.connect,),
        process=role,
        clock=clock,
        clock_master=clock_master and args.lockstep,
        security=node_security(args, role),
    )
    with threads_started_above():  # the bus's I/O threads above this process's loop
        return Bus(config).open()


def load(args: argparse.Namespace) -> Any:
    """The run's scenario (``--scenario``)."""
    from hil.scenario.loader import load_scenario

    return load_scenario(args.scenario)
