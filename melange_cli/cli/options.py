"""Reusable click options: one spelling and one help text for each option everywhere."""

from __future__ import annotations

import click

from ..config import BOUNDS, PHI0, RHO_I, RHO_W, Z0_ERROR_M, Ranged, check_bound


def point_callback(ctx, param, value):
    """Click callback: ``X,Y`` as a float pair inside EPSG:3413's area of use.

    Raises MelangeError (one line naming the option, exit 1) for anything else, including
    degrees given instead of metres.
    """
    from ..config import check_pipeline_point
    from ..errors import MelangeError
    from ..io.vectors import parse_point

    if value is None:
        return None
    name = param.opts[0] if param is not None else "point"
    try:
        return check_pipeline_point(*parse_point(value), name)
    except MelangeError as exc:
        message = exc.message if exc.message.startswith(name) else f"{name}: {exc.message}"
        raise MelangeError(message) from None


def bounded(key: str):
    """Click callback checking a float option (or each of a LOW HIGH pair) against BOUNDS[key].

    Out-of-range, NaN and infinite values stop with one line naming the option (exit 1); values
    above the bound's ``warn_above`` are accepted with a warning.
    """

    def callback(ctx, param, value):
        if value is None:
            return None
        name = param.opts[0]
        if isinstance(value, tuple):
            checked = tuple(check_bound(key, f"{name} {which}", v)
                            for which, v in zip(("LOW", "HIGH"), value, strict=True))
            if checked[0] > checked[1]:
                from ..errors import MelangeError

                raise MelangeError(f"{name}: LOW {checked[0]:g} is above HIGH {checked[1]:g}")
            return checked
        return check_bound(key, name, value)

    return callback


def bound_help(key: str) -> str:
    """``accepted: [LOW, HIGH] UNIT`` for an option's help text."""
    return BOUNDS[key].help()


overwrite_opt = click.option("--overwrite", is_flag=True,
                             help="Replace existing output files (refused otherwise).")
mode_opt = click.option(
    "--mode", type=click.Choice(["kde", "parabola", "binned"]), default="kde", show_default=True,
    help="Most common elevation of each distance bin: kde (a parabola through the peak of the "
         "Gaussian-smoothed column, sub-bin), parabola (through the fullest bin and its "
         "neighbours) or binned (the fullest bin's centre, the paper's rule; off by up to dz/2).")
json_opt = click.option("--json", "as_json", is_flag=True,
                        help="Print the result as JSON on stdout.")


STDOUT = "-"


def output_opt(suffix: str, required: bool = False, stdout: bool | None = None):
    """-o/--output; with ``stdout`` (default: for JSON records) ``-o -`` writes the whole output to
    stdout instead of a file."""
    text = suffix == "JSON" if stdout is None else stdout

    def refuse_stdout(ctx, param, value):
        if value == STDOUT and not text:
            raise click.BadParameter(f"a {suffix} output cannot go to stdout; give a file name")
        return value

    more = "; `-o -` prints it on stdout" if text else ""
    return click.option("-o", "--output", type=click.Path(dir_okay=False, allow_dash=text), required=required,
                        callback=refuse_stdout, help=f"Output record ({suffix}); written atomically{more}.")


def _rho(name: str, default: Ranged, what: str):
    def deco(f):
        key = name.replace("-", "_")
        f = click.option(f"--{name}-range", nargs=2, type=float, default=None,
                         metavar="LOW HIGH", callback=bounded(key),
                         help=f"Plausible range of {what} (kg/m3) [default: {default.low:g} "
                              f"{default.high:g}; {bound_help(key)}].")(f)
        return click.option(f"--{name}", type=float, default=None, metavar="KG_M3",
                            callback=bounded(key),
                            help=f"{what.capitalize()} (kg/m3) [default: {default.value:g}; "
                                 f"{bound_help(key)}; ice below sea water].")(f)
    return deco


def density_opts(f):
    """--rho-i/--rho-i-range and --rho-w/--rho-w-range."""
    f = _rho("rho-w", RHO_W, "sea-water density")(f)
    return _rho("rho-i", RHO_I, "ice density")(f)


z0_error_opt = click.option("--z0-error", type=float, default=None, metavar="M",
                            callback=bounded("z0_error"),
                            help=f"Vertical accuracy of Z0 (m) [default: {Z0_ERROR_M}, "
                                 f"registered ArcticDEM, paper §3.3; {bound_help('z0_error')}].")


def phi0_opts(f):
    f = click.option("--phi0-range", nargs=2, type=float, default=(PHI0.low, PHI0.high),
                     show_default=True, metavar="LOW HIGH", callback=bounded("phi0"),
                     help=f"Plausible range of the packing density ({bound_help('phi0')}).")(f)
    return click.option("--phi0", type=float, default=PHI0.value, show_default=True,
                        callback=bounded("phi0"),
                        help="Melange packing density at the terminus, in (0, 1].")(f)


def ranged(value, rng, default: Ranged) -> Ranged | None:
    """Combine a central value option and a range option; None when neither was given."""
    if value is None and rng is None:
        return None
    v = default.value if value is None else value
    lo, hi = (default.low, default.high) if rng is None else rng
    if rng is None and not lo <= v <= hi:  # a central value outside the default range widens it
        lo, hi = min(lo, v), max(hi, v)
    return Ranged(v, lo, hi)


def emit(record: dict, as_json: bool, keys: tuple[str, ...] | None = None) -> None:
    from ..io.records import dumps

    if as_json:
        click.echo(dumps({k: record[k] for k in keys} if keys else record))


def point_source_options(f):
    """--src-crs, --band, --beams, --granule-geoid/--no-granule-geoid, --granule-tide/…, --chunk-size.

    Parameters they fill: ``src_crs``, ``band``, ``beams``, ``use_granule_geoid``,
    ``use_granule_tide``, ``chunk_size`` (the names of the step functions' parameters).
    """
    opts = [
        click.option("--src-crs", metavar="CRS",
                     help="CRS of the point coordinates (EPSG:32624, WKT or PROJ string); needed "
                          "when a LAS/CSV file carries none, overrides the file's otherwise."),
        click.option("--band", metavar="N|NAME",
                     help="Band of a multi-band raster source: index or description (e.g. mean, "
                          "min, max of a gridded TLS DEM)."),
        click.option("--beams", metavar="LIST",
                     help="ATL06 beams: strong (default), weak, all, or names (gt1r,gt2r)."),
        click.option("--granule-geoid/--no-granule-geoid", "use_granule_geoid", default=False,
                     show_default=True,
                     help="ATL06: subtract the granule's dem/geoid_h (instead of --geoid)."),
        click.option("--granule-tide/--no-granule-tide", "use_granule_tide", default=False,
                     show_default=True,
                     help="ATL06: subtract the granule's geophysical/tide_ocean (instead of --tide)."),
        click.option("--chunk-size", type=click.IntRange(1000), default=2_000_000,
                     show_default=True,
                     help="Points read per chunk (peak memory ~250 B per point of a chunk)."),
    ]
    for opt in reversed(opts):
        f = opt(f)
    return f


def terminus_detect_options(f):
    """--detect-terminus, --terminus-tolerance: the line found from the ice cliff beside dated
    lines. Parameters they fill: ``detect_terminus``, ``terminus_tolerance``."""
    from ..config import TERMINUS_TOLERANCE_M

    opts = [
        click.option("--detect-terminus", type=click.Choice(["check", "use"]),
                     help="Also find the terminus from the ice cliff and compare it with the "
                          "line chosen from --terminus LINES: check keeps the chosen line, use "
                          "profiles from the detected one. (--terminus auto detects, with "
                          "nothing to compare.)"),
        click.option("--terminus-tolerance", type=float, default=TERMINUS_TOLERANCE_M,
                     show_default=True, metavar="M", callback=bounded("terminus_tolerance"),
                     help="Flag (terminus_flag) where the detected and chosen lines lie further "
                          f"apart than this on average (m; {bound_help('terminus_tolerance')})."),
    ]
    for opt in reversed(opts):
        f = opt(f)
    return f


TERMINUS_HELP = ("Terminus line(s) (vector file, any CRS); with many lines (e.g. MEaSUREs) the one "
                 "crossing the fjord dated nearest the acquisition is used. 'auto': found from "
                 "the source's ice cliff (the jump from melange to glacier above --iceberg-max).")


def bin_options(f):
    """The profile's bins, iceberg cut-off, Z0 rule and mode estimate (``dx``, ``dz``,
    ``iceberg_max``, ``z0_within``, ``z0_stat``, ``min_count``, ``mode``)."""
    opts = [
        click.option("--dx", type=float, default=50.0, show_default=True, callback=bounded("dx"),
                     help=f"Distance bin width (m; {bound_help('dx')})."),
        click.option("--dz", type=float, default=0.5, show_default=True, callback=bounded("dz"),
                     help=f"Elevation bin width (m; {bound_help('dz')})."),
        click.option("--iceberg-max", type=float, default=30.0, show_default=True,
                     callback=bounded("iceberg_max"),
                     help=f"Elevations above this (m) are icebergs and dropped "
                          f"({bound_help('iceberg_max')})."),
        click.option("--z0-within", type=float, default=None, callback=bounded("z0_within"),
                     help="Z0 window: distance from the terminus (m) [default: 200 for rasters and "
                          f"profile tables, 1000 for point clouds; {bound_help('z0_within')}]."),
        click.option("--z0-stat", type=click.Choice(["max", "mean"]), default=None,
                     help="max: max of Z(x) within --z0-within (DEM strips, paper §3.3); mean: mean "
                          "of all points within it (TLS, §1.1) [default: max for rasters and "
                          "profile tables, mean for point clouds]."),
        click.option("--min-count", type=click.IntRange(1), default=5, show_default=True,
                     help="Fewest points a distance bin needs to have a mode."),
        mode_opt,
    ]
    for opt in reversed(opts):
        f = opt(f)
    return f
