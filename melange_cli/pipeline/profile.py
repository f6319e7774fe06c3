"""The profile step for every source: distance × elevation density, mode profile Z(x) and Z0.

Every valid point of the source inside the fjord on the seaward side of the terminus gets its
exact distance to the terminus line (or, for an ATL06 beam, the along-track distance to where
the beam crosses it); heights above sea level come from the registration (offset, geoid, tide)
or, without one, are taken as they are. Then :class:`melange_cli.science.profile.ProfileAccumulator`:
icebergs above ``iceberg_max`` dropped, Z0 by the source's rule (paper §3.3 for gridded
surfaces: the max of Z(x) within 200 m; §1.1 for clouds: the mean of the points within 1 km).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, fields

import numpy as np

from ..config import ICEBERG_MAX_M
from ..errors import MelangeError
from ..io import records
from ..sources import Region, Source
from ..times import as_datetime, iso
from .corrections import Corrections

log = logging.getLogger("melange_cli")

DEM_RULE = ("max", 200.0)  # Z0 rule and window (m) of gridded surfaces, paper §3.3
POINT_RULE = ("mean", 1000.0)  # of point clouds and tracks, paper §1.1


@dataclass(frozen=True)
class ProfileOptions:
    """The profile step's settings: bins (m), iceberg cut-off (m), Z0 rule (None: the source's
    default, :data:`DEM_RULE` or :data:`POINT_RULE`), the mode estimate of each distance bin
    (:data:`melange_cli.science.profile.MODE_RULES`), terminus choice, time (UTC ISO 8601)."""

    terminus_where: str | None = None
    time: str | None = None
    dx: float = 50.0
    dz: float = 0.5
    iceberg_max: float = ICEBERG_MAX_M
    z0_within: float | None = None
    z0_stat: str | None = None
    min_count: int = 5
    mode: str = "kde"
    granule_geoid: bool = False
    granule_tide: bool = False

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def rule(self, source: Source) -> tuple[str, float]:
        stat, within = DEM_RULE if source.dem_like else POINT_RULE
        return self.z0_stat or stat, self.z0_within or within


def corrections_for(source: Source, reg: dict | None, registration: str | None,
                    opts: ProfileOptions) -> Corrections:
    """The corrections a profile applies: the registration record's, else the granule's (ATL06,
    when asked), else none (heights already above sea level); the time for choosing the line."""
    from .register import acquisition, check_granule_options

    check_granule_options(source, opts.granule_geoid, opts.granule_tide)
    if reg is not None:
        c = Corrections.from_record(reg, registration)
        for what, asked, held in (("geoid", opts.granule_geoid, c.granule_geoid),
                                  ("tide", opts.granule_tide, c.granule_tide)):
            if asked and not held:
                raise MelangeError(f"the {what} would be applied twice: the registration record "
                                   f"already holds a {what}; drop --granule-{what}", registration)
        if (c.granule_geoid or c.granule_tide) and source.kind != "atl06":
            raise MelangeError("registration record uses granule geoid/tide but the source is "
                               "not an ATL06 granule", registration)
        return c
    found = acquisition(source, opts.time) if opts.time else _quiet_time(source)
    when, time_source = found or (None, "unknown (give --time to choose a terminus line by date)")
    return Corrections(granule_geoid=opts.granule_geoid, granule_tide=opts.granule_tide, when=when,
                       time_source=time_source)


def _quiet_time(source: Source):
    try:
        return source.acquisition_time()
    except MelangeError:
        return None


class ProfilePass:
    """The profile step as a consumer of batches: set-up (terminus line for the acquisition time,
    seaward region, bins), :meth:`add` per batch, :meth:`finish` (the record and the Profile)."""

    def __init__(self, source: Source, terminus: str, fjord: str, seaward: tuple[float, float],
                 corrections: Corrections, opts: ProfileOptions, inputs: dict | None = None):
        from ..config import BOUNDS
        from ..io.vectors import read_lines, read_polygon
        from ..science.profile import (
            Bins,
            ProfileAccumulator,
            max_distance,
            seaward_region,
            segments_of,
            select_terminus,
        )
        from .corrections import require_files

        require_files(terminus=terminus, fjord=fjord)
        for key in ("dx", "dz", "iceberg_max"):
            BOUNDS[key].check(f"--{key.replace('_', '-')}", getattr(opts, key))
        self.z0_stat, self.z0_within = opts.rule(source)
        BOUNDS["z0_within"].check("--z0-within", self.z0_within)
        if self.z0_stat not in ("max", "mean"):
            raise MelangeError(f"unknown Z0 rule {self.z0_stat!r} (max or mean)")
        self.source, self.opts, self.corr = source, opts, corrections
        fjord_poly = read_polygon(fjord)
        lines = read_lines(terminus, "terminus file")
        try:
            self.chosen, self.rule = select_terminus(lines, fjord_poly, as_datetime(corrections.when),
                                                     opts.terminus_where)
            region, inside_line = seaward_region(fjord_poly, self.chosen.geometry, seaward)
        except MelangeError as exc:
            raise MelangeError(exc.message, exc.path or terminus) from None
        log.info("profile: terminus line by %s %s; seaward region %.2f km2", self.rule,
                 self.chosen.properties, region.area / 1e6)
        self.region, self.segs = Region(region), segments_of(inside_line)
        self.box = region.bounds
        why = source.outside_message(self.box, "the seaward part of the fjord")
        if why:
            raise MelangeError(why + ("" if source.dem_like else "; wrong CRS or wrong scan?"),
                               source.path)
        if source.kind == "atl06":
            b = self.box
            dmax = float(np.hypot(b[2] - b[0], b[3] - b[1])) * 1.05 + 1.0
            self.distance_rule = "along-track distance to the terminus crossing (ATL06 x_atc)"
        else:
            dmax = max_distance(region, self.segs)
            self.distance_rule = "exact distance to the terminus polyline"
        try:
            self.acc = ProfileAccumulator(Bins(opts.dx, opts.dz), dmax, self.z0_within,
                                          opts.iceberg_max)
        except MelangeError as exc:
            raise MelangeError(exc.message, source.path) from None
        self.inputs = inputs or {"source": source.path, "terminus": terminus, "fjord": fjord}
        self.seaward = seaward
        self.n_region = 0
        self.beams_used: list[str] = []
        self.beams_skipped: list[str] = []

    def add(self, b) -> None:
        from ..science.points import along_track_distance, track_crossings
        from ..science.profile import distance_to_polyline

        if b.beam is not None:
            crossings = track_crossings(b.beam.track_x, b.beam.track_y, b.beam.track_s, self.segs)
            if crossings.size == 0:
                self.beams_skipped.append(b.beam.name)
                return
            self.beams_used.append(b.beam.name)
        inside = b.inside(self.region)
        if not inside.any():
            return
        if not inside.all():
            b = b.take(inside)
        try:
            z = self.corr.apply(b)
        except MelangeError as exc:
            raise MelangeError(exc.message, exc.path or self.source.path) from None
        d = (along_track_distance(b.s, crossings) if b.beam is not None
             else distance_to_polyline(b.x, b.y, self.segs))
        self.n_region += b.size
        self.acc.add(d, z)

    def finish(self):
        """(record dict, Profile) once every batch is in; MelangeError naming the source."""
        src, opts, corr = self.source, self.opts, self.corr
        read = src.read_summary()
        if src.kind == "atl06" and not self.beams_used:
            names = ", ".join(b["beam"] for b in read.get("beams") or []) or "none"
            raise MelangeError("no beam of the track crosses the terminus line inside the fjord "
                               f"(beams read: {names})", src.path)
        if self.n_region == 0:
            if src.dem_like:
                raise MelangeError("no valid pixels on the seaward side of the terminus", src.path)
            raise MelangeError(
                f"no point on the seaward side of the terminus inside the fjord "
                f"({read['n_read']} read, {read['n_in_bbox']} in the region's box): "
                "the cloud misses the fjord", src.path)
        try:
            prof = self.acc.finish(self.z0_stat, opts.min_count, mode=opts.mode)
        except MelangeError as exc:
            msg = exc.message
            if corr.geo is None and not corr.granule_geoid and "lie above" in msg:
                msg += ("; or are the heights ellipsoidal? give --registration (geoid, tide)"
                        + (" or --granule-geoid" if src.kind == "atl06" else ""))
            raise MelangeError(msg, exc.path or src.path) from None
        log.info("profile: %d valid %s seaward, %d binned (%g m x %g m), %d in the Z0 window; "
                 "Z0 = %.2f +- %.2f m (%s within %g m)", self.n_region,
                 "pixels" if src.dem_like else "points", prof.n_points, opts.dx, opts.dz,
                 prof.n_within, prof.z0_m, prof.z0_spread_m, self.z0_stat, self.z0_within)
        rec = {
            "z0_m": prof.z0_m,
            "z0_spread_m": prof.z0_spread_m,
            "n_points": prof.n_points,
            "n_within": prof.n_within,
            "z0_rule": self.z0_stat,
            "mode_rule": prof.mode_rule,
            "z0_within_m": self.z0_within,
            "dx_m": opts.dx,
            "dz_m": opts.dz,
            "iceberg_max_m": opts.iceberg_max,
            "z0_by_bins": prof.z0_by_bins,
            "terminus_rule": self.rule,
            "terminus_properties": self.chosen.properties,
            "acquisition_time": None if corr.when is None else iso(corr.when),
            "time_source": corr.time_source,
            "registration": corr.name,
            "registration_status": corr.status,
            "source_kind": src.kind,
            "distance_rule": self.distance_rule,
            "n_in_region": self.n_region,
            **{k: v for k, v in read.items() if k != "beams"},
            "beams_used": ",".join(self.beams_used) if src.kind == "atl06" else None,
            "beams_skipped": ",".join(self.beams_skipped) if src.kind == "atl06" else None,
            "granule_geoid": int(corr.granule_geoid),
            "granule_tide": int(corr.granule_tide),
            "provenance": records.provenance(
                self.inputs, {"seaward": list(self.seaward), **opts.as_dict(),
                              "z0_stat": self.z0_stat, "z0_within": self.z0_within,
                              **src.options.as_dict()}),
        }
        return rec, prof


