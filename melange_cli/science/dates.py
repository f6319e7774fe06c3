"""Dates of vector features (terminus lines): the first date field, and whether it is a day."""

from __future__ import annotations

from datetime import datetime

DATE_FIELDS = ("date", "Date", "DATE", "SourceDate", "source_date", "acq_date", "datetime", "time")


def feature_when(props: dict) -> tuple[datetime, bool] | None:
    """(UTC datetime, date only?) of a feature from its first date field, or None.

    A date without a time of day, or a time of exactly 00:00:00 with no zone (what a date field
    becomes when read), is date-only: it names a calendar day, not an instant.
    """
    import pandas as pd

    for name in DATE_FIELDS:
        v = props.get(name)
        if v in (None, ""):
            continue
        try:
            ts = pd.Timestamp(str(v))
        except ValueError:
            continue
        if ts is pd.NaT:
            continue
        date_only = ts.tzinfo is None and ts == ts.normalize()
        ts = ts.tz_localize("UTC") if ts.tzinfo is None else ts.tz_convert("UTC")
        return ts.to_pydatetime(), bool(date_only)
    return None


def feature_date(props: dict) -> datetime | None:
    """UTC datetime of a feature from its first date field (date-only: 00:00 UTC), or None."""
    found = feature_when(props)
    return None if found is None else found[0]
