"""The register step for every source: offset to a mosaic on stable rock, geoid, tide, sea level.

Offset = mosaic − source on the rock segments (paper §3.3): for a raster, bilinear samples of
both every pixel along the segments, read before the pass; for a cloud, the points within
``rock_buffer`` of a segment, collected during the pass. Without a mosaic the offset is 0 and
the record says "not registered". Then every valid point in the fjord is corrected (source +
offset − N − tide) into the sea-level histogram (the most common corrected elevation must not
lie below sea level) and, for a raster, optionally into a corrected DEM.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, fields

import numpy as np

from ..errors import MelangeError
from ..geo import boxes_overlap, union_bounds
from ..io import records
from ..sources import Region, Source
from ..times import iso, parse_time
from .corrections import Corrections, geoid_grid, grid_to_record, require_files, tide_at_time

log = logging.getLogger("melange_cli")

ROCK_BUFFER_M = 10.0


@dataclass(frozen=True)
class RegisterOptions:
    """The register step's inputs and settings (paths, heights m, time UTC ISO 8601).

    Exactly one geoid (grid file, constant or, for ATL06, the granule's) and one tide (CSV,
    constant or granule). ``mosaic`` and ``rock`` together or neither.
    """

    mosaic: str | None = None
    rock: str | None = None
    fjord: str | None = None
    geoid: str | None = None
    geoid_height: float | None = None
    granule_geoid: bool = False
    tide: str | None = None
    tide_height: float | None = None
    granule_tide: bool = False
    time: str | None = None
    stat: str = "mean"
    min_samples: int = 30
    rock_buffer: float = ROCK_BUFFER_M

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _one_correction(what: str, grid, height, granule: bool) -> None:
    """Exactly one source for the geoid (or the tide): file, constant or granule, never two."""
    given = [n for n, v in ((f"--{what}", grid), (f"--{what}-height", height),
                            (f"--granule-{what}", granule or None)) if v is not None]
    if len(given) > 1:
        raise MelangeError(f"the {what} would be applied twice: give only one of {', '.join(given)}")
    if not given:
        raise MelangeError(f"give a {what}: --{what} FILE, --{what}-height M or --granule-{what} (ATL06)")


def check_granule_options(source: Source, granule_geoid: bool, granule_tide: bool) -> None:
    if (granule_geoid or granule_tide) and source.kind != "atl06":
        raise MelangeError("--granule-geoid/--granule-tide apply to ATL06 granules only", source.path)


def acquisition(source: Source, time: str | None) -> tuple[float, str] | None:
    """(POSIX s, where from): ``--time``, else the source's own (file, metadata, name)."""
    if time:
        return parse_time(time), "option --time"
    return source.acquisition_time()


class MosaicWindows:
    """The mosaic around the rock lines, read tile by tile where samples fall (never the tile
    file, nor a long line's whole bounding box)."""

    def __init__(self, mosaic: str, lines: list):
        from ..io.rasters import TiledSampler, open_raster, raster_bounds

        self._opened = open_raster(mosaic, "mosaic")
        src = self._opened.__enter__()
        if not any(boxes_overlap(raster_bounds(src), g.bounds) for g in lines):
            self.close()
            raise MelangeError("mosaic does not overlap any rock segment", mosaic)
        self.sampler = TiledSampler(src)

    def sample(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return self.sampler.sample(np.asarray(x, float), np.asarray(y, float))

    def close(self) -> None:
        if self._opened is not None:
            self._opened.__exit__(None, None, None)
            self._opened = None


class Registration:
    """The register step as a consumer of batches: set-up (inputs checked, time, tide, rock
    offset when the source can be sampled, geoid grid), :meth:`add` per batch, :meth:`record`.

    ``box`` and ``clip`` say which points the step needs; ``offset_known`` whether the offset
    is fixed before the pass (then a profile can share the pass).
    """

    def __init__(self, source: Source, opts: RegisterOptions):
        from ..io.vectors import read_lines, read_polygon
        from ..science.points import RunningStats, ShiftableHistogram
        from ..science.profile import segments_of

        require_files(mosaic=opts.mosaic, rock_segments=opts.rock, fjord=opts.fjord,
                      geoid=opts.geoid, tide=opts.tide)
        check_granule_options(source, opts.granule_geoid, opts.granule_tide)
        _one_correction("geoid", opts.geoid, opts.geoid_height, opts.granule_geoid)
        _one_correction("tide", opts.tide, opts.tide_height, opts.granule_tide)
        if (opts.mosaic is None) != (opts.rock is None):
            raise MelangeError("give --mosaic and --rock together (or neither: offset 0, not "
                               "registered)")
        if opts.stat not in ("mean", "median"):
            raise MelangeError(f"unknown statistic {opts.stat!r} (mean or median)")
        self.source, self.opts = source, opts
        found = acquisition(source, opts.time)
        if found is None:
            raise MelangeError("no acquisition time in the file or its name; give --time", source.path)
        self.when, self.time_source = found
        if opts.granule_tide:
            self.tide_m, self.tide_source = 0.0, "granule geophysical/tide_ocean (per segment)"
        else:
            self.tide_m, self.tide_source = tide_at_time(opts.tide, opts.tide_height, self.when)

        self.fjord = Region(read_polygon(opts.fjord)) if opts.fjord else None
        feats = read_lines(opts.rock, "rock segments file") if opts.rock else []
        self.lines = [f.geometry for f in feats]
        self.seg_ids = [str(f.properties.get("id") or f.properties.get("name") or f"segment{i + 1}")
                        for i, f in enumerate(feats)]
        sb = source.bounds()
        if sb is not None and self.fjord is not None and not boxes_overlap(sb, self.fjord.bounds):
            raise MelangeError(f"{source.noun} does not overlap the fjord polygon", source.path)
        self.offset = None  # from the rock before the pass, else after it
        self.rock_in_pass = bool(self.lines) and not source.samples_rock
        if self.lines:
            if sb is not None and not any(boxes_overlap(sb, g.bounds) for g in self.lines):
                raise MelangeError(f"{source.noun} does not overlap any rock segment", source.path)
            self.mosaic = MosaicWindows(opts.mosaic, self.lines)
            if source.samples_rock:
                try:
                    self.offset = self._offset(*self._sample_rock())
                finally:
                    self.mosaic.close()
            else:
                self.lines_segs = [segments_of(g) for g in self.lines]
                self.zs, self.zm, self.zi = [], [], []
        rock_box = (union_bounds(*[g.buffer(opts.rock_buffer).bounds for g in self.lines])
                    if self.rock_in_pass else None)
        if self.fjord is not None:
            area = self.fjord.bounds
            if self.rock_in_pass:
                why = source.outside_message(union_bounds(area, rock_box),
                                             "the fjord polygon or the rock segments")
                if why:
                    raise MelangeError(why + "; wrong CRS or wrong scan?", source.path)
        else:
            area = sb if sb is not None else _bounds_by_reading(source)
        self.box = union_bounds(area, rock_box)
        # rock points lie outside the fjord: a cloud that registers in the pass reads them too
        self.clip = None if self.rock_in_pass else self.fjord
        if opts.granule_geoid:
            self.geo, _ = geoid_grid(area, None, 0.0)
            self.geoid_source = "granule dem/geoid_h (per segment); geoid_grid holds 0"
        else:
            self.geo, self.geoid_source = geoid_grid(area, opts.geoid, opts.geoid_height)
        self.dem = None  # a CogBlockWriter, set by the caller to write the corrected DEM
        self.hist, self.n_stats, self.t_stats = ShiftableHistogram(), RunningStats(), RunningStats()

    @property
    def offset_known(self) -> bool:
        return not self.rock_in_pass

    def _sample_rock(self):
        from ..science.register import sample_points

        x, y, idx = sample_points(self.lines, self.source.pixel_m)
        zs, zm = np.full(x.size, np.nan), np.full(x.size, np.nan)
        for i in range(len(self.lines)):  # one small window per segment, never the whole file
            on = idx == i
            zs[on] = self.source.sample(x[on], y[on])
            zm[on] = self.mosaic.sample(x[on], y[on])
        return zs, zm, idx

    def _offset(self, zs, zm, zi):
        from ..science.register import estimate_offset

        try:
            off = estimate_offset(zs, zm, zi, self.seg_ids, stat=self.opts.stat,
                                  min_samples=self.opts.min_samples)
        except MelangeError as exc:
            raise MelangeError(exc.message, self.source.path) from None
        log.info("register: offset mosaic - %s = %.3f m (%s of %d samples on %d rock segments, "
                 "std %.2f m)", self.source.noun, off.offset_m, self.opts.stat, off.n_samples,
                 len(off.segments), off.offset_std_m)
        return off

    def corrections(self) -> Corrections:
        """What a profile in the same pass applies (the offset must be known already)."""
        return Corrections(self.offset.offset_m if self.offset else 0.0, self.tide_m, self.geo,
                           self.opts.granule_geoid, self.opts.granule_tide, self.when,
                           self.time_source, None, "registration")

    def add(self, b) -> None:
        from ..science.points import nearest_segment

        known = self.offset.offset_m if self.offset else 0.0
        if self.dem is not None:
            v = b.block.values.astype(np.float64)
            self.dem.write(b.block, v + known - b.geoid_lattice(self.geo) - self.tide_m)
        inside = b.inside(self.fjord) if self.fjord is not None else np.ones(b.size, bool)
        n = b.geoid if self.opts.granule_geoid else None
        tide = b.tide if self.opts.granule_tide else self.tide_m
        if self.opts.granule_geoid:  # segments without a granule geoid/tide cannot be corrected
            inside &= np.isfinite(n)
        if self.opts.granule_tide:
            inside &= np.isfinite(tide)
        if inside.any():
            f = b.take(inside) if not inside.all() else b
            nf = f.geoid if self.opts.granule_geoid else f.geoid_at(self.geo)
            if not np.isfinite(nf).all():
                raise MelangeError("the geoid does not cover all points in the fjord",
                                   self.opts.geoid or self.source.path)
            tf = f.tide if self.opts.granule_tide else self.tide_m
            self.n_stats.add(nf)
            if self.opts.granule_tide:
                self.t_stats.add(tf)
            self.hist.add(f.z + known - nf - tf)
        if self.rock_in_pass:
            k = nearest_segment(b.x, b.y, self.lines_segs, self.opts.rock_buffer)
            for i in np.unique(k[k >= 0]):
                on = k == i
                self.zs.append(b.z[on])
                self.zm.append(self.mosaic.sample(b.x[on], b.y[on]))
                self.zi.append(np.full(int(on.sum()), i))

    def record(self) -> dict:
        """The registration record once every batch is in; MelangeError naming the source."""
        src, opts = self.source, self.opts
        unit = "pixels" if src.dem_like else "points"
        read = src.read_summary()
        if self.n_stats.n == 0:
            if src.dem_like:
                raise MelangeError(f"{src.noun} has no valid pixels inside the fjord (all nodata)",
                                   src.path)
            where = "inside the fjord polygon" if self.fjord is not None else "in the file"
            raise MelangeError(f"no valid point {where} ({read['n_read']} read, "
                               f"{read['n_in_bbox']} in its bounding box)", src.path)
        if self.rock_in_pass:
            if not self.zs:
                raise MelangeError(f"no point lies within {opts.rock_buffer:g} m of a rock segment",
                                   src.path)
            self.mosaic.close()
            self.offset = self._offset(np.concatenate(self.zs), np.concatenate(self.zm),
                                       np.concatenate(self.zi))
        check = self.hist.check(self.offset.offset_m if self.rock_in_pass else 0.0)
        log.info("register: %d fjord %s corrected (geoid %.2f..%.2f m); sea-level peak %.2f m (%s)",
                 self.n_stats.n, unit, self.n_stats.lo, self.n_stats.hi, check.peak_m,
                 "ok" if check.ok else "flagged")
        if self.offset is not None:
            offset = self.offset.as_dict()
            segments = [asdict(s) for s in self.offset.segments]
            offset.pop("segments")
            offset_source = ("mosaic − source, bilinear samples every pixel along the rock segments"
                             if src.samples_rock else
                             f"mosaic − points within {opts.rock_buffer:g} m of the rock segments")
            offset_source += f" ({opts.stat})"
        else:
            offset = {"offset_m": 0.0, "offset_std_m": None, "offset_nmad_m": None,
                      "n_samples": 0, "stat": None}
            segments, offset_source = [], "not registered (no mosaic): offset 0 m"
        return {
            **src.identity(),
            "registered": self.offset is not None,
            "offset_source": offset_source,
            **offset,
            "segments": segments,
            "geoid_m": self.n_stats.mean,
            "geoid_min_m": self.n_stats.lo,
            "geoid_max_m": self.n_stats.hi,
            "geoid_source": self.geoid_source,
            "tide_m": self.t_stats.mean if opts.granule_tide else self.tide_m,
            "tide_source": self.tide_source,
            "granule_geoid": opts.granule_geoid,
            "granule_tide": opts.granule_tide,
            "acquisition_time": iso(self.when),
            "time_source": self.time_source,
            "sea_level_peak_m": check.peak_m,
            "sea_level_bin_m": check.bin_m,
            "sea_level_ok": check.ok,
            "status": "ok" if check.ok else "flagged",
            "reason": None if check.ok else (
                f"most common corrected fjord elevation {check.peak_m:.2f} m is below sea level"),
            f"n_fjord_{unit}": self.n_stats.n,
            "n_fjord_pixels": self.n_stats.n,
            **read,
            "rock_buffer_m": None if src.samples_rock or not self.lines else opts.rock_buffer,
            "geoid_grid": grid_to_record(self.geo),
            "corrected_dem": None,
            "provenance": records.provenance(
                {"source": src.path, "mosaic": opts.mosaic, "rock": opts.rock, "fjord": opts.fjord,
                 "geoid": opts.geoid, "tide": opts.tide},
                {**{k: v for k, v in opts.as_dict().items()
                    if k not in ("mosaic", "rock", "fjord", "geoid", "tide")},
                 **src.options.as_dict()}),
        }


def _bounds_by_reading(source: Source):
    lo, hi = np.array([np.inf, np.inf]), np.array([-np.inf, -np.inf])
    for b in source.batches(None):
        if b.size:
            lo = np.minimum(lo, [b.x.min(), b.y.min()])
            hi = np.maximum(hi, [b.x.max(), b.y.max()])
    if not np.isfinite(lo).all():
        raise MelangeError("the file holds no valid points", source.path)
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])
