"""Motion-capture exports: Qualisys QTM TSV (6D and 3D) and plain pose text files.

QTM TSV layout (QTM manual, "Motion data (.tsv)" and the 6DOF export): header lines of a
keyword and tab-separated values (``FILE_VERSION``, ``NO_OF_FRAMES``, ``NO_OF_CAMERAS``,
``NO_OF_MARKERS`` or ``NO_OF_BODIES``, ``FREQUENCY``, ``TIME_STAMP``, ``DATA_INCLUDED`` (3D or
6D), ``MARKER_NAMES`` or ``BODY_NAMES``, ``EVENT`` lines, ...), then an optional column-header
line, then one tab-separated row per frame. Recent QTM versions start each row with ``Frame``
and ``Time`` and name the columns ``<name> X`` etc.; older ones write one body's field names
(``X Y Z Roll Pitch Yaw Residual Rot[0] .. Rot[8]``), or none for 3D, and no frame columns.
Positions are in mm; a 6D body not seen in a frame has residual -1 or NaN values.

Each body or marker becomes a table of its raw fields (plus ``Frame``/``Time`` when the file
has them); ``info`` holds the header (``frequency``, ``data_included``, ``names``, ``events``).

Pose text: ``# time x y z qx qy qz qw`` (TUM / rpg_trajectory_evaluation, as the EuRoC ground
truth here) or any whitespace/comma separated numeric columns with a ``#`` header line naming
them; one table ``pose`` with the header's names (the TUM names when there is no header).
"""

from __future__ import annotations

import io
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from analysis.ingest.errors import IngestError, warn
from analysis.ingest.raw import RawLog

QTM_FIRST_KEYS = ("FILE_VERSION", "NO_OF_FRAMES", "NO_OF_CAMERAS")
_KEY = re.compile(r"^[A-Z][A-Z0-9_]{3,}$")  # FREQUENCY, NO_OF_FRAMES, ... (not a column " X")
_META_COLUMNS = ("Frame", "Time", "SMPTE")
TUM_NAMES = ("time", "x", "y", "z", "qx", "qy", "qz", "qw")
_EXACT_FLOAT_INT = 2**53  # integers beyond this lose digits as float64


def _header(lines: list[str]) -> tuple[dict[str, list[str]], list[tuple[str, ...]], int]:
    """(keyword -> values, EVENT rows, index of the first line after the header)."""
    header: dict[str, list[str]] = {}
    events: list[tuple[str, ...]] = []
    i = 0
    while i < len(lines):
        items = lines[i].rstrip("\r\n").split("\t")
        if not _KEY.match(items[0]):
            break
        key = items[0]
        values = [v.strip() for v in items[1:] if v.strip() != ""]
        if key == "EVENT":
            events.append(tuple(values))
        else:
            header[key] = values
        i += 1
    return header, events, i


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _strip_name(token: str, names: list[str]) -> str:
    for name in sorted(names, key=len, reverse=True):
        if token.startswith(f"{name} "):
            return token[len(name) + 1 :].strip()
    return token


def _columns_layout(
    tokens: list[str], names: list[str], row_width: int, three_d: bool
) -> tuple[list[str], list[list[str]]]:
    """(meta column names, per-name field lists) of the data rows."""
    meta = [t for t in tokens if t in _META_COLUMNS]
    fields = [_strip_name(t, names) for t in tokens if t not in _META_COLUMNS]
    if three_d:
        if not tokens:  # no column header: old export, maybe with Frame and Time
            meta = ["Frame", "Time"] if row_width == 3 * len(names) + 2 else []
        return meta, [["X", "Y", "Z"] for _ in names]
    if not fields:
        raise ValueError("no 6D column header line")
    blocks: list[list[str]] = []
    for field in fields:
        if field == "X" or not blocks:
            blocks.append([])
        blocks[-1].append(field)
    if len(blocks) == 1 and len(names) > 1:  # old export: one body's field names
        blocks = [list(blocks[0]) for _ in names]
        if row_width == len(names) * len(blocks[0]) + 2:
            meta = ["Frame", "Time"]
    return meta, blocks


def read_qtm_tsv(path: str | os.PathLike[str]) -> RawLog:
    """Parse a QTM TSV export (3D markers or 6D rigid bodies)."""
    path = Path(path)
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    header, events, start = _header(lines)
    if not header or next(iter(header)) not in QTM_FIRST_KEYS:
        raise IngestError(f"{path}: not a QTM TSV export (no NO_OF_FRAMES/FILE_VERSION header)")
    kind = (header.get("DATA_INCLUDED") or ["3D"])[0].upper()
    three_d = kind != "6D"
    names = header.get("MARKER_NAMES" if three_d else "BODY_NAMES", [])
    if not names:
        raise IngestError(
            f"{path}: QTM TSV header lists no {'MARKER' if three_d else 'BODY'}_NAMES"
        )
    tokens: list[str] = []
    if start < len(lines) and not _is_number(lines[start].split("\t")[0].strip() or "x"):
        tokens = [t.strip() for t in lines[start].split("\t") if t.strip() != ""]
        start += 1
    body_lines = [ln for ln in lines[start:] if ln.strip()]
    log = RawLog(path=path, format="qtm-tsv")
    if not body_lines:
        raise IngestError(f"{path}: QTM TSV export has no data rows")
    text = "\n".join(ln.rstrip("\t\r") for ln in body_lines)
    table = pl.read_csv(
        io.BytesIO(text.encode()),
        separator="\t",
        has_header=False,
        infer_schema=False,
        truncate_ragged_lines=True,
    )
    width = table.width
    try:
        meta, blocks = _columns_layout(tokens, names, width, three_d)
    except ValueError as exc:
        raise IngestError(f"{path}: {exc}") from exc
    expected = len(meta) + sum(len(b) for b in blocks)
    if width < expected:
        raise IngestError(f"{path}: rows have {width} columns, the header describes {expected}")
    values = table.select(pl.all().cast(pl.Float64, strict=False)).to_numpy()
    bad_rows = int(np.isnan(values[:, : len(meta)]).any(axis=1).sum()) if meta else 0
    if bad_rows:
        warn(path, f"{bad_rows} rows with unreadable frame/time columns", log.notes)
    col = len(meta)
    for name, fields in zip(names, blocks, strict=False):
        data: dict[str, np.ndarray] = {m: values[:, i] for i, m in enumerate(meta)}
        for field in fields:
            data[field] = values[:, col]
            col += 1
        log.tables[name] = pl.DataFrame(data)
    declared = header.get("NO_OF_FRAMES", [""])[0]
    if declared.isdigit() and int(declared) != len(body_lines):
        warn(
            path, f"header declares {declared} frames, the file holds {len(body_lines)}", log.notes
        )
    frequency = header.get("FREQUENCY", [""])[0]
    log.info.update(
        {
            "header": header,
            "data_included": kind,
            "names": list(names),
            "frequency": float(frequency) if _is_number(frequency) else None,
            "events": events,
        }
    )
    return log


def _pose_header(lines: list[str]) -> tuple[list[str] | None, int]:
    """(column names from the last ``#`` line before the data, index of the first data line)."""
    names: list[str] | None = None
    for i, line in enumerate(lines):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            body = stripped.lstrip("#").strip()
            sep = "," if "," in body else None
            parts = [p.strip() for p in body.split(sep) if p.strip()]
            if parts:
                names = parts
            continue
        return names, i
    return names, len(lines)


def _pose_rows_salvaged(
    path: Path, lines: list[str], delimiter: str | None, notes: list[str]
) -> np.ndarray:
    """Rows of a damaged pose file: the unreadable or ragged ones are skipped and counted."""
    rows: list[list[float]] = []
    bad = 0
    width: int | None = None
    for line in lines:
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        try:
            row = [float(v) for v in stripped.split(delimiter) if v.strip() != ""]
        except ValueError:
            bad += 1
            continue
        if width is None:
            width = len(row)
        if len(row) != width:
            bad += 1
            continue
        rows.append(row)
    if bad:
        warn(path, f"skipped {bad} unreadable or ragged rows", notes)
    return np.asarray(rows, dtype=float).reshape(len(rows), width or 0)


def read_pose_txt(path: str | os.PathLike[str]) -> RawLog:
    """Parse a plain pose text file into the table ``pose`` (columns named by its header)."""
    path = Path(path)
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    names, first = _pose_header(lines)
    if first >= len(lines):
        raise IngestError(f"{path}: no data rows in the pose text file")
    delimiter = "," if "," in lines[first] else None
    log = RawLog(path=path, format="pose-txt")
    try:  # fast path: a clean numeric table
        values = np.loadtxt(lines[first:], comments="#", delimiter=delimiter, ndmin=2)
    except ValueError:
        values = _pose_rows_salvaged(path, lines[first:], delimiter, log.notes)
    if values.size == 0:
        raise IngestError(f"{path}: no numeric rows in the pose text file")
    width = values.shape[1]
    had_header = names is not None
    if names is None or len(names) != width:
        if names is not None:
            log.notes.append(f"header names {names} do not match {width} columns; ignored")
        names = list(TUM_NAMES) if width == len(TUM_NAMES) else [f"col{i}" for i in range(width)]
    columns: dict[str, np.ndarray] = {n: values[:, i] for i, n in enumerate(names)}
    if np.all(np.abs(values[:, 0]) > _EXACT_FLOAT_INT):  # integer nanoseconds: keep them exact
        try:
            columns[names[0]] = np.loadtxt(
                lines[first:], comments="#", delimiter=delimiter, usecols=0, dtype=np.int64
            )
        except ValueError:
            log.notes.append(f"{names[0]}: beyond float precision but not integers; read as float")
    log.tables["pose"] = pl.DataFrame(columns)
    info: dict[str, Any] = {"columns": list(names), "header": had_header}
    log.info.update(info)
    return log
