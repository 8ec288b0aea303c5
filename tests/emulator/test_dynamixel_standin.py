"""The emulated MX-64(2.0): through dynamixel-sdk, by raw packets, and its motor physics."""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import select
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from dynamixel_sdk import (
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
)

from drivers.dynamixel import WaitingPortHandler
from hil.emulator.dynamixel import (
    CURRENT_UNIT_A,
    ERR_ACCESS,
    ERR_CRC,
    ERR_DATA_LENGTH,
    ERR_DATA_LIMIT,
    ERR_DATA_RANGE,
    ERR_INSTRUCTION,
    ERR_RESULT_FAIL,
    ERRBIT_ALERT,
    HW_OVERLOAD,
    INST_PING,
    INST_READ,
    INST_SYNC_WRITE,
    INST_WRITE,
    REGISTER,
    VELOCITY_UNIT_RAD_S,
    EmulatedMX64,
    EmulatorThread,
    ServoFaults,
    WinchMotor,
    WinchParams,
    crc16,
    instruction_packet,
    parse_status_packets,
    stuff,
    unstuff,
)

DXL_ID = 1


# --- fixtures -----------------------------------------------------------------------------


class Bus:
    """A stand-in running on a thread, with dynamixel-sdk's port and packet handler on it.

    The port is the SDK's PortHandler that waits in select() instead of spinning, so that the
    stand-in's thread gets the GIL and a core in time (see EmulatorThread), with a packet
    timeout of ~200 ms that rides out a stalled host; tests of timeouts shorten it to the
    SDK's ~34 ms with ``sdk_timeouts()``.
    """

    def __init__(self, servo: EmulatedMX64, runner: EmulatorThread) -> None:
        self.servo = servo
        self.runner = runner
        self.port = WaitingPortHandler(servo.port_path, latency_timer_ms=100.0)
        assert self.port.openPort()
        assert self.port.setBaudRate(1_000_000)
        self.ph = PacketHandler(2.0)

    @contextlib.contextmanager
    def sdk_timeouts(self) -> Iterator[None]:
        """dynamixel-sdk's own ~34 ms packet timeout, for answers that are meant to be missed."""
        self.port.latency_timer_ms = 16.0
        try:
            yield
        finally:
            self.port.latency_timer_ms = 100.0

    def write(self, name: str, value: int) -> tuple[int, int]:
        reg = REGISTER[name]
        fn = {1: self.ph.write1ByteTxRx, 2: self.ph.write2ByteTxRx, 4: self.ph.write4ByteTxRx}
        result, error = fn[reg.size](
            self.port, DXL_ID, reg.address, value & ((1 << 8 * reg.size) - 1)
        )
        return result, error

    def read(self, name: str) -> tuple[int, int, int]:
        reg = REGISTER[name]
        fn = {1: self.ph.read1ByteTxRx, 2: self.ph.read2ByteTxRx, 4: self.ph.read4ByteTxRx}
        value, result, error = fn[reg.size](self.port, DXL_ID, reg.address)
        bits = 8 * reg.size
        if reg.signed and value >= 1 << (bits - 1):
            value -= 1 << bits
        return value, result, error


@pytest.fixture
def bus() -> Iterator[Bus]:
    servo = EmulatedMX64(dxl_id=DXL_ID)
    runner = EmulatorThread(servo).start()
    b = Bus(servo, runner)
    try:
        yield b
    finally:
        b.port.closePort()
        runner.stop()
        servo.close()


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class Raw:
    """A stand-in polled by hand, and the client end of its pty as a raw file descriptor."""

    def __init__(self) -> None:
        self.clock = Clock()
        self.servo = EmulatedMX64(dxl_id=DXL_ID, clock=self.clock)
        self.fd = os.open(self.servo.port_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)

    def exchange(self, data: bytes, expect: int = 1) -> bytes:
        """Send bytes, let the servo handle them, return its answer (``expect`` packets)."""
        os.write(self.fd, data)
        deadline = time.monotonic() + 2.0
        while not select.select([self.servo.fileno()], [], [], 0.05)[0]:
            assert time.monotonic() < deadline, "pty did not deliver"
        self.servo.poll()
        out = b""
        while len(parse_status_packets(out)) < expect and time.monotonic() < deadline:
            if select.select([self.fd], [], [], 0.05)[0]:
                out += os.read(self.fd, 4096)
        while select.select([self.fd], [], [], 0.005)[0]:  # anything beyond what was expected
            out += os.read(self.fd, 4096)
        return out

    def close(self) -> None:
        os.close(self.fd)
        self.servo.close()


@pytest.fixture
def raw() -> Iterator[Raw]:
    r = Raw()
    try:
        yield r
    finally:
        r.close()


def wait_until(condition: Callable[[], bool], timeout: float = 2.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "condition not reached in time"
        time.sleep(0.002)


def ping_packet(dxl_id: int = DXL_ID) -> bytes:
    return instruction_packet(dxl_id, INST_PING)


def write_packet(address: int, data: bytes, dxl_id: int = DXL_ID, do_stuff: bool = True) -> bytes:
    return instruction_packet(
        dxl_id, INST_WRITE, bytes([address & 0xFF, address >> 8]) + data, do_stuff
    )


# --- CRC and stuffing ---------------------------------------------------------------------


def test_crc_matches_emanual_example_and_sdk() -> None:
    assert crc16(bytes([0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01])) == 0x4E19
    ph = PacketHandler(2.0)
    rng = np.random.default_rng(1)
    for n in (1, 7, 64, 300):
        data = rng.integers(0, 256, n).tolist()
        assert crc16(bytes(data)) == ph.updateCRC(0, data, n)


def test_stuffing_round_trip_and_sdk_agreement() -> None:
    rng = np.random.default_rng(2)
    ph = PacketHandler(2.0)
    for _ in range(200):
        body = bytes(rng.choice([0xFF, 0xFD, 0x00, 0x12], size=int(rng.integers(1, 30))).tolist())
        stuffed = stuff(body)
        headers = [i for i in range(len(stuffed) - 2) if stuffed[i : i + 3] == b"\xff\xff\xfd"]
        assert all(stuffed[i + 3 : i + 4] == b"\xfd" for i in headers)  # never a bare header
        assert unstuff(stuffed) == body
        # The SDK's addStuffing on an instruction packet with the same body gives the same bytes.
        n = len(body) + 2
        packet = [0xFF, 0xFF, 0xFD, 0x00, 1, n & 0xFF, n >> 8, *body, 0, 0]
        sdk = ph.addStuffing(packet)
        assert bytes(sdk[7:-2]) == stuffed


# --- through dynamixel-sdk ----------------------------------------------------------------


def test_ping_reports_mx64(bus: Bus) -> None:
    model, result, error = bus.ph.ping(bus.port, DXL_ID)
    assert (model, result, error) == (311, COMM_SUCCESS, 0)
    with bus.sdk_timeouts():
        assert bus.ph.ping(bus.port, 9)[1] == COMM_RX_TIMEOUT


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("Baud Rate", 3),
        ("Operating Mode", 0),
        ("Operating Mode", 1),
        ("Operating Mode", 4),
        ("Operating Mode", 5),
        ("Goal Current", -1200),
        ("Goal Current", 1941),
        ("Goal Velocity", -400),
        ("Goal Position", 123_456),
    ],
)
def test_write_then_read_register(bus: Bus, name: str, value: int) -> None:
    if name == "Goal Position":
        assert bus.write("Operating Mode", 4) == (COMM_SUCCESS, 0)
    assert bus.write(name, value) == (COMM_SUCCESS, 0)
    assert bus.read(name) == (value, COMM_SUCCESS, 0)
    assert bus.servo.register(name) == value


def test_read_only_registers(bus: Bus) -> None:
    assert bus.read("Model Number") == (311, COMM_SUCCESS, 0)
    assert bus.read("Hardware Error Status") == (0, COMM_SUCCESS, 0)
    assert bus.read("Present Input Voltage") == (120, COMM_SUCCESS, 0)
    assert bus.read("Present Temperature") == (40, COMM_SUCCESS, 0)
    for name in ("Model Number", "Present Position", "Hardware Error Status"):
        result, error = bus.write(name, 5)
        assert (result, error) == (COMM_SUCCESS, ERR_ACCESS), name


def test_present_values_follow_the_motor(bus: Bus) -> None:
    assert bus.write("Operating Mode", 0) == (COMM_SUCCESS, 0)
    assert bus.write("Goal Current", 300) == (COMM_SUCCESS, 0)
    assert bus.write("Torque Enable", 1) == (COMM_SUCCESS, 0)
    bus.runner.wait_physics(0.2)
    current, _, _ = bus.read("Present Current")
    velocity, _, _ = bus.read("Present Velocity")
    position, _, _ = bus.read("Present Position")
    with bus.servo.lock:
        motor = bus.servo.motor
        m_current, m_omega = motor.current, motor.omega
        m_position = bus.servo.register("Present Position")
    assert current == pytest.approx(m_current / CURRENT_UNIT_A, abs=2)
    assert velocity > 0  # positive current turns the spool the positive (reel-in) way
    assert velocity * VELOCITY_UNIT_RAD_S == pytest.approx(m_omega, abs=0.3)
    assert 0 <= m_position - position < 400  # still turning between the two reads
    assert position > 2048


def test_eeprom_locked_while_torque_on(bus: Bus) -> None:
    assert bus.write("Torque Enable", 1) == (COMM_SUCCESS, 0)
    result, error = bus.write("Operating Mode", 0)
    assert (result, error) == (COMM_SUCCESS, ERR_ACCESS)
    assert "not available" in bus.ph.getRxPacketError(error)
    assert bus.read("Operating Mode")[0] == 3
    assert bus.write("Goal Current", 10) == (COMM_SUCCESS, 0)  # RAM stays writable
    assert bus.write("Torque Enable", 0) == (COMM_SUCCESS, 0)
    assert bus.write("Operating Mode", 0) == (COMM_SUCCESS, 0)


def test_range_limit_and_length_errors(bus: Bus) -> None:
    assert bus.write("Operating Mode", 2) == (COMM_SUCCESS, ERR_DATA_RANGE)
    assert bus.write("Torque Enable", 2) == (COMM_SUCCESS, ERR_DATA_RANGE)
    assert bus.write("ID", 253) == (COMM_SUCCESS, ERR_DATA_RANGE)
    assert bus.write("Current Limit", 1000) == (COMM_SUCCESS, 0)
    result, error = bus.write("Goal Current", 1001)
    assert (result, error) == (COMM_SUCCESS, ERR_DATA_LIMIT)
    assert "exceeds the limit" in bus.ph.getRxPacketError(error)
    # Position mode bounds Goal Position by the position limits.
    assert bus.write("Goal Position", 5000) == (COMM_SUCCESS, ERR_DATA_LIMIT)
    # Half of a 4-byte register, and an address that is no register.
    assert bus.ph.write2ByteTxRx(bus.port, DXL_ID, 116, 7) == (COMM_SUCCESS, ERR_DATA_LENGTH)
    assert bus.ph.write1ByteTxRx(bus.port, DXL_ID, 66, 1) == (COMM_SUCCESS, ERR_ACCESS)
    # Nothing of the refused writes landed.
    assert bus.read("Operating Mode")[0] == 3
    assert bus.read("Goal Current")[0] == 0


def test_multi_register_write_with_header_pattern_unstuffed_by_sdk(bus: Bus) -> None:
    # Goal Current = -1 and Goal Velocity = 253 put FF FF FD in the data; the SDK sends it
    # unstuffed, the stand-in takes it, and answers a read of it stuffed.
    data = [0xFF, 0xFF, 0xFD, 0x00, 0x00, 0x00]
    assert bus.ph.writeTxRx(bus.port, DXL_ID, 102, 6, data) == (COMM_SUCCESS, 0)
    assert bus.servo.register("Goal Current") == -1
    assert bus.servo.register("Goal Velocity") == 253
    read, result, error = bus.ph.readTxRx(bus.port, DXL_ID, 102, 6)
    assert (read, result, error) == (data, COMM_SUCCESS, 0)


def test_sync_read_and_sync_write(bus: Bus) -> None:
    assert bus.write("Operating Mode", 0) == (COMM_SUCCESS, 0)
    writer = GroupSyncWrite(bus.port, bus.ph, 102, 2)
    writer.addParam(DXL_ID, [0x2C, 0x01])  # 300
    writer.addParam(5, [0x10, 0x00])  # another servo's block, ignored here
    assert writer.txPacket() == COMM_SUCCESS  # no answer to wait for
    wait_until(lambda: bus.servo.register("Goal Current") == 300)
    reader = GroupSyncRead(bus.port, bus.ph, 126, 10)
    assert reader.addParam(DXL_ID)
    assert reader.txRxPacket() == COMM_SUCCESS
    assert reader.isAvailable(DXL_ID, 132, 4)
    assert reader.getData(DXL_ID, 132, 4) == bus.servo.register("Present Position")
    assert reader.getData(DXL_ID, 126, 2) == 0  # torque is off


def test_crc_errors_seen_by_sdk(bus: Bus) -> None:
    # A corrupt instruction: the stand-in answers with the CRC error and does nothing.
    packet = bytearray(write_packet(64, b"\x01"))
    packet[-1] ^= 0x55
    bus.port.writePort(bytes(packet))
    bus.port.setPacketTimeout(11)
    status, result = bus.ph.rxPacket(bus.port, False)
    assert result == COMM_SUCCESS
    assert status[8] == ERR_CRC
    assert "CRC" in bus.ph.getRxPacketError(status[8])
    assert not bus.servo.torque_enabled
    assert bus.servo.stats.crc_errors == 1
    # Corrupted answers: the SDK reports a corrupt status packet.
    with bus.servo.lock:
        bus.servo.faults.corrupt_crc = True
    _, result, _ = bus.ph.read4ByteTxRx(bus.port, DXL_ID, 132)
    assert result == COMM_RX_CORRUPT


def test_id_change_and_factory_reset(bus: Bus) -> None:
    assert bus.write("ID", 7) == (COMM_SUCCESS, 0)
    assert bus.ph.ping(bus.port, 7)[1] == COMM_SUCCESS
    with bus.sdk_timeouts():
        assert bus.ph.ping(bus.port, DXL_ID)[1] == COMM_RX_TIMEOUT
    assert bus.ph.write1ByteTxRx(bus.port, 7, 11, 0) == (COMM_SUCCESS, 0)
    assert bus.ph.write1ByteTxRx(bus.port, 7, 64, 1) == (COMM_SUCCESS, 0)
    assert bus.ph.factoryReset(bus.port, 7, 0x02) == (COMM_SUCCESS, ERR_ACCESS)  # torque on
    assert bus.ph.write1ByteTxRx(bus.port, 7, 64, 0) == (COMM_SUCCESS, 0)
    assert bus.ph.factoryReset(bus.port, 7, 0x02) == (COMM_SUCCESS, 0)
    wait_until(lambda: not bus.servo.rebooting)
    assert bus.ph.read1ByteTxRx(bus.port, 7, 11) == (3, COMM_SUCCESS, 0)  # mode reset, ID kept
    assert bus.ph.factoryReset(bus.port, 7, 0xFF) == (COMM_SUCCESS, 0)
    wait_until(lambda: not bus.servo.rebooting)
    assert bus.ph.ping(bus.port, 1)[:2] == (311, COMM_SUCCESS)


def test_overload_alert_and_reboot(bus: Bus) -> None:
    with bus.servo.lock:
        bus.servo.motor.phi += 3 * 2.0 * math.pi  # three turns on from 2048
    assert bus.write("Operating Mode", 4) == (COMM_SUCCESS, 0)
    assert bus.write("Goal Position", 3 * 4096 + 2048) == (COMM_SUCCESS, 0)
    assert bus.write("Torque Enable", 1) == (COMM_SUCCESS, 0)
    bus.runner.wait_physics(0.05)
    assert bus.read("Present Position")[0] == pytest.approx(3 * 4096 + 2048, abs=3)
    with bus.servo.lock:
        bus.servo.faults.overload = True
    bus.runner.wait_physics(0.01)
    with bus.servo.lock:
        bus.servo.faults.overload = False
    value, result, error = bus.read("Hardware Error Status")
    assert (value, result) == (HW_OVERLOAD, COMM_SUCCESS)
    assert error == ERRBIT_ALERT
    assert "Hardware error" in bus.ph.getRxPacketError(error)
    assert bus.read("Torque Enable")[0] == 0  # Shutdown has the overload bit: torque dropped
    assert bus.write("Torque Enable", 1) == (COMM_SUCCESS, ERRBIT_ALERT | ERR_RESULT_FAIL)
    assert bus.ph.reboot(bus.port, DXL_ID) == (COMM_SUCCESS, ERRBIT_ALERT)
    wait_until(lambda: not bus.servo.rebooting)
    assert bus.read("Hardware Error Status") == (0, COMM_SUCCESS, 0)
    position, _, _ = bus.read("Present Position")
    assert 0 <= position < 4096  # a reboot resets the multi-turn count
    assert position == pytest.approx(2048, abs=3)
    assert bus.read("Operating Mode")[0] == 4  # EEPROM survives a reboot


def test_comm_faults(bus: Bus) -> None:
    with bus.servo.lock:
        bus.servo.faults.answer_delay_s = 0.005
    t0 = time.perf_counter()
    assert bus.ph.ping(bus.port, DXL_ID)[1] == COMM_SUCCESS
    assert time.perf_counter() - t0 >= 0.005
    with bus.sdk_timeouts():
        with bus.servo.lock:
            bus.servo.faults.answer_delay_s = 0.3  # well beyond the SDK's ~34 ms timeout
        assert bus.ph.ping(bus.port, DXL_ID)[1] == COMM_RX_TIMEOUT
        time.sleep(0.35)  # the late answer arrives; the SDK flushes it before its next packet
        with bus.servo.lock:
            bus.servo.faults = ServoFaults(no_answer=True)
        assert bus.ph.ping(bus.port, DXL_ID)[1] == COMM_RX_TIMEOUT
        assert bus.write("Torque Enable", 1)[0] == COMM_RX_TIMEOUT
    assert not bus.servo.torque_enabled  # a silent servo acts on nothing
    with bus.servo.lock:
        bus.servo.faults = ServoFaults()
    time.sleep(0.1)  # let the late answer arrive; the SDK flushes it before the next packet
    assert bus.ph.ping(bus.port, DXL_ID)[1] == COMM_SUCCESS


def test_status_return_level(bus: Bus) -> None:
    with bus.sdk_timeouts():
        assert bus.write("Status Return Level", 1)[0] == COMM_RX_TIMEOUT  # its own answer too
        wait_until(lambda: bus.servo.register("Status Return Level") == 1)
        assert bus.write("LED", 1)[0] == COMM_RX_TIMEOUT  # no status for writes
        wait_until(lambda: bus.servo.register("LED") == 1)
    assert bus.read("LED") == (1, COMM_SUCCESS, 0)
    assert bus.ph.ping(bus.port, DXL_ID)[1] == COMM_SUCCESS


# --- raw packets --------------------------------------------------------------------------


def test_stuffed_and_unstuffed_instructions_both_accepted(raw: Raw) -> None:
    data = b"\xff\xff\xfd\x00\x00\x00"  # Goal Current -1, Goal Velocity 253
    for do_stuff in (True, False):
        raw.servo.set_register("Goal Current", 0)
        packet = write_packet(102, data, do_stuff=do_stuff)
        assert (b"\xff\xff\xfd\xfd" in packet) == do_stuff
        (status,) = parse_status_packets(raw.exchange(packet))
        assert (status.dxl_id, status.error, status.crc_ok) == (DXL_ID, 0, True)
        assert raw.servo.register("Goal Current") == -1
        assert raw.servo.register("Goal Velocity") == 253
    # The answer to a read of those bytes is stuffed.
    reply = raw.exchange(instruction_packet(DXL_ID, INST_READ, bytes([102, 0, 6, 0])))
    assert b"\xff\xff\xfd\xfd" in reply
    (status,) = parse_status_packets(reply)
    assert status.params == data


def test_random_bytes_ignored_then_good_packet_answered(raw: Raw) -> None:
    rng = np.random.default_rng(3)
    before = raw.servo.table()
    for _ in range(50):
        junk = bytes(rng.integers(0, 256, int(rng.integers(1, 200))).tolist())
        raw.exchange(junk, expect=0)
    raw.clock.t += 1.0  # let any partial header time out
    raw.servo.poll()
    assert raw.servo.table() == before
    assert raw.servo.stats.junk_bytes > 0
    (status,) = parse_status_packets(raw.exchange(ping_packet()))
    assert status.params[:2] == bytes([311 & 0xFF, 311 >> 8])


def test_corrupted_packets_have_no_effect(raw: Raw) -> None:
    rng = np.random.default_rng(4)
    for i in range(100):
        packet = bytearray(write_packet(64, b"\x01"))  # torque on
        k = int(rng.integers(7, len(packet)))  # flip a bit after the header and ID
        packet[k] ^= 1 << int(rng.integers(0, 8))
        raw.exchange(bytes(packet))  # a CRC error status
        assert not raw.servo.torque_enabled, i
    assert raw.servo.stats.rejected == 100
    (status,) = parse_status_packets(raw.exchange(write_packet(64, b"\x01")))
    assert status.error == 0
    assert raw.servo.torque_enabled


def test_bad_crc_answered_with_crc_error_then_good_packet(raw: Raw) -> None:
    bad = bytearray(write_packet(64, b"\x01"))
    bad[-2] ^= 0xFF
    statuses = parse_status_packets(raw.exchange(bytes(bad) + ping_packet(), expect=2))
    assert [s.error for s in statuses] == [ERR_CRC, 0]
    assert statuses[1].params[:2] == b"\x37\x01"
    assert not raw.servo.torque_enabled
    assert raw.servo.stats.crc_errors == 1


def test_truncated_packets_dropped_and_counted(raw: Raw) -> None:
    # A packet cut short and left alone times out; the next good packet is answered.
    write = write_packet(64, b"\x01")
    assert raw.exchange(write[:9], expect=0) == b""
    raw.clock.t += 1.0
    raw.servo.poll()
    assert raw.servo.stats.truncated == 1
    assert len(parse_status_packets(raw.exchange(ping_packet()))) == 1
    # A long packet cut short and followed by a good one at once: the good one is answered.
    sync = instruction_packet(0xFE, INST_SYNC_WRITE, bytes([64, 0, 1, 0]) + bytes(range(60)))
    statuses = parse_status_packets(raw.exchange(sync[:20] + ping_packet()))
    assert len(statuses) == 1 and statuses[0].error == 0
    assert raw.servo.stats.truncated == 2
    assert not raw.servo.torque_enabled


def test_other_ids_and_broadcast(raw: Raw) -> None:
    assert raw.exchange(write_packet(64, b"\x01", dxl_id=2), expect=0) == b""
    assert not raw.servo.torque_enabled
    assert raw.servo.stats.other_id == 1
    assert raw.exchange(write_packet(65, b"\x01", dxl_id=0xFE), expect=0) == b""  # no answer
    assert raw.servo.register("LED") == 1
    (status,) = parse_status_packets(raw.exchange(ping_packet(0xFE)))
    assert status.dxl_id == DXL_ID


def test_well_formed_packets_with_random_contents_never_crash(raw: Raw) -> None:
    rng = np.random.default_rng(5)
    instructions = [0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x08, 0x10, 0x55, 0x82, 0x83, 0x92, 0xFF]
    for _ in range(300):
        dxl_id = int(rng.choice([DXL_ID, 0xFE, 3]))
        params = bytes(rng.integers(0, 256, int(rng.integers(0, 24))).tolist())
        packet = instruction_packet(dxl_id, int(rng.choice(instructions)), params)
        os.write(raw.fd, packet)
        raw.servo.poll()
        raw.clock.t += 0.2  # lets a reboot finish
        raw.servo.step(1e-3, 5.0)
    raw.servo.poll()
    while select.select([raw.fd], [], [], 0.01)[0]:
        os.read(raw.fd, 4096)
    (status,) = parse_status_packets(raw.exchange(ping_packet(0xFE)))  # ID may have changed
    assert status.params[:2] == b"\x37\x01"
    assert raw.servo.stats.packets > 250


def test_malformed_packets(raw: Raw) -> None:
    huge = bytearray(ping_packet())
    huge[5], huge[6] = 0xFF, 0xF0  # LEN far beyond any packet
    reserved = bytearray(ping_packet())
    reserved[3] = 0x01
    out = raw.exchange(bytes(huge) + bytes(reserved) + ping_packet())
    assert len(parse_status_packets(out)) == 1
    assert raw.servo.stats.malformed == 2
    (status,) = parse_status_packets(raw.exchange(instruction_packet(DXL_ID, 0x04, b"\x40\x00")))
    assert status.error == ERR_INSTRUCTION
    (status,) = parse_status_packets(raw.exchange(instruction_packet(DXL_ID, INST_READ, b"\x40")))
    assert status.error == ERR_DATA_LENGTH


# --- motor physics ------------------------------------------------------------------------

P = WinchParams(current_time_constant=0.0)


def run(motor: WinchMotor, current: float, tension: float, seconds: float, dt: float = 1e-4):
    out = None
    for _ in range(round(seconds / dt)):
        out = motor.step(dt, current, tension)
    assert out is not None
    return out


def test_stall_torque_is_kt_times_current_up_to_the_stall_figure() -> None:
    motor = WinchMotor(P)
    out = motor.step(1e-3, 2.0, P.torque_constant * 2.0 / P.spool_radius)
    assert out.torque == pytest.approx(P.torque_constant * 2.0)
    assert motor.omega == 0.0
    assert out.f_l == pytest.approx(-P.torque_constant * 2.0 / P.spool_radius)
    # Beyond the stall current the 12 V supply cannot push more: 6.0 N m at 4.1 A.
    out = WinchMotor(P).step(1e-3, 6.0, 1000.0)
    assert out.current == pytest.approx(4.1)
    assert out.torque == pytest.approx(6.0, abs=0.01)


def test_stiction_holds_within_coulomb_friction() -> None:
    i = 0.5
    balance = P.torque_constant * i / P.spool_radius
    band = P.coulomb_friction / P.spool_radius
    for tension in (balance - 0.9 * band, balance + 0.9 * band):
        motor = WinchMotor(P, l0=2.0)
        out = run(motor, i, tension, 0.5)
        assert (motor.omega, out.l) == (0.0, 2.0)
        assert out.f_l == pytest.approx(-tension)  # a sticking spool holds the tension exactly
    motor = WinchMotor(P, l0=2.0)
    out = run(motor, i, balance + 1.2 * band, 0.1)
    assert out.l > 2.0 and out.l_dot > 0.0  # the load wins: cable pays out


def test_constant_current_against_tension_acceleration_and_terminal_speed() -> None:
    current, net = 0.3, 0.03  # N m left after the load and Coulomb friction
    tension = (P.torque_constant * current - P.coulomb_friction - net) / P.spool_radius
    motor = WinchMotor(P, l0=3.0)
    dt = 1e-4
    motor.step(dt, current, tension)
    assert motor.omega / dt == pytest.approx(net / P.inertia, rel=1e-3)
    # Terminal speed where viscous friction takes the net torque (time constant J/b).
    out = run(motor, current, tension, 12 * P.inertia / P.viscous_friction, dt=1e-3)
    omega_inf = net / P.viscous_friction
    assert omega_inf < P.no_load_speed * (1.0 - current / P.stall_current)  # voltage not binding
    assert motor.omega == pytest.approx(omega_inf, rel=1e-3)
    assert out.l_dot == pytest.approx(-P.spool_radius * omega_inf, rel=1e-3)
    assert out.l < 3.0  # positive current reels in
    # Steady state: the force on the cable is the tension again (f_l = -T).
    assert out.f_l == pytest.approx(-tension, rel=1e-3)


def test_no_load_speed_is_voltage_limited() -> None:
    motor = WinchMotor(P)
    run(motor, 4.0, 0.0, 3.0, dt=1e-3)
    kt, stall, wnl = P.torque_constant, P.stall_current, P.no_load_speed
    # Kt * I_stall * (1 - w/w_nl) = tau_c + b w
    expected = (kt * stall - P.coulomb_friction) / (kt * stall / wnl + P.viscous_friction)
    assert motor.omega == pytest.approx(expected, rel=1e-3)
    assert motor.omega < wnl


def test_friction_stops_a_free_spool_and_it_stays_stopped() -> None:
    motor = WinchMotor(P)
    motor.omega = 2.0
    speeds = [motor.step(1e-3, 0.0, 0.0).l_dot for _ in range(400)]
    assert all(a <= b for a, b in itertools.pairwise(speeds))  # -r w rises to 0
    assert motor.omega == 0.0
    # Coulomb + viscous spin-down time from 2 rad/s: J/b ln(1 + b w0 / tau_c).
    t_stop = (
        P.inertia / P.viscous_friction * math.log(1 + P.viscous_friction * 2.0 / P.coulomb_friction)
    )
    assert sum(1 for s in speeds if s < 0.0) * 1e-3 == pytest.approx(t_stop, abs=2e-3)


def test_servo_current_mode_and_hold_mode_physics() -> None:
    servo = EmulatedMX64(params=WinchParams(), l0=2.0)
    try:
        servo.set_register("Operating Mode", 0)
        servo.set_register("Goal Current", 200)
        servo.set_register("Torque Enable", 1)
        stall = servo.params.torque_constant * 200 * CURRENT_UNIT_A / servo.params.spool_radius
        for _ in range(100):
            out = servo.step(1e-3, stall)
        # The tension balances the current (the spool gave a little while the current rose).
        assert servo.l == pytest.approx(2.0, abs=1e-4)
        assert servo.l_dot == 0.0
        assert out.current == pytest.approx(200 * CURRENT_UNIT_A, rel=1e-3)
        assert servo.register("Present Current") == 200
        # Current-based position hold under 20 N: small steady error, bounded by Goal Current.
        servo.set_register("Torque Enable", 0)
        servo.set_register("Operating Mode", 5)
        goal = servo.register("Present Position")
        servo.set_register("Goal Position", goal)
        servo.set_register("Goal Current", 300)
        servo.set_register("Torque Enable", 1)
        l_hold = servo.l
        for _ in range(1000):
            out = servo.step(1e-3, 20.0)
        p = servo.params
        error = p.spool_radius * 20.0 / (p.torque_constant * p.position_kp)
        assert out.l - l_hold == pytest.approx(error * p.spool_radius, abs=2e-4)
        assert abs(out.l_dot) < 1e-6
        # A load beyond what the current cap can hold slips.
        for _ in range(300):
            out = servo.step(1e-3, 120.0)
        assert out.l - l_hold > 0.01
    finally:
        servo.close()
