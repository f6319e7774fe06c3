"""Z0 against time: every scan of a folder through the same per-source pass as the catalog.

Each scan (LAS/LAZ, text, ATL06 or a gridded raster) goes through
:func:`melange_cli.pipeline.run.measure`: registered (geoid, tide, and a mosaic offset when
given) when any correction is given, then profiled; a scan that fails gets a row with the
reason and the series goes on. The CSV (rows in time order) and the figure are written together
at the end.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..errors import MelangeError
from ..io import records
from ..sources import SourceOptions, detect_kind, open_source
from . import batch
from .profile import ProfileOptions
from .register import RegisterOptions

TIMESERIES_PATTERNS = ("*.las", "*.laz", "*.LAS", "*.LAZ", "*.csv", "*.xyz", "*.h5", "*.hdf5")
TIMESERIES_COLUMNS = (
    "file", "kind", "acquisition_time", "time_source", "z0_m", "z0_spread_m", "n_points",
    "n_within", "n_read", "offset_m", "registered", "geoid_m", "tide_m", "sea_level_ok", "status",
    "reason",
)


def find_scans(scans_dir: str | Path, pattern: str | None = None,
               exclude: tuple = ()) -> list[Path]:
    """Scan files in ``scans_dir``: ``pattern`` (glob) or LAS/LAZ/CSV/XYZ/HDF5 by suffix."""
    d = Path(scans_dir)
    if not d.is_dir():
        raise MelangeError("scans directory not found", d)
    pats = (pattern,) if pattern else TIMESERIES_PATTERNS
    skip = {Path(p).resolve() for p in exclude if p}
    found = sorted({f for pat in pats for f in d.glob(pat) if f.is_file()}, key=str)
    found = [f for f in found if f.resolve() not in skip and not f.name.startswith(".")]
    if not found:
        raise MelangeError(f"no scan files ({', '.join(pats)}) in the directory", d)
    return found


def scan_row(scan: Path, reg_opts: RegisterOptions | None, terminus: str, fjord: str,
             seaward: tuple[float, float], prof_opts: ProfileOptions,
             source_opts: SourceOptions) -> dict:
    """One scan's row of the series; a MelangeError becomes a failed row with the reason."""
    from .run import measure

    row = dict.fromkeys(TIMESERIES_COLUMNS)
    row["file"] = scan.name
    try:
        row["kind"] = detect_kind(scan)
        with open_source(scan, source_opts, row["kind"]) as src:
            try:
                found = src.acquisition_time()
            except MelangeError:
                found = None
            if found is not None:
                from ..times import iso

                row["acquisition_time"], row["time_source"] = iso(found[0]), found[1]
            reg, prof, _ = measure(src, reg_opts, terminus, fjord, seaward, prof_opts,
                                   "in-memory record" if reg_opts else None)
        row["n_read"] = prof.get("n_read")
        if reg is not None:
            row.update({k: reg.get(k) for k in ("offset_m", "registered", "geoid_m", "tide_m",
                                                "sea_level_ok", "acquisition_time", "time_source")})
        row.update({k: prof.get(k) for k in ("z0_m", "z0_spread_m", "n_points", "n_within")})
        if prof.get("acquisition_time") and not row["acquisition_time"]:
            row["acquisition_time"], row["time_source"] = prof["acquisition_time"], prof["time_source"]
        row["status"] = "ok" if reg is None or reg.get("status") == "ok" else "flagged"
        row["reason"] = None if reg is None else reg.get("reason")
    except MelangeError as exc:
        row["status"], row["reason"] = "failed", str(exc)
    except Exception as exc:  # a batch goes on; the row says what broke
        msg = str(exc).splitlines()[0] if str(exc) else ""
        row["status"], row["reason"] = "failed", f"unexpected error ({type(exc).__name__}: {msg})"
    return row


def run_timeseries(scans_dir: str, terminus: str, fjord: str, seaward: tuple[float, float],
                   output: str, reg_opts: RegisterOptions, prof_opts: ProfileOptions,
                   source_opts: SourceOptions | None = None, plot: str | None = None,
                   calving: str | None = None, pattern: str | None = None,
                   overwrite: bool = False, jobs: int = 1, scheduler=None,
                   progress: Callable[[int, int, str], None] | None = None) -> list[dict]:
    """Z0 of every scan in ``scans_dir``, one row each, sorted by time; ``output`` ``-`` is stdout.

    Corrections apply when ``reg_opts`` names any (geoid, tide, granule, mosaic); otherwise the
    scans must hold heights above sea level. ``jobs`` worker processes or a Dask ``scheduler``
    run the scans as :mod:`.batch` runs a catalog's strips.
    """
    import pandas as pd

    from ..io.points import read_calving_periods
    from ..io.vectors import read_lines, read_polygon
    from .corrections import require_files

    to_stdout = output == "-"
    require_files(terminus=terminus, fjord=fjord, geoid=reg_opts.geoid, tide=reg_opts.tide,
                  mosaic=reg_opts.mosaic, rock_segments=reg_opts.rock, calving=calving)
    fmt = None
    if plot:
        from ..io.figures import figure_format

        fmt = figure_format(plot, "--plot")
    outputs = records.OutputSet({"-o": None if to_stdout else output, "--plot": plot},
                                (terminus, fjord, calving, reg_opts.geoid, reg_opts.tide,
                                 reg_opts.mosaic, reg_opts.rock), overwrite)
    periods = read_calving_periods(calving) if calving else []
    read_polygon(fjord)  # bad geometry files fail before any scan
    read_lines(terminus, "terminus file")
    correct = any(v not in (None, False) for v in (
        reg_opts.geoid, reg_opts.geoid_height, reg_opts.tide, reg_opts.tide_height,
        reg_opts.granule_geoid, reg_opts.granule_tide, reg_opts.mosaic))
    scans = find_scans(scans_dir, pattern, (None if to_stdout else output, plot, calving,
                                            reg_opts.geoid, reg_opts.tide, reg_opts.mosaic,
                                            reg_opts.rock))
    args = dict(reg_opts=reg_opts if correct else None, terminus=terminus, fjord=fjord,
                seaward=seaward, prof_opts=prof_opts, source_opts=source_opts)
    rows = []
    if progress:
        progress(0, len(scans), scans[0].name)
    with batch.connected(scheduler) as client:
        for row in batch.rows(scan_row, scans, lambda _: args, jobs, client):
            rows.append(row)
            if progress:
                progress(len(rows), len(scans), row["file"])
    rows.sort(key=lambda r: (r["acquisition_time"] is None, r["acquisition_time"] or "", r["file"]))
    table = pd.DataFrame(rows, columns=list(TIMESERIES_COLUMNS))
    for col in ("n_points", "n_within", "n_read"):
        table[col] = table[col].astype("Int64")
    with outputs as tmp:
        if not to_stdout:
            table.to_csv(tmp["-o"], index=False)
        if plot:
            from ..io.points import plot_z0_timeseries

            good = [r for r in rows if r["z0_m"] is not None and r["acquisition_time"]]
            times = np.array([pd.Timestamp(r["acquisition_time"]).timestamp() for r in good])
            z0 = np.array([r["z0_m"] for r in good], float)
            spread = np.array([r["z0_spread_m"] or 0.0 for r in good], float)
            flagged = np.array([r["status"] == "flagged" for r in good], bool)
            plot_z0_timeseries(times, z0, spread, flagged, tmp["--plot"], periods,
                               title=f"Z0 from {len(good)} of {len(rows)} scans in {Path(scans_dir).name}",
                               fmt=fmt)
    if to_stdout:
        sys.stdout.write(table.to_csv(index=False))
    return rows
