"""Process supervision of a bench run: what ends the run, and what a child does when the runner
is gone.

* :func:`interrupt_on_signals`: in the runner, SIGINT, SIGTERM and SIGHUP raise
  :class:`Interrupted`, so every way of stopping ``hil bench`` goes through the same ordered
  shutdown (controller, drivers, emulator, router; the recording closed).
* :func:`die_with_parent`: in each child, the kernel sends ``PARENT_DEATH_SIGNAL`` when the
  runner dies, even by SIGKILL (Linux ``PR_SET_PDEATHSIG``); the child handles it as a stop
  signal and takes its device to the safe state. A runner that died before the child set this
  up is caught by comparing the parent's pid with ``HIL_PARENT_PID``.
* :class:`SignalFlag`: what a signal handler sets and a loop waits on. Not a
  ``threading.Event``: its ``set()`` takes the lock its ``wait()`` holds, and a handler that runs
  in the main thread while that thread is inside ``wait()`` blocks on it for ever.
* :func:`check_listen_free`, :func:`check_connect_reachable`: a busy ``--listen`` port or an
  unreachable ``--connect`` is found before anything starts.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import select
import signal
import socket
import threading
from collections.abc import Iterator
from types import FrameType

PARENT_PID_ENV = "HIL_PARENT_PID"
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
# What the kernel sends a child when its runner dies. A signal of its own: the child cannot tell
# the runner's death from getppid() at that instant (a multithreaded parent's children are
# handed to one of its other threads first, with the same pid), and it must know, since the
# emulator and the router then stay a little longer for the drivers' safe states.
PARENT_DEATH_SIGNAL = signal.SIGUSR1
NODE_STOP_SIGNALS = (*STOP_SIGNALS, PARENT_DEATH_SIGNAL)  # what stops a bench child
CONNECT_CHECK_TIMEOUT_S = 2.0
# After the runner's death the emulator serves the devices, and the router the bus, this much
# longer (s), so that the drivers, signalled at the same instant, reach their safe states.
ORPHAN_GRACE_S = 1.0


class SignalFlag:
    """A flag that a signal handler may set: ``set()`` takes no lock, it writes one byte to a
    pipe that ``wait()`` selects on (the self-pipe pattern), so a handler that runs while the
    main thread is inside ``wait()`` cannot block on it. Once set it stays set.

    The API is ``threading.Event``'s without ``clear()``; any thread may wait.
    """

    def __init__(self) -> None:
        self._read_fd, self._write_fd = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
        self._set = False

    def set(self) -> None:
        self._set = True
        with contextlib.suppress(BlockingIOError):  # the pipe already holds a byte: enough
            os.write(self._write_fd, b"\0")

    def is_set(self) -> bool:
        return self._set

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until set or ``timeout_s`` has passed; True if set. A signal that interrupts
        the wait runs its handler and the wait goes on (PEP 475), seeing the byte if it set
        the flag."""
        if not self._set:
            select.select([self._read_fd], [], [], timeout_s)
        return self._set

    def close(self) -> None:
        os.close(self._read_fd)
        os.close(self._write_fd)


class Interrupted(BaseException):
    """The runner was asked to stop by a signal; ``signal_name`` says which."""

    def __init__(self, signal_name: str) -> None:
        super().__init__(signal_name)
        self.signal_name = signal_name


@contextlib.contextmanager
def interrupt_on_signals() -> Iterator[None]:
    """Within the block, SIGINT / SIGTERM / SIGHUP raise :class:`Interrupted` (in the main
    thread; elsewhere the handlers cannot be installed and the block runs unchanged)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, _frame: FrameType | None) -> None:
        raise Interrupted(signal.Signals(signum).name)

    previous = {sig: signal.signal(sig, handler) for sig in STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


@contextlib.contextmanager
def signals_deferred() -> Iterator[list[str]]:
    """Within the block (the ordered shutdown), stop signals are noted, not raised: a second
    Ctrl-C must not cut the shutdown that takes the devices to their safe states."""
    noted: list[str] = []
    if threading.current_thread() is not threading.main_thread():
        yield noted
        return

    def handler(signum: int, _frame: FrameType | None) -> None:
        noted.append(signal.Signals(signum).name)

    previous = {sig: signal.signal(sig, handler) for sig in STOP_SIGNALS}
    try:
        yield noted
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def child_environment() -> dict[str, str]:
    """The variables a child needs to notice its runner's death (see :func:`die_with_parent`)."""
    return {PARENT_PID_ENV: str(os.getpid())}


def die_with_parent(sig: int = PARENT_DEATH_SIGNAL) -> bool:
    """Ask the kernel for ``sig`` when this process's parent dies; True if it is set up.

    Called first thing in a bench child. If the parent named by ``HIL_PARENT_PID`` is already
    gone (it died before this call), ``sig`` is sent to this process at once.
    """
    expected = os.environ.get(PARENT_PID_ENV)
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        ok = libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        ok = False
    if expected is not None and parent_gone():
        os.kill(os.getpid(), sig)
    return ok


def parent_gone() -> bool:
    """True if the runner named by ``HIL_PARENT_PID`` is no longer this process's parent."""
    expected = os.environ.get(PARENT_PID_ENV)
    return expected is not None and expected.isdigit() and os.getppid() != int(expected)


def write_ready_file(path: str | os.PathLike[str], content: dict[str, str]) -> None:
    """Announce a node's endpoints: the JSON written whole under a temporary name, then renamed
    into place, so that whoever waits for ``path`` never reads half of it."""
    final = os.fspath(path)
    partial = f"{final}.partial"
    with open(partial, "w") as f:
        json.dump(content, f)
    os.replace(partial, final)


def _host_port(endpoint: str) -> tuple[str, int]:
    """(host, port) of a Zenoh locator such as ``tcp/127.0.0.1:7447`` or ``tls/[::1]:7447``."""
    _, _, address = endpoint.partition("/")
    address = address.split("#", 1)[0]
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise ValueError(f"endpoint {endpoint!r}: expected PROTOCOL/HOST:PORT")
    return host.strip("[]"), int(port)


def check_listen_free(endpoint: str) -> None:
    """ValueError naming ``endpoint`` if its TCP port cannot be bound here (busy, or an address
    this machine does not have)."""
    host, port = _host_port(endpoint)
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError as exc:
            raise ValueError(f"--listen {endpoint}: cannot listen there ({exc.strerror})") from None


def check_connect_reachable(endpoint: str, timeout_s: float = CONNECT_CHECK_TIMEOUT_S) -> None:
    """ValueError naming ``endpoint`` if nothing accepts a TCP connection there."""
    host, port = _host_port(endpoint)
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ValueError(f"--connect {endpoint}: no router answers there ({reason})") from None
