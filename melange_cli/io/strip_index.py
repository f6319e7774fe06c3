"""The PGC ArcticDEM/REMA strip index (GeoParquet) and the strip lists found in it.

:func:`search_strips` reads the index with pyarrow, keeps the strips acquired in a date window
and in chosen months, below an RMSE and a cloud fraction, whose footprint covers a fraction of
a fjord polygon, and :func:`write_strip_list` writes them as a CSV or GeoPackage that
``melange catalog`` takes as its list of strips (:func:`read_strip_list`).

The index columns used (PGC's names): ``dem_id``; the acquisition time from ``acqdate1`` and
``acqdate2`` (their midpoint) or ``acqdate``; ``rmse`` (m; PGC writes -1 where it is unknown);
``cloud_area_percent`` (a fraction 0–1 despite its name); the DEM's URL from ``fileurl`` when it
is a GeoTIFF, else from ``s3url`` (PGC's STAC item of the strip, whose ``_dem.tif`` lies beside
it in the same bucket). Footprints are WKB in the CRS of the GeoParquet ``geo`` metadata
(OGC:CRS84 when it names none; ArcticDEM's are lon/lat or EPSG:3413, REMA's EPSG:3031) and are
compared with the fjord in the pipeline CRS (:func:`melange_cli.geo.pipeline_crs`: EPSG:3413 for
an Arctic fjord, EPSG:3031 for an Antarctic one).
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field
from datetime import date, timedelta
from pathlib import Path

import numpy as np

from ..errors import MelangeError

log = logging.getLogger("melange_cli")

STRIP_LIST_SUFFIXES = (".csv", ".gpkg")
STRIP_LIST_COLUMNS = ("fileurl", "path")  # the column of a strip list naming the strips, by preference
TIME_COLUMNS = (("acqdate1", "acqdate2"), ("acqdate",))
RMSE_COLUMN = "rmse"
CLOUD_COLUMN = "cloud_area_percent"
URL_COLUMNS = ("fileurl", "s3url")
# index columns copied to the strip list where the index has them
KEEP_COLUMNS = ("pairname", "sensor1", "sensor2", "acqdate1", "acqdate2", "gsd", "epsg", "geocell",
                "is_xtrack", "rmse", "cloud_area_percent", "valid_area_percent", "s3url")
DEFAULT_CRS = "OGC:CRS84"  # GeoParquet: a column without a crs member is lon/lat
STAC_BROWSER = "/external/"  # PGC's s3url: https://…/stac-browser/#/external/<bucket host>/<key>.json


@dataclass(frozen=True)
class StripQuery:
    """What ``strips search`` keeps.

    ``start``/``end`` are UTC dates (both inclusive), ``months`` the months (1–12) of the
    acquisition, ``min_overlap`` the least fraction of the fjord's area a footprint covers
    (0 keeps every footprint that overlaps it at all), ``max_rmse`` in m, ``max_cloud`` a
    fraction 0–1 of the strip's area.
    """

    start: date | None = None
    end: date | None = None
    months: frozenset[int] | None = None
    min_overlap: float = 0.0
    max_rmse: float | None = None
    max_cloud: float | None = None


@dataclass
class StripSearch:
    """The strips found: ``rows`` (dicts, sorted by acquisition time), their ``footprints``
    (shapely, EPSG:3413), the strips left after each filter (``counts``) and the index columns
    used (``columns``)."""

    rows: list[dict]
    footprints: list
    counts: dict[str, int]
    columns: dict[str, object] = field(default_factory=dict)


def parse_months(text: str) -> frozenset[int]:
    """Months from ``"3-10"``, ``"6,7,8"``, ``"11-2"`` (a range that wraps over the new year) or
    a mix (``"1,3-5"``)."""
    months: set[int] = set()
    for part in (p.strip() for p in str(text).split(",")):
        lo, sep, hi = part.partition("-")
        try:
            a, b = int(lo), int(hi if sep else lo)
        except ValueError:
            raise MelangeError(f"--months: expected months 1-12 as 3-10 or 6,7,8, got {text!r}") from None
        if not (1 <= a <= 12 and 1 <= b <= 12):
            raise MelangeError(f"--months: months run 1-12, got {part!r}")
        months.update(range(a, b + 1) if a <= b else [*range(a, 13), *range(1, b + 1)])
    return frozenset(months)


def dem_url(fileurl: str | None, s3url: str | None) -> str | None:
    """The URL of a strip's DEM GeoTIFF from the index's ``fileurl`` and ``s3url``.

    PGC's ``fileurl`` is a .tar.gz archive of the strip's files and its ``s3url`` a STAC browser
    page of the strip's item (``…/#/external/<host>/<key>.json``), whose COG ``<key>_dem.tif``
    lies beside it in the bucket. A ``fileurl`` that is a GeoTIFF is taken as it is; without
    either, None.
    """
    if fileurl and fileurl.lower().endswith((".tif", ".tiff")):
        return fileurl
    if s3url:
        url = s3url.split(STAC_BROWSER, 1)[1] if STAC_BROWSER in s3url else s3url
        if "://" not in url:
            url = "https://" + url
        if url.endswith(".json"):
            return url[: -len(".json")] + "_dem.tif"
        if url.lower().endswith((".tif", ".tiff")):
            return url
    return fileurl or None


# ----------------------------------------------------------------------------- reading
def _geo_metadata(schema, path: Path) -> tuple[str, object]:
    """The footprint column and its CRS (a pyproj CRS) from the GeoParquet ``geo`` metadata."""
    from pyproj import CRS

    raw = (schema.metadata or {}).get(b"geo")
    if raw is None:
        raise MelangeError("not a GeoParquet file (no 'geo' metadata): an ArcticDEM/REMA strip "
                           "index in GeoParquet is expected", path)
    try:
        geo = json.loads(raw)
        name = geo["primary_column"]
        col = geo["columns"][name]
    except (ValueError, KeyError, TypeError):
        raise MelangeError("GeoParquet 'geo' metadata lacks its primary column", path) from None
    if str(col.get("encoding", "")).upper() != "WKB":
        raise MelangeError(f"footprint column {name!r} is encoded as {col.get('encoding')!r}; "
                           "only WKB is read", path)
    if "crs" in col and col["crs"] is None:
        raise MelangeError(f"footprint column {name!r} has an unknown CRS (crs: null)", path)
    try:
        crs = CRS.from_user_input(col["crs"]) if "crs" in col else CRS.from_user_input(DEFAULT_CRS)
    except Exception as exc:  # pyproj raises CRSError and others for bad PROJJSON
        raise MelangeError(f"footprint CRS cannot be read ({exc})", path) from None
    return name, crs


def _acquisition_times(table, path: Path) -> tuple[np.ndarray, tuple[str, ...]]:
    """Acquisition time of every row (datetime64[s], UTC; NaT where unknown) and the columns
    it comes from: the midpoint of ``acqdate1`` and ``acqdate2``, else ``acqdate``."""
    for cols in TIME_COLUMNS:
        if all(c in table.column_names for c in cols):
            times = [_utc_seconds(table, c) for c in cols]
            if len(times) == 1:
                return times[0], cols
            a, b = times
            mid = np.where(np.isnat(a), b, np.where(np.isnat(b), a, a + (b - a) // 2))
            return mid.astype("datetime64[s]"), cols
    names = " and ".join("/".join(c) for c in TIME_COLUMNS)
    raise MelangeError(f"index has no acquisition-time column ({names})", path)


def _utc_seconds(table, name: str) -> np.ndarray:
    """Column ``name`` as datetime64[s] UTC (naive times are UTC, as in PGC's index; NaT where
    unreadable)."""
    import pandas as pd

    t = pd.to_datetime(table.column(name).to_pandas(), utc=True, errors="coerce")
    return t.dt.tz_localize(None).to_numpy("datetime64[s]")


def _column(table, name: str, what: str, option: str, path: Path) -> np.ndarray:
    if name not in table.column_names:
        raise MelangeError(f"{option} needs the index column {name!r} ({what}), which this index "
                           "lacks", path)
    return table.column(name).to_numpy(zero_copy_only=False).astype(float)


def search_strips(index: str | Path, fjord, query: StripQuery) -> StripSearch:
    """The strips of the GeoParquet strip ``index`` that pass ``query``, with their overlap.

    Parameters
    ----------
    index : path
        ArcticDEM/REMA strip index (GeoParquet, as PGC distributes it).
    fjord : shapely Polygon or MultiPolygon
        The fjord in the pipeline CRS (m); overlap is the footprint's area inside it over its
        area.
    query : StripQuery
        The filters.
    """
    import pyarrow.parquet as pq
    import shapely

    from ..geo import geometry_to_crs, overlap_fractions, pipeline_crs
    from .rasters import check_input_file

    path = check_input_file(index, "strip index")
    try:
        pf = pq.ParquetFile(path)
    except Exception as exc:  # pyarrow raises ArrowInvalid, OSError … for a bad file
        raise MelangeError(f"cannot read strip index: not a Parquet file ({str(exc).splitlines()[0]})",
                           path) from None
    geom_col, crs = _geo_metadata(pf.schema_arrow, path)
    names = set(pf.schema_arrow.names)
    if "dem_id" not in names:
        raise MelangeError("index has no dem_id column (not a PGC strip index?)", path)
    if not names & set(URL_COLUMNS):
        raise MelangeError(f"index has no URL column ({' or '.join(URL_COLUMNS)})", path)
    wanted = ["dem_id", *{c for group in TIME_COLUMNS for c in group}, *URL_COLUMNS, *KEEP_COLUMNS]
    table = pf.read(columns=sorted(names & set(wanted)) + [geom_col])
    n = table.num_rows
    times, time_cols = _acquisition_times(table, path)
    columns: dict[str, object] = {"time": list(time_cols), "footprint": geom_col,
                                  "footprint_crs": crs.to_string()}
    keep = np.ones(n, bool)
    counts = {"index": n}
    if query.start is not None or query.end is not None:
        lo = np.datetime64(query.start, "s") if query.start else np.datetime64("NaT")
        hi = np.datetime64(query.end + timedelta(days=1), "s") if query.end else np.datetime64("NaT")
        keep &= ~np.isnat(times)
        if query.start is not None:
            keep &= times >= lo
        if query.end is not None:
            keep &= times < hi
        counts["dates"] = int(keep.sum())
    if query.months is not None:
        month = times.astype("datetime64[M]").astype(int) % 12 + 1
        keep &= ~np.isnat(times) & np.isin(month, sorted(query.months))
        counts["months"] = int(keep.sum())
    if query.max_rmse is not None:
        rmse = _column(table, RMSE_COLUMN, "m", "--max-rmse", path)
        keep &= (rmse >= 0) & (rmse <= query.max_rmse)  # -1: not known, so not shown to be below
        columns["rmse"] = RMSE_COLUMN
        counts["rmse"] = int(keep.sum())
    if query.max_cloud is not None:
        cloud = _column(table, CLOUD_COLUMN, "a fraction 0-1", "--max-cloud", path)
        keep &= cloud <= query.max_cloud
        columns["cloud"] = CLOUD_COLUMN
        counts["cloud"] = int(keep.sum())

    idx = np.flatnonzero(keep)
    wkb = table.column(geom_col).take(idx).to_pylist()
    try:
        footprints = shapely.from_wkb(np.asarray(wkb, dtype=object))
    except shapely.errors.GEOSException as exc:
        raise MelangeError(f"footprint column {geom_col!r} holds unreadable WKB ({exc})", path) from None
    near = _near_fjord(footprints, fjord, crs)
    # vertices reprojected, edges straight in the pipeline CRS (the strips' CRS), where a
    # footprint across the antimeridian stays whole
    fp3413 = np.full(len(idx), None, dtype=object)
    if near.any():
        fp3413[near] = geometry_to_crs(footprints[near], pipeline_crs(), crs.to_wkt())
    overlap = np.zeros(len(idx))
    overlap[near] = overlap_fractions(fp3413[near], fjord)
    hit = (overlap > 0) & (overlap >= query.min_overlap)
    counts["overlap"] = int(hit.sum())
    idx, overlap, fp3413 = idx[hit], overlap[hit], fp3413[hit]
    chosen = table.take(idx).drop_columns([geom_col])
    iso = {"acqdate": _iso(times[idx])}
    iso.update((c, _iso(_utc_seconds(chosen, c))) for c in ("acqdate1", "acqdate2")
               if c in chosen.column_names)
    rows = []
    for i, (rec, ov) in enumerate(zip(chosen.to_pylist(), overlap, strict=True)):
        row = {"dem_id": rec["dem_id"], "acqdate": iso["acqdate"][i], "overlap": round(float(ov), 6),
               "fileurl": dem_url(rec.get("fileurl"), rec.get("s3url"))}
        for c in KEEP_COLUMNS:
            if c in rec:
                row[c] = iso[c][i] if c in iso else rec[c]
        if rec.get("fileurl") and rec["fileurl"] != row["fileurl"]:
            row["archive_url"] = rec["fileurl"]
        rows.append(row)
    order = sorted(range(len(rows)), key=lambda i: (rows[i]["acqdate"] is None,
                                                    rows[i]["acqdate"] or "", rows[i]["dem_id"]))
    unreadable = sum(r["fileurl"] is None or not r["fileurl"].lower().endswith((".tif", ".tiff"))
                     for r in rows)
    if unreadable:
        log.warning("%s: %d strip(s) have no GeoTIFF URL (only an archive); download and unpack "
                    "them, then give the folder to catalog", path, unreadable)
    return StripSearch([rows[i] for i in order], [fp3413[i] for i in order], counts, columns)


def _near_fjord(footprints: np.ndarray, fjord, crs) -> np.ndarray:
    """Footprints whose box in the index's CRS comes near the fjord's box: a cheap first cut
    that keeps every footprint that can overlap the fjord (the margin covers the bulge of an
    polar stereographic edge beyond its lon/lat box; a box across the antimeridian is always
    kept)."""
    import shapely

    from ..geo import geometry_to_crs

    if len(footprints) == 0:
        return np.zeros(0, bool)
    x0, y0, x1, y1 = geometry_to_crs(shapely.segmentize(fjord, 100.0), crs.to_wkt()).bounds
    b = shapely.bounds(footprints)
    if crs.is_geographic:
        if x1 - x0 > 180:
            return np.ones(len(footprints), bool)
        pad, across = 0.1, b[:, 2] - b[:, 0] > 180  # degrees: kilometres at these latitudes
    else:
        pad, across = 1000.0, np.zeros(len(footprints), bool)  # CRS units (m)
    apart = (b[:, 2] < x0 - pad) | (b[:, 0] > x1 + pad) | (b[:, 3] < y0 - pad) | (b[:, 1] > y1 + pad)
    return across | ~apart  # NaN bounds (an empty footprint) compare False: kept, then overlap 0


def _iso(times: np.ndarray) -> list[str | None]:
    """ISO 8601 UTC to the second of datetime64 values (None for NaT)."""
    text = np.char.add(np.datetime_as_string(times.astype("datetime64[s]"), unit="s"), "Z")
    return [None if nat else str(t) for t, nat in zip(text, np.isnat(times), strict=True)]


# ----------------------------------------------------------------------------- strip lists
def write_strip_list(path: str | Path, found: StripSearch, fmt: str) -> None:
    """Write ``found`` to ``path`` as ``fmt`` ``csv`` or ``gpkg`` (footprints in the pipeline
    CRS, one layer ``strips``); ``path`` may be an existing empty temporary."""
    import pandas as pd

    names = list(dict.fromkeys(k for r in found.rows for k in r)) or ["dem_id", "acqdate",
                                                                       "overlap", "fileurl"]
    frame = pd.DataFrame(found.rows, columns=names)
    if fmt == "csv":
        frame.to_csv(path, index=False)
        return
    import pyogrio.raw
    import shapely
    from pyproj import CRS

    from ..geo import pipeline_crs

    os.remove(path)  # GDAL creates a GeoPackage anew
    fields = [np.asarray(frame[c].to_numpy(), dtype=object if frame[c].dtype == object else None)
              for c in names]
    pyogrio.raw.write(str(path), shapely.to_wkb(np.asarray(found.footprints, dtype=object)),
                      fields, names, layer="strips", driver="GPKG", geometry_type="MultiPolygon",
                      promote_to_multi=True, crs=CRS.from_user_input(pipeline_crs()).to_wkt())


def read_strip_list(path: str | Path) -> dict[str, str | None]:
    """The strips a CSV or GeoPackage strip list names, in its order: its ``fileurl`` column,
    else its ``path`` column (URLs or file paths, as written), each with its ``acqdate`` (ISO
    8601 UTC, as ``melange strips search`` writes it; None where the list has none)."""
    p = Path(path)
    try:
        if p.suffix.lower() == ".gpkg":
            import pyogrio.raw

            meta, _, _, data = pyogrio.raw.read(p, read_geometry=False)
            table = {n: list(v) for n, v in zip(meta["fields"], data, strict=True)}
        else:
            import pandas as pd

            frame = pd.read_csv(p, dtype=str, keep_default_na=False)
            table = {c: list(frame[c]) for c in frame.columns}
    except MelangeError:
        raise
    except Exception as exc:  # pandas and pyogrio raise several types for unreadable files
        raise MelangeError(f"cannot read strip list: {str(exc).splitlines()[0]}", p) from None
    column = next((c for c in STRIP_LIST_COLUMNS if c in table), None)
    if column is None:
        raise MelangeError(f"strip list has no {' or '.join(STRIP_LIST_COLUMNS)} column (columns: "
                           f"{', '.join(table) or 'none'})", p)
    values = [("" if v is None else str(v)).strip() for v in table[column]]
    empty = [i + 1 for i, v in enumerate(values) if not v]
    if empty:
        raise MelangeError(f"strip list: {column} is empty in {len(empty)} row(s) (first: row "
                           f"{empty[0]})", p)
    if not values:
        raise MelangeError("strip list names no strip", p)
    times = [("" if v is None else str(v)).strip() or None
             for v in table.get("acqdate", [None] * len(values))]
    return dict(zip(values, times, strict=True))
