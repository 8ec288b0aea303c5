"""``hil info LOG``: what a log holds, as ``ulog_info`` and ``mavlogdump --types`` print it.

Topics or message types with their counts and rates, parameters, the logged text messages and
the flight-mode changes with their names, and the format's header facts. Times are seconds on
the log's clock from its first sample, as ``hil analyze`` gives them where it reads the log.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from analysis.ingest import detect_kind
from analysis.ingest.errors import IngestError

MAX_PARAMETERS_TEXT = 40  # printed (all are in the JSON)


def _rate(stamps_s: np.ndarray) -> float | None:
    s = np.asarray(stamps_s, dtype=float)
    s = s[np.isfinite(s)]
    if s.size < 2 or s.max() <= s.min():
        return None
    return float((s.size - 1) / (s.max() - s.min()))


def _topic(name: str, stamps_s: np.ndarray, msgtype: str | None = None) -> dict[str, Any]:
    row: dict[str, Any] = {"name": name, "count": int(np.asarray(stamps_s).size)}
    if msgtype:
        row["type"] = msgtype
    row["rate_hz"] = _rate(stamps_s)
    return row


def _events(
    path: Path, kind: str, options: Any
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[str]]:
    """(messages, mode changes, notes) from the flight's events, when the log reads as one
    (no column but the stamps decoded: one of our recordings costs its events, not its rows)."""
    from analysis.commands import load

    try:
        flight = load(path, options, columns=())
    except Exception as exc:  # a log `hil analyze` cannot use may still have topics to list
        from hil.errors import user_error_code

        if user_error_code(exc) is None:
            raise
        return [], [], [f"events not read: {str(exc).splitlines()[0]}"]
    messages = [
        {"t": e.t, "text": e.detail, **({"level": e.values[0]} if e.values else {})}
        for e in flight.events
        if e.kind == "message"
    ]
    modes = [{"t": e.t, "mode": e.detail} for e in flight.events if e.kind == "mode"]
    other = [
        {"t": e.t, "event": e.kind, "detail": e.detail}
        for e in flight.events
        if e.kind not in ("message", "mode")
    ]
    return messages, modes + other, []


def _ulog(path: Path) -> dict[str, Any]:
    from analysis.ingest import read_ulog

    raw = read_ulog(path)
    span = raw.info.get("span_us")
    t0 = span[0] if span else 0
    counts = raw.info.get("message_counts", {})
    topics = []
    for name in sorted(counts):
        table = raw.tables.get(name)
        stamps = (
            (table["timestamp"].to_numpy().astype(np.int64) - t0) / 1e6
            if table is not None
            else np.array([])
        )
        row = _topic(name, stamps)
        row["count"] = int(counts[name])  # as in the file; the rate from the plausible stamps
        topics.append(row)
    info = dict(raw.info.get("msg_info", {}))
    info["dropouts"] = raw.tables["_dropouts"].height
    info["has_data_appended"] = raw.info.get("has_data_appended")
    return {
        "topics": topics,
        "parameters": dict(raw.info.get("parameters", {})),
        "info": info,
        "warnings": list(raw.warnings),
    }


def _dataflash(path: Path) -> dict[str, Any]:
    from analysis.ingest import read_dataflash

    raw = read_dataflash(path)
    t0 = min(
        (float(np.min(t["_timestamp"].to_numpy())) for t in raw.tables.values() if t.height),
        default=0.0,
    )
    topics = [
        _topic(name, table["_timestamp"].to_numpy() - t0)
        for name, table in sorted(raw.tables.items())
    ]
    return {
        "topics": topics,
        "parameters": dict(raw.info.get("parameters", {})),
        "info": {"mav_type": raw.info.get("mav_type"), "file_bytes": raw.info.get("file_bytes")},
        "warnings": list(raw.warnings),
    }


def _tlog(path: Path) -> dict[str, Any]:
    from analysis.ingest import read_tlog

    raw = read_tlog(path)
    t0 = min(
        (float(np.min(t["_timestamp"].to_numpy())) for t in raw.tables.values() if t.height),
        default=0.0,
    )
    topics = []
    for name, table in sorted(raw.tables.items()):
        row = _topic(name, table["_timestamp"].to_numpy() - t0)
        row["systems"] = sorted({int(v) for v in table["_src_system"].unique().to_list()})
        topics.append(row)
    params: dict[str, Any] = {}
    pv = raw.tables.get("PARAM_VALUE")
    if pv is not None and "param_id" in pv.columns:
        for pid, value in zip(pv["param_id"].to_list(), pv["param_value"].to_list(), strict=True):
            params[str(pid).rstrip("\x00")] = value
    return {
        "topics": topics,
        "parameters": params,
        "info": {"file_bytes": raw.info.get("file_bytes")},
        "warnings": list(raw.warnings),
    }


def _rosbag(path: Path) -> dict[str, Any]:
    from analysis.ingest import read_rosbag

    raw = read_rosbag(path, [])
    counts = raw.info.get("message_counts", {})
    types = raw.info.get("topic_types", {})
    start, end = raw.info.get("start_time_ns"), raw.info.get("end_time_ns")
    span = (end - start) / 1e9 if start is not None and end is not None else None
    topics = []
    for name in sorted(types):
        n = int(counts.get(name, 0))
        rate = (n - 1) / span if span and n > 1 else None
        topics.append({"name": name, "type": types[name], "count": n, "rate_hz": rate})
    return {"topics": topics, "parameters": {}, "info": {"duration_s": span}, "warnings": []}


def _mcap(path: Path) -> dict[str, Any]:
    from mcap.reader import make_reader

    topics = []
    meta: dict[str, Any] = {}
    with path.open("rb") as fh:
        reader = make_reader(fh)
        try:
            summary = reader.get_summary()
        except Exception:  # a salvaged recording has no summary
            summary = None
        if summary is not None and summary.statistics is not None:
            stats = summary.statistics
            span = (stats.message_end_time - stats.message_start_time) / 1e9
            for cid, channel in sorted(summary.channels.items(), key=lambda c: c[1].topic):
                n = int(stats.channel_message_counts.get(cid, 0))
                schema = summary.schemas.get(channel.schema_id)
                topics.append({
                    "name": channel.topic,
                    "type": schema.name if schema else None,
                    "count": n,
                    "rate_hz": (n - 1) / span if span > 0 and n > 1 else None,
                })  # fmt: skip
        try:
            for record in reader.iter_metadata():
                meta[record.name] = sorted(record.metadata)
        except Exception:
            pass
    return {"topics": topics, "parameters": {}, "info": {"metadata": meta}, "warnings": []}


def _mocap(path: Path, kind: str) -> dict[str, Any]:
    from analysis.ingest import read_pose_txt, read_qtm_tsv

    raw = read_qtm_tsv(path) if kind == "qtm-tsv" else read_pose_txt(path)
    topics = [
        {"name": name, "count": table.height, "fields": list(table.columns)}
        for name, table in raw.tables.items()
    ]
    info = {k: v for k, v in raw.info.items() if k in ("frequency", "data_included", "columns")}
    if kind == "qtm-tsv":
        info["events"] = [list(e) for e in raw.info.get("events", [])]
        info["header"] = {k: v for k, v in raw.info.get("header", {}).items()}
    return {"topics": topics, "parameters": {}, "info": info, "warnings": list(raw.warnings)}


def log_info(path: str | Path, options: Any = None) -> dict[str, Any]:
    """Everything ``hil info`` prints, as one dict (see the module docstring)."""
    path = Path(path)
    kind = getattr(options, "kind", None) or detect_kind(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if kind == "ulog":
            out = _ulog(path)
        elif kind == "dataflash":
            out = _dataflash(path)
        elif kind == "tlog":
            out = _tlog(path)
        elif kind in ("rosbag1", "rosbag2"):
            out = _bag_or_mcap(path)
        elif kind == "mcap-hil":
            out = _mcap(path)
        elif kind in ("qtm-tsv", "pose-txt"):
            out = _mocap(path, kind)
        else:
            raise IngestError(f"{path}: unknown kind {kind!r}")
        messages, modes, notes = _events(path, kind, options)
    return {"log": str(path), "kind": kind, **out, "messages": messages, "events": modes,
            "notes": notes}  # fmt: skip


def _bag_or_mcap(path: Path) -> dict[str, Any]:
    """A bag through rosbags; an MCAP file rosbags cannot open through the mcap library."""
    try:
        return _rosbag(path)
    except IngestError:
        if path.is_file():
            return _mcap(path)
        raise


def info_text(data: dict[str, Any]) -> str:
    """``hil info``'s text: topics, parameters, messages, modes and events."""
    lines = [f"{data['log']} ({data['kind']})"]
    for k, v in data.get("info", {}).items():
        if v not in (None, {}, []) and k != "header":
            lines.append(f"  {k}: {v}")
    topics = data["topics"]
    lines.append(f"Topics / message types ({len(topics)}):")
    width = max((len(t["name"]) for t in topics), default=10)
    for t in topics:
        rate = f"{t['rate_hz']:8.1f} Hz" if t.get("rate_hz") else " " * 11
        kind = f"  {t['type']}" if t.get("type") else ""
        lines.append(f"  {t['name']:{width}s} {t['count']:8d}  {rate}{kind}")
    params = data.get("parameters", {})
    lines.append(f"Parameters ({len(params)}):")
    for name in sorted(params)[:MAX_PARAMETERS_TEXT]:
        lines.append(f"  {name} = {params[name]}")
    if len(params) > MAX_PARAMETERS_TEXT:
        lines.append(f"  ... {len(params) - MAX_PARAMETERS_TEXT} more (--json lists them all)")
    lines.append(f"Logged messages ({len(data['messages'])}):")
    for m in data["messages"]:
        lines.append(f"  {m['t']:9.3f} s  {m['text']}")
    modes = [e for e in data["events"] if "mode" in e]
    lines.append(f"Flight modes ({len(modes)} changes):")
    for e in modes:
        lines.append(f"  {e['t']:9.3f} s  {e['mode']}")
    other = [e for e in data["events"] if "event" in e]
    if other:
        lines.append(f"Other events ({len(other)}):")
        for e in other:
            detail = f" {e['detail']}" if e.get("detail") else ""
            lines.append(f"  {e['t']:9.3f} s  {e['event']}{detail}")
    for w in data.get("warnings", []):
        lines.append(f"warning: {w}")
    for n in data.get("notes", []):
        lines.append(f"note: {n}")
    return "\n".join(lines)


__all__ = ["info_text", "log_info"]
