"""Record the bench's bus traffic as a flight recording (the physics core's MCAP format).

Ground truth from the emulator (``hil/truth/*``), the controller's reference, commands and
estimates, the mocap markers and every event go into the flight topics of one MCAP file
through :class:`hil.recording.FlightWriter` (what ``hil analyze`` reads); besides, every
sample on the bus (drivers' states, winch and platform commands, release handshake,
heartbeats, lockstep clock, the full mocap poses) goes in as it was sent, on a channel
``/bus/<key>`` with its ROS 2 schema, log time = bus time at receipt.

The file opens at the ``flight_start`` event (its stamp is t = 0 of the recording); what
arrives is buffered and written, and the file flushed, every ``flush_s``: a crash of any
process, this one included, loses at most that much (the reader salvages a file whose writer
was killed). One subscription (``hil/**``) feeds it, so each sample is decoded (and a
malformed one refused) once.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from hil.bus import Bus, Received, keys, msgs
from hil.bus.codec import bus_typestore
from hil.recording import (
    CONTROL_TOPIC,
    ESTIMATES_TOPIC,
    MOCAP_TOPIC,
    PLATFORM_TOPIC,
    REFERENCE_TOPIC,
    STATE_TOPIC,
    FlightWriter,
)

BUS_TOPIC_PREFIX = "/bus/"  # + the key: the raw bus samples

TOPIC_OF_KEY = {
    keys.TRUTH_STATE: STATE_TOPIC,
    keys.TRUTH_PLATFORM: PLATFORM_TOPIC,
    keys.CTRL_REFERENCE: REFERENCE_TOPIC,
    keys.CMD_PX4: CONTROL_TOPIC,
    keys.CTRL_ESTIMATES: ESTIMATES_TOPIC,
}


class BusRecorder:
    """Subscribes to the bench's keys and streams them into ``path``."""

    def __init__(
        self, bus: Bus, path: str | Path, metadata: Mapping[str, str], flush_s: float = 0.25
    ) -> None:
        self.bus = bus
        self.path = Path(path)
        self.metadata = dict(metadata)
        self.flush_s = flush_s
        self.writer: FlightWriter | None = None
        self.events: list[tuple[int, str, str, tuple[float, ...]]] = []
        self._lock = threading.Lock()
        self._rows: dict[str, list[tuple[int, np.ndarray]]] = {t: [] for t in TOPIC_OF_KEY.values()}
        self._rows[MOCAP_TOPIC] = []
        self._last: dict[str, int] = {}
        self._markers: dict[int, dict[str, np.ndarray]] = {}
        self._pending_events: list[tuple[int, str, str, tuple[float, ...]]] = []
        self.rows_written = 0
        self.dropped = 0  # rows out of order (a stamp not after the last one of its topic)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._samples: list[tuple[str, int, bytes]] = []  # (key, bus time, CDR) for /bus/*
        self._msgdefs: dict[str, tuple[str, str]] = {}  # key -> (type, ros2msg definition)
        self.samples_written = 0
        self._subscription = bus.subscribe(keys.EVERYTHING, self._on_sample)
        self._thread.start()

    # --- inputs (Zenoh threads) -----------------------------------------------------------
    def _on_sample(self, received: Received) -> None:
        with self._lock:
            self._samples.append((received.key, received.t_ns, received.payload))
        if received.key in TOPIC_OF_KEY:
            self._on_row(received)
        elif received.key in (keys.MOCAP_QUADROTOR, keys.MOCAP_PAYLOAD):
            self._on_marker(received)
        elif received.key == keys.EVENTS:
            self._on_event(received)

    def _on_row(self, received: Received) -> None:
        topic = TOPIC_OF_KEY[received.key]
        values = msgs.fixed_values(received.msg)
        with self._lock:
            self._rows[topic].append((msgs.stamp_ns(received.msg), values))

    def _on_marker(self, received: Received) -> None:
        t_ns = msgs.stamp_ns(received.msg)
        position, _ = msgs.pose_of(received.msg)
        name = received.key.rsplit("/", 1)[-1]
        with self._lock:
            frame = self._markers.setdefault(t_ns, {})
            frame[name] = position
            if "quadrotor" in frame and "payload" in frame:
                self._markers.pop(t_ns)
                row = np.concatenate([frame["quadrotor"], frame["payload"]])
                self._rows[MOCAP_TOPIC].append((t_ns, row))
            if len(self._markers) > 100:
                self._markers.pop(min(self._markers))

    def _on_event(self, received: Received) -> None:
        m = received.msg
        item = (msgs.stamp_ns(m), str(m.kind), str(m.detail), tuple(float(v) for v in m.values))
        with self._lock:
            self.events.append(item)
            self._pending_events.append(item)
            if m.kind == "flight_start" and self.writer is None:
                self.writer = FlightWriter(self.path, self.metadata, start_ns=item[0])

    # --- writing --------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.wait(self.flush_s):
            self.flush()

    def flush(self) -> None:
        """Write what has arrived and flush the file (no-op before the flight starts)."""
        with self._lock:
            writer = self.writer
            if writer is None:
                return
            rows = {topic: batch for topic, batch in self._rows.items() if batch}
            for topic in rows:
                self._rows[topic] = []
            events, self._pending_events = self._pending_events, []
            samples, self._samples = self._samples, []
        for topic, batch in rows.items():
            batch.sort(key=lambda r: r[0])
            last = self._last.get(topic, writer.start_ns - 1)
            keep: list[tuple[int, np.ndarray]] = []
            for t_ns, values in batch:
                if t_ns > last:
                    keep.append((t_ns, values))
                    last = t_ns
                elif t_ns >= writer.start_ns:
                    self.dropped += 1  # a repeated stamp (before the flight: not counted)
            if keep:
                self._last[topic] = last
                writer.write_rows(
                    topic, np.array([t for t, _ in keep]), np.stack([v for _, v in keep])
                )
                self.rows_written += len(keep)
        self._write_samples(writer, samples)
        for stamp, kind, detail, event_values in sorted(events, key=lambda e: e[0]):
            stamp = max(stamp, writer.start_ns, self._last.get("events", writer.start_ns))
            self._last["events"] = stamp
            writer.write_event(stamp, kind, detail, event_values)
        writer.flush()

    def _write_samples(self, writer: FlightWriter, samples: list[tuple[str, int, bytes]]) -> None:
        """The raw bus samples since the last flush, in receipt order, from t = 0 on."""
        for key, t_ns, payload in samples:
            if t_ns < writer.start_ns:
                continue  # preflight traffic
            topic = BUS_TOPIC_PREFIX + key
            t_ns = max(t_ns, self._last.get(topic, t_ns))  # receipt order, monotone per topic
            self._last[topic] = t_ns
            type_name, msgdef = self._msgdef(key)
            writer.write_message(topic, type_name, msgdef, t_ns, payload)
            self.samples_written += 1

    def _msgdef(self, key: str) -> tuple[str, str]:
        found = self._msgdefs.get(key)
        if found is None:
            type_name = keys.type_of(key)
            msgdef, _ = bus_typestore().generate_msgdef(type_name, ros_version=2)
            found = self._msgdefs[key] = (type_name, msgdef)
        return found

    def close(self) -> dict[str, Any]:
        """Write the rest and close the file; returns counts."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.flush()
        with self._lock:
            if self.writer is not None:
                self.writer.close()
        self._subscription.close()
        return {
            "rows": self.rows_written,
            "dropped": self.dropped,
            "events": len(self.events),
            "bus_samples": self.samples_written,
        }
