"""Bus configuration: Zenoh mode, endpoints, timing, clock source.

Default bench topology: the run opens its own router on loopback (:mod:`hil.bus.router`) and
every bench process is a Zenoh **client** of it (clients never talk peer to peer, so the router
sees, and an access-control list could police, all traffic). Multicast scouting is off: nothing
leaves the machine unless an endpoint says so.
"""

from __future__ import annotations

import ipaddress
import json
import re
import socket
from dataclasses import dataclass
from typing import TYPE_CHECKING

import zenoh

from hil.bus.clock import ClockSource

if TYPE_CHECKING:
    from hil.bus.security import BusSecurity

MODES = ("client", "peer", "router")
LOOPBACK = "127.0.0.1"
MAX_TX_QUEUE_BATCHES = 16
_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws)/(\[[0-9a-fA-F:.]+\]|[^:/\[\]]+):(\d{1,5})$")


def loopback_endpoint(port: int, host: str = LOOPBACK) -> str:
    """``tcp/127.0.0.1:<port>``."""
    return f"tcp/{host}:{int(port)}"


def endpoint_host(endpoint: str) -> str:
    """The host of ``<proto>/<host>:<port>`` (without IPv6 brackets)."""
    m = _ENDPOINT.match(check_endpoint(endpoint))
    assert m is not None
    return m.group(2).strip("[]")


def is_loopback(endpoint: str) -> bool:
    """The endpoint reaches (or listens on) this machine only: 127.0.0.0/8, ::1, localhost."""
    host = endpoint_host(endpoint)
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: another machine, as far as we can tell


def check_endpoint(endpoint: str) -> str:
    """The endpoint if it reads ``<proto>/<host>:<port>``; ValueError with an example otherwise."""
    m = _ENDPOINT.match(endpoint)
    if m is None or not 0 <= int(m.group(3)) <= 65535:
        raise ValueError(
            f"bus endpoint {endpoint!r}: expected <proto>/<host>:<port>, "
            "e.g. tcp/127.0.0.1:7447 or tcp/192.168.1.10:7447"
        )
    return endpoint


@dataclass(frozen=True)
class BusConfig:
    """How one process joins the bus."""

    mode: str = "client"
    connect: tuple[str, ...] = ()  # routers (or peers) to connect to
    listen: tuple[str, ...] = ()  # where this process accepts connections (router, peer)
    process: str = "bench"  # name used for heartbeats and in messages
    clock: ClockSource = ClockSource.WALL
    clock_master: bool = False  # lockstep only: this process owns and publishes bus time
    connect_timeout_s: float = 2.0  # client: wait this long for the router at open
    lease_s: float = 2.0  # a silent link is declared dead after this (keep-alive lease / 4)
    multicast_scouting: bool = False
    # Sending: every put is its own batch (``express``, lowest latency). A transmit queue then
    # holds ``tx_queue_batches`` samples per link, and a full queue (a receiver whose Python
    # callbacks are held up, e.g. waiting for the GIL) drops a sample only after
    # ``wait_before_drop_s``. Zenoh's defaults (2 batches, 1 ms) lose samples of a short burst
    # as soon as a receiving process is busy for a few milliseconds.
    express: bool = True
    tx_queue_batches: int = 16
    wait_before_drop_s: float = 0.01
    # mTLS with this process's certificate (hil.bus.security); None: plain links (loopback)
    security: BusSecurity | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(
                f"BusConfig.mode: must be one of {', '.join(MODES)}, got {self.mode!r}"
            )
        for name in ("connect", "listen"):
            value = getattr(self, name)
            if isinstance(value, str):
                raise TypeError(f"BusConfig.{name}: a tuple of endpoints, got the string {value!r}")
            for endpoint in value:
                check_endpoint(endpoint)
        if self.mode == "client" and not self.connect:
            raise ValueError(
                "BusConfig: a client needs a connect endpoint (the run's router), "
                "e.g. connect=('tcp/127.0.0.1:7447',)"
            )
        if self.mode == "router" and not self.listen:
            raise ValueError("BusConfig: a router needs a listen endpoint")
        if not isinstance(self.clock, ClockSource):
            raise TypeError(f"BusConfig.clock: a ClockSource, got {self.clock!r}")
        if self.clock_master and self.clock is not ClockSource.LOCKSTEP:
            raise ValueError("BusConfig.clock_master: only with clock=ClockSource.LOCKSTEP")
        # Zenoh 1.x asserts at most 16 batches when it builds a link's queue: with more, the
        # accepting side panics and the connection times out.
        if not 1 <= self.tx_queue_batches <= MAX_TX_QUEUE_BATCHES:
            raise ValueError(
                f"BusConfig.tx_queue_batches: 1 to {MAX_TX_QUEUE_BATCHES} (Zenoh's limit), "
                f"got {self.tx_queue_batches}"
            )
        if not 0.0 <= self.wait_before_drop_s <= 1.0:
            raise ValueError(
                f"BusConfig.wait_before_drop_s: 0 to 1 s, got {self.wait_before_drop_s}"
            )
        for name in ("connect_timeout_s", "lease_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"BusConfig.{name}: must be > 0, got {getattr(self, name)}")
        if self.security is not None:
            plain = [e for e in (*self.connect, *self.listen) if not e.startswith("tls/")]
            if plain:
                raise ValueError(
                    f"BusConfig: security {self.security.identity!r} needs tls/ endpoints, got "
                    f"{', '.join(plain)} (e.g. tls/127.0.0.1:7447)"
                )

    def zenoh_config(self) -> zenoh.Config:
        """The Zenoh 1.x configuration of this process."""
        cfg = zenoh.Config()
        cfg.insert_json5("mode", json.dumps(self.mode))
        cfg.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        cfg.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        cfg.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        if not self.multicast_scouting:
            # Zenoh waits scouting/delay (500 ms) at open for peers that scouting could find; with
            # no scouting there are none to wait for (a router opened in 0.50 s, now in 0.003 s)
            cfg.insert_json5("scouting/delay", "0")
        if self.mode == "client":
            cfg.insert_json5("connect/timeout_ms", str(int(self.connect_timeout_s * 1000)))
        cfg.insert_json5("transport/link/tx/lease", str(int(self.lease_s * 1000)))
        queue = "transport/link/tx/queue"
        cfg.insert_json5(f"{queue}/size/data", str(self.tx_queue_batches))
        cfg.insert_json5(
            f"{queue}/congestion_control/drop/wait_before_drop",
            str(round(self.wait_before_drop_s * 1e6)),  # microseconds
        )
        if self.security is not None:
            self.security.apply(cfg, router=self.mode == "router")
        return cfg


def free_tcp_port(host: str = LOOPBACK) -> int:
    """A TCP port free on ``host`` right now (bind to port 0 and read it back)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])
