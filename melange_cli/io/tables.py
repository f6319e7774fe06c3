"""Tabular inputs: time series CSVs (``time,tide_m`` tides, ``time,position_m`` terminus positions)."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..errors import MelangeError

log = logging.getLogger(__name__)


def read_time_series(path: str | Path, column: str, what: str,
                     bound_key: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Read a CSV with a ``time`` column (UTC ISO 8601) and a numeric ``column``.

    Times out of order are sorted, with a warning naming the first one; a time listed twice
    with the same value is kept once, with a warning; a time listed twice with different
    values is an error naming it (which one is right cannot be known). With ``bound_key``
    every value must lie in ``config.BOUNDS[bound_key]``.

    Returns
    -------
    seconds : ndarray
        POSIX seconds (UTC), strictly increasing.
    values : ndarray
        The column's values at those times; rows with missing values are dropped.
    """
    import pandas as pd

    from .rasters import check_input_file

    p = check_input_file(path, what)
    try:
        df = pd.read_csv(p)
    except Exception as exc:  # pandas raises many parser error types
        raise MelangeError(f"cannot read {what} CSV: {str(exc).splitlines()[0]}", p) from None
    missing = {"time", column} - set(df.columns)
    if missing:
        raise MelangeError(f"{what} CSV lacks column(s) {', '.join(sorted(missing))}", p)
    try:
        t = pd.to_datetime(df["time"], utc=True, format="ISO8601")
    except (ValueError, TypeError) as exc:
        raise MelangeError(f"{what} CSV has unreadable times: {exc}", p) from None
    vals = pd.to_numeric(df[column], errors="coerce").to_numpy(dtype=float)
    good = np.isfinite(vals) & t.notna().to_numpy()
    if good.sum() < 2:
        raise MelangeError(f"{what} CSV needs at least two valid rows", p)
    secs = ((t[good] - pd.Timestamp(0, tz="UTC")) / pd.Timedelta(seconds=1)).to_numpy(dtype=float)
    vals = vals[good]
    if bound_key is not None:
        from ..config import BOUNDS

        bound = BOUNDS[bound_key]
        outside = np.flatnonzero((vals < bound.low) | (vals > bound.high))
        if outside.size:
            k = outside[0]
            raise MelangeError(f"{what} CSV: {column} {vals[k]:g} at {_iso(secs[k])} is outside "
                               f"{bound.interval()} (wrong unit or column?)", p)
    back = np.flatnonzero(np.diff(secs) < 0)
    if back.size:
        log.warning("%s: %s times are not in order (first at %s, after %s); sorted", p, what,
                    _iso(secs[back[0] + 1]), _iso(secs[back[0]]))
    order = np.argsort(secs, kind="stable")
    secs, vals = secs[order], vals[order]
    dup = np.flatnonzero(np.diff(secs) == 0)
    if dup.size:
        differ = dup[vals[dup] != vals[dup + 1]]
        if differ.size:
            k = differ[0]
            raise MelangeError(f"{what} CSV lists time {_iso(secs[k])} twice with different "
                               f"{column} values ({vals[k]:g}, {vals[k + 1]:g})", p)
        log.warning("%s: %d repeated %s rows dropped (first at %s)", p, dup.size, what,
                    _iso(secs[dup[0]]))
        keep = np.ones(secs.size, bool)
        keep[dup + 1] = False
        secs, vals = secs[keep], vals[keep]
        if secs.size < 2:
            raise MelangeError(f"{what} CSV needs at least two distinct times", p)
    return secs, vals


def _iso(seconds: float) -> str:
    from datetime import UTC, datetime

    return datetime.fromtimestamp(float(seconds), UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def read_tide_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Tide series (POSIX s, m) from a CSV with columns ``time`` and ``tide_m`` (within ±10 m)."""
    return read_time_series(path, "tide_m", "tide", bound_key="tide")
