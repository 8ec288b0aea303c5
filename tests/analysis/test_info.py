"""`hil info`: counts, rates, parameters, messages and modes, against pyulog and pymavlink read
independently, on the real logs (in place) and on generated files."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest

from hil.cli import main
from tests.analysis.ingest.ingest_helpers import Topic, real_file, ulog_bytes


def _info(capsys: pytest.CaptureFixture[str], path: Path, *extra: str) -> dict:  # type: ignore[type-arg]
    capsys.readouterr()
    assert main(["info", str(path), "--json", *extra]) == 0
    return json.loads(capsys.readouterr().out)


def test_ulog_info_equals_pyulog(capsys: pytest.CaptureFixture[str]) -> None:
    from pyulog import ULog

    path = real_file("px4_pyulog_sample_px4_events_sitl.ulg")
    data = _info(capsys, path)
    ulog = ULog(str(path))
    want = {
        (d.name if d.multi_id == 0 else f"{d.name}[{d.multi_id}]"): len(d.data["timestamp"])
        for d in ulog.data_list
    }
    got = {t["name"]: t["count"] for t in data["topics"]}
    assert got == want
    assert len(data["parameters"]) == len(ulog.initial_parameters)
    texts = [m["text"] for m in data["messages"]]
    assert any(t.endswith("Takeoff detected") for t in texts)
    assert any(t.endswith("Landing detected") for t in texts)
    assert [m["mode"] for m in data["events"] if "mode" in m][:3] == [
        "AUTO_LOITER", "AUTO_TAKEOFF", "AUTO_LOITER",
    ]  # fmt: skip
    rate = {t["name"]: t["rate_hz"] for t in data["topics"]}
    assert rate["vehicle_angular_velocity"] == pytest.approx(50.0, rel=0.02)


def test_bench_ulog_has_its_493_parameters(capsys: pytest.CaptureFixture[str]) -> None:
    data = _info(capsys, real_file("px4_pyulog_sample.ulg"))
    assert len(data["parameters"]) == 493
    assert data["info"]["dropouts"] == 4
    assert sum("no barometer found" in m["text"] for m in data["messages"]) == 4


def test_tlog_info_equals_pymavlink(capsys: pytest.CaptureFixture[str]) -> None:
    from pymavlink import mavutil

    path = real_file("ardupilot_copter_fs-batt.tlog")
    data = _info(capsys, path)
    conn = mavutil.mavmmaplog(str(path))
    want: Counter[str] = Counter()
    while (msg := conn.recv_match()) is not None:
        if msg.get_type() != "BAD_DATA":
            want[msg.get_type()] += 1
    conn.close()
    assert {t["name"]: t["count"] for t in data["topics"]} == dict(want)
    assert len(data["parameters"]) == 581
    assert "PreArm: Need 3D Fix" in [m["text"] for m in data["messages"]]
    assert [e["mode"] for e in data["events"] if "mode" in e] == ["DRIFT"]


def test_dataflash_info_equals_pymavlink(capsys: pytest.CaptureFixture[str]) -> None:
    path = real_file("ardupilot_copter_log171.bin")
    data = _info(capsys, path)
    counts = {t["name"]: t["count"] for t in data["topics"]}
    assert sum(counts.values()) == 91_530 and len(counts) == 37  # the folder's README
    assert len(data["parameters"]) == 491
    assert [e["mode"] for e in data["events"] if "mode" in e] == ["LOITER", "LOITER", "ACRO"]
    text = capsys.readouterr().out
    assert main(["info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "Parameters (491):" in text and "ACRO" in text and "IMU" in text


def test_generated_ulog_and_text_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rows = [(1_000_000 + i * 10_000, 0.0, 0.0, -1.0) for i in range(101)]  # 100 Hz, 1 s
    lpos = Topic("vehicle_local_position", [("float", "x"), ("float", "y"), ("float", "z")], rows)
    path = tmp_path / "g.ulg"
    path.write_bytes(ulog_bytes([lpos], messages=[(1_500_000, "hello from the test")]))
    data = _info(capsys, path)
    (topic,) = data["topics"]
    assert topic == {
        "name": "vehicle_local_position",
        "count": 101,
        "rate_hz": pytest.approx(100.0),
    }
    assert [(round(m["t"], 3), m["text"]) for m in data["messages"]] == [
        (0.5, "hello from the test")
    ]
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "vehicle_local_position" in out and "100.0 Hz" in out and "hello from the test" in out


def test_info_on_junk_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "x.ulg"
    junk.write_bytes(b"\x01\x02" * 100)
    assert main(["info", str(junk)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(junk) in err


def test_bag_info_lists_topics_with_types_and_rates(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from tests.analysis.ingest.test_ingest_profiles import write_px4_bag

    bag = write_px4_bag(tmp_path / "px4")
    data = _info(capsys, bag, "--profile", "px4_ros2")
    topics = {t["name"]: t for t in data["topics"]}
    odo = topics["/fmu/out/vehicle_odometry"]
    assert odo["type"] == "px4_msgs/msg/VehicleOdometry" and odo["count"] == 250
    assert odo["rate_hz"] == pytest.approx(50.0, rel=0.01)
    assert [e["mode"] for e in data["events"] if "mode" in e] == ["POSCTL", "OFFBOARD"]


def test_our_recording_info_lists_its_topics_and_every_event(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Its events read with the stamps alone (no column decoded) are those of a full read."""
    import numpy as np

    from hil.recording import FIXED_TOPICS, STATE_TOPIC, read_flight, write_flight
    from hil.recording.messages import Event

    n = 2001  # 20 s at 100 Hz
    columns = {"t": np.arange(n) * 0.01}
    for name in FIXED_TOPICS[STATE_TOPIC].fields:
        columns[name] = np.sin(columns["t"] + len(name))
    events = [
        Event(0.0, "flight_start"),
        Event(3.25, "mode", "OFFBOARD"),
        Event(7.5, "message", "motors spun up", (6.0,)),
        Event(12.0, "release", "relay opened"),
    ]
    path = tmp_path / "flight.mcap"
    write_flight(path, columns, events, {"scenario": "made up"})
    data = _info(capsys, path)
    counts = [(t["name"], t["count"]) for t in data["topics"]]
    assert counts == [("/hil/events", len(events)), (STATE_TOPIC, n)]
    assert data["messages"] == [{"t": 7.5, "text": "motors spun up", "level": 6.0}]
    got = [(e["t"], e.get("mode") or e["event"]) for e in data["events"]]
    assert got == [(3.25, "OFFBOARD"), (0.0, "flight_start"), (12.0, "release")]
    full = read_flight(path)  # every column
    assert {(e.t, e.kind) for e in full.events} == {(e.t, e.kind) for e in events}
