"""Summaries of catalogs by terminus state (paper §1.6, §2, Fig. 7b, SI Table 1).

For each terminus and over all termini, strips with status ``ok`` in state ``advance`` or
``retreat`` are counted and their mean freeboard Z0 taken; H0 and F/W with their bounds are then
computed from that mean Z0 with the same correlated bounds as for one strip (this reproduces the
paper's averages: 119 (+31, −37) m and 6.5 (+3.4, −3.7) × 10⁶ N/m from mean H0 = 119 m).
The mean of the per-strip F/W is given beside it (it is larger, F/W being quadratic in Z0).
Per terminus the thickest advance strip and the thinnest retreat strip are listed, like the SI
table's H0_max / H0_min with their month.
"""

from __future__ import annotations

import numpy as np

from . import physics

SUMMARY_COLUMNS = (
    "terminus_id", "terminus_name", "region", "state", "n_strips", "z0_mean_m", "h0_m",
    "h0_low_m", "h0_high_m", "fw_n_per_m", "fw_low_n_per_m", "fw_high_n_per_m",
    "fw_mean_of_strips_n_per_m", "h0_extreme_kind", "h0_extreme_m", "h0_extreme_low_m",
    "h0_extreme_high_m", "extreme_month", "extreme_strip_id",
)
STATES = ("advance", "retreat")


def usable(df):
    """Strips that enter the summaries: status ok, state advance or retreat, finite Z0."""
    z0 = df["z0_m"].astype(float)
    return df[(df["status"] == "ok") & df["state"].isin(STATES) & np.isfinite(z0)]


def _group_row(g, terminus_id, name, region, state) -> dict:
    z0 = g["z0_m"].astype(float).to_numpy()
    row = dict.fromkeys(SUMMARY_COLUMNS)
    row.update(terminus_id=terminus_id, terminus_name=name, region=region, state=state,
               n_strips=int(z0.size))
    if z0.size == 0:
        return row
    inp = physics.make_inputs(float(z0.mean()))
    h, f = physics.thickness_bounds(inp), physics.force_bounds(inp)
    row.update(z0_mean_m=float(z0.mean()), h0_m=h.value, h0_low_m=h.low, h0_high_m=h.high,
               fw_n_per_m=f.value, fw_low_n_per_m=f.low, fw_high_n_per_m=f.high,
               fw_mean_of_strips_n_per_m=float(g["fw_n_per_m"].astype(float).mean()))
    pick = g.loc[g["h0_m"].astype(float).idxmax() if state == "advance"
                 else g["h0_m"].astype(float).idxmin()]
    row.update(h0_extreme_kind="max" if state == "advance" else "min",
               h0_extreme_m=float(pick["h0_m"]), h0_extreme_low_m=float(pick["h0_low_m"]),
               h0_extreme_high_m=float(pick["h0_high_m"]),
               extreme_month=str(pick["acquisition_time"])[:7], extreme_strip_id=pick["strip_id"])
    return row


def drop_repeated_strips(df):
    """``df`` with each strip once per terminus (the first row kept), and the number dropped.

    A strip is its path (``strip``; ``strip_id`` when there is no path column); rows without
    one are all kept.
    """
    key = ["terminus_id", "strip" if "strip" in df.columns else "strip_id"]
    repeated = df.duplicated(subset=key, keep="first") & df[key].notna().all(axis=1)
    return df[~repeated].reset_index(drop=True), int(repeated.sum())


def summarize(df):
    """Per-terminus and all-termini rows (pandas DataFrame with SUMMARY_COLUMNS)."""
    import pandas as pd

    use = usable(df)
    rows = []
    for tid, g in df.groupby("terminus_id", sort=True):
        u = use[use["terminus_id"] == tid]
        for state in STATES:
            rows.append(_group_row(u[u["state"] == state], tid, g["terminus_name"].iloc[0],
                                   g["region"].iloc[0], state))
    for state in STATES:
        rows.append(_group_row(use[use["state"] == state], "ALL", "all termini", "", state))
    return pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))
