"""Reusable click options: one spelling and one help text for each option everywhere."""

from __future__ import annotations

import click

from .config import PHI0, RHO_I, RHO_W, Z0_ERROR_M, Ranged


def point_callback(ctx, param, value):
    """Click callback: ``X,Y`` (EPSG:3413 m) as a float pair, or a usage error."""
    from .errors import MelangeError
    from .io.vectors import parse_point

    if value is None:
        return None
    try:
        return parse_point(value)
    except MelangeError as exc:
        raise click.BadParameter(str(exc)) from None


overwrite_opt = click.option("--overwrite", is_flag=True,
                             help="Replace existing output files (refused otherwise).")
json_opt = click.option("--json", "as_json", is_flag=True,
                        help="Print the result as JSON on stdout.")


def output_opt(suffix: str, required: bool = False):
    return click.option("-o", "--output", type=click.Path(dir_okay=False), required=required,
                        help=f"Output record ({suffix}); written atomically.")


def _rho(name: str, default: Ranged, what: str):
    def deco(f):
        f = click.option(f"--{name}-range", nargs=2, type=float, default=None,
                         metavar="LOW HIGH",
                         help=f"Plausible range of {what} (kg/m3) [default: {default.low:g} "
                              f"{default.high:g}].")(f)
        return click.option(f"--{name}", type=float, default=None, metavar="KG_M3",
                            help=f"{what.capitalize()} (kg/m3) [default: {default.value:g}].")(f)
    return deco


def density_opts(f):
    """--rho-i/--rho-i-range and --rho-w/--rho-w-range."""
    f = _rho("rho-w", RHO_W, "sea-water density")(f)
    return _rho("rho-i", RHO_I, "ice density")(f)


z0_error_opt = click.option("--z0-error", type=float, default=None, metavar="M",
                            help=f"Vertical accuracy of Z0 (m) [default: {Z0_ERROR_M}, "
                                 "registered ArcticDEM, paper §3.3].")


def phi0_opts(f):
    f = click.option("--phi0-range", nargs=2, type=float, default=(PHI0.low, PHI0.high),
                     show_default=True, metavar="LOW HIGH",
                     help="Plausible range of the packing density.")(f)
    return click.option("--phi0", type=float, default=PHI0.value, show_default=True,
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
