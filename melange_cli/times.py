"""Times: ISO 8601 text in and out, always UTC; POSIX seconds inside."""

from __future__ import annotations

from datetime import UTC, datetime

from .errors import MelangeError


def iso(ts: float) -> str:
    """POSIX seconds as ``YYYY-MM-DDTHH:MM:SSZ``."""
    return datetime.fromtimestamp(ts, UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def parse_time(text: str, what: str = "--time") -> float:
    """POSIX seconds from an ISO 8601 string (UTC when no zone is given)."""
    import pandas as pd

    try:
        ts = pd.Timestamp(text)
    except ValueError:
        raise MelangeError(f"{what}: not an ISO 8601 time: {text!r}") from None
    if ts.tzinfo is None:
        ts = ts.tz_localize("UTC")
    return ts.timestamp()


def as_datetime(ts: float | None) -> datetime | None:
    return None if ts is None else datetime.fromtimestamp(ts, UTC)
