"""The ``timeseries`` command: Z0 of every scan of a folder, in time order."""

from __future__ import annotations

import sys

import click

from .options import (
    SEAWARD_HELP,
    TERMINUS_HELP,
    bin_options,
    bitmask_options,
    crs_opt,
    point_callback,
    point_source_options,
    seaward_crs_opt,
    setting_option,
    terminus_detect_options,
)
from .options import bitmask_bits as bitmask_bits_of
from .steps import GEOID_HELP, SEA_LEVEL_HELP, tide_model_options
from .termini import flowline_options


@click.command()
@click.argument("scans_dir", type=click.Path(exists=True))
@click.option("--terminus", required=True, metavar="LINES|auto", type=click.Path(dir_okay=False),
              help=TERMINUS_HELP + " Each scan gets its own line.")
@click.option("--terminus-where", metavar="FIELD=VALUE", help="Pick the terminus line by attribute.")
@terminus_detect_options
@click.option("--fjord", required=True, type=click.Path(dir_okay=False), help="Fjord polygon.")
@click.option("--seaward", required=True, callback=point_callback, metavar="X,Y",
              help=SEAWARD_HELP)
@seaward_crs_opt
@crs_opt
@click.option("--pattern", metavar="GLOB",
              help="Scan files to take [default: *.las *.laz *.csv *.xyz *.h5 *.hdf5].")
@click.option("--geoid", type=click.Path(dir_okay=False), metavar="GRID|EGM2008|EGM96",
              help=GEOID_HELP + " Without --geoid/--geoid-height (or --granule-geoid) the scans "
                   "must already hold heights above sea level.")
@setting_option("geoid_height")
@click.option("--tide", type=click.Path(dir_okay=False),
              help="Tide CSV (time UTC ISO 8601, tide_m m) or TMD prediction (.out), "
                   "interpolated at each scan's time.")
@setting_option("tide_height")
@tide_model_options
@setting_option("register.sea_level", "sea_level", help=SEA_LEVEL_HELP)
@click.option("--mosaic", type=click.Path(dir_okay=False),
              help="Reference mosaic (ellipsoidal m): register every scan on the rock segments.")
@click.option("--rock", type=click.Path(dir_okay=False), help="Rock line segments (with --mosaic).")
@click.option("--rock-buffer", type=float, default=10.0, show_default=True,
              help="Points within this distance (m) of a rock segment register the scan.")
@point_source_options
@bin_options
@click.option("--subsample", type=click.IntRange(1), default=1, show_default=True,
              help="Use every n-th point (quick looks).")
@bitmask_options()
@flowline_options(date=False)
@click.option("--positions", type=click.Path(dir_okay=False),
              help="Terminus positions (CSV time, position_m; m, positive = advance) for the "
                   "terminus_state column. Without it, --flowline measures the dated --terminus "
                   "lines along the flowline (advance: toward --seaward).")
@setting_option("classify.rule", "state_rule")
@setting_option("classify.window_days", "state_window")
@setting_option("classify.tolerance_m", "state_tolerance")
@click.option("--calving", type=click.Path(dir_okay=False),
              help="CSV of calving periods (start, end UTC ISO 8601 [, type]) shaded in --plot.")
@click.option("--plot", type=click.Path(dir_okay=False),
              help="Figure of Z0 against time (PNG/PDF/SVG), like the paper's Fig. 1b.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, allow_dash=True),
              help="Output CSV, one row per scan ('-': stdout, the summary lines on stderr).")
@click.option("--overwrite", is_flag=True, help="Replace existing outputs.")
@click.option("-j", "--jobs", type=click.IntRange(1), default=1, show_default=True,
              help="Worker processes on this machine (as for catalog).")
@click.option("--scheduler", metavar="ADDRESS",
              help="Run on an existing Dask distributed cluster (e.g. tcp://host:8786).")
@click.option("--progress/--no-progress", default=True, show_default=True,
              help="Progress bar on stderr.")
@click.option("--json", "as_json", is_flag=True, help="Print the rows as JSON on stdout too.")
def timeseries(scans_dir, terminus, terminus_where, detect_terminus, terminus_tolerance, fjord,
               seaward, pattern, geoid, geoid_height,
               tide, tide_height, mosaic, rock, rock_buffer, src_crs, band, beams,
               use_granule_geoid, use_granule_tide, chunk_size, dx, dz, iceberg_max, z0_within,
               z0_stat, min_count, mode, subsample, flowline, flowline_sign, flowline_origin,
               positions, state_rule, state_window, state_tolerance, calving, plot, output,
               overwrite, jobs, scheduler, progress, as_json, tide_model=None,
               tide_model_name=None, sea_level=False, crs=None, seaward_crs=None,
               bitmask_bits=(0, 2), no_bitmask=False):
    """Melange freeboard at the terminus Z0 (m) for every scan in SCANS_DIR, in time order.

    Each scan (LAS/LAZ, CSV/XYZ or ATL06; read in chunks, points outside the fjord's box
    skipped first) gets geoid and tide (and a registration to --mosaic on --rock when given),
    then the profile: exact distance of every point on the seaward side to the terminus (along
    track for ATL06), icebergs above --iceberg-max dropped, Z0 = mean of the points within
    --z0-within (1 km, paper §1.1) with its standard error as spread.

    SCANS_DIR may also be a profile table (a distance column, then one column per date
    YYYYMMDD, e.g. ArcticDEM samples along a centreline), or hold some: each date column is
    one scan, placed on --flowline (see --flowline-sign, --flowline-origin), dated by its
    column (date only) and given the DEM rule for Z0 (max of Z(x) within 200 m, §3.3).

    \b
    CSV columns: file, kind, acquisition_time (UTC), time_source, z0_m, z0_spread_m (m),
    n_points, n_within, n_read, offset_m, registered, geoid_m, tide_m (m), sea_level_ok,
    date_column (of a profile table), terminus_rule (which terminus line), terminus (how it
    was found: detected, nearest date, attribute, only line), n_window (points in the Z0
    window), terminus_confidence, terminus_distance_mean_m and terminus_offset_m (m, detected
    against chosen line, + = detected seaward; with --detect-terminus), terminus_flag,
    terminus_state (advance / retreat / alternating / stationary / unknown, with --positions or --flowline
    and dated lines) and state_detail, status (ok / flagged: sea-level check failed /
    failed), reason. A scan that fails gets a row with the reason and the series goes on;
    the CSV and figure are written at the end, atomically.

    \b
    Examples:
      melange timeseries scans/ --terminus terminus.geojson --fjord fjord.geojson \\
          --seaward 312700,-2576500 --geoid geoid.tif --tide tide.csv \\
          -o z0_timeseries.csv --plot z0.png --calving calving.csv
      melange timeseries jakobshavn_isbrae_ArcticDEM_2M.csv --flowline centreline.shp \\
          --flowline-origin 58000 --terminus termini.geojson --fjord fjord.geojson \\
          --seaward -188000,-2272300 --state-rule net -o z0.csv
    """
    from ..pipeline.profile import ProfileOptions
    from ..pipeline.register import RegisterOptions
    from ..pipeline.timeseries import run_timeseries
    from ..sources import SourceOptions

    bar = None

    def report(i, n, name):
        nonlocal bar
        if not progress:
            return
        if bar is None:
            bar = click.progressbar(length=n, label="scans", file=sys.stderr,
                                    item_show_func=lambda s: s or "")
            bar.__enter__()
        bar.update(1 if i > 0 else 0, name)  # i scans done

    if as_json and output == "-":
        raise click.UsageError("-o - and --json both write to stdout; give one")
    from ..geoids import resolve_geoid

    reg_opts = RegisterOptions(mosaic=mosaic, rock=rock, fjord=fjord, geoid=resolve_geoid(geoid),
                               geoid_height=geoid_height, granule_geoid=use_granule_geoid, tide=tide,
                               tide_height=tide_height, granule_tide=use_granule_tide,
                               rock_buffer=rock_buffer, tide_model=tide_model,
                               tide_model_name=tide_model_name, sea_level=sea_level)
    prof_opts = ProfileOptions(terminus_where=terminus_where, dx=dx, dz=dz, iceberg_max=iceberg_max,
                               z0_within=z0_within, z0_stat=z0_stat, min_count=min_count, mode=mode,
                               detect_terminus=detect_terminus,
                               terminus_tolerance=terminus_tolerance)
    source_opts = SourceOptions(src_crs=src_crs, band=band, beams=beams, chunk_size=chunk_size,
                                subsample=subsample, flowline=flowline,
                                flowline_sign=flowline_sign, flowline_origin=flowline_origin,
                                bitmask_bits=bitmask_bits_of(bitmask_bits, no_bitmask))
    classify_opts = {"rule": state_rule, "window_days": state_window,
                     "tolerance_m": state_tolerance}
    try:
        rows = run_timeseries(scans_dir, terminus, fjord, seaward, output, reg_opts, prof_opts,
                              source_opts, plot=plot, calving=calving, pattern=pattern,
                              overwrite=overwrite, jobs=jobs, scheduler=scheduler,
                              progress=report, positions=positions, classify_opts=classify_opts,
                              crs=crs, seaward_crs=seaward_crs)
    finally:
        if bar is not None:
            bar.__exit__(None, None, None)
    from ..pipeline.timeseries import summary_counts

    counts = summary_counts(rows)
    if as_json:
        from ..io.records import dumps

        click.echo(dumps({"rows": rows}))
    click.echo(f"{output}: {len(rows)} scans: " + ", ".join(f"{n} {k}" for k, n in counts.items()),
               err=as_json or output == "-")
    for r in rows:
        if r["status"] == "failed":
            click.echo(f"  failed: {r['file']}: {r['reason']}", err=True)


COMMANDS = (timeseries,)
