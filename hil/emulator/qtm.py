"""Qualisys QTM stand-in: the real-time (RT) server of QTM as qtm-rt sees it (DESIGN.md §6).

It serves the QTM RT protocol over TCP, little-endian (what QTM offers on port 22223, base port
22222 + 1; here the port is chosen free by default, see :attr:`QtmStandin.port`), so the
unmodified ``qtm-rt`` client is exercised. Facts and sources: ``shared/notes/protocols.md`` §5.

Packets: ``Size`` uint32 (including the 8-byte header) + ``Type`` uint32, then the body. Types
0 Error, 1 Command, 2 XML, 3 Data, 4 No More Data, 6 Event; text bodies are NUL-terminated ASCII.
On accept the server sends the command packet ``QTM RT Interface connected`` (no trailing
period: qtm-rt filters exactly that text and would pair every later response with the wrong
request otherwise). Commands, case-insensitive, answered in order:

* ``Version [n.n]`` -> ``Version set to n.n`` (1.1 ... 1.25) or ``Version is n.n``; another
  version gets the Error ``Version NOT supported``.
* ``QTMVersion`` -> ``QTM Version is ...``; ``ByteOrder`` -> ``Byte order is little endian``.
* ``GetState`` -> an Event packet: 3 (capture started) while frames are being published, 4
  (capture stopped) after :meth:`QtmStandin.end_measurement`, 1 (connected) before any frame.
* ``GetParameters All | General | 6D`` (any combination) -> XML packet
  ``<QTM_Parameters_Ver_n.n>`` with ``<General><Frequency>`` and ``<The_6D>``: ``<Bodies>``,
  one ``<Body><Name>`` per body in frame order, ``<Euler>``. Other parameter groups: Error.
* ``GetCurrentFrame 6D`` -> the last frame as a Data packet (No More Data if none).
* ``StreamFrames AllFrames | Frequency:n | FrequencyDivisor:n 6D`` -> no text reply; from then
  on every published frame (AllFrames), every n-th (FrequencyDivisor:n) or frames about n Hz
  apart in frame time (Frequency:n) go to this client as Data packets. If no measurement is
  running, a No More Data packet is sent at once (as QTM does; it also completes qtm-rt's
  ``stream_frames``). ``StreamFrames Stop`` ends the stream, without a reply. UDP streaming and
  components other than 6D are refused with an Error.
* Anything else: Error ``Parse error`` (QTM's answer to an unknown command). XML packets from a
  client (settings) get the Error ``Command not supported.``; packets of other types are
  counted and ignored.

Data packet (type 3): timestamp int64 (µs, the ``t_us`` given to :meth:`QtmStandin.
publish_frame`), frame number uint32 (counting publish_frame calls from 1), component count
uint32 = 1; the 6D component (type 5): size uint32 (8 + 8 + 48 per body), type uint32, body
count int32, 2D drop rate uint16 = 0, 2D out-of-sync rate uint16 = 0; per body, in the order of
``QtmStandinConfig.bodies`` (= the XML order), 12 float32:

* ``x, y, z``: position in **millimetres** in the QTM global frame, which is the bench's world
  frame (z up, the frame the plant emulator publishes its mocap poses in);
* ``rot[0..8]``: the body-to-world rotation matrix **column by column** (``rot[0:3]`` is the
  first column, i.e. the body x axis in world coordinates), the order QTM's 6D export uses and
  :func:`hil.frames.rotation_from_qtm_rot` reads. The RT documentation does not spell out the
  order and qtm-rt passes the 9 floats through unchanged, so this is the one convention the
  stand-in and :mod:`drivers.mocap` share.
* A body that is not tracked in a frame (``None`` or absent from ``bodies``) is sent with all 12
  floats NaN, which is how QTM marks an untracked 6D body.

Robustness: any input is counted in :class:`QtmCounters` and never crashes the server. An
unknown or malformed command gets an Error packet and changes nothing. A size field below 8 or
above ``max_packet_bytes`` breaks the framing: that client is dropped. A client that stops inside
a packet for ``partial_timeout_s``, closes inside one, or does not read its data
(``max_backlog_bytes`` queued) is dropped too. Other clients are never affected.

Threading: :meth:`QtmStandin.start` runs the server on its own thread (non-blocking sockets and
a selector); :meth:`publish_frame` and :meth:`end_measurement` may be called from any thread
(the plant emulator calls publish_frame at the mocap rate) and only queue the frame; the server
thread sends it to every streaming client. Faults (:class:`QtmFaults`) may be changed while it
runs.
"""

from __future__ import annotations

import contextlib
import math
import re
import selectors
import socket
import struct
import threading
import time
import xml.etree.ElementTree as ET
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from hil.frames import rotation_from_quat

# Packet types (QTM RT protocol, "Packet types").
PACKET_ERROR = 0
PACKET_COMMAND = 1
PACKET_XML = 2
PACKET_DATA = 3
PACKET_NO_MORE_DATA = 4
PACKET_EVENT = 6
COMPONENT_6D = 5

# Events (QTM RT protocol, "Event packet").
EVENT_CONNECTED = 1
EVENT_CAPTURE_STARTED = 3
EVENT_CAPTURE_STOPPED = 4

HEADER = struct.Struct("<II")  # size (including the header), type
DATA_HEADER = struct.Struct("<qII")  # timestamp (µs), frame number, component count
COMPONENT_6D_HEADER = struct.Struct("<IIihh")  # size, type, body count, drop rate, out-of-sync
BODY_FLOATS = 12  # x, y, z (mm) + 9 rotation matrix elements
BODY_BYTES = 4 * BODY_FLOATS

GREETING = "QTM RT Interface connected"  # no trailing period (protocols.md §5, "Surprise")
DEFAULT_PORT = 22223  # QTM's little-endian port
PROTOCOL_VERSION = (1, 25)  # the newest version served; qtm-rt 3.1 asks for it
QTM_VERSION_TEXT = "QTM Version is 2024.2 (build 0, cablebench stand-in)"
PARSE_ERROR = "Parse error"
MM_PER_M = 1000.0


def packet(packet_type: int, body: bytes) -> bytes:
    """One RT packet: the 8-byte header (size including itself, type) and the body."""
    return HEADER.pack(HEADER.size + len(body), packet_type) + body


def text_packet(packet_type: int, text: str) -> bytes:
    """A command, error or XML packet: NUL-terminated ASCII."""
    return packet(packet_type, text.encode("ascii") + b"\0")


def qtm_rot_from_rotation(R: np.ndarray) -> np.ndarray:
    """The 9 RT/export rotation elements (column by column) of a 3x3 matrix; the inverse of
    :func:`hil.frames.rotation_from_qtm_rot`."""
    return np.asarray(R, dtype=float).reshape(3, 3).T.reshape(9)


def body_values(p_world_m: np.ndarray, q_wxyz: np.ndarray) -> np.ndarray:
    """The 12 wire floats of one tracked body: position in mm, then the rotation elements."""
    p = np.asarray(p_world_m, dtype=float).reshape(3)
    q = np.asarray(q_wxyz, dtype=float).reshape(4)
    return np.concatenate([p * MM_PER_M, qtm_rot_from_rotation(rotation_from_quat(q))])


def data_packet_6d(t_us: int, frame_number: int, values: np.ndarray) -> bytes:
    """A Data packet with one 6D component; ``values`` (n_bodies, 12) as :func:`body_values`."""
    v = np.asarray(values, dtype="<f4").reshape(-1, BODY_FLOATS)
    n = v.shape[0]
    component = COMPONENT_6D_HEADER.pack(
        COMPONENT_6D_HEADER.size + n * BODY_BYTES, COMPONENT_6D, n, 0, 0
    )
    body = DATA_HEADER.pack(int(t_us), int(frame_number) & 0xFFFFFFFF, 1) + component + v.tobytes()
    return packet(PACKET_DATA, body)


def parameters_xml(
    version: str, bodies: tuple[str, ...], frequency_hz: float, groups: tuple[str, ...]
) -> str:
    """The XML answer to ``GetParameters``: ``general`` and/or ``6d`` elements."""
    root = ET.Element(f"QTM_Parameters_Ver_{version}")
    if "general" in groups:
        general = ET.SubElement(root, "General")
        ET.SubElement(general, "Frequency").text = f"{frequency_hz:g}"
    if "6d" in groups:
        sixd = ET.SubElement(root, "The_6D")
        ET.SubElement(sixd, "Bodies").text = str(len(bodies))
        for name in bodies:
            body = ET.SubElement(sixd, "Body")
            ET.SubElement(body, "Name").text = name
            ET.SubElement(body, "RGBColor").text = "ffffff"
        euler = ET.SubElement(sixd, "Euler")
        for tag, angle in (("First", "Roll"), ("Second", "Pitch"), ("Third", "Yaw")):
            ET.SubElement(euler, tag).text = angle
    return ET.tostring(root, encoding="unicode")


@dataclass
class QtmFaults:
    """Fault injection; may be changed while running.

    drop_frames: frames are not sent (the stream goes silent; commands are still answered).
    latency_s: each Data packet leaves this long after publish_frame (command replies do not
      wait).
    stop_answering: commands are read, counted and ignored (no reply, no action).
    untracked: names of bodies sent as NaN whatever publish_frame was given (occlusion).
    """

    drop_frames: bool = False
    latency_s: float = 0.0
    stop_answering: bool = False
    untracked: frozenset[str] = frozenset()


@dataclass
class QtmCounters:
    """What came in and went out, and what was rejected and why."""

    connections: int = 0
    disconnects: int = 0  # clients gone, for any reason
    packets: int = 0  # complete packets received (any type)
    commands: int = 0  # commands answered or carried out
    frames_published: int = 0  # publish_frame calls
    frames_sent: int = 0  # Data packets queued to clients (streamed or current frame)
    frames_dropped: int = 0  # publish_frame calls not sent because of ``drop_frames``
    no_more_data_sent: int = 0
    ignored_commands: int = 0  # read while ``stop_answering``
    unknown_commands: int = 0  # answered with Parse error
    bad_arguments: int = 0  # a known command with arguments it cannot take (Error sent)
    bad_text: int = 0  # a command that is not ASCII text (Error sent)
    unsupported_packets: int = 0  # XML settings from a client (Error sent)
    bad_type: int = 0  # packets of a type a client does not send (ignored)
    bad_framing: int = 0  # size field < 8 or > max_packet_bytes: client dropped
    truncated: int = 0  # client closed or stalled inside a packet: client dropped
    slow_clients: int = 0  # output backlog over max_backlog_bytes: client dropped

    @property
    def rejected(self) -> int:
        return (
            self.unknown_commands
            + self.bad_arguments
            + self.bad_text
            + self.unsupported_packets
            + self.bad_type
            + self.bad_framing
            + self.truncated
        )


@dataclass(frozen=True)
class QtmStandinConfig:
    """Where the stand-in listens, the bodies it knows and its input limits."""

    host: str = "127.0.0.1"
    port: int = 0  # 0: chosen free by the OS (see ``QtmStandin.port``); QTM uses 22223
    bodies: tuple[str, ...] = ("quadrotor", "payload", "platform")  # 6D bodies in frame order
    frequency_hz: float = 100.0  # the capture rate reported in GetParameters General
    max_packet_bytes: int = 65536  # a larger size field breaks the framing
    partial_timeout_s: float = 2.0  # a packet must complete within this
    max_backlog_bytes: int = 1 << 20  # unsent bytes per client before it is dropped

    def __post_init__(self) -> None:
        if isinstance(self.bodies, str) or not self.bodies:
            raise ValueError("QtmStandinConfig.bodies: a non-empty tuple of body names")
        if len(set(self.bodies)) != len(self.bodies):
            raise ValueError(f"QtmStandinConfig.bodies: names must be unique, got {self.bodies}")
        for name in self.bodies:
            if not name or name != name.strip() or not name.isascii():
                raise ValueError(f"QtmStandinConfig.bodies: bad body name {name!r}")
        if not self.frequency_hz > 0.0:
            raise ValueError(f"QtmStandinConfig.frequency_hz: must be > 0, got {self.frequency_hz}")
        if self.max_packet_bytes < 64 or not self.partial_timeout_s > 0.0:
            raise ValueError("QtmStandinConfig: max_packet_bytes >= 64, partial_timeout_s > 0")
        if self.max_backlog_bytes < self.max_packet_bytes:
            raise ValueError("QtmStandinConfig.max_backlog_bytes: must be >= max_packet_bytes")


@dataclass
class _Client:
    """One connection's state; owned by the server thread."""

    sock: socket.socket
    address: str
    version: str = "1.1"  # the protocol default until Version is sent
    rx: bytearray = field(default_factory=bytearray)
    tx: bytearray = field(default_factory=bytearray)
    rx_since: float | None = None  # monotonic time the pending partial packet began
    streaming: bool = False
    divisor: int = 1  # FrequencyDivisor:n (1 for AllFrames)
    period_us: float = 0.0  # Frequency:n as a frame-time period (0: off)
    frames_seen: int = 0  # frames offered since the stream started (for the divisor)
    next_due_us: float | None = None  # frame time the next Frequency:n frame is due
    writing: bool = False  # registered for EVENT_WRITE


@dataclass(frozen=True)
class _Frame:
    due: float  # monotonic time to send
    t_us: int
    data: bytes  # the whole Data packet, or b"" for No More Data


class QtmStandin:
    """The QTM RT server on its own thread; feed it with :meth:`publish_frame`."""

    def __init__(
        self, config: QtmStandinConfig | None = None, faults: QtmFaults | None = None
    ) -> None:
        self.config = config or QtmStandinConfig()
        self.faults = faults or QtmFaults()
        self.counters = QtmCounters()
        self._lock = threading.Lock()  # guards counters, the outbox and the measurement state
        self._outbox: deque[_Frame] = deque()
        self._frame_number = 0
        self._last_frame: bytes | None = None
        self._measuring: bool | None = None  # None: never started
        self._clients: dict[socket.socket, _Client] = {}
        self._kick = False
        self._closed = False
        self._stop = threading.Event()
        self._selector = selectors.DefaultSelector()
        self._listener = socket.create_server((self.config.host, self.config.port))
        self._listener.setblocking(False)
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._selector.register(self._listener, selectors.EVENT_READ)
        self._selector.register(self._wake_r, selectors.EVENT_READ)
        self._thread = threading.Thread(target=self._run, name="qtm-standin", daemon=True)
        self.error: BaseException | None = None  # what stopped the server thread, if anything

    # --- public ---------------------------------------------------------------------------
    @property
    def port(self) -> int:
        """The TCP port the server listens on."""
        return int(self._listener.getsockname()[1])

    @property
    def host(self) -> str:
        return str(self._listener.getsockname()[0])

    @property
    def clients(self) -> int:
        """Connected clients."""
        with self._lock:
            return len(self._clients)

    @property
    def streaming_clients(self) -> int:
        """Clients with a running StreamFrames."""
        with self._lock:
            return sum(1 for c in self._clients.values() if c.streaming)

    def start(self) -> QtmStandin:
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the server thread and close every socket."""
        self._stop.set()
        self._wake()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        if not self._thread.is_alive():
            self._close_all()

    def __enter__(self) -> QtmStandin:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def publish_frame(
        self, t_us: int, bodies: Mapping[str, tuple[np.ndarray, np.ndarray] | None]
    ) -> int:
        """Queue one frame at capture time ``t_us`` (µs) for every streaming client; returns its
        frame number. ``bodies`` maps body names to ``(p_world_m (3,), q_wxyz (4,))`` (world
        frame z up, body to world) or None; a body left out or None is sent untracked (NaN)."""
        unknown = set(bodies) - set(self.config.bodies)
        if unknown:
            raise ValueError(
                f"publish_frame: unknown bodies {sorted(unknown)}; "
                f"the stand-in knows {list(self.config.bodies)}"
            )
        values = np.full((len(self.config.bodies), BODY_FLOATS), np.nan)
        untracked = self.faults.untracked
        for i, name in enumerate(self.config.bodies):
            pose = bodies.get(name)
            if pose is not None and name not in untracked:
                values[i] = body_values(pose[0], pose[1])
        due = time.monotonic() + max(0.0, self.faults.latency_s)
        drop = self.faults.drop_frames
        with self._lock:
            self._frame_number += 1
            number = self._frame_number
            data = data_packet_6d(t_us, number, values)
            self._last_frame = data
            self._measuring = True
            self.counters.frames_published += 1
            if drop:
                self.counters.frames_dropped += 1
            else:
                self._outbox.append(_Frame(due, int(t_us), data))
        if not drop:
            self._wake()
        return number

    def end_measurement(self) -> None:
        """The measurement stops: streaming clients get No More Data (after queued frames)."""
        with self._lock:
            self._measuring = False
            self._outbox.append(_Frame(time.monotonic(), 0, b""))
        self._wake()

    def kick_clients(self) -> None:
        """Close every client connection (as when QTM closes its RT server)."""
        with self._lock:
            self._kick = True
        self._wake()

    # --- server thread ----------------------------------------------------------------------
    def _wake(self) -> None:
        with contextlib.suppress(OSError):  # full (a wake-up is pending anyway) or closed
            self._wake_w.send(b"\0")

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                timeout = self._timeout()
                for key, events in self._selector.select(timeout):
                    sock = key.fileobj
                    if sock is self._listener:
                        self._accept()
                    elif sock is self._wake_r:
                        with contextlib.suppress(OSError):
                            self._wake_r.recv(4096)
                    else:
                        assert isinstance(sock, socket.socket)
                        client = self._clients.get(sock)
                        if client is None:
                            continue
                        if events & selectors.EVENT_READ:
                            self._receive(client)
                        if events & selectors.EVENT_WRITE and sock in self._clients:
                            self._flush(client)
                self._housekeeping()
        except BaseException as exc:  # reported to whoever owns the stand-in
            self.error = exc
        finally:
            self._close_all()

    def _timeout(self) -> float:
        now = time.monotonic()
        timeout = 0.05
        with self._lock:
            if self._outbox:
                timeout = min(timeout, max(0.0, self._outbox[0].due - now))
        return timeout

    def _housekeeping(self) -> None:
        now = time.monotonic()
        with self._lock:
            kick, self._kick = self._kick, False
            due: list[_Frame] = []
            while self._outbox and self._outbox[0].due <= now:
                due.append(self._outbox.popleft())
        if kick:
            for client in list(self._clients.values()):
                self._drop(client)
        for frame in due:
            for client in list(self._clients.values()):
                if client.streaming:
                    self._offer(client, frame)
        limit = self.config.partial_timeout_s
        for client in list(self._clients.values()):
            if client.rx_since is not None and now - client.rx_since > limit:
                self._count("truncated")
                self._drop(client)

    def _offer(self, client: _Client, frame: _Frame) -> None:
        """Send a streamed frame to a client if its frame selection takes it."""
        if not frame.data:
            self._count("no_more_data_sent")  # before: the client may react at once
            self._send(client, packet(PACKET_NO_MORE_DATA, b""))
            return
        client.frames_seen += 1
        if (client.frames_seen - 1) % client.divisor:
            return
        period = client.period_us
        if period > 0.0:
            due = client.next_due_us
            if due is None or frame.t_us < due - 2.0 * period:
                due = float(frame.t_us)  # the first frame, or frame time went backwards
            if frame.t_us < due:
                return
            due += period
            client.next_due_us = due if due > frame.t_us else frame.t_us + period
        self._count("frames_sent")  # counted first, like every packet a client may react to
        self._send(client, frame.data)

    def _accept(self) -> None:
        try:
            sock, address = self._listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            return
        sock.setblocking(False)
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        client = _Client(sock, f"{address[0]}:{address[1]}")
        with self._lock:
            self._clients[sock] = client
            self.counters.connections += 1
        self._selector.register(sock, selectors.EVENT_READ)
        self._send(client, text_packet(PACKET_COMMAND, GREETING))

    def _receive(self, client: _Client) -> None:
        try:
            data = client.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop(client)
            return
        if not data:
            if client.rx:
                self._count("truncated")
            self._drop(client)
            return
        client.rx += data
        self._parse(client)

    def _parse(self, client: _Client) -> None:
        """Handle every complete packet in the client's input buffer."""
        rx = client.rx
        offset = 0
        while len(rx) - offset >= HEADER.size:
            size, packet_type = HEADER.unpack_from(rx, offset)
            if size < HEADER.size or size > self.config.max_packet_bytes:
                self._count("bad_framing")
                self._drop(client)
                return
            if len(rx) - offset < size:
                break
            body = bytes(rx[offset + HEADER.size : offset + size])
            offset += size
            self._count("packets")
            self._handle(client, packet_type, body)
            if client.sock not in self._clients:
                return
        del rx[:offset]
        if not rx:
            client.rx_since = None
        elif offset or client.rx_since is None:
            client.rx_since = time.monotonic()  # a new partial packet began

    def _handle(self, client: _Client, packet_type: int, body: bytes) -> None:
        if packet_type not in (PACKET_COMMAND, PACKET_XML):
            self._count("bad_type")
            return
        if self.faults.stop_answering:
            self._count("ignored_commands")
            return
        if packet_type == PACKET_XML:
            self._count("unsupported_packets")
            self._error(client, "Command not supported.")
            return
        text_bytes = body.split(b"\0", 1)[0]
        try:
            text = text_bytes.decode("ascii")
        except UnicodeDecodeError:
            self._count("bad_text")
            self._error(client, PARSE_ERROR)
            return
        if not text.isprintable():
            self._count("bad_text")
            self._error(client, PARSE_ERROR)
            return
        words = text.lower().split()
        if not words:
            self._count("unknown_commands")
            self._error(client, PARSE_ERROR)
            return
        self._command(client, words[0], words[1:])

    def _command(self, client: _Client, name: str, args: list[str]) -> None:
        """Carry out one command (lower-case words)."""
        if name == "version":
            self._version(client, args)
        elif name == "qtmversion" and not args:
            self._reply(client, QTM_VERSION_TEXT)
        elif name == "byteorder" and not args:
            self._reply(client, "Byte order is little endian")
        elif name == "getstate" and not args:
            with self._lock:
                measuring = self._measuring
            event = EVENT_CAPTURE_STARTED if measuring else EVENT_CAPTURE_STOPPED
            if measuring is None:
                event = EVENT_CONNECTED
            self._count("commands")
            self._send(client, packet(PACKET_EVENT, bytes([event])))
        elif name == "getparameters":
            self._get_parameters(client, args)
        elif name == "getcurrentframe":
            self._get_current_frame(client, args)
        elif name == "streamframes":
            self._stream_frames(client, args)
        elif name in ("qtmversion", "byteorder", "getstate"):
            self._bad_arguments(client, f"{name} takes no arguments")
        else:
            self._count("unknown_commands")
            self._error(client, PARSE_ERROR)

    def _version(self, client: _Client, args: list[str]) -> None:
        if not args:
            self._reply(client, f"Version is {client.version}")
            return
        match = re.fullmatch(r"(\d{1,3})\.(\d{1,3})", args[0]) if len(args) == 1 else None
        if match is None:
            self._bad_arguments(client, "Version NOT supported")
            return
        major, minor = int(match[1]), int(match[2])
        if major != PROTOCOL_VERSION[0] or not 1 <= minor <= PROTOCOL_VERSION[1]:
            self._bad_arguments(client, "Version NOT supported")
            return
        client.version = f"{major}.{minor}"
        self._reply(client, f"Version set to {client.version}")

    def _get_parameters(self, client: _Client, args: list[str]) -> None:
        served = {"all": ("general", "6d"), "general": ("general",), "6d": ("6d",)}
        if not args or any(a not in served for a in args):
            other = [a for a in args if a not in served]
            self._bad_arguments(client, f"Parameters not available: {' '.join(other) or '-'}")
            return
        groups = tuple(g for a in args for g in served[a])
        xml = parameters_xml(client.version, self.config.bodies, self.config.frequency_hz, groups)
        self._count("commands")
        self._send(client, text_packet(PACKET_XML, xml))

    def _components_ok(self, client: _Client, components: list[str]) -> bool:
        if not components or any(c != "6d" for c in components):
            other = [c for c in components if c != "6d"]
            self._bad_arguments(client, f"Components not available: {' '.join(other) or '-'}")
            return False
        return True

    def _get_current_frame(self, client: _Client, args: list[str]) -> None:
        if not self._components_ok(client, args):
            return
        with self._lock:
            data = self._last_frame if self._measuring else None
        self._count("commands")
        if data is None:
            self._count("no_more_data_sent")  # before: the client may react at once
            self._send(client, packet(PACKET_NO_MORE_DATA, b""))
        else:
            self._count("frames_sent")
            self._send(client, data)

    def _stream_frames(self, client: _Client, args: list[str]) -> None:
        if args == ["stop"]:
            client.streaming = False
            self._count("commands")
            return
        if not args:
            self._bad_arguments(client, PARSE_ERROR)
            return
        rate, components = args[0], args[1:]
        divisor, period_us = 1, 0.0
        if rate.startswith("frequencydivisor:"):
            value = rate.partition(":")[2]
            if not value.isdigit() or not 1 <= int(value) <= 1_000_000:
                self._bad_arguments(client, f"Bad frequency divisor: {value}")
                return
            divisor = int(value)
        elif rate.startswith("frequency:"):
            try:
                hz = float(rate.partition(":")[2])
            except ValueError:
                hz = math.nan
            if not 0.0 < hz <= 1e6:
                self._bad_arguments(client, f"Bad frequency: {rate.partition(':')[2]}")
                return
            period_us = 1e6 / hz
        elif rate != "allframes":
            self._bad_arguments(client, PARSE_ERROR)
            return
        if any(c.startswith("udp") for c in components):
            self._bad_arguments(client, "UDP streaming is not supported")
            return
        if not self._components_ok(client, components):
            return
        client.streaming = True
        client.divisor, client.period_us = divisor, period_us
        client.frames_seen, client.next_due_us = 0, None
        self._count("commands")
        with self._lock:
            measuring = bool(self._measuring)
        if not measuring:
            self._count("no_more_data_sent")  # before: the client may react at once
            self._send(client, packet(PACKET_NO_MORE_DATA, b""))

    def _reply(self, client: _Client, text: str) -> None:
        self._count("commands")
        self._send(client, text_packet(PACKET_COMMAND, text))

    def _bad_arguments(self, client: _Client, text: str) -> None:
        self._count("bad_arguments")
        self._error(client, text)

    def _error(self, client: _Client, text: str) -> None:
        self._send(client, text_packet(PACKET_ERROR, text))

    def _count(self, name: str) -> None:
        with self._lock:
            setattr(self.counters, name, getattr(self.counters, name) + 1)

    def _send(self, client: _Client, data: bytes) -> None:
        if client.sock not in self._clients:
            return
        if len(client.tx) + len(data) > self.config.max_backlog_bytes:
            self._count("slow_clients")
            self._drop(client)
            return
        client.tx += data
        self._flush(client)

    def _flush(self, client: _Client) -> None:
        """Write what the socket takes; wait for EVENT_WRITE for the rest."""
        while client.tx:
            try:
                sent = client.sock.send(client.tx)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._drop(client)
                return
            del client.tx[:sent]
        want_write = bool(client.tx)
        if want_write != client.writing:
            client.writing = want_write
            events = selectors.EVENT_READ | (selectors.EVENT_WRITE if want_write else 0)
            self._selector.modify(client.sock, events)

    def _drop(self, client: _Client) -> None:
        with self._lock:
            if self._clients.pop(client.sock, None) is None:
                return
            self.counters.disconnects += 1
        with contextlib.suppress(KeyError, ValueError, OSError):
            self._selector.unregister(client.sock)
        with contextlib.suppress(OSError):
            client.sock.close()

    def _close_all(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        for client in list(self._clients.values()):
            self._drop(client)
        for sock in (self._listener, self._wake_r, self._wake_w):
            with contextlib.suppress(KeyError, ValueError, OSError):
                self._selector.unregister(sock)
            with contextlib.suppress(OSError):
                sock.close()
        with contextlib.suppress(OSError, RuntimeError):
            self._selector.close()
