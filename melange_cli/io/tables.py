"""Tabular inputs: time series CSVs (``time,tide_m`` tides, ``time,position_m`` terminus positions)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import MelangeError


def read_time_series(path: str | Path, column: str, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Read a CSV with a ``time`` column (UTC ISO 8601) and a numeric ``column``.

    Returns
    -------
    seconds : ndarray
        POSIX seconds (UTC), sorted ascending.
    values : ndarray
        The column's values at those times; rows with missing values are dropped.
    """
    import pandas as pd

    p = Path(path)
    if not p.exists():
        raise MelangeError(f"{what} file not found", p)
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
    order = np.argsort(secs, kind="stable")
    return secs[order], vals[good][order]


def read_tide_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Tide series (POSIX s, m) from a CSV with columns ``time`` and ``tide_m``."""
    return read_time_series(path, "tide_m", "tide")
