"""Flowline commands and options: ``termini-from-positions`` (dated terminus lines from positions
along a flowline), and the options that place a profile table on its flowline."""

from __future__ import annotations

import click

from .options import json_opt, overwrite_opt

SIGNS = {"+1": 1, "1": 1, "-1": -1}


def _sign(ctx, param, value):
    return None if value is None else SIGNS[value]


def flowline_options(date: bool):
    """--flowline, --flowline-sign, --flowline-origin (and --date) for profile-table sources.

    Parameters they fill: ``flowline``, ``flowline_sign``, ``flowline_origin`` (and ``date``).
    """

    def deco(f):
        opts = [
            click.option("--flowline", type=click.Path(dir_okay=False),
                         help="Flowline (vector line, any CRS) a profile table's distances run "
                              "along (the table: a distance column, then one column per date)."),
            click.option("--flowline-sign", type=click.Choice(["+1", "-1"]), default="+1",
                         show_default=True, callback=_sign,
                         help="+1: the table's distance grows in the flowline's own direction "
                              "(first vertex to last); -1: against it."),
            click.option("--flowline-origin", type=float, metavar="M",
                         help="Flowline distance (m from its first vertex) of the table's "
                              "distance 0 [default: the first vertex for +1, the last for -1]."),
        ]
        if date:
            opts.append(click.option("--date", metavar="YYYYMMDD",
                                     help="Date column of a profile table (needed when it "
                                          "holds several)."))
        for opt in reversed(opts):
            f = opt(f)
        return f

    return deco


@click.command("termini-from-positions")
@click.argument("positions", type=click.Path(dir_okay=False))
@click.option("--flowline", required=True, type=click.Path(dir_okay=False),
              help="The flowline the positions are measured along (vector line, any CRS).")
@click.option("--sign", required=True, type=click.Choice(["+1", "-1"]), callback=_sign,
              help="+1: the file's positions grow in the flowline's own direction (first vertex "
                   "to last); -1: against it.")
@click.option("--origin", type=float, metavar="M",
              help="Flowline distance (m from its first vertex) of position 0 [default: the "
                   "first vertex for --sign +1, the last for -1].")
@click.option("--half-width", type=float, metavar="M",
              help="Half the length of each line (m) [default: 3000; with --fjord, far enough "
                   "to reach its walls].")
@click.option("--fjord", type=click.Path(dir_okay=False),
              help="Fjord polygon: each line is clipped to it (the piece crossing the flowline).")
@click.option("--position-column", metavar="NAME",
              help="Column of the positions (m) [default: position_m, else the one column "
                   "named '... position ...' that is not relative, a change or a rate].")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Output GeoJSON (RFC 7946 lon/lat): one dated line per position.")
@overwrite_opt
@json_opt
def termini_from_positions(positions, flowline, sign, origin, half_width, fjord, position_column,
                           output, overwrite, as_json):
    """Dated terminus lines from terminus positions along a flowline (e.g. MaQiT output).

    POSITIONS is a CSV of dated positions (m) along FLOWLINE: title lines before the header
    are skipped; dates come from Year, Month, Day columns or a date/time column (UTC ISO
    8601). Each position becomes a straight line perpendicular to the flowline at flowline
    distance s = origin + sign x position (m), --half-width either side or clipped to --fjord,
    with properties date (ISO 8601), position_m (as in the file) and flowline_m (s). Positions
    off the flowline (or outside the fjord) are skipped and counted. The lines serve as
    `--terminus` of `profile`, `run` and `timeseries` (the one dated nearest each acquisition
    is used). MaQiT's positions grow as the terminus retreats (up the glacier): the opposite
    sign of a terminus config's `positions` (positive = advance).

    \b
    Example (MaQiT positions grow from the first vertex of the Jakobshavn centreline, which
    is digitised from the sea up the glacier):
      melange termini-from-positions MaQiT_output_2018_2023.csv \\
          --flowline jakobshavn_centreline.shp --sign +1 -o termini.geojson
    """
    from ..errors import MelangeError
    from ..io import records
    from ..io.tables import read_positions_table, write_lines_geojson
    from ..io.vectors import read_lines, read_polygon
    from ..science.flowline import cross_lines, flowline_distance, single_line

    if not str(output).lower().endswith((".geojson", ".json")):
        raise click.BadParameter("the output is GeoJSON: name it .geojson", param_hint="-o")
    outputs = records.OutputSet({"-o": output}, (positions, flowline, fjord), overwrite)
    labels, _, pos = read_positions_table(positions, position_column)
    try:
        line = single_line([f.geometry for f in read_lines(flowline, "flowline")])
    except MelangeError as exc:
        raise MelangeError(exc.message, exc.path or flowline) from None
    fjord_poly = read_polygon(fjord) if fjord else None
    if half_width is None:
        if fjord_poly is None:
            half_width = 3000.0
        else:
            b = fjord_poly.bounds
            half_width = float(((b[2] - b[0]) ** 2 + (b[3] - b[1]) ** 2) ** 0.5)
    s = flowline_distance(pos, line.length, sign, origin)
    on = (s >= 0) & (s <= line.length)
    lines = [None] * len(s)
    if on.any():
        for i, g in zip(on.nonzero()[0], cross_lines(line, s[on], half_width, fjord_poly),
                        strict=True):
            lines[i] = g
    keep = [i for i, g in enumerate(lines) if g is not None]
    n_off, n_out = int((~on).sum()), int(on.sum()) - len(keep)
    if not keep:
        raise MelangeError(f"no position lies on the flowline{' inside the fjord' if fjord else ''} "
                           f"(flowline distances {s.min():.0f}..{s.max():.0f} m of "
                           f"{line.length:.0f} m; check --sign and --origin)", positions)
    with outputs as tmp:
        write_lines_geojson(tmp["-o"], [lines[i] for i in keep],
                            {"date": [labels[i] for i in keep],
                             "position_m": [float(pos[i]) for i in keep],
                             "flowline_m": [round(float(s[i]), 3) for i in keep]})
    summary = {"output": output, "n_lines": len(keep), "n_off_flowline": n_off,
               "n_outside_fjord": n_out, "first": labels[keep[0]], "last": labels[keep[-1]],
               "half_width_m": half_width}
    if as_json:
        from ..io.records import dumps

        click.echo(dumps(summary))
    else:
        skipped = (f"; skipped {n_off} off the flowline" if n_off else "") + (
            f", {n_out} outside the fjord" if n_out else "")
        click.echo(f"{output}: {len(keep)} terminus lines {summary['first']} .. "
                   f"{summary['last']}{skipped}")


COMMANDS = (termini_from_positions,)
