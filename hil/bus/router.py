"""The run's own Zenoh router: in this process (:class:`Router`) or as a child process
(:class:`RouterProcess`, also ``python -m hil.bus.router --listen tcp/127.0.0.1:7447``).

By default a run listens on a free loopback port and its bench processes are clients of it;
``--listen tcp/0.0.0.0:7447`` lets other machines join, ``--connect`` skips the local router
and joins someone else's (a ``zenohd`` or another run's router).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from types import TracebackType

import zenoh

from hil.bus.config import LOOPBACK, BusConfig, check_endpoint, free_tcp_port, loopback_endpoint
from hil.bus.session import BusError

READY_LINE = "hil-bus-router ready"
_BIND_ATTEMPTS = 3


def _client_endpoint(listen_endpoint: str) -> str:
    """Where a local client connects to reach a router listening on ``listen_endpoint``."""
    proto, rest = listen_endpoint.split("/", 1)
    host, port = rest.rsplit(":", 1)
    if host in ("0.0.0.0", "[::]"):
        host = LOOPBACK
    return f"{proto}/{host}:{port}"


class Router:
    """A Zenoh session in router mode inside this process."""

    def __init__(self, listen: Sequence[str] = (), lease_s: float = 2.0) -> None:
        self._chosen = not listen  # we pick the port, so we may pick another one if it is taken
        self.listen = tuple(check_endpoint(e) for e in listen)
        self.lease_s = lease_s
        self._session: zenoh.Session | None = None

    @property
    def endpoint(self) -> str:
        """The endpoint local clients connect to."""
        if not self.listen:
            raise BusError("router: not open yet (no endpoint chosen)")
        return _client_endpoint(self.listen[0])

    def client_config(self, process: str, **fields: object) -> BusConfig:
        """A client configuration for one bench process of this run."""
        return BusConfig(mode="client", connect=(self.endpoint,), process=process, **fields)  # type: ignore[arg-type]

    def open(self) -> Router:
        if self._session is not None:
            return self
        attempts = _BIND_ATTEMPTS if self._chosen else 1
        for attempt in range(attempts):
            if self._chosen:
                self.listen = (loopback_endpoint(free_tcp_port()),)
            config = BusConfig(mode="router", listen=self.listen, lease_s=self.lease_s)
            try:
                self._session = zenoh.open(config.zenoh_config())
                return self
            except zenoh.ZError as exc:
                if attempt == attempts - 1:
                    raise BusError(
                        f"router: cannot listen on {', '.join(self.listen)}: {exc}"
                    ) from exc
        return self

    def close(self) -> None:
        if self._session is not None:
            self._session.close()
            self._session = None

    @property
    def is_open(self) -> bool:
        return self._session is not None

    def __enter__(self) -> Router:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class RouterProcess:
    """A router in a child Python process; ``kill()`` simulates the router machine dying."""

    def __init__(
        self, listen: Sequence[str] = (), lease_s: float = 2.0, start_timeout_s: float = 20.0
    ) -> None:
        self.listen = tuple(check_endpoint(e) for e in listen) or (
            loopback_endpoint(free_tcp_port()),
        )
        self.lease_s = lease_s
        self.start_timeout_s = start_timeout_s
        self._proc: subprocess.Popen[bytes] | None = None

    @property
    def endpoint(self) -> str:
        return _client_endpoint(self.listen[0])

    def client_config(self, process: str, **fields: object) -> BusConfig:
        return BusConfig(mode="client", connect=(self.endpoint,), process=process, **fields)  # type: ignore[arg-type]

    def start(self) -> RouterProcess:
        """Start the child and wait (bounded) until it listens."""
        if self.alive:
            return self
        cmd = [sys.executable, "-m", "hil.bus.router", "--lease", str(self.lease_s)]
        for endpoint in self.listen:
            cmd += ["--listen", endpoint]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        self._proc = proc
        assert proc.stdout is not None
        fd = proc.stdout.fileno()
        deadline = time.monotonic() + self.start_timeout_s
        out = b""
        while READY_LINE.encode() not in out:
            left = deadline - time.monotonic()
            if left <= 0.0 or not select.select([fd], [], [], left)[0]:
                break
            chunk = os.read(fd, 4096)
            if not chunk:  # the child exited
                break
            out += chunk
        else:
            return self
        self.kill()
        tail = out.decode(errors="replace").strip().splitlines()[-5:]
        raise BusError(
            f"router process on {', '.join(self.listen)} did not start within "
            f"{self.start_timeout_s} s: " + (" | ".join(tail) or "no output")
        )

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def kill(self) -> None:
        """SIGKILL: the router vanishes without closing its links."""
        if self._proc is not None:
            if self._proc.poll() is None:
                self._proc.kill()
            self._proc.wait(timeout=10.0)
            if self._proc.stdout is not None:
                self._proc.stdout.close()
            self._proc = None

    def stop(self, timeout_s: float = 5.0) -> None:
        """SIGTERM and wait; SIGKILL if it does not exit in time."""
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
            with contextlib.suppress(subprocess.TimeoutExpired):
                self._proc.wait(timeout=timeout_s)
        self.kill()

    def __enter__(self) -> RouterProcess:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()


@contextlib.contextmanager
def run_router(config: BusConfig) -> Iterator[BusConfig]:
    """The bus of one run: yields the configuration template of its client processes.

    ``config.mode == "router"``: open the run's own router on ``config.listen`` (in this
    process) for the duration; otherwise (``--connect``) use the router named there.
    """
    if config.mode != "router":
        yield config
        return
    with Router(config.listen, lease_s=config.lease_s) as router:
        yield dataclasses.replace(config, mode="client", connect=(router.endpoint,), listen=())


def main(argv: Sequence[str] | None = None) -> int:
    """Run a router until SIGTERM / SIGINT."""
    parser = argparse.ArgumentParser(prog="python -m hil.bus.router", description=__doc__)
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT")
    parser.add_argument("--lease", type=float, default=2.0, help="link lease, s")
    args = parser.parse_args(argv)
    listen = tuple(args.listen) or (loopback_endpoint(7447),)
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM, signal.SIGINT})
    try:
        router = Router(listen, lease_s=args.lease).open()
    except BusError as exc:
        print(exc, flush=True)
        return 1
    print(READY_LINE, flush=True)
    try:
        signal.sigwait({signal.SIGTERM, signal.SIGINT})
    finally:
        router.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
