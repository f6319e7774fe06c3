"""The ``melange strips`` commands: find the ArcticDEM strips over a fjord in PGC's strip index."""

from __future__ import annotations

import click

from .options import crs_opt, json_opt, output_opt, overwrite_opt
from .synth import SubcommandGroup

DATE = click.DateTime(["%Y-%m-%d"])


@click.group("strips", cls=SubcommandGroup)
def strips():
    """Find ArcticDEM (or REMA) strips over a fjord (`strips search`), for `melange catalog`.

    \b
    Example:
      melange strips search --index ArcticDEM_Strip_Index_s2s041.parquet --fjord fjord.geojson \\
          --start 2017-01-01 --end 2022-12-31 --months 3-10 --min-overlap 0.3 -o strips.csv
      melange catalog strips.csv --terminus config/termini/helheim.toml -o helheim.csv
    """


@strips.command("search")
@click.option("--index", "index_path", required=True, type=click.Path(dir_okay=False),
              help="PGC strip index (GeoParquet, e.g. ArcticDEM_Strip_Index_s2s041.parquet).")
@click.option("--fjord", required=True, type=click.Path(dir_okay=False),
              help="Fjord polygon; the overlap is the fraction of its area a footprint covers.")
@click.option("--start", type=DATE, help="First acquisition date kept (YYYY-MM-DD, UTC).")
@click.option("--end", type=DATE, help="Last acquisition date kept (YYYY-MM-DD, UTC, inclusive).")
@click.option("--months", metavar="LIST",
              help="Months kept: 3-10, 6,7,8, or 11-3 (wraps over the new year).")
@click.option("--min-overlap", type=click.FloatRange(0, 1), default=0.0, show_default=True,
              metavar="FRACTION",
              help="Least fraction of the fjord's area the footprint covers (0: any overlap).")
@click.option("--max-rmse", type=click.FloatRange(0, min_open=True), metavar="M",
              help="Largest registration RMSE (m, index column rmse); strips whose RMSE is "
                   "unknown (-1) are left out.")
@click.option("--max-cloud", type=click.FloatRange(0, 1), metavar="FRACTION",
              help="Largest cloud fraction of the strip (0-1, index column cloud_area_percent, "
                   "which PGC stores as a fraction).")
@crs_opt
@output_opt("CSV, or GeoPackage when it ends in .gpkg", required=True, stdout=False)
@overwrite_opt
@json_opt
def search(index_path, fjord, start, end, months, min_overlap, max_rmse, max_cloud, output,
           overwrite, as_json, crs=None):
    """Find the strips of PGC's ArcticDEM (or REMA) strip index over a fjord.

    Reads the index (GeoParquet) and keeps the strips acquired between --start and --end, in
    --months, within --max-rmse and --max-cloud, whose footprint covers at least
    --min-overlap of the fjord's area, measured in --crs (default: EPSG:3413 for a fjord north
    of 60°N, ArcticDEM; EPSG:3031 south of 60°S, REMA; the index's footprints may be in
    lon/lat or any projected CRS). The acquisition time is the midpoint of
    the index's acqdate1 and acqdate2 (UTC). A filter whose column the index lacks is
    refused.

    \b
    Output, sorted by acquisition time: one row per strip with dem_id, acqdate (ISO 8601
    UTC), overlap (0-1), fileurl (the strip's DEM GeoTIFF on PGC's bucket, derived from the
    index's s3url; the index's own fileurl is a .tar.gz archive, kept as archive_url), and
    the index's pairname, sensor1/2, acqdate1/2, gsd, epsg, geocell, is_xtrack, rmse,
    cloud_area_percent, valid_area_percent, s3url. A .gpkg output adds the footprints
    (in that CRS, layer "strips"). `melange catalog` takes the file as its list of strips and
    reads them over HTTP, only the windows it needs.
    --json prints {"output", "counts" (strips left after each filter), "columns" (the
    index columns used), "strips"}.

    \b
    Examples:
      melange strips search --index ArcticDEM_Strip_Index_s2s041.parquet \\
          --fjord fjord.geojson --months 3-10 --min-overlap 0.3 --max-rmse 1 -o strips.csv
      melange strips search --index index.parquet --fjord fjord.gpkg --start 2019-01-01 \\
          --end 2019-12-31 -o strips_2019.gpkg --json
    """
    from ..geo import use_pipeline_crs
    from ..io import records
    from ..io.strip_index import StripQuery, parse_months, search_strips, write_strip_list
    from ..io.vectors import polar_crs_of, read_polygon

    fmt = "gpkg" if str(output).lower().endswith(".gpkg") else "csv"
    if start and end and end < start:
        raise click.BadParameter(f"{end:%Y-%m-%d} is before --start {start:%Y-%m-%d}",
                                 param_hint="--end")
    query = StripQuery(start=start.date() if start else None, end=end.date() if end else None,
                       months=parse_months(months) if months is not None else None,
                       min_overlap=min_overlap, max_rmse=max_rmse, max_cloud=max_cloud)
    outputs = records.OutputSet({"-o": output}, (index_path, fjord), overwrite)
    with use_pipeline_crs(crs or polar_crs_of(fjord)):
        polygon = read_polygon(fjord)
        found = search_strips(index_path, polygon, query)
        with outputs as tmp:
            write_strip_list(tmp["-o"], found, fmt)
    counts = ", ".join(f"{k} {v}" for k, v in found.counts.items())
    click.echo(f"{output}: {len(found.rows)} strips ({counts})", err=as_json)
    if as_json:
        click.echo(records.dumps({"output": str(output), "counts": found.counts,
                                  "columns": found.columns, "strips": found.rows}))


COMMANDS = (strips,)
