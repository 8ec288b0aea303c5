"""Errors and warnings of the ingest package, and the missing-topic helper."""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable, Mapping
from typing import TypeVar

T = TypeVar("T")


class IngestError(ValueError):
    """A log that cannot be ingested: unknown format, nothing usable, a missing topic."""


class IngestWarning(UserWarning):
    """A log was ingested only in part (truncated or corrupt data, implausible stamps)."""


def warn(path: str | os.PathLike[str], message: str, notes: list[str] | None = None) -> None:
    """Emit an :class:`IngestWarning` naming the file, and keep the message in ``notes``."""
    if notes is not None:
        notes.append(message)
    warnings.warn(f"{path}: {message}", IngestWarning, stacklevel=3)


def available_list(names: Iterable[str], limit: int = 40) -> str:
    """Comma-separated sorted names, shortened after ``limit`` entries."""
    ordered = sorted(names)
    if not ordered:
        return "(none)"
    shown = ", ".join(ordered[:limit])
    more = len(ordered) - limit
    return shown if more <= 0 else f"{shown}, ... ({more} more)"


def require_topic(tables: Mapping[str, T], name: str, path: str | os.PathLike[str]) -> T:
    """The table ``name`` of a parsed log, or an IngestError naming it and listing what is there."""
    if name in tables:
        return tables[name]
    raise IngestError(
        f"{path}: no topic/message {name!r} in this log; available: {available_list(tables)}"
    )
