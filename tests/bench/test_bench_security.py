"""A secured bench under attack, on loopback (issue: "a bench bus that lets no one in where they
don't belong"). One secured lockstep exp2_landing is flown while outside sessions try every
attack that used to work on the open bus, from t = 2 s of flight: with no certificate, with a
certificate from another CA, and with valid certificates of the wrong roles (the viewer's, the
platform driver's). A second, unattacked secured flight is the reference. Besides: the unsafe
set-up is refused with one line, and ``--insecure`` is an event in the recording.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest

from analysis.metrics import flight_metrics
from hil.bench import BenchOptions, load_profile, run_bench
from hil.bench.runner import BenchSetupError
from hil.bus import Bus, BusConfig, BusError, Received, keys, msgs
from hil.bus.codec import encode, message_class
from hil.bus.config import free_tcp_port
from hil.bus.security import BusSecurity, generate_keys
from hil.recording import read_flight

ATTACK_AT_S = 2.0
IDENTITIES = ("no certificate", "another CA", "viewer", "platform")


@pytest.fixture(scope="module")
def bench_keys(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("keys")
    generate_keys(root / "bench")
    generate_keys(root / "other", roles=("controller", "viewer"), ca_name="not the bench's CA")
    return {"bench": root / "bench", "other": root / "other"}


def secured_profile(tmp: Path, keys_dir: Path, port: int) -> Path:
    path = tmp / "secured.toml"
    path.write_text(
        f'[bus]\nlisten = "tls/127.0.0.1:{port}"\nsecurity = "mtls"\nkeys = "{keys_dir}"\n'
    )
    return path


def relay_state(t_ns: int) -> Any:
    return message_class(keys.RELAY_STATE)(
        stamp=msgs.time_msg(t_ns), energized=False, armed=True, challenge=1, arm_remaining=1.0,
        released_at=msgs.time_msg(t_ns), rejected=0, malformed=0, state="active", detail="",
    )  # fmt: skip


def event(t_ns: int, kind: str, detail: str = "") -> Any:
    return message_class(keys.EVENT)(
        stamp=msgs.time_msg(t_ns), kind=kind, detail=detail, values=np.zeros(0)
    )


def attack(bus: Bus, t_ns: int) -> int:
    """Every row of the issue's table from one session; returns the samples it read from
    others on ``hil/**`` (its own puts come back inside its session, and are not counted)."""
    heard: list[Received] = []
    bus.subscribe(keys.EVERYTHING, heard.append)
    sent: set[bytes] = set()

    def put(key: str, msg: Any) -> None:
        sent.add(encode(msg))
        bus.publish(key, msg)

    for i in range(5):
        put(keys.CMD_RELEASE_ARM, msgs.release_arm(t_ns, 1 + i))
        put(keys.CMD_RELEASE, msgs.bool_msg(True))
        put(keys.STATE_RELAY, relay_state(t_ns))
        put(keys.TRUTH_STATE, msgs.fixed(keys.PLANT_STATE, t_ns + 3600 * 10**9, np.zeros(27)))
        put(keys.CLOCK, msgs.clock_msg(t_ns + 3600 * 10**9))
        put(keys.EVENTS, event(t_ns, "flight_end", "forged"))
        summary = json.dumps({"status": "COMPLETE", "late": {}, "frames": 1})
        put(keys.EVENTS, event(t_ns, "emulator_summary", summary))
        for key in (keys.MOCAP_QUADROTOR, keys.MOCAP_PAYLOAD, keys.MOCAP_PLATFORM):
            put(key, msgs.pose_stamped(t_ns, [5.0, 5.0, 0.1]))
        put(keys.CMD_PX4, msgs.fixed(keys.CONTROL_INPUT, t_ns, np.zeros(8)))
        put(keys.CMD_WINCH, msgs.joint_state(t_ns, ["winch"], effort=[5.0]))
        put(keys.CMD_PLATFORM_VEL, msgs.planar_twist(1.0, 0.0, 1.0))
        time.sleep(0.05)
    time.sleep(0.5)
    return len([r for r in heard if r.payload not in sent])


class Attacker:
    """Starts at flight t = ATTACK_AT_S (watching the runner's bus) and tries each identity."""

    def __init__(self, endpoint: str, keys_dirs: dict[str, Path]) -> None:
        self.endpoint = endpoint
        self.keys = keys_dirs
        self.outcome: dict[str, str] = {}
        self.heard: dict[str, int] = {}
        self.t0_ns: int | None = None
        self.thread: threading.Thread | None = None

    def attach(self, bus: Bus) -> None:
        def on_event(received: Received) -> None:
            if received.msg.kind == "flight_start" and self.t0_ns is None:
                self.t0_ns = msgs.stamp_ns(received.msg)

        bus.subscribe(keys.EVENTS, on_event)
        self.thread = threading.Thread(target=self.run, args=(bus,), daemon=True)
        self.thread.start()

    def run(self, runner_bus: Bus) -> None:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:
            if self.t0_ns is not None and runner_bus.now_ns() - self.t0_ns >= ATTACK_AT_S * 1e9:
                break
            time.sleep(0.005)
        for who in IDENTITIES:
            if who == "no certificate":
                config = BusConfig(mode="client", connect=(self.endpoint,), process="intruder",
                                   connect_timeout_s=1.0)  # fmt: skip
            else:
                keys_dir = self.keys["other" if who == "another CA" else "bench"]
                role = "controller" if who == "another CA" else who
                config = BusConfig(
                    mode="client", connect=(self.endpoint,), process=f"intruder-{who}",
                    connect_timeout_s=1.0, security=BusSecurity(str(keys_dir), role),
                )  # fmt: skip
            try:
                bus = self.open(config, who)
            except BusError as exc:
                self.outcome[who] = f"refused at open: {str(exc)[:120]}"
                continue
            try:
                self.heard[who] = attack(bus, runner_bus.now_ns())
                self.outcome[who] = "joined"
            finally:
                bus.close()

    def open(self, config: BusConfig, who: str) -> Bus:
        if who == "no certificate":  # a plain Zenoh client, TLS without a certificate
            import zenoh

            cfg = config.zenoh_config()
            cfg.insert_json5("transport/link/tls/root_ca_certificate",
                             json.dumps(str(self.keys["bench"] / "ca.crt")))  # fmt: skip
            try:
                session = zenoh.open(cfg)
            except zenoh.ZError as exc:
                raise BusError(str(exc)) from exc
            session.close()
            raise AssertionError("a session without a certificate opened")
        return Bus(config).open()


@pytest.fixture(scope="module")
def attacked(
    tmp_path_factory: pytest.TempPathFactory, bench_keys: dict[str, Path]
) -> tuple[dict[str, Any], Attacker]:
    tmp = tmp_path_factory.mktemp("attacked")
    port = free_tcp_port()
    profile = load_profile(secured_profile(tmp, bench_keys["bench"], port))
    attacker = Attacker(f"tls/127.0.0.1:{port}", bench_keys)
    options = BenchOptions(lockstep=True, out=tmp / "attacked.mcap", profile=profile)
    result = run_bench("exp2_landing", options, on_bus=attacker.attach)
    assert attacker.thread is not None
    attacker.thread.join(30.0)
    return result, attacker


@pytest.fixture(scope="module")
def reference(
    tmp_path_factory: pytest.TempPathFactory, bench_keys: dict[str, Path]
) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("reference")
    profile = load_profile(secured_profile(tmp, bench_keys["bench"], free_tcp_port()))
    return run_bench("exp2_landing", BenchOptions(lockstep=True, out=tmp / "ref.mcap",
                                                  profile=profile))  # fmt: skip


def test_every_identity_was_refused(attacked: tuple[dict[str, Any], Attacker]) -> None:
    result, attacker = attacked
    print(attacker.outcome, attacker.heard, result["security"])
    assert set(attacker.outcome) == set(IDENTITIES), attacker.outcome
    assert attacker.outcome["no certificate"].startswith("refused at open")
    assert attacker.outcome["another CA"].startswith("refused at open")
    for who in ("viewer", "platform"):  # valid certificates, wrong roles: in, but powerless
        assert attacker.outcome[who] == "joined"
        assert attacker.heard[who] == 0, who  # subscribe hil/**: read nothing of anyone's
    sec = result["security"]
    assert sec["bus"] == "mtls"
    assert any(s.startswith("viewer from") for s in sec["sessions"]), sec
    assert any(s.startswith("platform from") for s in sec["sessions"]), sec
    assert sec["tls_refused"], sec  # the two handshakes, in the router's log
    denied = sec["denied"]  # each put the ACL dropped, by certificate, action and key
    for who in ("viewer", "platform"):
        for key in (keys.CMD_RELEASE, keys.CMD_RELEASE_ARM, keys.STATE_RELAY, keys.TRUTH_STATE,
                    keys.CLOCK, keys.MOCAP_PAYLOAD, keys.CMD_PX4, keys.CMD_WINCH):  # fmt: skip
            assert denied.get(f"{who}: put (ingress) on {key}") == 5, (who, key, denied)
        assert denied.get(f"{who}: declare subscriber (ingress) on hil/**") == 1
    assert denied.get(f"viewer: put (ingress) on {keys.EVENTS}") == 10  # the platform may
    kinds = [e["kind"] for e in result["events"]]
    assert "bus_session" in kinds and "bus_denied" in kinds


def test_the_attacked_flight_is_the_unattacked_one(
    attacked: tuple[dict[str, Any], Attacker], reference: dict[str, Any]
) -> None:
    result, _ = attacked
    for r in (result, reference):
        assert r["status"] == "COMPLETE", r["reason"]
        assert all(code == 0 for code in r["exit_codes"].values()), r["exit_codes"]
        assert r["landing"]["released"] and r["landing"]["landed_on_platform"]
    # the payload stayed on the cable until the controller's own release, well after t = 2 s
    kinds = [e["kind"] for e in result["events"]]
    assert kinds.count("release") == 1 and kinds.count("flight_end") == 1
    assert kinds.count("emulator_summary") == 0  # (the runner keeps the emulator's apart)

    def first(r: dict[str, Any], kind: str) -> float:
        return float(next(e["t"] for e in r["events"] if e["kind"] == kind))

    trigger, release = first(result, "release_trigger"), first(result, "release")
    ref_trigger, ref_release = first(reference, "release_trigger"), first(reference, "release")
    assert ATTACK_AT_S + 1.0 < trigger < release
    # The controller's decision is the flight's, within a few ticks: two unattacked lockstep
    # flights already differ by up to two ticks in it (5.47 against 5.45 s in one CI run: the
    # drivers' answers are asynchronous to the lockstep clock). The magnet opens when the
    # relay's answer reaches the emulator, a varying number of ticks later (5.480 against
    # 5.494 s, and 5.495 against 5.585 s, measured on a loaded machine).
    assert trigger == pytest.approx(ref_trigger, abs=0.035), (trigger, ref_trigger)
    assert 0.0 < release - trigger < 0.5 and 0.0 < ref_release - ref_trigger < 0.5
    # Compared over the window both flights have, up to the decision: each flight's own metric
    # window ends at its release, and e_l grows in those last milliseconds (e_l max 11.57
    # against 11.80 mm over the two windows).
    t_end = min(trigger, ref_trigger) - 0.02
    attacked_m, reference_m = (
        flight_metrics(read_flight(r["log"]).frame.filter(pl.col("t") <= t_end))
        for r in (result, reference)
    )
    assert attacked_m.keys() == reference_m.keys()
    for key, value in reference_m.items():
        # The cable's length error follows the winch, whose answers over its serial link are
        # the least synchronous to the lockstep clock: e_l max 11.70 against 12.03 mm (2.7 %)
        # in one CI run between two flights with no command of the attacker's getting through.
        rel = 0.05 if key.startswith("e_l") else 0.02
        assert attacked_m[key] == pytest.approx(value, rel=rel, abs=1e-4), key
    assert result["recorder"]["dropped"] == 0


def test_the_recording_holds_only_the_benchs_truth(
    attacked: tuple[dict[str, Any], Attacker],
) -> None:
    result, _ = attacked
    flight = read_flight(result["log"])
    t = flight.frame["t"].to_numpy()
    assert t[-1] == pytest.approx(15.0, abs=0.02) and np.all(np.diff(t) > 0)
    assert flight.metadata["status"] == "COMPLETE"
    forged = [e for e in flight.events if "forged" in e.detail]
    assert forged == []


def test_unsafe_setups_are_refused_with_one_line(tmp_path: Path) -> None:
    plain = tmp_path / "open.toml"
    plain.write_text('[bus]\nlisten = "tcp/0.0.0.0:7447"\n')
    with pytest.raises(BenchSetupError, match=r"bus\.listen = 'tcp/0\.0\.0\.0:7447'"):
        run_bench("exp2_landing", BenchOptions(profile=load_profile(plain), out=tmp_path / "x"))
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli", "bench", "exp2_landing", "--profile", str(plain)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "bus.listen" in lines[0], proc.stderr
    # a node joining a router on another machine over plain links
    proc = subprocess.run(
        [sys.executable, "-m", "hil.bench.nodes", "relay", "--connect", "tcp/192.0.2.7:7447"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 1 and "beyond loopback without security" in proc.stderr
    # mtls with a plain endpoint, or without keys
    for text, key in (
        ('[bus]\nsecurity = "mtls"\nkeys = "k"\nlisten = "tcp/0.0.0.0:7447"\n', "bus.listen"),
        ('[bus]\nsecurity = "mtls"\n', "bus.keys"),
        ('[bus]\nsecurity = "tls"\n', "bus.security"),
        ('[bus]\nlisten = "tls/0.0.0.0:7447"\n', "bus.listen"),
    ):
        path = tmp_path / "bad.toml"
        path.write_text(text)
        with pytest.raises(ValueError, match=key):
            load_profile(path)
    missing = tmp_path / "missing.toml"
    missing.write_text(f'[bus]\nsecurity = "mtls"\nkeys = "{tmp_path / "nokeys"}"\n')
    with pytest.raises(BenchSetupError, match=r"bus\.keys"):
        run_bench("exp2_landing", BenchOptions(profile=load_profile(missing), out=tmp_path / "y"))


def test_insecure_is_an_event_of_the_recording(tmp_path: Path) -> None:
    """--insecure flies the open set-up (a short hover) and says so in the recording."""
    scenario = tmp_path / "hover.toml"
    text = Path("scenarios/exp2_landing.toml").read_text()
    text = text.replace("duration_s = 15.0", "duration_s = 1.0")
    scenario.write_text(text.replace("pd = [1.8, 3.0, 1.2, 0.9]", "pd = [0.0, 0.0, 1.8, 0.7]"))
    plain = tmp_path / "open.toml"
    plain.write_text(f'[bus]\nlisten = "tcp/0.0.0.0:{free_tcp_port()}"\n')
    options = BenchOptions(profile=load_profile(plain), out=tmp_path / "f.mcap", insecure=True)
    result = run_bench(scenario, options)
    assert result["status"] == "COMPLETE", result["reason"]
    assert result["security"]["bus"] == "insecure"
    events = read_flight(result["log"]).events
    assert any(e.kind == "insecure_bus" for e in events), [e.kind for e in events]


@pytest.mark.wall_clock
def test_secured_flight_in_real_time(tmp_path: Path, bench_keys: dict[str, Path]) -> None:
    """The secured exp2_landing in real time: it lands, and the latency stays in the plain
    bus's range (benchmarks/bench_latency.py --compare measures the difference)."""
    profile = load_profile(secured_profile(tmp_path, bench_keys["bench"], free_tcp_port()))
    result = run_bench("exp2_landing", BenchOptions(lockstep=False, out=tmp_path / "rt.mcap",
                                                    profile=profile))  # fmt: skip
    assert result["status"] == "COMPLETE", result["reason"]
    landing, security = result["landing"], result["security"]
    assert landing["released"] and landing["landed_on_platform"], (landing, security)
    assert security["bus"] == "mtls" and not security["forged"], security
    print(result["timing"])
    assert result["timing"]["latency_p50_ms"] < 5.0
