"""The bench bus over real Zenoh sessions on loopback: a router and client sessions."""

from __future__ import annotations

import json
import math
import queue
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import zenoh

from hil import frames
from hil.bus import (
    Bus,
    BusConfig,
    BusDisconnectedError,
    BusError,
    BusStatus,
    ClockSource,
    HeartbeatPublisher,
    Received,
    Router,
    RouterProcess,
    Watchdog,
    codec,
    free_tcp_port,
    keys,
    loopback_endpoint,
    msgs,
)
from hil.recording.messages import typestore
from hil.recording.schema import STATE_COLUMNS
from tests.support import until

TIMEOUT_S = 5.0


@pytest.fixture(scope="module")
def router() -> Iterator[Router]:
    with Router() as r:
        yield r


@pytest.fixture
def pair(router: Router) -> Iterator[tuple[Bus, Bus]]:
    with Bus(router.client_config("alice")) as a, Bus(router.client_config("bob")) as b:
        yield a, b


def route(pub: Bus, sub: Bus, q: queue.Queue[Received], probe: str = "probe") -> None:
    """Wait until ``sub``'s subscription on ``hil/**`` is known to ``pub`` (publish a probe
    heartbeat until one arrives), then empty the queue."""
    key = keys.heartbeat(probe)
    deadline = time.monotonic() + TIMEOUT_S
    while True:
        pub.publish(key, msgs.heartbeat_msg(pub.now_ns(), probe, 0))
        try:
            q.get(timeout=0.02)
            break
        except queue.Empty:
            assert time.monotonic() < deadline, "subscription never reached the publisher"
    time.sleep(0.05)  # let duplicate probes arrive, then drop them
    while not q.empty():
        q.get_nowait()


def sample_messages(t_ns: int) -> dict[str, Any]:
    """One message of every type the key table names."""
    cls = codec.message_class
    px4 = cls(keys.PX4_STATUS)(
        stamp=msgs.time_msg(t_ns),
        connected=True,
        armed=True,
        offboard=False,
        failsafe=False,
        offboard_lost=True,
        main_mode=6,
        sub_mode=0,
        mode="OFFBOARD",
        heartbeat_age=0.125,
        state="active",
        detail="ok",
    )
    relay = cls(keys.RELAY_STATE)(
        stamp=msgs.time_msg(t_ns),
        energized=True,
        armed=False,
        challenge=0xDEADBEEF,
        arm_remaining=0.0,
        released_at=msgs.time_msg(0),
        rejected=2,
        malformed=1,
        state="active",
        detail="",
    )
    event = cls("hil_msgs/msg/Event")(
        stamp=msgs.time_msg(t_ns), kind="release", detail="magnet off", values=np.array([1.5])
    )
    out: dict[str, Any] = {}
    for type_name in ("PlantState", "Reference", "AdaptiveEstimates"):
        full = f"hil_msgs/msg/{type_name}"
        n = len([f for f in cls(full).__dataclass_fields__ if f not in ("stamp", "__msgtype__")])
        out[full] = msgs.fixed(full, t_ns, np.linspace(-1.0, 1.0, n))
    return out | {
        "hil_msgs/msg/Event": event,
        keys.POSE_STAMPED: msgs.pose_stamped(t_ns, [1.0, -2.0, 0.2], frames.q_wxyz_from_yaw(0.7)),
        keys.TWIST: msgs.planar_twist(0.5, -0.1, -0.25),
        keys.JOINT_STATE: msgs.joint_state(t_ns, ["winch"], [1.25], [0.1], [-1.5]),
        keys.BOOL: msgs.bool_msg(True),
        keys.CLOCK_TYPE: msgs.clock_msg(t_ns),
        keys.CONTROL_INPUT: msgs.fixed(keys.CONTROL_INPUT, t_ns, np.arange(8.0) * 0.5 + 0.25),
        keys.PX4_STATUS: px4,
        keys.RELAY_STATE: relay,
        keys.RELEASE_ARM: msgs.release_arm(t_ns, 123456),
        keys.PLATFORM_STATE: msgs.fixed(keys.PLATFORM_STATE, t_ns, [1.0, 2.0, 0.2, 0.3, -0.4]),
        keys.HEARTBEAT_TYPE: msgs.heartbeat_msg(t_ns, "controller", 41, "active"),
    }


ALL_KEYS = [*keys.TYPES, keys.heartbeat("controller")]


# key helpers -------------------------------------------------------------------------------
def test_heartbeat_keys_round_trip() -> None:
    assert keys.heartbeat("controller") == "hil/heartbeat/controller"
    assert keys.process_of("hil/heartbeat/relay-1") == "relay-1"
    assert keys.type_of(keys.heartbeat("winch")) == keys.HEARTBEAT_TYPE
    assert zenoh.KeyExpr(keys.HEARTBEAT_ALL).intersects(keys.heartbeat("winch"))


@pytest.mark.parametrize("name", ["", "a/b", "*", "**", "a$b", "x?", "#", " ctl", "ctl\n"])
def test_heartbeat_rejects_names_that_are_not_one_chunk(name: str) -> None:
    with pytest.raises(ValueError, match="one non-empty key chunk"):
        keys.heartbeat(name)


@pytest.mark.parametrize(
    "key",
    ["hil/heartbeat/", "hil/heartbeat", "hil/heartbeat/a/b", "hil/heartbeat/*", "hil/mocap/x"],
)
def test_process_of_rejects_other_keys(key: str) -> None:
    with pytest.raises(ValueError, match="not the heartbeat key of one process"):
        keys.process_of(key)


@pytest.mark.parametrize("key", ["hil/cmd/unknown", "hil/heartbeat/", "hil/heartbeat/a/b", ""])
def test_type_of_unknown_key_names_the_known_ones(key: str) -> None:
    with pytest.raises(KeyError, match=r"no message type .* known keys: .*hil/mocap/platform"):
        keys.type_of(key)


def test_key_table_is_consistent() -> None:
    store_types = typestore().types
    for key, type_name in keys.TYPES.items():
        assert type_name in store_types, key
        assert not set("*$?#") & set(key) and not key.startswith("/"), key
        zenoh.KeyExpr(key)  # a valid key expression
    assert keys.HEARTBEAT_TYPE in store_types
    assert set(sample_messages(0)) == {*keys.TYPES.values(), keys.HEARTBEAT_TYPE}


# codec, without the network --------------------------------------------------------------
def test_twist_is_the_52_byte_cdr_of_the_bridge() -> None:
    payload = codec.encode(msgs.planar_twist(0.5, 0.0, -0.25))
    assert len(payload) == 52 and payload[:4] == b"\x00\x01\x00\x00"
    assert np.frombuffer(payload[4:], "<f8").tolist() == [0.5, 0, 0, 0, 0, -0.25]


def test_pose_and_time_conversions() -> None:
    q = frames.q_wxyz_from_yaw(-2.5)
    msg = codec.decode(codec.encode(msgs.pose_stamped(-1, [1, 2, 3], q)), keys.POSE_STAMPED)
    p, q2 = msgs.pose_of(msg)
    assert p.tolist() == [1, 2, 3] and np.allclose(q2, q)
    assert frames.yaw_from_q_wxyz(q2) == pytest.approx(-2.5)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (-1, 999_999_999)
    assert msgs.stamp_ns(msg) == -1
    with pytest.raises(TypeError, match="expected a geometry_msgs/msg/Twist"):
        codec.encode(msg, keys.TWIST)
    with pytest.raises(ValueError, match="expected 5 values"):
        msgs.fixed(keys.PLATFORM_STATE, 0, [1.0])


# pub/sub --------------------------------------------------------------------------------
def test_every_key_round_trips_between_two_clients(pair: tuple[Bus, Bus]) -> None:
    a, b = pair
    assert a.status is BusStatus.CONNECTED and b.status is BusStatus.CONNECTED
    assert a.routers() == b.routers() and len(a.routers()) == 1
    q: queue.Queue[Received] = queue.Queue()
    b.subscribe("hil/**", q)
    route(a, b, q)
    t_ns = 1_700_000_000_123_456_789
    samples = sample_messages(t_ns)
    for key in ALL_KEYS:
        a.publish(key, samples[keys.type_of(key)])
    got = [q.get(timeout=TIMEOUT_S) for _ in ALL_KEYS]
    assert [r.key for r in got] == ALL_KEYS  # one publisher per key, but order kept here
    for r in got:
        type_name = keys.type_of(r.key)
        sent = codec.encode(samples[type_name])
        assert r.payload == sent
        assert codec.type_name_of(r.msg) == type_name
        assert codec.encode(r.msg) == sent  # decoded field for field
        assert b.latest(r.key) is r
        assert b.decoder.stats(r.key).accepted == 1 and b.decoder.stats(r.key).rejected == 0
    pose = b.latest(keys.MOCAP_PLATFORM)
    assert pose is not None and msgs.stamp_ns(pose.msg) == t_ns
    assert frames.yaw_from_q_wxyz(msgs.pose_of(pose.msg)[1]) == pytest.approx(0.7)
    relay = b.latest(keys.STATE_RELAY)
    assert relay is not None and relay.msg.challenge == 0xDEADBEEF
    assert b.latest(keys.CMD_RELEASE) is not None
    assert b.latest(keys.CMD_RELEASE).msg.data is True  # type: ignore[union-attr]
    assert b.age_s(keys.CMD_PLATFORM_VEL) < 1.0 and b.age_s("hil/never") == math.inf
    assert set(b.latest_matching("hil/mocap/*")) == {
        keys.MOCAP_QUADROTOR,
        keys.MOCAP_PAYLOAD,
        keys.MOCAP_PLATFORM,
    }


def test_publish_checks_the_type_of_the_key(pair: tuple[Bus, Bus]) -> None:
    a, _ = pair
    with pytest.raises(TypeError, match="hil/mocap/platform carries geometry_msgs/msg/Pose"):
        a.publish(keys.MOCAP_PLATFORM, msgs.planar_twist(1.0, 0.0, 0.0))
    with pytest.raises(TypeError, match="not a rosbags message"):
        a.publish(keys.CMD_PLATFORM_VEL, (1.0, 0.0, 0.0))


def _malformed_cases() -> list[tuple[str, bytes, str]]:
    """(key, payload, what the decoder must say) of payloads that must never be delivered."""
    rng = np.random.default_rng(7)
    pose = codec.encode(msgs.pose_stamped(5, [1.0, 2.0, 3.0]))
    twist = codec.encode(msgs.planar_twist(0.1, 0.2, 0.3))
    nan_pose = codec.encode(msgs.pose_stamped(5, [math.nan, 2.0, 3.0]))
    inf_twist = codec.encode(msgs.planar_twist(math.inf, 0.0, 0.0))
    skew = codec.encode(msgs.pose_stamped(5, [1.0, 2.0, 3.0], (1.0, 1.0, 0.0, 0.0)))
    zero_q = codec.encode(msgs.pose_stamped(5, [1.0, 2.0, 3.0], (0.0, 0.0, 0.0, 0.0)))
    bad_ns = bytearray(codec.encode(msgs.release_arm(5, 99)))
    bad_ns[8:12] = (1_000_000_000).to_bytes(4, "little")
    joint = msgs.joint_state(5, ["winch"], [1.0, 2.0])
    cases = [
        (keys.MOCAP_PLATFORM, rng.bytes(n), "PoseStamped") for n in (0, 1, 5, 16, 60, 84, 84, 200)
    ]
    cases += [(keys.MOCAP_PLATFORM, pose[:n], "PoseStamped") for n in (0, 4, 8, 20, len(pose) - 1)]
    cases += [
        (keys.CMD_PLATFORM_VEL, twist[:-8], "Twist"),
        (keys.CMD_PLATFORM_VEL, twist[:-1], "Twist"),
        (keys.CMD_PLATFORM_VEL, twist + bytes(8), "Twist"),  # trailing bytes beyond padding
        (keys.CMD_PLATFORM_VEL, inf_twist, "linear.x = inf is not finite"),
        (keys.CMD_RELEASE, b"\x00\x01\x00\x00\x02", "neither 0 nor 1"),
        (keys.CMD_RELEASE, b"\x00\x01\x00\x00\xff", "neither 0 nor 1"),
        (keys.CMD_RELEASE, b"\x00\x01\x00\x00", "Bool"),
        (keys.MOCAP_PLATFORM, nan_pose, "pose.position.x = nan is not finite"),
        (keys.MOCAP_PLATFORM, skew, "orientation norm 1.41421 is not 1"),
        (keys.MOCAP_PLATFORM, zero_q, "orientation norm 0 is not 1"),
        (keys.CMD_RELEASE_ARM, bytes(bad_ns), "nanosec = 1000000000"),
        (keys.CMD_WINCH, codec.encode(joint), "position has 2 entries for 1 names"),
    ]
    return cases


def _hostile_cases() -> list[tuple[str, Any, str]]:
    """Well-formed CDR of the key's type that no bench process would send."""
    cls = codec.message_class
    control = np.array([12.0, 0.01, 0.0, 0.0, -1.5, 0.0, 0.0, 12.0])
    long_kind = cls(keys.EVENT)(stamp=msgs.time_msg(1), kind="", detail="", values=np.zeros(0))
    return [
        (keys.CMD_WINCH, msgs.joint_state(1, ["winch"]), "one effort"),  # the IndexError
        (keys.CMD_WINCH, msgs.joint_state(1, [], effort=[]), "one effort"),
        (keys.CMD_WINCH, msgs.joint_state(1, ["winch", "x"], effort=[1.0, 2.0]), "one joint"),
        (keys.CMD_WINCH, msgs.joint_state(1, ["spool"], effort=[1.0]), "one joint"),
        (keys.CMD_WINCH, msgs.joint_state(1, ["winch"], effort=[1e6]), "effort[0] = 1e+06"),
        (keys.CMD_PX4, msgs.fixed(keys.CONTROL_INPUT, 1, [-1e3, *control[1:]]), "f = -1000"),
        (keys.CMD_PX4, msgs.fixed(keys.CONTROL_INPUT, 1, [1e9, *control[1:]]), "f = 1e+09"),
        (keys.CMD_PX4, msgs.fixed(keys.CONTROL_INPUT, 1, [12.0, 1e3, *control[2:]]), "tau_x"),
        (keys.CMD_RELEASE_ARM, msgs.release_arm(1, 0), "token 0"),
        (keys.CMD_PLATFORM_VEL, msgs.planar_twist(1e3, 0.0, 0.0), "linear.x"),
        (keys.CMD_PLATFORM_VEL, msgs.planar_twist(0.0, 0.0, -1e3), "angular.z"),
        (keys.MOCAP_QUADROTOR, msgs.pose_stamped(1, [0.0, 0.0, 1.0], frame_id="map"), "frame"),
        (keys.MOCAP_PAYLOAD, msgs.pose_stamped(1, [0.0, 0.0, 1e5]), "position.z"),
        (keys.STATE_WINCH, msgs.joint_state(1, ["winch", "winch"]), "joints"),
        (keys.EVENTS, long_kind, "kind must be"),
        (keys.heartbeat("relay"), msgs.heartbeat_msg(1, "controller", 0), "not of its key"),
        (keys.heartbeat("relay"), msgs.heartbeat_msg(1, "relay", 0, "x" * 5000), "characters"),
    ]


def test_decoder_checks_shape_and_range_per_key() -> None:
    """What decodes as its type yet has the wrong shape or is out of range is refused too."""
    decoder = codec.Decoder()
    for key, msg, reason in _hostile_cases():
        got, why = decoder.try_decode(key, codec.encode(msg))
        assert got is None and reason in why, (key, why)
    ok = msgs.joint_state(1, ["winch"], effort=[-1.5])
    assert decoder.try_decode(keys.CMD_WINCH, codec.encode(ok))[0] is not None


def test_decode_rejects_each_malformed_payload() -> None:
    for key, payload, reason in _malformed_cases():
        with pytest.raises(codec.MalformedPayload) as info:
            codec.decode(payload, keys.type_of(key))
        assert reason in str(info.value), (key, payload, str(info.value))


def test_malformed_payloads_are_counted_and_never_delivered(pair: tuple[Bus, Bus]) -> None:
    a, b = pair
    q: queue.Queue[Received] = queue.Queue()
    calls: list[Received] = []
    sub_all = b.subscribe("hil/**", q)
    sub_pose = b.subscribe(keys.MOCAP_PLATFORM, calls.append)
    route(a, b, q)
    probes = sub_all.delivered
    cases = _malformed_cases()
    good = {
        keys.MOCAP_PLATFORM: msgs.pose_stamped(9, [0.5, 0.5, 0.2]),
        keys.CMD_PLATFORM_VEL: msgs.planar_twist(0.0, 0.0, 0.0),
        keys.CMD_RELEASE: msgs.bool_msg(False),
        keys.CMD_RELEASE_ARM: msgs.release_arm(9, 1),
        keys.CMD_WINCH: msgs.joint_state(9, ["winch"], [1.0], effort=[-1.5]),
    }
    for key, payload, _ in cases:
        a.publish_raw(key, payload)
    for key, msg in good.items():  # sentinels: same publisher, so after the bad ones
        a.publish(key, msg)
    got = [q.get(timeout=TIMEOUT_S) for _ in good]
    time.sleep(0.05)
    assert q.empty()
    assert [r.key for r in got] == list(good)
    for r in got:
        assert r.payload == codec.encode(good[r.key])
        latest = b.latest(r.key)
        assert latest is not None and latest.payload == r.payload
    assert [msgs.stamp_ns(r.msg) for r in calls] == [9]
    n_pose = sum(k == keys.MOCAP_PLATFORM for k, _, _ in cases)
    assert (sub_all.malformed, sub_all.delivered - probes) == (len(cases), len(good))
    assert (sub_pose.malformed, sub_pose.delivered) == (n_pose, 1)
    assert "orientation norm 0 is not 1" in sub_pose.last_malformed
    assert "position has 2 entries" in sub_all.last_malformed
    for key in good:
        bad = [reason for k, _, reason in cases if k == key]
        stats = b.decoder.stats(key)
        # the session decodes once per subscription: the pose key is covered twice
        times = 2 if key == keys.MOCAP_PLATFORM else 1
        assert (stats.accepted, stats.rejected) == (times, times * len(bad)), key
        assert bad[-1] in stats.last_error
    assert b.decoder.rejected == len(cases) + n_pose


def test_sample_on_a_key_without_a_type_is_counted_not_delivered(pair: tuple[Bus, Bus]) -> None:
    a, b = pair
    q: queue.Queue[Received] = queue.Queue()
    b.subscribe("hil/**", q)
    route(a, b, q)
    a.publish_raw("hil/heartbeat/a/b", codec.encode(msgs.heartbeat_msg(0, "a", 0)))
    a.publish_raw("hil/something/else", b"\x00\x01\x00\x00")
    a.publish(keys.CMD_RELEASE, msgs.bool_msg(False))
    assert q.get(timeout=TIMEOUT_S).key == keys.CMD_RELEASE
    assert b.decoder.stats("hil/heartbeat/a/b").rejected == 1
    assert "no message type" in b.decoder.stats("hil/something/else").last_error
    # with an explicit type a bridged topic outside the table is decoded
    got: queue.Queue[Received] = queue.Queue()
    b.subscribe("cmd_vel", got, type_name=keys.TWIST)
    sub_ready = until(lambda: _put_until(a, got))
    assert sub_ready and codec.type_name_of(got.get_nowait().msg) == keys.TWIST


def _put_until(a: Bus, got: queue.Queue[Received]) -> bool:
    a.publish("cmd_vel", msgs.planar_twist(0.2, 0.0, 0.0))
    time.sleep(0.01)
    return not got.empty()


def test_consumer_errors_and_full_queues_do_not_stop_delivery(pair: tuple[Bus, Bus]) -> None:
    a, b = pair
    probe: queue.Queue[Received] = queue.Queue()
    b.subscribe("hil/**", probe)

    def broken(_: Received) -> None:
        raise RuntimeError("consumer bug")

    bad = b.subscribe(keys.CMD_PLATFORM_VEL, broken)
    small: queue.Queue[Received] = queue.Queue(maxsize=1)
    full = b.subscribe(keys.CMD_PLATFORM_VEL, small)
    route(a, b, probe)
    for i in range(3):
        a.publish(keys.CMD_PLATFORM_VEL, msgs.planar_twist(float(i), 0.0, 0.0))
    for _ in range(3):
        probe.get(timeout=TIMEOUT_S)
    assert until(lambda: bad.callback_errors == 3 and full.dropped == 2)
    assert "RuntimeError: consumer bug" in bad.last_error
    assert full.delivered == 1 and small.get_nowait().msg.linear.x == 0.0
    latest = b.latest(keys.CMD_PLATFORM_VEL)
    assert latest is not None and latest.msg.linear.x == 2.0
    bad.close()
    a.publish(keys.CMD_PLATFORM_VEL, msgs.planar_twist(3.0, 0.0, 0.0))
    probe.get(timeout=TIMEOUT_S)
    assert bad.callback_errors == 3  # closed: no longer called


# lifecycle and routers -------------------------------------------------------------------
def test_closed_bus_refuses_to_publish(router: Router) -> None:
    bus = Bus(router.client_config("x"))
    with pytest.raises(BusError, match="not open"):
        bus.publish(keys.CMD_RELEASE, msgs.bool_msg(False))
    bus.open()
    assert bus.status is BusStatus.CONNECTED
    bus.close()
    bus.close()
    assert bus.status is BusStatus.CLOSED
    with pytest.raises(BusError, match="not open"):
        bus.publish(keys.CMD_RELEASE, msgs.bool_msg(False))


def test_client_without_router_fails_to_open_with_advice() -> None:
    endpoint = loopback_endpoint(free_tcp_port())
    config = BusConfig(connect=(endpoint,), process="lonely", connect_timeout_s=0.3)
    t0 = time.monotonic()
    with pytest.raises(BusError, match=rf"lonely, client.*{endpoint}.*Is the run's router up"):
        Bus(config).open()
    assert time.monotonic() - t0 < 3.0


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="client needs a connect endpoint"):
        BusConfig()
    with pytest.raises(ValueError, match="expected <proto>/<host>:<port>"):
        BusConfig(connect=("127.0.0.1:7447",))
    with pytest.raises(TypeError, match="tuple of endpoints"):
        BusConfig(connect="tcp/127.0.0.1:7447")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="clock_master: only with"):
        BusConfig(connect=("tcp/127.0.0.1:7447",), clock_master=True)
    with pytest.raises(ValueError, match="tx_queue_batches"):
        BusConfig(connect=("tcp/127.0.0.1:7447",), tx_queue_batches=0)
    with pytest.raises(ValueError, match="Zenoh's limit"):  # more breaks every connection
        BusConfig(connect=("tcp/127.0.0.1:7447",), tx_queue_batches=17)
    cfg = BusConfig(connect=("tcp/127.0.0.1:7447",)).zenoh_config()
    assert json.loads(cfg.get_json("mode")) == "client"
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    # a short burst must survive a receiver that is busy for a few ms (Zenoh's default: 2, 1 ms)
    tx_queue = json.loads(cfg.get_json("transport/link/tx/queue"))
    assert tx_queue["size"]["data"] == 16
    assert tx_queue["congestion_control"]["drop"]["wait_before_drop"] == 10_000


def test_router_process_start_kill_restart_and_stop() -> None:
    rp = RouterProcess(lease_s=1.0).start()
    try:
        assert rp.alive
        with Bus(rp.client_config("pub")) as a, Bus(rp.client_config("sub")) as b:
            q: queue.Queue[Received] = queue.Queue()
            b.subscribe("hil/**", q)
            route(a, b, q)
            lost: list[BusStatus] = []
            a.add_status_listener(lost.append)
            rp.kill()  # the router machine dies
            assert not rp.alive
            assert a.wait_status(BusStatus.DISCONNECTED, TIMEOUT_S)
            assert b.wait_status(BusStatus.DISCONNECTED, TIMEOUT_S)
            assert lost == [BusStatus.DISCONNECTED] and a.lost_at_ns is not None
            with pytest.raises(BusDisconnectedError, match="no router on"):
                a.publish(keys.CMD_RELEASE, msgs.bool_msg(True))
            hb = HeartbeatPublisher(a, "pub")
            hb.beat()  # counted as missed, never raises
            assert (hb.seq, hb.missed) == (1, 1)
            rp = RouterProcess(listen=rp.listen, lease_s=1.0).start()  # same endpoint
            assert a.wait_status(BusStatus.CONNECTED, 15.0)
            assert b.wait_status(BusStatus.CONNECTED, 15.0)
            assert lost == [BusStatus.DISCONNECTED, BusStatus.CONNECTED]
            route(a, b, q, probe="again")  # the subscription came back with the router
        rp.stop()
        assert not rp.alive
        rp.stop()  # idempotent
    finally:
        rp.kill()


def test_router_process_that_cannot_listen_reports_why(router: Router) -> None:
    rp = RouterProcess(listen=(router.listen[0],), start_timeout_s=20.0)
    with pytest.raises(BusError, match="did not start"):
        rp.start()
    assert not rp.alive


def test_in_process_router_on_a_taken_port_fails(router: Router) -> None:
    with pytest.raises(BusError, match="router: cannot listen on"):
        Router(router.listen).open()


# clock and heartbeats ------------------------------------------------------------------------
def test_lockstep_clock_follows_the_master(router: Router) -> None:
    master_cfg = router.client_config("sim", clock=ClockSource.LOCKSTEP, clock_master=True)
    with Bus(master_cfg) as sim, Bus(router.client_config("ctl", clock=ClockSource.LOCKSTEP)) as c:
        assert c.now_ns() == 0
        assert until(lambda: _advance(sim, c, 1_000))
        sim.advance_clock(5_000_000)
        assert until(lambda: c.now_ns() == 5_000_000)
        with pytest.raises(ValueError, match="before the current bus time"):
            sim.advance_clock(4_000_000)
        sim.publish(keys.CLOCK, msgs.clock_msg(1))  # an old sample never moves time back
        sim.advance_clock(6_000_000)
        assert until(lambda: c.now_ns() == 6_000_000)
        with pytest.raises(BusError, match="clock_master"):
            c.advance_clock(7_000_000)


def _advance(sim: Bus, c: Bus, step: int) -> bool:
    sim.advance_clock(sim.now_ns() + step)
    time.sleep(0.01)
    return c.now_ns() > 0


def test_watchdog_reports_late_processes(pair: tuple[Bus, Bus]) -> None:
    a, b = pair
    beats: queue.Queue[Received] = queue.Queue()
    b.subscribe(keys.heartbeat("controller"), beats)
    dog = Watchdog(b, ["controller", "winch"], timeout_s=0.2)
    assert dog.late() == ["controller", "winch"] and not dog.healthy  # none beat yet
    hb = HeartbeatPublisher(a, "controller", rate_hz=50.0, state=lambda: "active").start()
    try:
        assert until(lambda: dog.late() == ["winch"])
        first, second = beats.get(timeout=TIMEOUT_S), beats.get(timeout=TIMEOUT_S)
        assert first.msg.process == "controller" and first.msg.state == "active"
        assert second.msg.seq == first.msg.seq + 1
        hb_w = HeartbeatPublisher(a, "winch", rate_hz=50.0).start()
        assert until(lambda: dog.healthy)
        hb.stop()
        t_stop = time.monotonic()
        assert until(lambda: dog.late() == ["controller"], timeout_s=2.0)
        assert time.monotonic() - t_stop >= 0.15  # not before the timeout (minus one period)
        hb_w.stop()
    finally:
        hb.stop()
        dog.close()
    with pytest.raises(ValueError, match="timeout_s"):
        Watchdog(b, ["x"], timeout_s=0.0)
    with pytest.raises(ValueError, match="rate_hz"):
        HeartbeatPublisher(a, rate_hz=0.0)


def test_heartbeat_soon_after_a_state_change(pair: tuple[Bus, Bus]) -> None:
    """beat_soon(): the new state goes out at once, not at the end of the period (1 s here),
    and the beats stay in sequence."""
    a, b = pair
    beats: queue.Queue[Received] = queue.Queue()
    b.subscribe(keys.heartbeat("px4"), beats)
    state = ["inactive"]
    hb = HeartbeatPublisher(a, "px4", rate_hz=1.0, state=lambda: state[0]).start()
    try:
        first = beats.get(timeout=TIMEOUT_S)
        assert first.msg.state == "inactive"
        state[0] = "active"
        changed = time.monotonic()
        hb.beat_soon()
        second = beats.get(timeout=TIMEOUT_S)
        assert second.msg.state == "active" and second.msg.seq == first.msg.seq + 1
        assert time.monotonic() - changed < 0.5  # the period would have been up to 1 s
    finally:
        hb.stop()


def test_plant_state_carries_nan_for_absent_channels() -> None:
    """After a release the emulator's ground truth has no cable geometry (NaN l, theta, ...):
    that is the recording's "no value", so it must reach the recorder."""
    n = len(STATE_COLUMNS)
    values = np.linspace(0.1, 2.0, n)
    values[3:6] = math.nan
    payload = codec.encode(msgs.fixed(keys.PLANT_STATE, 7, values))
    decoded = codec.decode(payload, keys.PLANT_STATE)
    got = msgs.fixed_values(decoded)
    assert np.all(np.isnan(got[3:6])) and np.allclose(got[6:], values[6:])
    ok, error = codec.Decoder().try_decode(keys.TRUTH_STATE, payload, None)
    assert ok is not None, error


def test_a_command_with_a_non_finite_float_is_refused_whatever_its_type() -> None:
    """A winch state may report NaN ("no reading"); a winch command may not carry one."""
    nan_effort = codec.encode(msgs.joint_state(7, ["winch"], [0.7], [0.0], [math.nan]))
    decoder = codec.Decoder()
    state, error = decoder.try_decode(keys.STATE_WINCH, nan_effort, None)
    assert state is not None, error
    command, error = decoder.try_decode(keys.CMD_WINCH, nan_effort, None)
    assert command is None and "non-finite" in error
    assert decoder.stats(keys.CMD_WINCH).rejected == 1
    finite = codec.encode(msgs.joint_state(7, ["winch"], effort=[-1.6]))
    assert decoder.try_decode(keys.CMD_WINCH, finite, None)[0] is not None
