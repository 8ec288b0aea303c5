"""Flight recordings: one MCAP file per flight, ROS 2 message schemas, CDR payloads.

The names below load on first use: the bus's codec needs :mod:`hil.recording.messages` only,
not the reader (polars) and the writer.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from hil.lazy import lazy_exports

if TYPE_CHECKING:
    from hil.recording.messages import (
        ALL_TOPICS,
        CONTROL_TOPIC,
        ESTIMATES_TOPIC,
        EVENTS_TOPIC,
        FIXED_TOPICS,
        MOCAP_TOPIC,
        PLATFORM_TOPIC,
        REFERENCE_TOPIC,
        STATE_TOPIC,
        Event,
    )
    from hil.recording.paths import RecordingPathError, recording_path
    from hil.recording.reader import (
        Flight,
        RecordingError,
        RecordingWarning,
        Salvage,
        available_topics,
        read_flight,
        read_topic,
        summary_rows,
    )
    from hil.recording.writer import (
        CHUNK_SIZE_BYTES,
        FLUSH_INTERVAL_S,
        RUN_METADATA_NAME,
        FlightWriter,
        write_flight,
    )

_HOME = {
    "ALL_TOPICS": "messages",
    "CONTROL_TOPIC": "messages",
    "ESTIMATES_TOPIC": "messages",
    "EVENTS_TOPIC": "messages",
    "FIXED_TOPICS": "messages",
    "MOCAP_TOPIC": "messages",
    "PLATFORM_TOPIC": "messages",
    "REFERENCE_TOPIC": "messages",
    "STATE_TOPIC": "messages",
    "Event": "messages",
    "RecordingPathError": "paths",
    "recording_path": "paths",
    "Flight": "reader",
    "RecordingError": "reader",
    "RecordingWarning": "reader",
    "Salvage": "reader",
    "available_topics": "reader",
    "read_flight": "reader",
    "read_topic": "reader",
    "summary_rows": "reader",
    "CHUNK_SIZE_BYTES": "writer",
    "FLUSH_INTERVAL_S": "writer",
    "RUN_METADATA_NAME": "writer",
    "FlightWriter": "writer",
    "write_flight": "writer",
}

__all__ = [
    "ALL_TOPICS",
    "CHUNK_SIZE_BYTES",
    "CONTROL_TOPIC",
    "ESTIMATES_TOPIC",
    "EVENTS_TOPIC",
    "FIXED_TOPICS",
    "FLUSH_INTERVAL_S",
    "MOCAP_TOPIC",
    "PLATFORM_TOPIC",
    "REFERENCE_TOPIC",
    "RUN_METADATA_NAME",
    "STATE_TOPIC",
    "Event",
    "Flight",
    "FlightWriter",
    "RecordingError",
    "RecordingPathError",
    "RecordingWarning",
    "Salvage",
    "available_topics",
    "read_flight",
    "read_topic",
    "recording_path",
    "summary_rows",
    "write_flight",
]

__getattr__ = lazy_exports(__name__, _HOME)
