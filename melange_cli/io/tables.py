"""Tabular inputs: tide time series CSV (``time,tide_m``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import MelangeError


def read_tide_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a tide CSV with columns ``time`` (UTC ISO 8601) and ``tide_m`` (m).

    Returns
    -------
    seconds : ndarray
        POSIX seconds (UTC), sorted ascending.
    tide_m : ndarray
        Tide height (m) at those times.
    """
    import pandas as pd

    p = Path(path)
    if not p.exists():
        raise MelangeError("tide file not found", p)
    try:
        df = pd.read_csv(p)
    except Exception as exc:  # pandas raises many parser error types
        raise MelangeError(f"cannot read tide CSV: {str(exc).splitlines()[0]}", p) from None
    missing = {"time", "tide_m"} - set(df.columns)
    if missing:
        raise MelangeError(f"tide CSV lacks column(s) {', '.join(sorted(missing))}", p)
    try:
        t = pd.to_datetime(df["time"], utc=True, format="ISO8601")
    except (ValueError, TypeError) as exc:
        raise MelangeError(f"tide CSV has unreadable times: {exc}", p) from None
    tide = pd.to_numeric(df["tide_m"], errors="coerce").to_numpy(dtype=float)
    good = np.isfinite(tide) & t.notna().to_numpy()
    if good.sum() < 2:
        raise MelangeError("tide CSV needs at least two valid rows", p)
    secs = ((t[good] - pd.Timestamp(0, tz="UTC")) / pd.Timedelta(seconds=1)).to_numpy(dtype=float)
    order = np.argsort(secs, kind="stable")
    return secs[order], tide[good][order]
