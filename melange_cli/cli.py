"""The ``melange`` command line: one thin command per pipeline step.

Heavy imports happen inside the commands so that ``melange --help``, ``thickness`` and ``force``
start instantly.
"""

from __future__ import annotations

import logging
import sys

import click

from .cli_points import point_source_options, timeseries
from .cli_simulate import simulate
from .cli_synth import synth
from .errors import MelangeError
from .options import (
    STDOUT,
    bound_help,
    bounded,
    density_opts,
    json_opt,
    mode_opt,
    output_opt,
    overwrite_opt,
    phi0_opts,
    point_callback,
    ranged,
    z0_error_opt,
)

log = logging.getLogger("melange_cli")


VERBOSE_HELP = "More log output: what each step does (repeatable: -vv debug and tracebacks)."


def _set_log_level(obj: dict) -> None:
    level = logging.WARNING - 10 * obj.get("verbose", 0) + 10 * obj.get("quiet", 0)
    logging.getLogger().setLevel(max(level, logging.DEBUG))


def _count_after_subcommand(ctx, param, value: int) -> None:
    """-v / -q given after the subcommand count like those before it."""
    if value and not ctx.resilient_parsing:
        obj = ctx.find_root().ensure_object(dict)
        obj[param.name] = obj.get(param.name, 0) + value
        _set_log_level(obj)


class MelangeGroup(click.Group):
    """Turns MelangeError (and unexpected errors) into one-line messages with exit code 1, and
    gives every command the group's -v/-q, so they work after the subcommand too."""

    def add_command(self, cmd: click.Command, name: str | None = None) -> None:
        if not any(p.name in ("verbose", "quiet") for p in cmd.params):
            opts = dict(count=True, expose_value=False, callback=_count_after_subcommand)
            cmd.params += [
                click.Option(["-v", "--verbose"], help=VERBOSE_HELP, **opts),
                click.Option(["-q", "--quiet"], help="Less log output (errors only).", **opts),
            ]
        super().add_command(cmd, name)

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except MelangeError as exc:
            raise click.ClickException(str(exc)) from None
        except (click.ClickException, click.exceptions.Exit, click.exceptions.Abort):
            raise
        except KeyboardInterrupt:
            raise click.ClickException("interrupted; no output was written") from None
        except Exception as exc:
            if ctx.obj and ctx.obj.get("verbose", 0) > 1:
                raise
            msg = str(exc).splitlines()[0] if str(exc) else ""
            raise click.ClickException(
                f"unexpected error ({type(exc).__name__}: {msg}); run with -vv for details"
            ) from None


def _emit(record: dict, as_json: bool, keys: tuple[str, ...] | None = None) -> None:
    from .io.records import dumps

    if as_json:
        click.echo(dumps({k: record[k] for k in keys} if keys else record))


def _print_version(ctx, param, value) -> None:
    if not value or ctx.resilient_parsing:
        return
    from .versions import library_versions, package_version

    click.echo(f"melange {package_version()}")
    click.echo(", ".join(f"{k} {v}" for k, v in library_versions().items() if v))
    ctx.exit()


@click.group(cls=MelangeGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--version", is_flag=True, expose_value=False, is_eager=True, callback=_print_version,
              help="Show the version of melange and of the libraries it runs on, and exit.")
@click.option("-v", "--verbose", count=True, help=VERBOSE_HELP)
@click.option("-q", "--quiet", count=True, help="Less log output.")
@click.pass_context
def cli(ctx, verbose, quiet):
    """Ice melange freeboard, thickness and buttressing force from DEM strips, laser scans and
    ICESat-2 tracks, and a discrete element model of melange (`simulate`).

    \b
    The pipeline (coordinates EPSG:3413 m, heights m, forces per width N/m, times UTC):
      register   strip vs mosaic on bedrock segments + geoid + tide -> REG.json
      profile    distance x elevation density, mode profile Z(x), Z0 -> PROFILE.nc
      thickness  H0 = Z0 / (1 - rho_i/rho_w) with bounds             -> THICK.json
      force      F/W = 1/2 rho_i (1 - rho_i/rho_w) g phi0 H0^2       -> FORCE.json
    Batches: `catalog` (a folder of strips -> one CSV row each), `summarize` (catalogs by
    terminus state), `check-config`, `timeseries` (a year of scans -> Z0 against time).
    Also `simulate` (3-D DEM of cubic icebergs), `synth` (sample scenes with ground truth) and
    `report` (a folder of records -> one CSV row).

    \b
    Example (the bundled sample scene, see `make demo`):
      melange register STRIP.tif --mosaic MOSAIC.tif --rock rock.geojson \\
          --fjord fjord.geojson --geoid geoid.tif --tide tide.csv -o reg.json
      melange profile STRIP.tif --registration reg.json --terminus terminus.geojson \\
          --fjord fjord.geojson --seaward 312000,-2579000 -o profile.nc --plot profile.png
      melange thickness profile.nc -o thick.json
      melange force thick.json --json
    """
    ctx.ensure_object(dict)
    ctx.obj["verbose"], ctx.obj["quiet"] = verbose, quiet
    logging.basicConfig(format="%(levelname)s %(message)s")
    _set_log_level(ctx.obj)


# --------------------------------------------------------------------------- register
@cli.command()
@click.argument("strip", type=click.Path(dir_okay=False))
@click.option("--mosaic", type=click.Path(dir_okay=False),
              help="Reference mosaic DEM (ellipsoidal heights, m), e.g. an ArcticDEM mosaic tile. "
                   "Required for a strip; optional for a point cloud (offset 0, 'not registered').")
@click.option("--rock", type=click.Path(dir_okay=False),
              help="Line segments on stable bedrock (GeoJSON/GeoPackage/shapefile, any CRS).")
@click.option("--fjord", type=click.Path(dir_okay=False),
              help="Fjord polygon (vector file, any CRS); required for a strip.")
@click.option("--geoid", type=click.Path(dir_okay=False),
              help="Geoid grid N (m; GeoTIFF or netCDF, any CRS, sampled bilinearly).")
@click.option("--geoid-height", type=float, metavar="M", callback=bounded("geoid"),
              help=f"Constant geoid height N (m; {bound_help('geoid')}).")
@click.option("--tide", type=click.Path(dir_okay=False),
              help="Tide CSV with columns time (UTC ISO 8601), tide_m (m); interpolated linearly.")
@click.option("--tide-height", type=float, metavar="M", callback=bounded("tide"),
              help=f"Constant tide (m; {bound_help('tide')}).")
@click.option("--time", "time_", metavar="ISO8601",
              help="Acquisition time (UTC) [default: the date in the SETSM name, 12:00 UTC].")
@click.option("--stat", type=click.Choice(["mean", "median"]), default="mean", show_default=True,
              help="Statistic of mosaic − strip along the segments.")
@click.option("--min-samples", type=click.IntRange(1), default=30, show_default=True,
              help="Fewest valid samples a segment needs to count.")
@click.option("--write-dem", type=click.Path(dir_okay=False),
              help="Also write the corrected DEM (m above sea level) over the fjord window, as a "
                   "Cloud-Optimized GeoTIFF (float32, 512 px tiles, overviews).")
@point_source_options
@output_opt("JSON")
@overwrite_opt
@json_opt
def register(strip, mosaic, rock, fjord, geoid, geoid_height, tide, tide_height, time_, stat,
             min_samples, write_dem, src_crs, band, beams, use_granule_geoid, use_granule_tide,
             chunk_size, output, overwrite, as_json):
    """Register STRIP vertically to a mosaic on bedrock, then geoid, tide and a sea-level check.

    STRIP is a DEM strip (GeoTIFF) or a point cloud (LAS/LAZ, CSV/XYZ x,y,z[,time], ATL06 HDF5);
    a point cloud without --mosaic gets offset 0 and is recorded as not registered.

    Offset = mosaic − strip (m), the mean (or median) of bilinear samples every strip pixel along
    the rock segments; its std, NMAD, sample count and per-segment values are recorded. The
    corrected elevation is strip + offset − N(x, y) − tide(t). The most common corrected
    elevation in the fjord (0.25 m histogram) must not be below sea level, else the strip is
    flagged (status "flagged"). Only windows around the segments and the fjord are read.

    \b
    JSON keys: offset_m, offset_std_m, offset_nmad_m, n_samples, segments, geoid_m, tide_m,
    acquisition_time, sea_level_peak_m, sea_level_ok, status, geoid_grid (coarse N for later
    steps), provenance.

    \b
    Example:
      melange register SETSM_..._2m_lsf_seg1_dem.tif --mosaic mosaic_10m.tif \\
          --rock rock_segments.geojson --fjord fjord.geojson --geoid EGM2008.tif \\
          --tide tide.csv -o reg.json
    """
    from .pipeline.register import RegisterOptions
    from .pipeline.run import run_register
    from .sources import SourceOptions

    output, to_stdout = (None, True) if output == STDOUT else (output, False)
    if output is None and not as_json and not to_stdout:
        raise click.UsageError("give -o REG.json and/or --json")
    opts = RegisterOptions(mosaic=mosaic, rock=rock, fjord=fjord, geoid=geoid,
                           geoid_height=geoid_height, granule_geoid=use_granule_geoid, tide=tide,
                           tide_height=tide_height, granule_tide=use_granule_tide, time=time_,
                           stat=stat, min_samples=min_samples)
    rec = run_register(strip, opts, output, SourceOptions(src_crs=src_crs, band=band, beams=beams,
                                                          chunk_size=chunk_size),
                       write_dem=write_dem, overwrite=overwrite)
    _emit(rec if to_stdout else {k: v for k, v in rec.items() if k not in ("geoid_grid", "provenance")},
          as_json or to_stdout)


# --------------------------------------------------------------------------- profile
@cli.command()
@click.argument("source", type=click.Path(dir_okay=False))
@click.option("--registration", type=click.Path(dir_okay=False),
              help="REG.json from `register`: applies offset, geoid and tide. Without it SOURCE "
                   "must already hold heights above sea level (e.g. from --write-dem).")
@click.option("--terminus", required=True, type=click.Path(dir_okay=False),
              help="Terminus line(s) (vector file, any CRS); with many lines (e.g. MEaSUREs) the "
                   "one crossing the fjord dated nearest the acquisition is used.")
@click.option("--terminus-where", metavar="FIELD=VALUE",
              help="Pick the terminus line by attribute instead of by date.")
@click.option("--fjord", required=True, type=click.Path(dir_okay=False), help="Fjord polygon.")
@click.option("--seaward", required=True, callback=point_callback, metavar="X,Y",
              help="A point in the melange (EPSG:3413 m) telling which side is seaward.")
@click.option("--time", "time_", metavar="ISO8601",
              help="Acquisition time if there is no registration record.")
@click.option("--dx", type=float, default=50.0, show_default=True, callback=bounded("dx"),
              help=f"Distance bin width (m; {bound_help('dx')}).")
@click.option("--dz", type=float, default=0.5, show_default=True, callback=bounded("dz"),
              help=f"Elevation bin width (m; {bound_help('dz')}).")
@click.option("--iceberg-max", type=float, default=30.0, show_default=True,
              callback=bounded("iceberg_max"),
              help=f"Elevations above this (m) are icebergs and dropped ({bound_help('iceberg_max')}).")
@click.option("--z0-within", type=float, default=None, callback=bounded("z0_within"),
              help="Z0 uses the profile (or points) within this distance of the terminus (m) "
                   f"[default: 200 for rasters, 1000 for point clouds; {bound_help('z0_within')}].")
@click.option("--z0-stat", type=click.Choice(["max", "mean"]), default=None,
              help="max: max of Z(x) within --z0-within; mean: mean of all points within it "
                   "[default: max for rasters (paper §3.3), mean for point clouds (§1.1)].")
@click.option("--min-count", type=click.IntRange(1), default=5, show_default=True,
              help="Fewest pixels a distance bin needs to have a mode.")
@mode_opt
@click.option("--subsample", type=click.IntRange(1), default=1, show_default=True,
              help="Use every n-th pixel in each direction (faster, for large strips).")
@click.option("--plot", type=click.Path(dir_okay=False),
              help="Draw the density map with the mode profile (PNG/PDF/SVG).")
@point_source_options
@output_opt("netCDF")
@overwrite_opt
@json_opt
def profile(source, registration, terminus, terminus_where, fjord, seaward, time_, dx, dz,
            iceberg_max, z0_within, z0_stat, min_count, mode, subsample, plot, src_crs, band, beams,
            use_granule_geoid, use_granule_tide, chunk_size, output, overwrite, as_json):
    """Melange elevation profile against distance from the terminus, and Z0.

    SOURCE is a DEM strip or gridded DEM (GeoTIFF; --band for a min/max/mean TLS grid) or a point
    cloud (LAS/LAZ, CSV/XYZ, ATL06 HDF5: along-track distance to the terminus crossing), read in
    chunks so memory stays flat.

    Every valid pixel of SOURCE inside the fjord on the seaward side of the terminus gets its
    distance to the terminus line (EPSG:3413 m); pixels above --iceberg-max are dropped; a 2-D
    histogram (distance × elevation) gives in each distance bin the most common elevation, the
    profile Z(x). Z0 (m) follows --z0-stat; its spread is the standard deviation of Z0 over
    bin widths {dx/2, dx, 2dx} × {dz/2, dz, 2dz}.

    \b
    netCDF: density(distance, elevation), mode_profile(distance), count(distance); attributes
    z0_m, z0_spread_m, n_points, provenance. --json prints z0_m, z0_spread_m, n_points.

    \b
    Example:
      melange profile STRIP.tif --registration reg.json --terminus termini.shp \\
          --fjord fjord.geojson --seaward 312000,-2579000 -o profile.nc --plot profile.png
    """
    from .pipeline.profile import ProfileOptions
    from .pipeline.run import run_profile
    from .sources import SourceOptions

    if output is None and not as_json:
        raise click.UsageError("give -o PROFILE.nc and/or --json")
    opts = ProfileOptions(terminus_where=terminus_where, time=time_, dx=dx, dz=dz,
                          iceberg_max=iceberg_max, z0_within=z0_within, z0_stat=z0_stat,
                          min_count=min_count, mode=mode, granule_geoid=use_granule_geoid,
                          granule_tide=use_granule_tide)
    rec = run_profile(source, terminus, fjord, seaward, output, opts, registration,
                      SourceOptions(src_crs=src_crs, band=band, beams=beams, chunk_size=chunk_size,
                                    subsample=subsample), plot=plot, overwrite=overwrite)
    _emit(rec, as_json, ("z0_m", "z0_spread_m", "n_points"))


# --------------------------------------------------------------------------- thickness & force
def _densities(rho_i, rho_i_range, rho_w, rho_w_range):
    from .config import RHO_I, RHO_W

    return ranged(rho_i, rho_i_range, RHO_I), ranged(rho_w, rho_w_range, RHO_W)


@cli.command()
@click.argument("profile_nc", metavar="[PROFILE.nc]", required=False,
                type=click.Path(dir_okay=False))
@click.option("--z0", type=float, metavar="M", callback=bounded("z0"),
              help=f"Freeboard Z0 (m) instead of PROFILE.nc ({bound_help('z0')}).")
@z0_error_opt
@density_opts
@output_opt("JSON")
@overwrite_opt
@json_opt
def thickness(profile_nc, z0, z0_error, rho_i, rho_i_range, rho_w, rho_w_range, output,
              overwrite, as_json):
    """Melange thickness at the terminus, H0 = Z0 / (1 − ρi/ρw) (m), hydrostatic equilibrium.

    Bounds are worst cases over Z0 ± --z0-error (low end clipped at 0) and the density ranges.
    JSON keys: z0_m, h0_m, h0_low_m, h0_high_m (m), z0_error_m, rho_i, rho_w.

    \b
    Examples:
      melange thickness profile.nc -o thick.json
      melange thickness --z0 6.887 --json       # H0 = 60.0 (+21.1, −22.3) m
    """
    from .config import RHO_I, RHO_W, Z0_ERROR_M
    from .pipeline.force import PhysicsOptions, run_thickness

    ri, rw = _densities(rho_i, rho_i_range, rho_w, rho_w_range)
    output, to_stdout = (None, True) if output == STDOUT else (output, False)
    opts = PhysicsOptions(Z0_ERROR_M if z0_error is None else z0_error, ri or RHO_I, rw or RHO_W)
    rec = run_thickness(profile_nc, z0, output, opts, overwrite)
    _emit(rec, output is None or as_json, None if to_stdout else ("z0_m", "h0_m", "h0_low_m", "h0_high_m"))


@cli.command()
@click.argument("thick_json", metavar="[THICK.json]", required=False,
                type=click.Path(dir_okay=False))
@click.option("--h0", type=float, metavar="M", callback=bounded("h0"),
              help=f"Thickness H0 (m) instead of THICK.json ({bound_help('h0')}).")
@click.option("--z0", type=float, metavar="M", callback=bounded("z0"),
              help=f"Freeboard Z0 (m) instead of THICK.json ({bound_help('z0')}).")
@phi0_opts
@click.option("--method", type=click.Choice(["interval", "montecarlo"]), default="interval",
              show_default=True,
              help="interval: worst case at the input extremes (the paper's); montecarlo: "
                   "2.5–97.5 percentiles with triangular input distributions.")
@click.option("--seed", type=click.IntRange(0), default=0, show_default=True, help="Monte Carlo seed.")
@z0_error_opt
@density_opts
@output_opt("JSON")
@overwrite_opt
@json_opt
def force(thick_json, h0, z0, phi0, phi0_range, method, seed, z0_error, rho_i, rho_i_range,
          rho_w, rho_w_range, output, overwrite, as_json):
    """Buttressing force per width F/W = ½ ρi (1 − ρi/ρw) g φ0 H0² (N/m), paper Eq. 5.

    From THICK.json the freeboard, its error and the densities are those of the thickness step
    (bounds correlated, not stacked: F/W is propagated from Z0, never from H0's bounds). With
    --h0 alone, Z0 = H0 (1 − ρi/ρw) at the central densities.
    JSON keys: h0_m, fw_n_per_m, fw_low_n_per_m, fw_high_n_per_m, method.

    \b
    Examples:
      melange force thick.json -o force.json
      melange force --h0 60 --json     # F/W = 1.66 (+1.25, −1.06) × 10^6 N/m
    """
    from .config import PHI0
    from .pipeline.force import PhysicsOptions, run_force

    ri, rw = _densities(rho_i, rho_i_range, rho_w, rho_w_range)
    output, to_stdout = (None, True) if output == STDOUT else (output, False)
    opts = PhysicsOptions(phi0=ranged(phi0, tuple(phi0_range), PHI0), method=method, seed=seed)
    rec = run_force(thick_json, h0, z0, output, opts, overwrite, z0_error=z0_error, rho_i=ri,
                    rho_w=rw)
    keys = None if to_stdout else ("h0_m", "fw_n_per_m", "fw_low_n_per_m", "fw_high_n_per_m", "method")
    _emit(rec, output is None or as_json, keys)


# --------------------------------------------------------------------------- the fused run
@cli.command("run")
@click.argument("source", type=click.Path(dir_okay=False))
@click.option("--terminus-config", "terminus_cfg", required=True, type=click.Path(dir_okay=False),
              help="Terminus config TOML (config/termini/<id>.toml), the file `catalog` reads.")
@click.option("-o", "--output", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Folder for the four records (made if missing).")
@click.option("--plot/--no-plot", default=True, show_default=True,
              help="Also draw profile.png (the density map with the mode profile).")
@click.option("--src-crs", metavar="CRS", help="CRS of a point file's coordinates (see `profile`).")
@click.option("--band", metavar="N|NAME", help="Band of a multi-band raster source.")
@click.option("--subsample", type=click.IntRange(1), default=1, show_default=True,
              help="Use every n-th pixel in each direction (quick looks).")
@overwrite_opt
@json_opt
def run_cmd(source, terminus_cfg, out_dir, plot, src_crs, band, subsample, overwrite, as_json):
    """Register, profile, thickness and force of SOURCE in one pass over its pixels or points.

    SOURCE is any source `register` and `profile` take (a DEM strip, a gridded scan, LAS/LAZ,
    text points, ATL06). The terminus config gives the fjord, seaward point, rock segments,
    mosaic, terminus lines, geoid, tide and the step settings, as for `catalog`. Writes
    registration.json, profile.nc (+ profile.png), thickness.json and force.json into -o DIR,
    all or none, with the numbers the four step commands give; each block of SOURCE is read
    once (a point cloud registered to a mosaic takes a second pass: its offset comes from the
    points near the rock).

    \b
    --json prints z0_m, h0_m, fw_n_per_m (N/m), offset_m and status.

    \b
    Example:
      melange run SETSM_..._2m_lsf_seg1_dem.tif --terminus-config config/termini/helheim.toml \\
          -o records/2019-06-15
    """
    from .io.configs import read_terminus_config
    from .pipeline.run import options_from_config, run_source
    from .sources import SourceOptions

    cfg = read_terminus_config(terminus_cfg)
    recs = run_source(source, options_from_config(cfg), out_dir,
                      SourceOptions(src_crs=src_crs, band=band, subsample=subsample), plot=plot,
                      overwrite=overwrite)
    reg, force = recs["registration"], recs["force"]
    summary = {"z0_m": force["z0_m"], "h0_m": force["h0_m"], "fw_n_per_m": force["fw_n_per_m"],
               "offset_m": reg["offset_m"], "status": reg["status"]}
    if as_json:
        _emit(summary, True)
    else:
        click.echo(f"{out_dir}: Z0 {summary['z0_m']:.2f} m, H0 {summary['h0_m']:.1f} m, "
                   f"F/W {summary['fw_n_per_m']:.3g} N/m ({reg['status']})")


# --------------------------------------------------------------------------- batches
@cli.command("check-config")
@click.argument("config", type=click.Path(dir_okay=False))
def check_config(config):
    """Validate a terminus config (config/termini/<id>.toml), reporting every problem at once.

    Checks every key: unknown, missing and conflicting keys, types, choices and the accepted
    ranges (the options' --help state them), that every file it names is a regular file
    (paths are relative to the config file), and then reads them: the fjord must be a valid
    polygon holding the seaward point, rock and terminus files must hold lines, mosaic and
    geoid must open as georeferenced rasters, tide and positions as time series. Each problem
    is one line `CONFIG: KEY: problem` on stderr; exit code 1 if any, 0 when valid.

    \b
    Example:
      melange check-config config/termini/sample_helheim.toml
    """
    from pathlib import Path

    from .config import ConfigError, check_terminus_inputs, terminus_config_from_dict
    from .io.configs import read_toml

    doc = read_toml(config, "terminus config")
    try:
        cfg = terminus_config_from_dict(doc, Path(config).parent.resolve(), str(config))
        err = ConfigError([], str(config))
        checked = {**cfg.as_dict(), "mosaic": cfg.mosaic}
    except ConfigError as exc:
        cfg, err, checked = None, exc, exc.checked
    err.problems += check_terminus_inputs(checked)
    if err.problems:
        for line in err.lines():
            click.echo(line, err=True)
        click.get_current_context().exit(1)
    click.echo(f"{config}: ok ({cfg.id}, {cfg.name}; {len(cfg.mosaic)} mosaic file(s))")


@cli.command()
@click.argument("strips", nargs=-1, type=click.Path(), metavar="[STRIPS...]")
@click.option("--terminus", "terminus_cfg", required=True, type=click.Path(dir_okay=False),
              help="Terminus config TOML (config/termini/<id>.toml).")
@output_opt("CSV", required=True)
@click.option("-j", "--jobs", type=click.IntRange(1), default=1, show_default=True,
              help="Worker processes on this machine.")
@click.option("--scheduler", metavar="ADDRESS",
              help="Run on an existing Dask distributed cluster (e.g. tcp://host:8786).")
@click.option("--resume", is_flag=True,
              help="Continue the CSV: keep all its rows, run the strips that have none.")
@click.option("--retry-failed", is_flag=True,
              help="Like --resume, and also redo the given strips whose row is failed.")
@click.option("--allow-config-change", is_flag=True,
              help="Let --resume add rows made with a terminus config other than the catalog's.")
@click.option("--force", is_flag=True, help="Redo every strip, replacing the CSV and records.")
@click.option("--strict", is_flag=True, help="Exit with status 3 when the catalog has failed rows.")
@json_opt
@click.pass_context
def catalog(ctx, strips, terminus_cfg, output, jobs, scheduler, resume, retry_failed,
            allow_config_change, force, strict, as_json):
    """Run register → profile → thickness → force on every strip in STRIPS... (default: the
    config's `strips` folder).

    STRIPS are folders (searched recursively for SETSM `*_dem.tif` files), strip files, or
    quoted glob patterns ('strips/2019*/*_dem.tif'; `**` recurses). A `*_bitmask.tif` beside a
    strip is applied, and the acquisition time comes from its `*_meta.txt` when present, else
    from the name's date (the `time_source` column says which). Each strip is classified as
    advance, retreat, alternating, stationary or unknown from the config's terminus-position
    series. The config's shared inputs (fjord, rock segments, terminus lines, mosaic, geoid,
    tide) are read once before the batch; a bad one stops it with one line naming the file.

    \b
    Output: one CSV row per strip — terminus_id, strip_id, sensor, acquisition_time, state,
    offset_m, geoid_m, tide_m, sea_level_ok, z0_m, z0_spread_m, h0_m (+ bounds), fw_n_per_m
    (+ bounds, N/m), n_points, status (ok, flagged, failed, skipped), reason, run_time_s,
    version — and per-strip records in <CSV stem>_records/<strip_id>/ (two strips with the
    same name in different folders: <strip_id>-<8 hex digits of their path>). A failing strip
    gets a failed row and the batch goes on; strips whose bounds miss the fjord are skipped
    before any pixel is read. <CSV>.meta.json names the terminus config the catalog is made
    with (its settings and the SHA-256 of its input files).

    \b
    Interruptions: a strip's row is added, by rewriting the CSV atomically, once its records
    are complete, so a run stopped at any point (Ctrl-C, SIGTERM, SIGKILL, out of memory)
    leaves a valid catalog of the finished strips, and nothing is written before the batch
    starts. Worker processes end with the command (on Linux by PR_SET_PDEATHSIG). --resume
    keeps every row, also those of strips not given this time, and runs the strips without
    one; --retry-failed also redoes the failed ones. Both refuse a catalog made with another
    terminus config (changed settings or input files) unless --allow-config-change. One run
    at a time may write a catalog; a new run removes the temporary files a killed one left.

    \b
    Exit status: 0 the batch ran (rows may be failed unless --strict); 1 an error stopped it
    (bad input or config, another config, an interruption; the finished rows are kept);
    2 a usage error; 3 with --strict, the catalog has failed rows (it is written).
    --json prints {"catalog", "counts" (this run's rows by status), "rows" (all rows)}.

    \b
    Examples:
      melange catalog strips/helheim --terminus config/termini/helheim.toml -o helheim.csv -j 2
      melange catalog 'strips/*/SETSM_*_2019*_dem.tif' --terminus cfg.toml -o cat.csv --resume
      melange catalog strips/ --terminus cfg.toml -o cat.csv --scheduler tcp://10.0.0.5:8786
    """
    import signal
    import threading

    from .io.configs import read_terminus_config
    from .pipeline.catalog import run_catalog

    if allow_config_change and not (resume or retry_failed):
        raise click.UsageError("--allow-config-change goes with --resume or --retry-failed")
    if force and (resume or retry_failed):
        raise click.UsageError("--force excludes --resume and --retry-failed")
    cfg = read_terminus_config(terminus_cfg)
    if not strips:
        if cfg.strips is None:
            raise click.UsageError("give STRIPS... or set `strips` in the terminus config")
        strips = (cfg.strips,)
    counts: dict[str, int] = {}
    bars = []

    def on_start(n):
        bars.append(click.progressbar(length=n, label=f"{cfg.id}: strips", file=sys.stderr,
                                      show_pos=True))
        bars[0].__enter__()

    def progress(row):
        counts[row["status"]] = counts.get(row["status"], 0) + 1
        if row["status"] == "failed":
            log.warning("%s: %s", row["strip_id"], row["reason"])
        bars[0].update(1)

    def on_term(signum, frame):  # a scheduler ending the job: stop as cleanly as on Ctrl-C
        raise KeyboardInterrupt

    stops = [getattr(signal, n) for n in ("SIGTERM", "SIGHUP") if hasattr(signal, n)]
    main_thread = threading.current_thread() is threading.main_thread()
    previous = {sig: signal.signal(sig, on_term) for sig in stops} if main_thread else {}
    try:
        rows = run_catalog(strips, cfg, output, jobs=jobs, scheduler=scheduler, resume=resume,
                           force=force, retry_failed=retry_failed,
                           allow_config_change=allow_config_change, progress=progress,
                           on_start=on_start)
    except KeyboardInterrupt:
        raise click.ClickException(f"interrupted; {output} holds every strip finished so far "
                                   "and --resume continues it") from None
    finally:
        if bars:
            bars[0].__exit__(None, None, None)
        for sig, handler in previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
    summary = ", ".join(f"{v} {k}" for k, v in sorted(counts.items())) or "nothing new to run"
    click.echo(f"{output}: {len(rows)} strips ({summary})", err=as_json)
    if as_json:
        from .io.records import dumps

        click.echo(dumps({"catalog": str(output), "counts": counts, "rows": rows}))
    failed = sum(r["status"] == "failed" for r in rows)
    if strict and failed:
        click.echo(f"{output}: {failed} failed row(s) (--strict)", err=True)
        ctx.exit(3)


@cli.command()
@click.argument("catalogs", nargs=-1, required=True, type=click.Path(dir_okay=False),
                metavar="CATALOG.csv...")
@output_opt("CSV", required=True, stdout=True)
@click.option("--plot", type=click.Path(dir_okay=False),
              help="Figure like the paper's Fig. 7b (Z0, H0, F/W by terminus state).")
@overwrite_opt
@json_opt
def summarize(catalogs, output, plot, overwrite, as_json):
    """Summarise catalogs by terminus state, per terminus and over all termini.

    Strips with status ok in state advance or retreat count; per group: the number of strips,
    the mean Z0 (m), and H0 (m) and F/W (N/m) with bounds computed from that mean (as the paper's
    averages), the mean of the per-strip F/W, and the thickest advance / thinnest retreat strip
    with its month (the paper's SI table). Each strip counts once: a catalog given twice is read
    once, and a row of the same strip for the same terminus in several catalogs is kept from
    the first (a warning says so). --json prints {"summary", "rows"} on stdout.

    \b
    Example:
      melange summarize catalogs/*.csv -o summary.csv --plot fig7b.png
    """
    from .pipeline.catalog import run_summarize

    df = run_summarize(catalogs, output, plot, overwrite)
    aside = as_json or output == "-"  # stdout carries data: the human lines go to stderr
    for _, r in df[df["terminus_id"] == "ALL"].iterrows():
        if r["n_strips"]:
            click.echo(f"{r['state']}: {r['n_strips']} strips, H0 {r['h0_m']:.0f} "
                       f"(+{r['h0_high_m'] - r['h0_m']:.0f}, -{r['h0_m'] - r['h0_low_m']:.0f}) m, "
                       f"F/W {r['fw_n_per_m']:.2e} N/m", err=aside)
    if output != "-":
        click.echo(f"summary written to {output}", err=aside)
    if as_json:
        from .io.records import dumps

        click.echo(dumps({"summary": str(output), "rows": df.to_dict("records")}))


# --------------------------------------------------------------------------- report
@cli.command()
@click.argument("directory", type=click.Path(file_okay=False, exists=True))
@click.option("--truth", type=click.Path(dir_okay=False),
              help="truth.json of a generated scene: adds truth_* and error_* columns.")
@output_opt("CSV", required=True, stdout=True)
@overwrite_opt
def report(directory, truth, output, overwrite):
    """Collect DIRECTORY's registration.json, profile.nc, thickness.json and force.json into a
    one-row CSV catalog (columns are the steps' JSON keys plus status and reason).

    \b
    Example:
      melange report demo_output --truth sample_data/scene_small/truth.json -o catalog.csv
    """
    from pathlib import Path

    from .io.records import check_outputs
    from .pipeline.catalog import run_report

    names = ("registration.json", "profile.nc", "thickness.json", "force.json")
    check_outputs({"-o": None if output == "-" else output}, (truth, *(Path(directory) / n for n in names)),
                  overwrite)
    row = run_report(directory, output, truth, overwrite)
    keys = ("offset_m", "z0_m", "h0_m", "fw_n_per_m")
    summary = ", ".join(f"{k}={row[k]:.4g}" for k in keys if row.get(k) is not None)
    if truth:
        summary += "; errors vs truth: " + ", ".join(
            f"{k[6:]}={row[k]:+.3f}" for k in row if k.startswith("error_"))
    click.echo(f"{output}: {summary}", err=output == "-")


@cli.command()
@click.argument("names", nargs=-1)
@click.option("-o", "--output-dir", "out_dir", type=click.Path(file_okay=False),
              help="Copy the templates (all, or NAMES) into this folder.")
@overwrite_opt
def templates(names, out_dir, overwrite):
    """List the configuration templates that come with melange, or copy them out.

    The simulator's run configs (the paper-scale and reduced piles, small_demo.toml) and the
    terminus-config template (every key documented) that the help's examples use.

    \b
    Examples:
      melange templates                              # list them
      melange templates small_demo.toml -o .         # then: melange simulate small_demo.toml -o demo.nc
      melange templates TEMPLATE.toml.example -o config/termini
    """
    from .io.templates import copy_templates, list_templates

    if out_dir is None:
        for name, path in list_templates().items():
            click.echo(f"{name}\t{path}")
        return
    for path in copy_templates(list(names), out_dir, overwrite):
        click.echo(f"wrote {path}")


cli.add_command(timeseries)
cli.add_command(simulate)
cli.add_command(synth)


def main() -> None:
    """Console-script entry point."""
    import os

    # GDAL's block cache defaults to 5 % of RAM; windowed reads need far less.
    os.environ.setdefault("GDAL_CACHEMAX", "256")
    # numba's OpenMP threads sleep rather than spin when idle (a shared machine is many times
    # slower otherwise; measured up to 50x on an oversubscribed 2-core machine).
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    cli(prog_name="melange")


if __name__ == "__main__":
    sys.exit(main())
