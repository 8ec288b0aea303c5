"""``load_flight``: any supported log to one canonical frame (hil.recording.schema).

The format is told by content (``detect.detect_kind``) unless ``kind`` is given; each format
has a parser that knows nothing of meaning (``ulog``, ``mavlink``, ``rosbag``, ``mocap``) and a
meaning module that maps its tables to the canonical columns (``from_*``). Our own MCAP
recordings are read by ``hil.recording.read_flight``.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable, Collection
from pathlib import Path
from typing import TYPE_CHECKING

from analysis.ingest.build import IngestedFlight
from analysis.ingest.detect import detect_kind
from analysis.ingest.errors import IngestError
from analysis.ingest.kinds import KINDS
from analysis.ingest.profile import Profile, load_profile
from hil.errors import user_error_code

if TYPE_CHECKING:
    from hil.recording import Flight


def flight_from_mcap_hil(
    path: str | os.PathLike[str], profile: Profile, columns: Collection[str] | None = None
) -> IngestedFlight:
    """One of our own MCAP recordings (``hil.recording.read_flight``; the profile is unused);
    ``columns``: only these are decoded (and ``t``); a recording whose columns would take more
    than ``SPILL_ABOVE_BYTES`` (or whose rows its summary does not count) decodes them into
    temporary files, its frame's pages released as the analysis moves on (``spilled``)."""
    from analysis.columns import SPILL_ABOVE_BYTES
    from hil.recording import FIXED_TOPICS, RecordingError, read_flight, summary_rows

    path = Path(path)
    spill = False
    if columns is not None:
        rows = summary_rows(path)  # None: no summary (a writer killed before its end)
        spill = rows is None or rows * 8 * len(columns) > SPILL_ABOVE_BYTES
    try:
        flight = read_flight(path, columns, spill)
    except RecordingError as exc:
        raise IngestError(str(exc)) from exc
    warnings: list[str] = []
    salvage = flight.salvage
    if not salvage.complete or salvage.corrupt_chunks:
        detail = f"; {salvage.note}" if salvage.note else ""
        warnings.append(
            f"recording salvaged: {salvage.lost_bytes} of {salvage.file_bytes} bytes unread, "
            f"{salvage.corrupt_chunks} corrupt chunks skipped{detail}"
        )
    present = set(flight.frame.columns)
    if columns is not None:  # the columns not decoded are there when their topic is
        present |= {c for t in flight.topics if t in FIXED_TOPICS for c in FIXED_TOPICS[t].fields}
    warnings += _channel_check(flight, present)
    meta = {**flight.metadata, "start_ns": flight.start_ns, "complete": salvage.complete}
    ingested = IngestedFlight(
        flight.frame, "mcap-hil", path, meta, [], list(flight.events), warnings=warnings
    )
    if flight.spill is not None:
        from analysis.columns import FlightColumns

        ingested.spilled = FlightColumns(flight.frame, flight.release)
    return ingested


BUS_PREFIX = "/bus/"  # a bench recording's raw bus samples, not read into the frame


def _channel_check(flight: Flight, frame_columns: set[str]) -> list[str]:
    """Channels whose messages did not reach the frame: a channel record with a topic that is
    not one of a recording's (a damaged record: the reader skips every message of it, and the
    frame silently lacks its columns), or whose known topic's columns the frame lacks, and
    messages on channels no record describes. From what the reader's own pass over the file
    saw (every channel record's topic, the messages per channel)."""
    from hil.recording.messages import EVENTS_TOPIC, FIXED_TOPICS

    known = set(FIXED_TOPICS) | {EVENTS_TOPIC}
    names, counts = flight.channel_topics, flight.channel_messages
    out = []
    for cid, topics in sorted(names.items()):
        ours = {t for t in topics if t in known or t.startswith(BUS_PREFIX)}
        strange = sorted(topics - ours)
        if not strange:
            continue
        n = counts.get(cid, 0)
        fixed = [t for t in ours if t in FIXED_TOPICS]
        lacking = [t for t in fixed if not set(FIXED_TOPICS[t].fields) <= frame_columns]
        if not ours or lacking:
            described = " and ".join(repr(t) for t in sorted(topics))
            out.append(
                f"channel {cid} is described as {described} (a damaged channel record): its "
                f"{n} messages did not reach the frame"
                + (f" (no {', '.join(lacking)} columns)" if lacking else "")
            )
    orphans = sorted(cid for cid in counts if cid not in names)
    if orphans:
        n = sum(counts[c] for c in orphans)
        out.append(f"{n} messages on channels no channel record describes ({orphans}) skipped")
    return out


# each format's reader as (module, function): imported when a log of that kind is read, so that
# reading a ULog does not import pymavlink, rosbags or the recording's reader
READERS: dict[str, tuple[str, str]] = {
    "mcap-hil": ("analysis.ingest.flight", "flight_from_mcap_hil"),
    "ulog": ("analysis.ingest.from_ulog", "flight_from_ulog"),
    "dataflash": ("analysis.ingest.from_mavlink", "flight_from_dataflash"),
    "tlog": ("analysis.ingest.from_mavlink", "flight_from_tlog"),
    "rosbag1": ("analysis.ingest.from_rosbag", "flight_from_rosbag"),
    "rosbag2": ("analysis.ingest.from_rosbag", "flight_from_rosbag"),
    "qtm-tsv": ("analysis.ingest.from_mocap", "flight_from_qtm"),
    "pose-txt": ("analysis.ingest.from_mocap", "flight_from_pose_txt"),
}


def reader_of(kind: str) -> Callable[[Path, Profile], IngestedFlight]:
    """The function that ingests a log of ``kind`` (one of ``KINDS``)."""
    module, name = READERS[kind]
    reader: Callable[[Path, Profile], IngestedFlight] = getattr(
        importlib.import_module(module), name
    )
    return reader


def load_flight(
    path: str | os.PathLike[str],
    profile: Profile | str | os.PathLike[str] | None = None,
    kind: str | None = None,
    columns: Collection[str] | None = None,
) -> IngestedFlight:
    """Ingest one flight log into the canonical frame.

    ``profile``: a :class:`Profile` or the path of a TOML profile (topic and body mapping,
    derivative settings); ``kind``: force a format (one of ``KINDS``) instead of detecting it;
    ``columns``: the frame columns the caller uses (besides ``t``): our recordings decode only
    those (a long recording's other columns never take memory), other formats give them all.
    Raises :class:`IngestError` for an unknown format or nothing usable; data lost to
    truncation or corruption is reported with an ``IngestWarning`` and in ``notes``.
    """
    path = Path(path)
    if kind is None:
        kind = detect_kind(path)
    elif kind not in KINDS:
        raise IngestError(f"{path}: unknown kind {kind!r}; known: {', '.join(KINDS)}")
    elif not path.exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    if profile is None:
        prof = Profile()
    elif isinstance(profile, Profile):
        prof = profile
    else:
        prof = load_profile(profile)
    try:
        if kind == "mcap-hil" and columns is not None:
            flight = flight_from_mcap_hil(path, prof, columns)
        else:
            flight = reader_of(kind)(path, prof)
    except (IngestError, MemoryError, RecursionError):
        raise
    except Exception as exc:
        # a parser or meaning step that fails on damaged data (a field a corrupt format lacks,
        # a value out of range): the one-line error naming the file, the cause chained
        if user_error_code(exc) is not None:
            raise
        raise IngestError(
            f"{path}: unreadable {kind} log ({type(exc).__name__}: {str(exc)[:200]})"
        ) from exc
    if flight.frame.height == 0:
        raise IngestError(f"{path}: no usable samples ({kind})")
    flight.metadata.setdefault(
        "alignment", {"method": prof.alignment.method, "limit_s": prof.alignment.limit_s}
    )
    return flight
