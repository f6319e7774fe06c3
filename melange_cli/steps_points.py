"""Pipeline steps for point sources: TLS clouds (LAS/LAZ, CSV/XYZ) and ICESat-2 ATL06 tracks.

The same records as :mod:`melange_cli.steps` (registration JSON, profile netCDF, catalog-like
rows), from files read chunk by chunk through :mod:`melange_cli.io.points`: memory stays at one
chunk whatever the cloud size, and points outside the fjord's bounding box are dropped first.

* :func:`run_register_points` -- geoid and tide for a cloud without a mosaic (offset 0, recorded
  as not registered), or registration to a mosaic on the points next to the rock segments;
  the sea-level check over the fjord. One pass over the file.
* :func:`run_profile_points` -- exact point-to-polyline distance (TLS) or along-track distance to
  the terminus crossing (ATL06), seaward side only, the distance × elevation histogram, Z0
  (default for points: mean within 1 km, paper §1.1).
* :func:`run_timeseries` -- Z0 for every scan in a directory, one row per scan in time order.
"""

from __future__ import annotations

import inspect
import tempfile
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from .config import ICEBERG_MAX_M
from .errors import MelangeError
from .io import records
from .io.points import DEFAULT_CHUNK, detect_kind
from .steps import _iso, _overlaps

PIPELINE_CRS = "EPSG:3413"
ROCK_BUFFER_M = 10.0
POINT_Z0_STAT = "mean"
POINT_Z0_WITHIN_M = 1000.0
SENSORS = {"las": "point cloud (LAS/LAZ)", "csv": "point cloud (text)", "atl06": "ICESat-2 ATL06"}
TIMESERIES_PATTERNS = ("*.las", "*.laz", "*.LAS", "*.LAZ", "*.csv", "*.xyz", "*.h5", "*.hdf5")
TIMESERIES_COLUMNS = (
    "file", "kind", "acquisition_time", "time_source", "z0_m", "z0_spread_m", "n_points",
    "n_within", "n_read", "offset_m", "registered", "geoid_m", "tide_m", "sea_level_ok", "status",
    "reason",
)


# --------------------------------------------------------------------------- shared helpers
def _check_positive(**values: float) -> None:
    for name, v in values.items():
        if v is None or not np.isfinite(v) or v <= 0:
            raise MelangeError(f"--{name.replace('_', '-')} must be a positive number, got {v}")


def _check_granule_options(kind: str, use_granule_geoid: bool, use_granule_tide: bool,
                           source: str) -> None:
    if (use_granule_geoid or use_granule_tide) and kind != "atl06":
        raise MelangeError("--granule-geoid/--granule-tide apply to ATL06 granules only", source)


def _correction_choice(what: str, grid: str | None, height: float | None, granule: bool) -> None:
    """Exactly one source for the geoid (or the tide): file, constant or granule, never two."""
    given = [n for n, v in ((f"--{what}", grid), (f"--{what}-height", height),
                            (f"--granule-{what}", granule or None)) if v is not None]
    if len(given) > 1:
        raise MelangeError(f"the {what} would be applied twice: give only one of {', '.join(given)}")
    if not given:
        raise MelangeError(f"give a {what}: --{what} FILE, --{what}-height M"
                           + (" or --granule-" + what + " (ATL06)"))


def _acquisition(source: str, kind: str, time: str | None, src_crs, beams) -> tuple[float, str]:
    from .io.points import points_time
    from .steps import parse_time

    if time:
        return parse_time(time), "option --time"
    found = points_time(source, kind, src_crs, beams)
    if found is None:
        raise MelangeError("no acquisition time in the file or its name; give --time", source)
    return found


def _sensor(kind: str) -> str:
    return SENSORS.get(kind, kind)


class PointBatch:
    """Raw points of one chunk: x, y (EPSG:3413 m), z (m, ellipsoidal as stored), t (POSIX s);
    for ATL06 also the granule geoid/tide (m), along-track x_atc (m) and the beam."""

    __slots__ = ("x", "y", "z", "t", "geoid", "tide", "s", "beam")

    def __init__(self, x, y, z, t, geoid=None, tide=None, s=None, beam=None):
        self.x, self.y, self.z, self.t = x, y, z, t
        self.geoid, self.tide, self.s, self.beam = geoid, tide, s, beam

    def take(self, m: np.ndarray) -> PointBatch:
        """The points where the boolean mask ``m`` holds."""
        sub = [None if v is None else v[m] for v in (self.geoid, self.tide, self.s)]
        return PointBatch(self.x[m], self.y[m], self.z[m], self.t[m], *sub, beam=self.beam)


class _Chunks:
    """Chunks of raw points with, for ATL06, their granule geoid/tide and x_atc.

    ATL06 is read without the granule corrections so that rock points keep ellipsoidal heights
    for the offset; the steps subtract geoid and tide themselves (exactly once).
    """

    def __init__(self, source, kind, src_crs, bbox, chunk_size, beams, subsample):
        from .io.points import ReadStats

        self.source, self.kind, self.src_crs, self.bbox = source, kind, src_crs, bbox
        self.chunk_size, self.beams, self.subsample = chunk_size, beams, max(int(subsample), 1)
        self.stats = ReadStats()
        self.beam_info: list[dict] = []

    def __iter__(self):
        from .io.points import iter_points, read_atl06

        if self.kind == "atl06":
            k = self.subsample
            for b in read_atl06(self.source, self.beams, self.bbox, stats=self.stats):
                self.beam_info.append({"beam": b.name, "strength": b.strength,
                                       "n_segments": b.n_segments, "n_good_in_box": b.n_good})
                yield PointBatch(b.x[::k], b.y[::k], b.z[::k], b.t[::k], b.geoid[::k], b.tide[::k],
                             b.x_atc[::k], b)
            return
        for c in iter_points(self.source, self.src_crs, self.bbox, self.chunk_size,
                             subsample=self.subsample, stats=self.stats, kind=self.kind):
            yield PointBatch(c.x, c.y, c.z, c.t)


def _union_bounds(*boxes):
    boxes = [b for b in boxes if b is not None]
    if not boxes:
        return None
    a = np.array(boxes, float)
    return float(a[:, 0].min()), float(a[:, 1].min()), float(a[:, 2].max()), float(a[:, 3].max())


def _check_cloud_overlap(source, kind, src_crs, box, what: str) -> None:
    """LAS: compare the header bounds with ``box`` before reading any point."""
    if kind != "las":
        return
    from .io.points import las_bounds_3413

    cb = las_bounds_3413(source, src_crs)
    if not _overlaps(cb, box):
        raise MelangeError(
            f"point cloud (x {cb[0]:.0f}..{cb[2]:.0f}, y {cb[1]:.0f}..{cb[3]:.0f} in EPSG:3413) "
            f"does not overlap {what} (x {box[0]:.0f}..{box[2]:.0f}, y {box[1]:.0f}..{box[3]:.0f}); "
            "wrong CRS or wrong scan?", source)


# --------------------------------------------------------------------------- register
def run_register_points(
    source: str,
    output: str | None,
    geoid: str | None = None,
    geoid_height: float | None = None,
    tide: str | None = None,
    tide_height: float | None = None,
    time: str | None = None,
    mosaic: str | None = None,
    rock: str | None = None,
    fjord: str | None = None,
    src_crs: str | None = None,
    overwrite: bool = False,
    stat: str = "mean",
    min_samples: int = 30,
    rock_buffer: float = ROCK_BUFFER_M,
    beams=None,
    use_granule_geoid: bool = False,
    use_granule_tide: bool = False,
    chunk_size: int = DEFAULT_CHUNK,
    subsample: int = 1,
) -> dict:
    """Geoid, tide, optional mosaic registration and sea-level check of a point source.

    Parameters
    ----------
    source : str
        LAS/LAZ, CSV/XYZ or ATL06 granule (a raster with --mosaic/--rock/--fjord goes to
        :func:`melange_cli.steps.run_register`).
    output : str or None
        Registration JSON to write (atomically); None returns the record only.
    geoid, geoid_height, use_granule_geoid : exactly one
        Geoid grid file (any CRS), constant N (m), or the ATL06 granule's ``dem/geoid_h``.
    tide, tide_height, use_granule_tide : exactly one
        Tide CSV (``time,tide_m``, interpolated at the acquisition time), constant (m), or the
        granule's ``geophysical/tide_ocean`` (per segment).
    time : str, optional
        Acquisition time (UTC ISO 8601); default: the file's own times, then its name.
    mosaic, rock : str, optional
        Reference mosaic (ellipsoidal m) and rock line segments, given together. Offset = mosaic
        − point height for the points within ``rock_buffer`` (m) of a segment (each assigned to
        its nearest segment), averaged by ``stat``. Without them: offset 0, ``registered``
        false.
    fjord : str, optional
        Fjord polygon: the geoid grid covers its box and the sea-level check uses the points
        inside it. Without it, the cloud's bounds and all its points.
    src_crs : str, optional
        CRS of the file's coordinates, overriding the file's (required when it has none).
    chunk_size, subsample : int
        Points per chunk; keep every n-th point.

    Returns
    -------
    dict
        The keys of :func:`melange_cli.steps.run_register` (offset_m, offset_std_m,
        offset_nmad_m, n_samples, segments, geoid_m, tide_m, acquisition_time,
        sea_level_peak_m, sea_level_ok, status, reason, geoid_grid, registered, …) plus
        ``source_kind``, ``granule_geoid``, ``granule_tide``, ``src_crs``, ``n_read``.
    """
    from .steps import require_files

    require_files(source=source)
    kind = detect_kind(source)
    if kind == "raster":
        if mosaic and rock and fjord:
            from .steps import run_register

            return run_register(source, mosaic, rock, fjord, output, geoid=geoid,
                                geoid_height=geoid_height, tide=tide, tide_height=tide_height,
                                time=time, stat=stat, overwrite=overwrite, min_samples=min_samples)
        raise MelangeError("a raster source is registered as a strip: give --mosaic, --rock and "
                           "--fjord", source)
    records.check_output(output, overwrite)
    run = _RegisterRun(source, kind, geoid=geoid, geoid_height=geoid_height, tide=tide,
                       tide_height=tide_height, time=time, mosaic=mosaic, rock=rock, fjord=fjord,
                       src_crs=src_crs, stat=stat, min_samples=min_samples, rock_buffer=rock_buffer,
                       beams=beams, use_granule_geoid=use_granule_geoid,
                       use_granule_tide=use_granule_tide, chunk_size=chunk_size, subsample=subsample)
    chunks = run.chunks()
    for c in chunks:
        run.add(c)
    rec = run.record(chunks)
    if output:
        records.write_json(output, rec, overwrite)
    return rec


class _RegisterRun:
    """The register step for a point source in three parts: set-up (inputs checked, time, tide,
    geoid grid, mosaic windows), :meth:`add` per batch, :meth:`record` at the end. Split so that
    a batch run can feed the same batches to a :class:`_ProfileRun` (one pass over the file)."""

    def __init__(self, source, kind, *, geoid, geoid_height, tide, tide_height, time, mosaic, rock,
                 fjord, src_crs, stat, min_samples, rock_buffer, beams, use_granule_geoid,
                 use_granule_tide, chunk_size, subsample):

        from .io.rasters import open_raster, raster_bounds, read_window_in_crs
        from .io.tables import read_tide_csv
        from .io.vectors import read_lines, read_polygon
        from .points import LazyRegionMask, RunningStats, ShiftableHistogram
        from .profile import segments_of
        from .register import tide_at
        from .steps import geoid_grid, require_files

        require_files(mosaic=mosaic, rock_segments=rock, fjord=fjord, geoid=geoid, tide=tide)
        _check_granule_options(kind, use_granule_geoid, use_granule_tide, source)
        _correction_choice("geoid", geoid, geoid_height, use_granule_geoid)
        _correction_choice("tide", tide, tide_height, use_granule_tide)
        if (mosaic is None) != (rock is None):
            raise MelangeError("give --mosaic and --rock together (or neither: offset 0, not "
                               "registered)")
        _check_positive(rock_buffer=rock_buffer, chunk_size=chunk_size, subsample=subsample)
        if stat not in ("mean", "median"):
            raise MelangeError(f"unknown statistic {stat!r} (mean or median)")
        self.source, self.kind = source, kind
        self.inputs = {"source": source, "mosaic": mosaic, "rock": rock, "fjord": fjord,
                       "geoid": geoid, "tide": tide}
        self.params = {"stat": stat, "geoid_height": geoid_height, "tide_height": tide_height,
                       "min_samples": min_samples, "rock_buffer": rock_buffer, "src_crs": src_crs,
                       "beams": beams, "granule_geoid": use_granule_geoid,
                       "granule_tide": use_granule_tide, "chunk_size": chunk_size,
                       "subsample": subsample, "time": time}
        self.src_crs, self.beams = src_crs, beams
        self.chunk_size, self.subsample = chunk_size, subsample
        self.stat, self.min_samples, self.rock_buffer = stat, min_samples, rock_buffer
        self.granule_geoid, self.granule_tide = bool(use_granule_geoid), bool(use_granule_tide)
        self.geoid_path = geoid
        self.fjord_poly = read_polygon(fjord) if fjord else None
        self.when, self.time_source = _acquisition(source, kind, time, src_crs, beams)
        if tide is not None:
            secs, vals = read_tide_csv(tide)
            try:
                self.tide_m = tide_at(secs, vals, self.when)
            except MelangeError as exc:
                raise MelangeError(f"{exc.message} ({_iso(self.when)})", tide) from None
            self.tide_source = str(tide)
        elif tide_height is not None:
            self.tide_m, self.tide_source = float(tide_height), "constant"
        else:
            self.tide_m, self.tide_source = 0.0, "granule geophysical/tide_ocean (per segment)"

        self.lines, self.seg_ids, self.lines_segs, self.grids, m_crs = [], [], [], [], None
        if rock is not None:
            feats = read_lines(rock, "rock segments file")
            self.lines = [f.geometry for f in feats]
            self.seg_ids = [str(f.properties.get("id") or f.properties.get("name")
                                or f"segment{i + 1}") for i, f in enumerate(feats)]
            self.lines_segs = [segments_of(g) for g in self.lines]
            with open_raster(mosaic, "mosaic") as m_src:
                if not any(_overlaps(raster_bounds(m_src), g.bounds) for g in self.lines):
                    raise MelangeError("mosaic does not overlap any rock segment", mosaic)
                m_crs = m_src.crs.to_string()
                for g in self.lines:  # one small window per segment, never the whole tile
                    self.grids.append(read_window_in_crs(m_src, g.buffer(rock_buffer + 1.0).bounds))
        rock_box = (_union_bounds(*[g.buffer(rock_buffer).bounds for g in self.lines])
                    if self.lines else None)
        if self.fjord_poly is not None:
            area_box = self.fjord_poly.bounds
            _check_cloud_overlap(source, kind, src_crs, _union_bounds(area_box, rock_box),
                                 "the fjord polygon or the rock segments")
            self.fjord_inside = LazyRegionMask(self.fjord_poly)
        else:
            from .io.points import point_bounds_3413

            area_box = point_bounds_3413(source, src_crs, kind, beams)
        self.box = _union_bounds(area_box, rock_box)
        if self.granule_geoid:
            self.geo, _ = geoid_grid(area_box, None, 0.0)
            self.geoid_source = "granule dem/geoid_h (per segment); geoid_grid holds 0"
        else:
            self.geo, self.geoid_source = geoid_grid(area_box, geoid, geoid_height)
        self.m_tr = None
        if m_crs is not None:
            from pyproj import CRS, Transformer

            if CRS.from_user_input(m_crs) != CRS.from_user_input(PIPELINE_CRS):
                self.m_tr = Transformer.from_crs(PIPELINE_CRS, m_crs, always_xy=True)
        self.hist, self.n_stats, self.t_stats = ShiftableHistogram(), RunningStats(), RunningStats()
        self.zs, self.zm, self.zi = [], [], []

    def chunks(self, box=None) -> _Chunks:
        """The batches this step needs (the fjord's and the rock segments' box)."""
        return _Chunks(self.source, self.kind, self.src_crs, box or self.box, self.chunk_size,
                       self.beams, self.subsample)

    def corrections(self) -> dict:
        """What a profile needs before the offset is known: a registration record without it."""
        from .steps import grid_to_record

        return {"offset_m": 0.0, "tide_m": 0.0 if self.granule_tide else self.tide_m,
                "geoid_grid": grid_to_record(self.geo), "acquisition_time": _iso(self.when),
                "time_source": self.time_source, "granule_geoid": self.granule_geoid,
                "granule_tide": self.granule_tide, "status": None}

    def add(self, c: PointBatch) -> None:
        from .points import nearest_segment

        x, y, z = c.x, c.y, c.z
        n = c.geoid if self.granule_geoid else self.geo.bilinear(x, y)
        tt = c.tide if self.granule_tide else self.tide_m
        inside = (self.fjord_inside.contains(x, y) if self.fjord_poly is not None
                  else np.ones(x.size, bool))
        if self.granule_geoid:  # segments without a granule geoid/tide cannot be corrected
            inside &= np.isfinite(n)
        if self.granule_tide:
            inside &= np.isfinite(tt)
        if inside.any():
            ni = n[inside]
            if not np.isfinite(ni).all():
                raise MelangeError("the geoid does not cover all points in the fjord",
                                   self.geoid_path or self.source)
            self.n_stats.add(ni)
            if self.granule_tide:
                self.t_stats.add(tt[inside])
            self.hist.add(z[inside] - ni - (tt[inside] if self.granule_tide else tt))
        if self.lines:
            k = nearest_segment(x, y, self.lines_segs, self.rock_buffer)
            for i in np.unique(k[k >= 0]):
                on = k == i
                px, py = x[on], y[on]
                if self.m_tr is not None:
                    px, py = self.m_tr.transform(px, py)
                vals = (np.full(px.size, np.nan) if self.grids[i] is None
                        else self.grids[i].bilinear(np.asarray(px), np.asarray(py)))
                self.zs.append(z[on])
                self.zm.append(vals)
                self.zi.append(np.full(px.size, i))

    def record(self, chunks: _Chunks) -> dict:
        from .register import estimate_offset
        from .steps import grid_to_record

        source = self.source
        if self.n_stats.n == 0:
            where = "inside the fjord polygon" if self.fjord_poly is not None else "in the file"
            raise MelangeError(f"no valid point {where} ({chunks.stats.n_read} read, "
                               f"{chunks.stats.n_in_bbox} in its bounding box)", source)
        if self.lines:
            if not self.zs:
                raise MelangeError(f"no point lies within {self.rock_buffer:g} m of a rock segment",
                                   source)
            try:
                off = estimate_offset(np.concatenate(self.zs), np.concatenate(self.zm),
                                      np.concatenate(self.zi), self.seg_ids, stat=self.stat,
                                      min_samples=self.min_samples)
            except MelangeError as exc:
                raise MelangeError(exc.message, source) from None
            offset = off.as_dict()
            segments = offset.pop("segments")
            offset_source = (f"mosaic − points within {self.rock_buffer:g} m of the rock segments "
                             f"({self.stat})")
        else:
            offset = {"offset_m": 0.0, "offset_std_m": None, "offset_nmad_m": None, "n_samples": 0,
                      "stat": None}
            segments = []
            offset_source = "not registered (no mosaic): offset 0 m"
        check = self.hist.check(offset["offset_m"])
        tide_m = self.t_stats.mean if self.granule_tide else self.tide_m
        return {
            "strip": str(source),
            "strip_id": Path(source).stem,
            "sensor": _sensor(self.kind),
            "source": str(source),
            "source_kind": self.kind,
            "registered": bool(self.lines),
            "offset_source": offset_source,
            **offset,
            "segments": segments,
            "geoid_m": self.n_stats.mean,
            "geoid_min_m": self.n_stats.lo,
            "geoid_max_m": self.n_stats.hi,
            "geoid_source": self.geoid_source,
            "tide_m": tide_m,
            "tide_source": self.tide_source,
            "granule_geoid": self.granule_geoid,
            "granule_tide": self.granule_tide,
            "acquisition_time": _iso(self.when),
            "time_source": self.time_source,
            "sea_level_peak_m": check.peak_m,
            "sea_level_bin_m": check.bin_m,
            "sea_level_ok": check.ok,
            "status": "ok" if check.ok else "flagged",
            "reason": None if check.ok else (
                f"most common corrected fjord elevation {check.peak_m:.2f} m is below sea level"),
            "n_fjord_points": self.n_stats.n,
            "n_fjord_pixels": self.n_stats.n,
            "n_read": chunks.stats.n_read,
            "src_crs": chunks.stats.crs,
            "crs_source": chunks.stats.crs_source,
            "rock_buffer_m": self.rock_buffer if self.lines else None,
            "beams": chunks.beam_info or None,
            "geoid_grid": grid_to_record(self.geo),
            "corrected_dem": None,
            "provenance": records.provenance(self.inputs, self.params),
        }


# --------------------------------------------------------------------------- profile
class PointProfiler:
    """Feeds point batches (EPSG:3413) into a :class:`~melange_cli.profile.ProfileAccumulator`.

    Per batch: keep the points inside ``region`` (the seaward part of the fjord), correct their
    heights (z + offset − N(x, y) − tide with the registration's geoid grid ``geo``; minus the
    granule geoid/tide of ATL06 batches when asked), then the exact distance to the terminus
    segments ``segs`` (or, for a batch that carries an ATL06 beam, the along-track distance to
    where that beam crosses the terminus), and add them. Memory: one batch.
    """

    def __init__(self, region, segs: np.ndarray, acc, geo=None, offset: float = 0.0,
                 tide_m: float = 0.0, granule_geoid: bool = False, granule_tide: bool = False,
                 registration: str | None = None):
        from .points import LazyRegionMask

        self.region, self.segs, self.acc, self.geo = region, segs, acc, geo
        self.inside = LazyRegionMask(region)
        self.offset, self.tide_m = float(offset), float(tide_m)
        self.granule_geoid, self.granule_tide = granule_geoid, granule_tide
        self.registration = registration
        self.n_region = 0
        self.beams_used: list[str] = []
        self.beams_skipped: list[str] = []

    def add(self, c: PointBatch) -> int:
        """Add one batch; returns how many of its points lie in the region."""
        from .points import along_track_distance, track_crossings
        from .profile import distance_to_polyline

        beam = getattr(c, "beam", None)
        if beam is not None:
            crossings = track_crossings(beam.track_x, beam.track_y, beam.track_s, self.segs)
            if crossings.size == 0:
                self.beams_skipped.append(beam.name)
                return 0
            self.beams_used.append(beam.name)
        inside = self.inside.contains(c.x, c.y)
        if not inside.any():
            return 0
        c = c.take(inside)
        z = c.z
        if self.geo is not None:
            n = self.geo.bilinear(c.x, c.y)
            if not np.isfinite(n).all():
                raise MelangeError("the registration's geoid grid does not cover these points",
                                   self.registration)
            z = z + self.offset - n - self.tide_m
        if self.granule_geoid:
            z = z - c.geoid
        if self.granule_tide:
            z = z - c.tide
        if beam is not None:
            d = along_track_distance(c.s, crossings)
        else:
            d = distance_to_polyline(c.x, c.y, self.segs)
        self.n_region += c.x.size
        self.acc.add(d, z)
        return int(c.x.size)


def _read_registration(registration: str | None) -> dict | None:
    if registration is None:
        return None
    return records.read_json(registration, ("offset_m", "tide_m", "geoid_grid", "acquisition_time"),
                             "registration record")


def run_profile_points(
    source: str,
    terminus: str,
    fjord: str,
    seaward: tuple[float, float],
    output: str | None,
    registration: str | None = None,
    terminus_where: str | None = None,
    time: str | None = None,
    dx: float = 50.0,
    dz: float = 0.5,
    iceberg_max: float = ICEBERG_MAX_M,
    z0_within: float = POINT_Z0_WITHIN_M,
    z0_stat: str = POINT_Z0_STAT,
    plot: str | None = None,
    overwrite: bool = False,
    min_count: int = 5,
    subsample: int = 1,
    src_crs: str | None = None,
    band: int | str | None = None,
    beams=None,
    use_granule_geoid: bool = False,
    use_granule_tide: bool = False,
    chunk_size: int = DEFAULT_CHUNK,
    registration_record: dict | None = None,
) -> dict:
    """Distance × elevation density, mode profile and Z0 of a point source; writes netCDF.

    Every point inside the fjord on the seaward side of the terminus (``shapely.contains_xy``)
    gets its exact distance to the terminus line (TLS, CSV) or its along-track distance to where
    its beam crosses the terminus (ATL06; beams that do not cross are skipped and listed).
    Heights: z + offset − N(x, y) − tide from the registration record (or the granule's geoid
    and tide, never both); without a record the file must hold heights above sea level. Then
    :class:`melange_cli.profile.ProfileAccumulator`, chunk by chunk: icebergs above
    ``iceberg_max`` dropped, Z0 by ``z0_stat`` within ``z0_within`` (points: mean within
    1000 m, paper §1.1).

    Parameters
    ----------
    source : str
        LAS/LAZ, CSV/XYZ or ATL06 (a raster goes to :func:`melange_cli.steps.run_profile`, with
        ``band`` when that function accepts it).
    registration : str, optional
        Registration JSON (from :func:`run_register_points`).
    registration_record : dict, optional
        The record itself instead of a file (batch use).
    dx, dz, iceberg_max, z0_within, min_count : float, int
        Bin widths (m), iceberg cut-off (m), Z0 window (m), fewest points for a mode.
    src_crs, beams, chunk_size, subsample
        See :func:`melange_cli.io.points.iter_points`.
    use_granule_geoid, use_granule_tide : bool
        ATL06 without a registration: subtract the granule's geoid_h / tide_ocean.

    Returns
    -------
    dict
        The keys of :func:`melange_cli.steps.run_profile` (z0_m, z0_spread_m, n_points,
        n_within, z0_rule, z0_within_m, dx_m, dz_m, iceberg_max_m, z0_by_bins, terminus_rule,
        terminus_properties, acquisition_time, time_source, registration, registration_status,
        provenance) plus source_kind, distance_rule, n_read, n_in_bbox, n_in_region, src_crs,
        beams, granule_geoid, granule_tide.
    """
    from .steps import require_files

    require_files(source=source)
    kind = detect_kind(source)
    if kind == "raster":
        return _profile_raster(source, terminus, fjord, seaward, output, registration, band,
                               terminus_where=terminus_where, time=time, dx=dx, dz=dz,
                               iceberg_max=iceberg_max, z0_within=z0_within, z0_stat=z0_stat,
                               plot=plot, overwrite=overwrite, min_count=min_count,
                               subsample=subsample)
    require_files(registration=registration)
    records.check_output(output, overwrite)
    records.check_output(plot, overwrite)
    reg = registration_record if registration_record is not None else _read_registration(registration)
    run = _ProfileRun(source, kind, terminus, fjord, seaward, reg, registration,
                      terminus_where=terminus_where, time=time, dx=dx, dz=dz,
                      iceberg_max=iceberg_max, z0_within=z0_within, z0_stat=z0_stat,
                      min_count=min_count, subsample=subsample, src_crs=src_crs, beams=beams,
                      use_granule_geoid=use_granule_geoid, use_granule_tide=use_granule_tide,
                      chunk_size=chunk_size)
    chunks = run.chunks()
    for c in chunks:
        run.add(c)
    rec, prof = run.record(chunks)
    from .steps import write_profile_outputs

    write_profile_outputs(prof, rec, output, plot, source, overwrite)
    return rec


class _ProfileRun:
    """The profile step for a point source: set-up (terminus chosen for the acquisition time,
    seaward region, corrections from the registration record), :meth:`add` per batch,
    :meth:`record` (Z0 and the record). See :class:`_RegisterRun` for why it is split."""

    def __init__(self, source, kind, terminus, fjord, seaward, reg: dict | None,
                 registration: str | None, *, terminus_where, time, dx, dz, iceberg_max, z0_within,
                 z0_stat, min_count, subsample, src_crs, beams, use_granule_geoid,
                 use_granule_tide, chunk_size):
        from .io.vectors import read_lines, read_polygon
        from .profile import (
            Bins,
            ProfileAccumulator,
            max_distance,
            seaward_region,
            segments_of,
            select_terminus,
        )
        from .steps import grid_from_record, parse_time, require_files

        require_files(terminus=terminus, fjord=fjord)
        _check_positive(dx=dx, dz=dz, z0_within=z0_within, iceberg_max=iceberg_max,
                        chunk_size=chunk_size, subsample=subsample)
        if z0_stat not in ("max", "mean"):
            raise MelangeError(f"unknown Z0 rule {z0_stat!r} (max or mean)")
        _check_granule_options(kind, use_granule_geoid, use_granule_tide, source)
        self.source, self.kind, self.reg = source, kind, reg
        self.registration = registration
        self.reg_name = registration if registration else ("in-memory record" if reg is not None
                                                           else None)
        granule_geoid, granule_tide = bool(use_granule_geoid), bool(use_granule_tide)
        if reg is not None:
            if use_granule_geoid and not reg.get("granule_geoid"):
                raise MelangeError("the geoid would be applied twice: the registration record "
                                   "already holds a geoid; drop --granule-geoid", registration)
            if use_granule_tide and not reg.get("granule_tide"):
                raise MelangeError("the tide would be applied twice: the registration record "
                                   "already holds a tide; drop --granule-tide", registration)
            granule_geoid = bool(reg.get("granule_geoid"))
            granule_tide = bool(reg.get("granule_tide"))
            if (granule_geoid or granule_tide) and kind != "atl06":
                raise MelangeError("registration record uses granule geoid/tide but the source is "
                                   "not an ATL06 granule", registration)
            when = parse_time(reg["acquisition_time"], registration or "registration record")
            time_source = f"registration record ({reg.get('time_source', '')})"
        else:
            try:
                when, time_source = _acquisition(source, kind, time, src_crs, beams)
            except MelangeError:
                when, time_source = None, "unknown (give --time to choose a terminus line by date)"
        self.when, self.time_source = when, time_source
        self.granule_geoid, self.granule_tide = granule_geoid, granule_tide

        fjord_poly = read_polygon(fjord)
        lines = read_lines(terminus, "terminus file")
        try:
            self.chosen, self.rule = select_terminus(
                lines, fjord_poly, None if when is None else datetime.fromtimestamp(when, UTC),
                terminus_where)
            region, inside_line = seaward_region(fjord_poly, self.chosen.geometry, seaward)
        except MelangeError as exc:
            raise MelangeError(exc.message, exc.path or terminus) from None
        segs = segments_of(inside_line)
        self.box = region.bounds
        _check_cloud_overlap(source, kind, src_crs, self.box, "the seaward part of the fjord")

        geo = grid_from_record(reg["geoid_grid"]) if reg is not None else None
        offset = float(reg["offset_m"]) if reg is not None else 0.0
        tide_m = float(reg["tide_m"]) if reg is not None and not granule_tide else 0.0
        if kind == "atl06":
            b = self.box
            dmax = float(np.hypot(b[2] - b[0], b[3] - b[1])) * 1.05 + 1.0
            self.distance_rule = "along-track distance to the terminus crossing (ATL06 x_atc)"
        else:
            dmax = max_distance(region, segs)
            self.distance_rule = "exact distance to the terminus polyline"
        try:
            self.acc = ProfileAccumulator(Bins(dx, dz), dmax, z0_within, iceberg_max)
        except MelangeError as exc:
            raise MelangeError(exc.message, source) from None
        self.feeder = PointProfiler(region, segs, self.acc, geo, offset, tide_m, granule_geoid,
                                    granule_tide, registration)
        self.src_crs, self.beams, self.chunk_size, self.subsample = src_crs, beams, chunk_size, subsample
        self.z0_stat, self.min_count, self.z0_within = z0_stat, min_count, z0_within
        self.dx, self.dz, self.iceberg_max = dx, dz, iceberg_max
        self.inputs = {"source": source, "registration": registration, "terminus": terminus,
                       "fjord": fjord}
        self.params = {"seaward": list(seaward), "dx": dx, "dz": dz, "iceberg_max": iceberg_max,
                       "z0_within": z0_within, "z0_stat": z0_stat, "min_count": min_count,
                       "subsample": subsample, "src_crs": src_crs, "beams": beams,
                       "granule_geoid": granule_geoid, "granule_tide": granule_tide,
                       "chunk_size": chunk_size}

    def chunks(self) -> _Chunks:
        """The batches this step needs (the seaward region's box)."""
        return _Chunks(self.source, self.kind, self.src_crs, self.box, self.chunk_size, self.beams,
                       self.subsample)

    def add(self, c: PointBatch) -> None:
        try:
            self.feeder.add(c)
        except MelangeError as exc:
            raise MelangeError(exc.message, exc.path or self.source) from None

    def record(self, chunks: _Chunks):
        """(record dict, Profile) once every batch is in; MelangeError naming the source."""
        source, kind, feeder = self.source, self.kind, self.feeder
        if kind == "atl06" and not feeder.beams_used:
            read = ", ".join(b["beam"] for b in chunks.beam_info) or "none"
            raise MelangeError("no beam of the track crosses the terminus line inside the fjord "
                               f"(beams read: {read})", source)
        if feeder.n_region == 0:
            raise MelangeError(
                f"no point on the seaward side of the terminus inside the fjord "
                f"({chunks.stats.n_read} read, {chunks.stats.n_in_bbox} in the region's box): "
                "the cloud misses the fjord", source)
        try:
            prof = self.acc.finish(self.z0_stat, self.min_count)
        except MelangeError as exc:
            msg = exc.message
            if self.reg is None and not self.granule_geoid and "lie above" in msg:
                msg += ("; or are the heights ellipsoidal? give --registration (geoid, tide)"
                        + (" or --granule-geoid" if kind == "atl06" else ""))
            raise MelangeError(msg, exc.path or source) from None
        rec = {
            "z0_m": prof.z0_m,
            "z0_spread_m": prof.z0_spread_m,
            "n_points": prof.n_points,
            "n_within": prof.n_within,
            "z0_rule": self.z0_stat,
            "z0_within_m": self.z0_within,
            "dx_m": self.dx,
            "dz_m": self.dz,
            "iceberg_max_m": self.iceberg_max,
            "z0_by_bins": prof.z0_by_bins,
            "terminus_rule": self.rule,
            "terminus_properties": self.chosen.properties,
            "acquisition_time": None if self.when is None else _iso(self.when),
            "time_source": self.time_source,
            "registration": self.reg_name,
            "registration_status": None if self.reg is None else self.reg.get("status"),
            "source_kind": kind,
            "distance_rule": self.distance_rule,
            "n_read": chunks.stats.n_read,
            "n_in_bbox": chunks.stats.n_in_bbox,
            "n_in_region": feeder.n_region,
            "src_crs": chunks.stats.crs,
            "crs_source": chunks.stats.crs_source,
            "beams_used": ",".join(feeder.beams_used) if kind == "atl06" else None,
            "beams_skipped": ",".join(feeder.beams_skipped) if kind == "atl06" else None,
            "granule_geoid": int(self.granule_geoid),
            "granule_tide": int(self.granule_tide),
            "chunk_size": int(self.chunk_size),
            "subsample": int(self.subsample),
            "provenance": records.provenance(self.inputs, self.params),
        }
        return rec, prof


def _profile_raster(source, terminus, fjord, seaward, output, registration, band, **kw) -> dict:
    """A gridded source (e.g. a 100 m TLS DEM) through the strip path, with ``band`` if any."""
    from . import steps

    if band is not None:
        if "band" not in inspect.signature(steps.run_profile).parameters:
            raise MelangeError("--band needs steps.run_profile(band=...), not available in this "
                               "version", source)
        kw["band"] = band
    return steps.run_profile(source, terminus, fjord, seaward, output, registration=registration,
                             **kw)


# --------------------------------------------------------------------------- time series
def find_scans(scans_dir: str | Path, pattern: str | None = None,
               exclude: tuple = ()) -> list[Path]:
    """Scan files in ``scans_dir``: ``pattern`` (glob) or LAS/LAZ/CSV/XYZ/HDF5 by suffix."""
    d = Path(scans_dir)
    if not d.is_dir():
        raise MelangeError("scans directory not found", d)
    pats = (pattern,) if pattern else TIMESERIES_PATTERNS
    skip = {Path(p).resolve() for p in exclude if p}
    found = sorted({f for pat in pats for f in d.glob(pat) if f.is_file()} - set(), key=str)
    found = [f for f in found if f.resolve() not in skip and not f.name.startswith(".")]
    if not found:
        raise MelangeError(f"no scan files ({', '.join(pats)}) in the directory", d)
    return found


def run_timeseries(
    scans_dir: str,
    terminus: str,
    fjord: str,
    seaward: tuple[float, float],
    output: str,
    plot: str | None = None,
    calving: str | None = None,
    pattern: str | None = None,
    geoid: str | None = None,
    geoid_height: float | None = None,
    tide: str | None = None,
    tide_height: float | None = None,
    mosaic: str | None = None,
    rock: str | None = None,
    src_crs: str | None = None,
    band: int | str | None = None,
    beams=None,
    use_granule_geoid: bool = False,
    use_granule_tide: bool = False,
    terminus_where: str | None = None,
    dx: float = 50.0,
    dz: float = 0.5,
    iceberg_max: float = ICEBERG_MAX_M,
    z0_within: float = POINT_Z0_WITHIN_M,
    z0_stat: str = POINT_Z0_STAT,
    min_count: int = 5,
    stat: str = "mean",
    min_samples: int = 30,
    rock_buffer: float = ROCK_BUFFER_M,
    chunk_size: int = DEFAULT_CHUNK,
    subsample: int = 1,
    overwrite: bool = False,
    progress=None,
) -> list[dict]:
    """Z0 of every scan in ``scans_dir``: one CSV row per scan (time order), optional figure.

    Each scan is registered in memory (:func:`run_register_points`, when a geoid/tide is given;
    without one the scans must hold heights above sea level) and profiled
    (:func:`run_profile_points`). A scan that fails gets a row with ``status`` "failed" and the
    reason; the series goes on. ``progress(i, n, name)`` is called before each scan.

    Returns
    -------
    list of dict
        Rows with :data:`TIMESERIES_COLUMNS` (times UTC ISO 8601, heights m), sorted by time.
    """
    import pandas as pd

    from .io.points import read_calving_periods
    from .io.vectors import read_lines, read_polygon
    from .steps import require_files

    require_files(terminus=terminus, fjord=fjord, geoid=geoid, tide=tide, mosaic=mosaic,
                  rock_segments=rock, calving=calving)
    records.check_output(output, overwrite)
    records.check_output(plot, overwrite)
    periods = read_calving_periods(calving) if calving else []
    read_polygon(fjord)  # bad geometry files fail before any scan
    read_lines(terminus, "terminus file")
    correct = any(v is not None for v in (geoid, geoid_height, tide, tide_height)) or \
        use_granule_geoid or use_granule_tide or mosaic is not None
    scans = find_scans(scans_dir, pattern, (output, plot, calving, geoid, tide, mosaic, rock))

    rows = []
    with tempfile.TemporaryDirectory(prefix="melange_ts_") as tmp:
        for i, scan in enumerate(scans):
            if progress:
                progress(i, len(scans), scan.name)
            rows.append(_timeseries_row(
                scan, Path(tmp), correct, terminus, fjord, seaward, terminus_where=terminus_where,
                geoid=geoid, geoid_height=geoid_height, tide=tide, tide_height=tide_height,
                mosaic=mosaic, rock=rock, src_crs=src_crs, band=band, beams=beams,
                use_granule_geoid=use_granule_geoid, use_granule_tide=use_granule_tide, dx=dx,
                dz=dz, iceberg_max=iceberg_max, z0_within=z0_within, z0_stat=z0_stat,
                min_count=min_count, stat=stat, min_samples=min_samples, rock_buffer=rock_buffer,
                chunk_size=chunk_size, subsample=subsample))
        if progress:
            progress(len(scans), len(scans), "")
    rows.sort(key=lambda r: (r["acquisition_time"] is None, r["acquisition_time"] or "", r["file"]))
    table = pd.DataFrame(rows, columns=list(TIMESERIES_COLUMNS))
    for col in ("n_points", "n_within", "n_read"):
        table[col] = table[col].astype("Int64")
    with records.atomic_path(output, overwrite) as tmp_csv:
        table.to_csv(tmp_csv, index=False)
    if plot:
        from .io.points import plot_z0_timeseries

        good = [r for r in rows if r["z0_m"] is not None and r["acquisition_time"]]
        times = np.array([pd.Timestamp(r["acquisition_time"]).timestamp() for r in good])
        z0 = np.array([r["z0_m"] for r in good], float)
        spread = np.array([r["z0_spread_m"] or 0.0 for r in good], float)
        flagged = np.array([r["status"] == "flagged" for r in good], bool)
        plot_z0_timeseries(times, z0, spread, flagged, plot, periods,
                           title=f"Z0 from {len(good)} of {len(rows)} scans in {Path(scans_dir).name}",
                           overwrite=overwrite)
    return rows


def _register_and_profile(source: str, kind: str, terminus, fjord, seaward, kw: dict,
                          prof_kw: dict) -> tuple[dict, dict]:
    """Register (no mosaic: offset 0) and profile a point source in a single pass over the file.

    The same records as :func:`run_register_points` then :func:`run_profile_points`: the
    profile's corrections (geoid grid, tide, time) are known before any point is read.
    """
    rr = _RegisterRun(source, kind, geoid=kw["geoid"], geoid_height=kw["geoid_height"],
                      tide=kw["tide"], tide_height=kw["tide_height"], time=None, mosaic=None,
                      rock=None, fjord=fjord, src_crs=kw["src_crs"], stat=kw["stat"],
                      min_samples=kw["min_samples"], rock_buffer=kw["rock_buffer"],
                      beams=kw["beams"], use_granule_geoid=kw["use_granule_geoid"],
                      use_granule_tide=kw["use_granule_tide"], chunk_size=kw["chunk_size"],
                      subsample=kw["subsample"])
    pr = _ProfileRun(source, kind, terminus, fjord, seaward, rr.corrections(), None,
                     src_crs=kw["src_crs"], beams=kw["beams"], use_granule_geoid=False,
                     use_granule_tide=False, chunk_size=kw["chunk_size"], time=None, **prof_kw)
    chunks = rr.chunks(_union_bounds(rr.box, pr.box))
    for c in chunks:
        rr.add(c)
        pr.add(c)
    reg = rr.record(chunks)
    prof, _ = pr.record(chunks)
    prof["registration_status"] = reg["status"]
    return reg, prof


def _timeseries_row(scan: Path, tmp: Path, correct: bool, terminus, fjord, seaward, **kw) -> dict:
    row = {k: None for k in TIMESERIES_COLUMNS}
    row["file"] = scan.name
    try:
        kind = detect_kind(scan)
        row["kind"] = kind
        try:
            when, source = _acquisition(str(scan), kind, None, kw["src_crs"], kw["beams"]) \
                if kind != "raster" else (None, None)
            if when is not None:
                row["acquisition_time"], row["time_source"] = _iso(when), source
        except MelangeError:
            pass
        prof_kw = {k: kw[k] for k in ("terminus_where", "dx", "dz", "iceberg_max", "z0_within",
                                      "z0_stat", "min_count", "subsample")}
        reg = None
        if kind == "raster":
            reg_path = None
            if correct:
                from .steps import run_register

                if kw["mosaic"] is None or kw["rock"] is None:
                    raise MelangeError("a gridded scan is registered as a strip: give --mosaic "
                                       "and --rock", scan)
                reg_path = str(tmp / f"{scan.stem}.reg.json")
                reg = run_register(str(scan), kw["mosaic"], kw["rock"], fjord, reg_path,
                                   geoid=kw["geoid"], geoid_height=kw["geoid_height"],
                                   tide=kw["tide"], tide_height=kw["tide_height"],
                                   stat=kw["stat"], min_samples=kw["min_samples"], overwrite=True,
                                   band=kw["band"])
            prof = _profile_raster(str(scan), terminus, fjord, seaward, None, reg_path, kw["band"],
                                   **prof_kw)
        elif correct and kw["mosaic"] is None:  # offset 0: register and profile in one pass
            reg, prof = _register_and_profile(str(scan), kind, terminus, fjord, seaward, kw, prof_kw)
        else:
            if correct:
                reg = run_register_points(
                    str(scan), None, geoid=kw["geoid"], geoid_height=kw["geoid_height"],
                    tide=kw["tide"], tide_height=kw["tide_height"], mosaic=kw["mosaic"],
                    rock=kw["rock"], fjord=fjord, src_crs=kw["src_crs"], stat=kw["stat"],
                    min_samples=kw["min_samples"], rock_buffer=kw["rock_buffer"], beams=kw["beams"],
                    use_granule_geoid=kw["use_granule_geoid"],
                    use_granule_tide=kw["use_granule_tide"], chunk_size=kw["chunk_size"],
                    subsample=kw["subsample"])
            prof = run_profile_points(
                str(scan), terminus, fjord, seaward, None, registration_record=reg,
                src_crs=kw["src_crs"], beams=kw["beams"], chunk_size=kw["chunk_size"],
                use_granule_geoid=kw["use_granule_geoid"] and reg is None,
                use_granule_tide=kw["use_granule_tide"] and reg is None, **prof_kw)
        if kind != "raster":
            row["n_read"] = prof.get("n_read")
        if reg is not None:
            row.update({k: reg.get(k) for k in ("offset_m", "registered", "geoid_m", "tide_m",
                                                "sea_level_ok")})
            row["acquisition_time"] = reg.get("acquisition_time") or row["acquisition_time"]
            row["time_source"] = reg.get("time_source") or row["time_source"]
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
