"""The QTM RT stand-in: the unmodified qtm-rt client against it, and raw malformed input."""

from __future__ import annotations

import asyncio
import math
import socket
import struct
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import qtm_rt
from qtm_rt.packet import QRTEvent

from hil.emulator.qtm import (
    BODY_FLOATS,
    GREETING,
    PACKET_COMMAND,
    PACKET_DATA,
    PACKET_ERROR,
    PACKET_NO_MORE_DATA,
    PACKET_XML,
    QtmStandin,
    QtmStandinConfig,
    packet,
    qtm_rot_from_rotation,
    text_packet,
)
from hil.frames import quat_from_rotation, rotation_from_qtm_rot, rotation_from_quat

BODIES = ("quadrotor", "payload", "platform")
TIMEOUT_S = 3.0
FRAME_US = 10_000  # 100 Hz


@pytest.fixture
def standin() -> Iterator[QtmStandin]:
    with QtmStandin(QtmStandinConfig(bodies=BODIES, partial_timeout_s=0.3)) as s:
        yield s
        assert s.error is None


def random_pose(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A position within 2 m of the origin and a unit quaternion with w > 0."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return rng.uniform(-2.0, 2.0, 3), q * np.sign(q[0])


async def connect(port: int, timeout: float = TIMEOUT_S) -> Any:
    conn = await qtm_rt.connect("127.0.0.1", port, timeout=timeout)
    assert conn is not None, "qtm-rt could not connect to the stand-in"
    return conn


async def stream(conn: Any, frames: str = "allframes") -> asyncio.Queue[Any]:
    """Start a 6D stream; the packets land in the returned queue."""
    q: asyncio.Queue[Any] = asyncio.Queue()
    assert await conn.stream_frames(frames=frames, components=["6d"], on_packet=q.put_nowait) == (
        b"Ok"
    )
    return q


async def take(q: asyncio.Queue[Any], n: int, timeout: float = TIMEOUT_S) -> list[Any]:
    return [await asyncio.wait_for(q.get(), timeout) for _ in range(n)]


async def until(condition: Any, timeout: float = TIMEOUT_S) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        await asyncio.sleep(0.005)
    return True


async def serves_a_fresh_client(standin: QtmStandin) -> None:
    """A new qtm-rt client connects, asks, streams and decodes one frame correctly."""
    conn = await connect(standin.port)
    assert (await conn.byte_order()) == b"Byte order is little endian"
    q: asyncio.Queue[Any] = asyncio.Queue()
    started = asyncio.ensure_future(conn.stream_frames(components=["6d"], on_packet=q.put_nowait))
    p, quat = np.array([0.25, -0.5, 1.25]), np.array([1.0, 0.0, 0.0, 0.0])
    deadline = time.monotonic() + TIMEOUT_S
    while not started.done():  # with a measurement running, the first frame completes it
        standin.publish_frame(0, {})
        assert time.monotonic() < deadline, "stream_frames did not complete"
        await asyncio.sleep(0.01)
    assert started.result() == b"Ok"
    number = standin.publish_frame(123_456, {"quadrotor": (p, quat)})
    got = await asyncio.wait_for(q.get(), TIMEOUT_S)
    while got.framenumber != number:
        got = await asyncio.wait_for(q.get(), TIMEOUT_S)
    assert got.timestamp == 123_456
    position, rotation = got.get_6d()[1][0]
    assert tuple(position) == (250.0, -500.0, 1250.0)
    assert rotation.matrix == (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    await conn.stream_frames_stop()
    conn.disconnect()


# --- qtm-rt against the stand-in -------------------------------------------------------------


def test_handshake_versions_byte_order_and_6d_parameters(standin: QtmStandin) -> None:
    async def run() -> None:
        conn = await connect(standin.port)
        assert await conn.qtm_version() == b"QTM Version is 2024.2 (build 0, cablebench stand-in)"
        assert await conn.byte_order() == b"Byte order is little endian"
        root = ET.fromstring(await conn.get_parameters(["6d"]))
        assert root.tag == "QTM_Parameters_Ver_1.25"  # qtm-rt's Version 1.25 was taken
        assert root.findtext("The_6D/Bodies") == "3"
        assert [e.text for e in root.findall("The_6D/Body/Name")] == list(BODIES)
        assert root.find("General") is None
        everything = ET.fromstring(await conn.get_parameters(["all"]))
        assert everything.findtext("General/Frequency") == "100"
        assert len(everything.findall("The_6D/Body")) == 3
        with pytest.raises(qtm_rt.QRTCommandException, match="Parameters not available: 3d"):
            await conn.get_parameters(["3d"])
        # the error was paired with its own request: the next answer is the right one
        assert await conn.byte_order() == b"Byte order is little endian"
        assert await conn.get_state() == QRTEvent.EventConnected  # no frame published yet
        standin.publish_frame(0, {})
        assert await conn.get_state() == QRTEvent.EventCaptureStarted
        standin.end_measurement()
        assert await conn.get_state() == QRTEvent.EventCaptureStopped
        conn.disconnect()

    asyncio.run(run())
    assert standin.counters.connections == 1
    assert standin.counters.bad_arguments == 1


def test_unsupported_protocol_version_is_refused() -> None:
    with QtmStandin() as s:

        async def run() -> None:
            assert await qtm_rt.connect("127.0.0.1", s.port, version="2.0", timeout=1.0) is None
            conn = await qtm_rt.connect("127.0.0.1", s.port, version="1.19", timeout=1.0)
            assert conn is not None
            root = ET.fromstring(await conn.get_parameters(["6d"]))
            assert root.tag == "QTM_Parameters_Ver_1.19"
            conn.disconnect()

        asyncio.run(run())
        assert s.counters.bad_arguments == 1


def test_streamed_6d_frames_decode_exactly_as_published(standin: QtmStandin) -> None:
    rng = np.random.default_rng(20240611)
    published: list[dict[str, tuple[np.ndarray, np.ndarray] | None]] = []

    async def run() -> list[Any]:
        conn = await connect(standin.port)
        q = await stream(conn)  # no measurement yet: No More Data completes stream_frames
        assert standin.counters.no_more_data_sent == 1
        for k in range(20):
            bodies: dict[str, tuple[np.ndarray, np.ndarray] | None] = {
                "quadrotor": random_pose(rng),
                "payload": None if k % 5 == 4 else random_pose(rng),  # lost every 5th frame
                "platform": random_pose(rng),
            }
            if k == 7:
                del bodies["platform"]  # absent = untracked as well
            published.append(bodies)
            standin.publish_frame(1_000_000 + k * FRAME_US, bodies)
        packets = await take(q, 20)
        await conn.stream_frames_stop()
        conn.disconnect()
        return packets

    packets = asyncio.run(run())
    for k, (got, bodies) in enumerate(zip(packets, published, strict=True)):
        assert got.timestamp == 1_000_000 + k * FRAME_US
        assert got.framenumber == k + 1
        info, decoded = got.get_6d()
        assert info.body_count == 3
        for name, (position, rotation) in zip(BODIES, decoded, strict=True):
            pose = bodies.get(name)
            if pose is None:
                assert all(math.isnan(v) for v in (*position, *rotation.matrix)), (k, name)
                continue
            p, q = pose
            # on the wire: float32 millimetres and the column-major body-to-world matrix
            assert np.array_equal(np.array(position, dtype=np.float32), np.float32(p * 1000.0))
            R = rotation_from_quat(q)
            assert np.array_equal(
                np.array(rotation.matrix, dtype=np.float32), np.float32(qtm_rot_from_rotation(R))
            )
            assert np.allclose(np.array(position) / 1000.0, p, atol=1e-6)
            assert np.allclose(rotation_from_qtm_rot(np.array(rotation.matrix)), R, atol=1e-6)
            assert np.allclose(
                quat_from_rotation(rotation_from_qtm_rot(rotation.matrix)), q, atol=1e-6
            )
    assert standin.counters.frames_sent == 20


def test_rotation_elements_go_column_by_column() -> None:
    """Yaw +90 deg: the body x axis points along world y, so rot[0:3] = (0, 1, 0)."""
    with QtmStandin() as s:

        async def run() -> Any:
            conn = await connect(s.port)
            q = await stream(conn)
            s.publish_frame(
                0,
                {"quadrotor": (np.zeros(3), np.array([math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)]))},
            )
            (got,) = await take(q, 1)
            conn.disconnect()
            return got

        rot = np.array(asyncio.run(run()).get_6d()[1][0][1].matrix)
    assert np.allclose(rot, [0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0], atol=1e-7)


def test_current_frame_and_frame_selection(standin: QtmStandin) -> None:
    async def run() -> None:
        every = await connect(standin.port)
        halves = await connect(standin.port)
        quarter = await connect(standin.port)
        q_every = await stream(every)
        q_halves = await stream(halves, "frequencydivisor:2")
        q_quarter = await stream(quarter, "frequency:25")
        for k in range(12):
            standin.publish_frame(
                k * FRAME_US, {"quadrotor": (np.zeros(3), np.array([1.0, 0, 0, 0]))}
            )
        assert [p.framenumber for p in await take(q_every, 12)] == list(range(1, 13))
        assert [p.framenumber for p in await take(q_halves, 6)] == [1, 3, 5, 7, 9, 11]
        assert [p.framenumber for p in await take(q_quarter, 3)] == [1, 5, 9]  # 100 Hz -> 25 Hz
        await asyncio.sleep(0.1)
        assert q_halves.empty() and q_quarter.empty()
        await every.stream_frames_stop()
        current = await every.get_current_frame(["6d"])
        assert current.framenumber == 12
        with pytest.raises(qtm_rt.QRTCommandException, match="Components not available: 3d"):
            await every.stream_frames(components=["3d"], on_packet=lambda p: None)
        for conn in (every, halves, quarter):
            conn.disconnect()

    asyncio.run(run())


def test_two_clients_then_one_leaves_without_affecting_the_other(standin: QtmStandin) -> None:
    pose = (np.array([1.0, 2.0, 3.0]), np.array([1.0, 0.0, 0.0, 0.0]))

    async def run() -> None:
        a, b = await connect(standin.port), await connect(standin.port)
        qa, qb = await stream(a), await stream(b)
        assert standin.streaming_clients == 2
        for k in range(5):
            standin.publish_frame(k * FRAME_US, {"payload": pose})
        got_a, got_b = await take(qa, 5), await take(qb, 5)
        assert [p.data for p in got_a] == [p.data for p in got_b]
        a.disconnect()
        assert await until(lambda: standin.clients == 1)
        for k in range(5, 10):
            standin.publish_frame(k * FRAME_US, {"payload": pose})
        assert [p.framenumber for p in await take(qb, 5)] == [6, 7, 8, 9, 10]
        assert tuple(got_b[0].get_6d()[1][1][0]) == (1000.0, 2000.0, 3000.0)
        b.disconnect()
        assert await until(lambda: standin.clients == 0)

    asyncio.run(run())
    assert standin.counters.connections == 2
    assert standin.counters.disconnects == 2
    assert standin.counters.rejected == 0


def test_publish_frame_refuses_unknown_bodies(standin: QtmStandin) -> None:
    with pytest.raises(ValueError, match=r"unknown bodies \['drone'\]"):
        standin.publish_frame(0, {"drone": (np.zeros(3), np.array([1.0, 0, 0, 0]))})
    assert standin.counters.frames_published == 0


# --- faults --------------------------------------------------------------------------------


def test_drop_frames_latency_and_untracked_faults(standin: QtmStandin) -> None:
    pose = (np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]))

    async def run() -> None:
        conn = await connect(standin.port)
        q = await stream(conn)
        standin.faults.drop_frames = True
        for k in range(3):
            standin.publish_frame(k * FRAME_US, {"quadrotor": pose})
        await asyncio.sleep(0.2)
        assert q.empty()
        assert standin.counters.frames_dropped == 3
        standin.faults.drop_frames = False
        standin.faults.latency_s = 0.15
        t0 = time.monotonic()
        standin.publish_frame(3 * FRAME_US, {"quadrotor": pose, "payload": pose})
        (late,) = await take(q, 1)
        assert 0.15 <= time.monotonic() - t0 < 2.0
        assert late.framenumber == 4  # QTM kept counting while the frames were lost
        standin.faults.latency_s = 0.0
        standin.faults.untracked = frozenset({"payload"})
        standin.publish_frame(4 * FRAME_US, {"quadrotor": pose, "payload": pose})
        (occluded,) = await take(q, 1)
        bodies = occluded.get_6d()[1]
        assert tuple(bodies[0][0]) == (0.0, 0.0, 1000.0)
        assert all(math.isnan(v) for v in (*bodies[1][0], *bodies[1][1].matrix))
        conn.disconnect()

    asyncio.run(run())


def test_stop_answering_fault() -> None:
    with QtmStandin() as s:

        async def run() -> None:
            conn = await connect(s.port, timeout=0.3)
            s.faults.stop_answering = True
            with pytest.raises(asyncio.TimeoutError):
                await conn.qtm_version()
            conn.disconnect()
            s.faults.stop_answering = False
            fresh = await connect(s.port)
            assert (await fresh.byte_order()).startswith(b"Byte order")
            fresh.disconnect()

        asyncio.run(run())
        assert s.counters.ignored_commands == 1


# --- malformed input -----------------------------------------------------------------------


class Raw:
    """A plain TCP client that has read the greeting."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=TIMEOUT_S)
        assert self.read() == (PACKET_COMMAND, GREETING.encode() + b"\0")

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def command(self, text: str) -> None:
        self.send(text_packet(PACKET_COMMAND, text))

    def read(self, timeout: float = TIMEOUT_S) -> tuple[int, bytes] | None:
        """The next packet (type, body); None when the server closed the connection."""
        self.sock.settimeout(timeout)
        header = self._exactly(8)
        if header is None:
            return None
        size, packet_type = struct.unpack("<II", header)
        body = self._exactly(size - 8)
        assert body is not None, "connection closed inside a packet"
        return packet_type, body

    def closed_by_server(self, timeout: float = TIMEOUT_S) -> bool:
        self.sock.settimeout(timeout)
        try:
            return self.sock.recv(1) == b""
        except ConnectionResetError:
            return True

    def close(self) -> None:
        self.sock.close()

    def _exactly(self, n: int) -> bytes | None:
        data = b""
        while len(data) < n:
            chunk = self.sock.recv(n - len(data))
            if not chunk:
                return None
            data += chunk
        return data


def test_unknown_and_malformed_commands_get_error_packets_and_the_link_stays(
    standin: QtmStandin,
) -> None:
    raw = Raw(standin.port)
    raw.command("FlyTo mars")
    assert raw.read() == (PACKET_ERROR, b"Parse error\0")
    raw.send(packet(PACKET_COMMAND, b"qtmversion\xff\xfe\0"))  # not ASCII
    assert raw.read() == (PACKET_ERROR, b"Parse error\0")
    raw.send(packet(PACKET_COMMAND, b"\0"))  # empty
    assert raw.read() == (PACKET_ERROR, b"Parse error\0")
    raw.command("ByteOrder please")
    assert raw.read() == (PACKET_ERROR, b"byteorder takes no arguments\0")
    raw.command("StreamFrames Frequency:-5 6D")
    assert raw.read() == (PACKET_ERROR, b"Bad frequency: -5\0")
    raw.command("StreamFrames AllFrames UDP:4545 6D")
    assert raw.read() == (PACKET_ERROR, b"UDP streaming is not supported\0")
    raw.send(text_packet(PACKET_XML, "<QTM_Settings/>"))
    assert raw.read() == (PACKET_ERROR, b"Command not supported.\0")
    raw.send(packet(9, b"\x01\x02\x03"))  # a type no client sends: ignored, no answer
    raw.send(packet(PACKET_DATA, b"\x00" * 16))
    raw.command("QTMVersion")  # the very next packet is this command's answer
    kind, body = raw.read() or (None, b"")
    assert (kind, body.startswith(b"QTM Version is")) == (PACKET_COMMAND, True)
    assert standin.streaming_clients == 0  # none of the refused StreamFrames took effect
    raw.close()
    c = standin.counters
    assert (c.unknown_commands, c.bad_text, c.bad_arguments) == (2, 1, 3)
    assert (c.unsupported_packets, c.bad_type, c.bad_framing, c.truncated) == (1, 2, 0, 0)
    assert c.rejected == 9
    asyncio.run(serves_a_fresh_client(standin))


def test_broken_framing_drops_only_that_client(standin: QtmStandin) -> None:
    rng = np.random.default_rng(5)
    pose = (np.array([0.5, 0.5, 0.5]), np.array([1.0, 0.0, 0.0, 0.0]))

    async def run() -> None:
        good = await connect(standin.port)
        q = await stream(good)
        blobs = [rng.bytes(int(rng.integers(8, 512))) for _ in range(10)]
        for blob in blobs:  # random bytes: a size field far beyond any packet
            assert not 8 <= struct.unpack_from("<I", blob)[0] <= 65536
            raw = Raw(standin.port)
            raw.send(blob)
            assert raw.closed_by_server()
            raw.close()
        for size in (0, 7, 70_000, 0xFFFFFFFF):  # sizes that cannot frame a packet
            raw = Raw(standin.port)
            raw.send(struct.pack("<II", size, PACKET_COMMAND) + b"qtmversion\0")
            assert raw.closed_by_server()
            raw.close()
        standin.publish_frame(0, {"platform": pose})
        (got,) = await take(q, 1)  # the good client streamed on throughout
        assert tuple(got.get_6d()[1][2][0]) == (500.0, 500.0, 500.0)
        assert await until(lambda: standin.clients == 1)
        good.disconnect()

    asyncio.run(run())
    assert standin.counters.bad_framing == 14
    assert standin.counters.commands == 2  # only the good client's Version and StreamFrames
    asyncio.run(serves_a_fresh_client(standin))


def test_truncated_packets_are_never_acted_on(standin: QtmStandin) -> None:
    lying = struct.pack("<II", 1000, PACKET_COMMAND) + b"streamframes allframes 6d\0"
    raw = Raw(standin.port)  # a size field that promises more than comes, then close
    raw.send(lying)
    raw.close()
    raw = Raw(standin.port)  # half a header, then close
    raw.send(b"\x10\x00\x00")
    raw.close()
    raw = Raw(standin.port)  # a size field that lies, and the client just waits
    raw.send(lying)
    t0 = time.monotonic()
    assert raw.closed_by_server()  # after partial_timeout_s
    assert time.monotonic() - t0 >= 0.25
    raw.close()
    deadline = time.monotonic() + TIMEOUT_S
    while standin.clients and time.monotonic() < deadline:
        time.sleep(0.005)
    c = standin.counters
    assert (c.truncated, c.commands, c.packets, c.frames_sent) == (3, 0, 0, 0)
    assert standin.streaming_clients == 0
    asyncio.run(serves_a_fresh_client(standin))


def test_no_more_data_after_the_measurement_ends(standin: QtmStandin) -> None:
    raw = Raw(standin.port)
    raw.command("StreamFrames AllFrames 6D")
    assert raw.read() == (PACKET_NO_MORE_DATA, b"")  # nothing measured yet
    standin.publish_frame(42, {"quadrotor": (np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))})
    kind, body = raw.read() or (None, b"")
    assert kind == PACKET_DATA
    header = struct.unpack_from("<qIIIIihh", body)  # frame, then the 6D component's header
    assert header == (42, 1, 1, 16 + 3 * 48, 5, 3, 0, 0)  # t_us, number, 1 component, 6D, 3
    values = np.frombuffer(body, dtype="<f4", offset=32).reshape(3, BODY_FLOATS)
    assert np.array_equal(values[0], [0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1])
    assert np.isnan(values[1:]).all()
    standin.end_measurement()
    assert raw.read() == (PACKET_NO_MORE_DATA, b"")
    raw.command("StreamFrames Stop")  # no answer to Stop: the next answer is ByteOrder's
    raw.command("ByteOrder")
    assert raw.read() == (PACKET_COMMAND, b"Byte order is little endian\0")
    raw.close()
