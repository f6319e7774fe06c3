"""The ``melange synth`` commands: generated scenes with their ground truth (``truth.json``).

``cli.py`` registers the group with ``cli.add_command(synth)``. The writers are in
:mod:`melange_cli.synthetic`; they are imported inside the command bodies.
"""

from __future__ import annotations

import click

SCAN_FORMATS = ("las", "laz", "csv", "csv3413")

out_dir_arg = click.argument("out_dir", metavar="DIR", type=click.Path(file_okay=False))
scene_overwrite_opt = click.option("--overwrite", is_flag=True,
                                   help="Replace DIR if it exists and is not empty (refused otherwise); "
                                        "the old one is removed only once the new scene is complete.")


class SubcommandGroup(click.Group):
    """A group that hands the -v/-q options it was given (by ``melange``'s group) to its
    subcommands, so that they work after the subcommand too, as for every other command."""

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        cmd = super().get_command(ctx, cmd_name)
        if cmd is not None and not any(p.name in ("verbose", "quiet") for p in cmd.params):
            cmd.params += [p for p in self.params if p.name in ("verbose", "quiet")]
        return cmd


@click.group("synth", cls=SubcommandGroup)
def synth():
    """Generate scenes with known ground truth (truth.json) for tests, demos and benchmarks.

    \b
    strips  an ArcticDEM-like strip (or REMA-like: --hemisphere south), its reference mosaic,
            geoid, tide, vectors
    tls     terrestrial laser scans (LAS/LAZ/CSV), an ATL06 granule, scan series

    Each writes DIR whole or not at all, deterministically for a seed; an existing non-empty
    DIR is refused unless --overwrite.

    \b
    Examples:
      melange synth strips scene --seed 3 --angle 50 --curvature 0.05
      melange synth tls tls_scene --n-points 200000 --formats laz,csv --atl06
    """


# --------------------------------------------------------------------------- strips
@synth.command("strips")
@out_dir_arg
@click.option("--seed", type=click.IntRange(0), default=1, show_default=True,
              help="Seed of every random draw (geometry, bergs, holes, noise).")
@click.option("--size", type=click.Choice(["small", "large"]), default="small", show_default=True,
              help="small: the committed sample (a few MB); large: a 15 km x 4 km melange at 2 m "
                   "(~15 M pixels) with a 50 km x 50 km 2 m mosaic tile, for benchmarks.")
@click.option("--strip-resolution", "--resolution", "resolution", type=click.Choice(["2", "4", "8"]),
              default="2", show_default=True, help="Strip pixel size (m).")
@click.option("--angle", type=click.FloatRange(-80.0, 360.0), default=30.0, show_default=True,
              help="Fjord axis angle (glacier to sea) from the +x axis, counter-clockwise (degrees).")
@click.option("--curvature", type=click.FloatRange(-0.1, 0.1), default=0.0, show_default=True,
              help="Fjord centreline curvature (1/km); 0 = straight, 0.05 = an arc of radius 20 km.")
@click.option("--obliquity", type=click.FloatRange(-40.0, 40.0), default=15.0, show_default=True,
              help="Terminus angle to the fjord cross-section (degrees).")
@click.option("--noise", type=click.FloatRange(0.0), default=0.5, show_default=True,
              help="Standard deviation of the strip's Gaussian noise (m).")
@click.option("--offset", type=float, default=None, metavar="M",
              help="True mosaic - strip offset on rock (m) [default: drawn from the seed in -3..3].")
@click.option("--z0", type=click.FloatRange(2.0, 30.0), default=None, metavar="M",
              help="True melange freeboard at the terminus (m) [default: drawn from the seed in 8..25].")
@click.option("--hemisphere", type=click.Choice(["north", "south"]), default="north",
              show_default=True,
              help="north: ArcticDEM-like at Helheim (EPSG:3413); south: REMA-like, the same "
                   "scene at a Pine Island-like terminus near 75°S, 100°W (EPSG:3031).")
@scene_overwrite_opt
def strips(out_dir, seed, size, resolution, angle, curvature, obliquity, noise, offset, z0, overwrite,
           hemisphere="north"):
    """Write a strip scene with its ground truth (truth.json) to DIR.

    EPSG:3413 at Helheim (--hemisphere south: EPSG:3031 near 75°S, 100°W): reference mosaic, a
    SETSM-named strip with a known offset, noise and nodata holes, bedrock walls, a glacier with
    a terminus cliff, a melange wedge with icebergs, open water, a geoid grid (EPSG:4326 GeoTIFF
    and a netCDF in the scene's CRS, geoid_3413.nc or geoid_3031.nc), a tide CSV, rock segments,
    fjord polygon, dated terminus lines and the seaward point (sample_data/README.md lists them).

    \b
    Examples:
      melange synth strips scene --seed 3 --angle 50 --curvature 0.05
      melange synth strips sample_data/scene_small --seed 1 --overwrite   # the committed sample
      melange synth strips big --size large --strip-resolution 4          # a benchmark scene
      melange synth strips rema --hemisphere south                        # REMA-like, EPSG:3031
    """
    from ..synthetic.strips import SceneSpec
    from ..synthetic.write_strips import write_scene

    spec = SceneSpec(seed=seed, size=size, strip_resolution_m=float(resolution),
                     fjord_angle_deg=angle, curvature_per_km=curvature,
                     terminus_obliquity_deg=obliquity, noise_m=noise, offset_m=offset, z0_m=z0,
                     hemisphere=hemisphere)
    path = write_scene(spec, out_dir, overwrite=overwrite)
    click.echo(f"scene written to {path}")


# --------------------------------------------------------------------------- tls
def _formats(ctx, param, value: str) -> tuple[str, ...]:
    formats = tuple(f.strip() for f in value.split(",") if f.strip())
    unknown = [f for f in formats if f not in SCAN_FORMATS]
    if unknown or not formats:
        raise click.BadParameter(f"{value!r}: give a comma list of {', '.join(SCAN_FORMATS)}")
    return formats


def _iso_time(ctx, param, value: str) -> str:
    from ..synthetic.tls import parse_time

    try:
        parse_time(value)
    except ValueError:
        raise click.BadParameter(f"{value!r} is not an ISO 8601 time (e.g. 2019-11-30T12:00:00Z)") from None
    return value


@synth.command("tls")
@out_dir_arg
@click.option("--seed", type=click.IntRange(0), default=0, show_default=True,
              help="Seed of every random draw (bergs, rays, noise); scan i of a series uses seed + i.")
@click.option("--n-points", type=click.IntRange(1), default=200_000, show_default=True,
              help="Laser rays fired per scan; shadowed rays and water drop-outs return nothing.")
@click.option("--z0", type=click.FloatRange(0.0, 30.0, min_open=True), default=15.0, show_default=True,
              help="Melange freeboard at the terminus (m).")
@click.option("--time", "time_", metavar="ISO8601", default="2019-11-30T12:00:00Z", show_default=True,
              callback=_iso_time, help="Start of the scan (UTC).")
@click.option("--offset", type=float, default=0.0, show_default=True,
              help="Vertical error of the scan: mosaic - scan on rock (m).")
@click.option("--formats", default="laz", show_default=True, callback=_formats, metavar="LIST",
              help=f"Scan files, a comma list of {', '.join(SCAN_FORMATS)} (csv in UTM 24N like the "
                   "LAS files, csv3413 in EPSG:3413).")
@click.option("--grid-dem", is_flag=True, help="Also the gridded TLS DEM: 100 m cells, bands min/max/mean.")
@click.option("--atl06", is_flag=True,
              help="Also a synthetic ATL06 granule (ATL06_synthetic.h5) and its truth_atl06.json.")
@click.option("--series", type=click.IntRange(0), default=0, show_default=True, metavar="N",
              help="Instead of one scan: N scans every 6 h from --time, Z0 dipping by 3 m half-way "
                   "(truth_series.json); one format, no --grid-dem or --atl06.")
@scene_overwrite_opt
def tls(out_dir, seed, n_points, z0, time_, offset, formats, grid_dem, atl06, series, overwrite):
    """Write a terrestrial laser scan of Helheim's melange with its ground truth to DIR.

    The scan (ellipsoidal heights, UTM 24N, adjusted GPS time) with the scene's fjord, dated
    terminus, rock segments and seaward point (EPSG:3413), a 20 m reference mosaic, a planar geoid
    grid and a tide CSV; truth.json holds the Z0 the paper's TLS rule should recover (mean of the
    points within 1 km of the terminus).

    \b
    Examples:
      melange synth tls tls_scene --n-points 200000 --formats laz,csv --grid-dem --atl06
      melange synth tls scans --series 8 --n-points 50000    # then: melange timeseries scans ...
    """
    from ..synthetic.tls import TLSSpec, seasonal_series
    from ..synthetic.write_tls import write_tls_scene, write_tls_series

    if series:
        conflicts = [name for name, given in (("--grid-dem", grid_dem), ("--atl06", atl06),
                                              ("more than one of --formats", len(formats) > 1)) if given]
        if conflicts:
            raise click.UsageError("--series writes one scan format and no extras; drop "
                                   + ", ".join(conflicts))
        times, z0s = seasonal_series(time_, series, z0)
        write_tls_series(out_dir, times, z0s, n_points, formats[0], seed, overwrite=overwrite,
                         offset_m=offset)
        click.echo(f"{series} scans written to {out_dir}")
        return
    spec = TLSSpec(seed=seed, n_points=n_points, z0_m=z0, time=time_, offset_m=offset)
    truth = write_tls_scene(out_dir, spec, formats, grid_dem, overwrite, atl06=atl06)
    click.echo(f"scene written to {out_dir} (Z0 truth {truth['z0_m']:.3f} m)")


COMMANDS = (synth,)
