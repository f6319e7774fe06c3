"""The campaign page of ``melange summarize --html``: one self-contained HTML file.

Everything is inline (figures as base64 PNG, CSS and JavaScript in the page), so the file can
be mailed or opened offline and fetches nothing. Sections: a map of the termini (each at the
centroid of its fjord polygon, from the terminus config the catalog's ``<csv>.meta.json``
names), Z0, H0 and F/W against time per terminus by terminus state, the paper's Fig. 7b
(:func:`melange_cli.io.figures.plot_summary`), a sortable table of every strip with its status
and reason, and the summary table. Every text taken from the data is HTML-escaped.
"""

from __future__ import annotations

import base64
import io
import json
import logging
import math
from collections.abc import Iterable
from dataclasses import dataclass
from datetime import UTC, datetime
from html import escape
from pathlib import Path

log = logging.getLogger("melange_cli")

STRIP_COLUMNS = (
    "terminus_id", "strip_id", "acquisition_time", "sensor", "state", "status", "reason",
    "z0_m", "z0_spread_m", "h0_m", "h0_low_m", "h0_high_m", "fw_n_per_m", "sea_level_ok",
    "offset_m",
)
# digits shown per column (the sort uses the full value); F/W columns are shown in 10⁶ N/m
_DIGITS = {"z0_m": 2, "z0_spread_m": 2, "h0_m": 1, "h0_low_m": 1, "h0_high_m": 1,
           "offset_m": 2, "z0_mean_m": 2, "h0_extreme_m": 1, "h0_extreme_low_m": 1,
           "h0_extreme_high_m": 1}
_MEGA = ("fw_n_per_m", "fw_low_n_per_m", "fw_high_n_per_m", "fw_mean_of_strips_n_per_m")


@dataclass
class Site:
    """One terminus of the campaign: where it is (lon/lat degrees, None when unknown), where
    that came from (or why it is unknown), and the Z0 error (m) its catalog was made with."""

    terminus_id: str
    name: str = ""
    region: str = ""
    lon: float | None = None
    lat: float | None = None
    located_from: str = ""
    z0_error_m: float | None = None


# --------------------------------------------------------------------------- where the termini are
def read_sidecars(catalogs: Iterable[str | Path]) -> list[dict]:
    """The ``<csv>.meta.json`` of each catalog that has a readable one (others are skipped
    with a debug message: a catalog from an older version has none)."""
    from .records import meta_path

    out = []
    for c in catalogs:
        p = meta_path(c)
        try:
            rec = json.loads(p.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            log.debug("%s: no readable catalog sidecar (%s)", p, exc)
            continue
        if isinstance(rec, dict) and rec.get("terminus_id"):
            out.append(rec)
    return out


def z0_errors(sidecars: list[dict]) -> dict[str, float]:
    """Terminus id → the Z0 error (m) its config set (``[physics] z0_error``); termini whose
    config kept the default are not listed."""
    out = {}
    for rec in sidecars:
        value = ((rec.get("settings") or {}).get("physics") or {}).get("z0_error")
        if isinstance(value, int | float) and math.isfinite(value):
            out.setdefault(str(rec["terminus_id"]), float(value))
    return out


def _fjord_lonlat(config: Path) -> tuple[float, float]:
    """Longitude and latitude (degrees) of the centroid of the fjord polygon of a terminus
    config, the centroid taken in the config's polar stereographic CRS."""
    import numpy as np

    from ..errors import MelangeError
    from ..geo import to_crs, use_pipeline_crs
    from .configs import read_toml
    from .vectors import polar_crs_of, read_polygon

    doc = read_toml(config, "terminus config")
    if not isinstance(doc.get("fjord"), str):
        raise MelangeError("names no fjord file", config)
    fjord = (config.parent / doc["fjord"]).resolve()
    crs = doc["crs"] if isinstance(doc.get("crs"), str) else polar_crs_of(fjord)
    with use_pipeline_crs(crs):
        c = read_polygon(fjord).centroid
    lon, lat = (float(v[0]) for v in to_crs(np.array([c.x]), np.array([c.y]), crs, "EPSG:4326"))
    if not (math.isfinite(lon) and math.isfinite(lat)):
        raise MelangeError(f"the fjord centroid does not transform from {crs} to lon/lat", fjord)
    return lon, lat


def _config_for(tid: str, sidecars: list[dict]) -> tuple[Path | None, str]:
    """The terminus config of ``tid``: the one a catalog sidecar names for it, else
    ``<id>.toml`` beside a config another sidecar names; None with the reason when neither."""
    named = [Path(r["config"]) for r in sidecars
             if str(r["terminus_id"]) == tid and isinstance(r.get("config"), str)]
    for p in named:
        if p.is_file():
            return p, ""
    folders = {Path(r["config"]).parent for r in sidecars if isinstance(r.get("config"), str)}
    for folder in sorted(folders):
        p = folder / f"{tid}.toml"
        if p.is_file():
            return p, ""
    if named:
        return None, f"its config {named[0]} is not found"
    return None, "no catalog sidecar (<csv>.meta.json) names a terminus config for it"


def locate_termini(catalog, sidecars: list[dict]) -> list[Site]:
    """One :class:`Site` per terminus of ``catalog`` (DataFrame of catalog rows), sorted by id,
    located at its fjord polygon's centroid where its terminus config can be read."""
    from ..errors import MelangeError

    errors = z0_errors(sidecars)
    sites = []
    for tid, g in catalog.groupby(catalog["terminus_id"].astype(str), sort=True):
        site = Site(tid, _first_text(g, "terminus_name"), _first_text(g, "region"),
                    z0_error_m=errors.get(tid))
        config, why = _config_for(tid, sidecars)
        if config is None:
            site.located_from = f"no location: {why}"
        else:
            try:
                site.lon, site.lat = _fjord_lonlat(config)
                site.located_from = f"fjord centroid, {config.name}"
            except MelangeError as exc:
                site.located_from = f"no location: {exc}"
        sites.append(site)
    return sites


def _first_text(g, column: str) -> str:
    if column not in g:
        return ""
    v = g[column].dropna()
    return str(v.iloc[0]) if len(v) else ""


# --------------------------------------------------------------------------- figures and cells
def _figure_uri(draw, data, **kwargs) -> str:
    """The figure ``draw(data, buffer, **kwargs)`` writes, as a data: URI (base64 PNG)."""
    buf = io.BytesIO()
    draw(data, buf, **kwargs)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _number(v) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _cell(column: str, v) -> str:
    """One ``<td>``: the value shown rounded (F/W in 10⁶ N/m), the full value in data-v."""
    boolean = isinstance(v, bool) or getattr(getattr(v, "dtype", None), "kind", "") == "b"
    x = None if boolean or isinstance(v, str) else _number(v)
    if x is not None:
        if column in _MEGA:
            shown = f"{x / 1e6:.2f}"
        elif column in _DIGITS:
            shown = f"{x:.{_DIGITS[column]}f}"
        else:
            shown = f"{x:g}"
        return f'<td class="num" data-v="{x!r}">{escape(shown)}</td>'
    text = "" if v is None or (isinstance(v, float) and math.isnan(v)) else str(v)
    if text in ("<NA>", "nan", "NaT"):
        text = ""
    shown = text
    if column == "acquisition_time" and len(text) >= 16 and text[10] == "T":
        shown = f"{text[:10]} {text[11:16]}"  # minutes; the full time in the tooltip and sort
    return (f'<td class="c-{escape(column)}" data-v="{escape(text)}" title="{escape(text)}">'
            f"{escape(shown)}</td>")


def _header(column: str) -> str:
    unit = " (10⁶ N/m)" if column in _MEGA else ""
    return (f'<th scope="col" data-col="{escape(column)}" tabindex="0" '
            f'title="click to sort">{escape(column)}{escape(unit)}</th>')


def _table(frame, columns: Iterable[str], table_id: str, row_class=None) -> str:
    cols = [c for c in columns if c in frame.columns]
    rows = []
    for rec in frame[cols].to_dict("records"):
        cls = f' class="{escape(row_class(rec))}"' if row_class else ""
        rows.append(f"<tr{cls}>" + "".join(_cell(c, rec[c]) for c in cols) + "</tr>")
    return (f'<div class="scroll"><table class="sortable" id="{escape(table_id)}">'
            f'<thead><tr>{"".join(_header(c) for c in cols)}</tr></thead>'
            f'<tbody>{"".join(rows)}</tbody></table></div>')


def _status_class(rec: dict) -> str:
    return f"status-{rec.get('status') or 'none'}"


# --------------------------------------------------------------------------- the page
def campaign_page(catalog, summary, sites: list[Site], catalogs: Iterable[str | Path] = ()
                  ) -> str:
    """The whole page as one HTML string.

    Parameters
    ----------
    catalog : pandas.DataFrame
        Every strip row of the catalogs (each strip once per terminus).
    summary : pandas.DataFrame
        The summary rows (``summary.csv``).
    sites : list of Site
        From :func:`locate_termini`.
    catalogs : iterable of path
        The catalog CSVs, named in the page's header.
    """

    from ..config import Z0_ERROR_M
    from ..science.summary import usable
    from ..versions import package_version
    from .figures import plot_summary

    use = usable(catalog)
    in_fig = sorted(use["terminus_id"].astype(str).unique())
    colours = dict(zip(in_fig, (f"C{i % 10}" for i in range(len(in_fig))), strict=True))
    tids = catalog["terminus_id"].astype(str)
    status = catalog["status"].fillna("").astype(str)
    n_total, n_ok = len(catalog), int((status == "ok").sum())

    site_rows, note, map_uri = _termini_parts(sites, tids, status, use, colours)
    series = _series_parts(catalog, sites, tids)
    fig7_uri = _figure_uri(plot_summary, catalog, atomic=False, fmt="png")

    names = "".join(f"<li><code>{escape(str(c))}</code></li>" for c in catalogs)
    counts = status.value_counts()
    count_words = ", ".join(f"{int(n)} {escape(k or 'no status')}" for k, n in counts.items())
    created = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    title = f"Mélange campaign: {n_total} strips over {len(sites)} termini"
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{escape(title)}</title>
<style>{_CSS}</style>
</head>
<body>
<header>
<h1>{escape(title)}</h1>
<p>{count_words}; {len(use)} strip(s) enter the summary (status ok, terminus advancing or
retreating). Made {escape(created)} by melange_cli {escape(package_version())} from:</p>
<ul class="catalogs">{names}</ul>
<nav><a href="#map">map</a> · <a href="#series">series</a> · <a href="#fig7b">Fig. 7b</a> ·
<a href="#strips">strips</a> · <a href="#summary">summary</a></nav>
</header>
<section id="map">
<h2>Termini</h2>
<p>Each terminus at the centroid of its fjord polygon (from the terminus config the catalog's
<code>.meta.json</code> names), in longitude and latitude; markers coloured as in Fig. 7b
(grey: no strip enters the summary).</p>
{note}
<img src="{map_uri}" alt="map of the termini">
<div class="scroll"><table id="termini"><thead><tr><th>terminus_id</th><th>name</th><th>region</th>
<th>strips</th><th>ok</th><th>in summary</th><th>lon (°E)</th><th>lat (°N)</th>
<th>Z0 error (m)</th><th>location</th></tr></thead>
<tbody>{"".join(site_rows)}</tbody></table></div>
</section>
<section id="series">
<h2>Z0, H0 and F/W against time</h2>
<p>Red ▲ terminus advancing, black ○ retreating, grey □ state unknown or mixed; lighter markers:
flagged strips. Error bars: Z0 ± the Z0 error (vertical accuracy of registered ArcticDEM,
{Z0_ERROR_M:g} m unless the terminus config sets another); H0 and F/W with the strip's bounds.</p>
{"".join(series)}
</section>
<section id="fig7b">
<h2>Fig. 7b: Z0, H0 and F/W by terminus state</h2>
<img src="{fig7_uri}" alt="Z0 against date by terminus state (paper Fig. 7b)">
</section>
<section id="strips">
<h2>All strips</h2>
<p>{n_total} rows ({n_ok} ok). Click a column header to sort (again to reverse); empty cells
sort last. F/W in 10⁶ N/m.</p>
{_table(catalog, STRIP_COLUMNS, "strip-table", _status_class)}
</section>
<section id="summary">
<h2>Summary by terminus and state</h2>
<p>The rows of the summary CSV: H0 and F/W with bounds computed from the mean Z0 of each group
(default constants), beside the mean of the strips' F/W.</p>
{_table(summary, list(summary.columns), "summary-table")}
</section>
<script>{_JS}</script>
</body>
</html>
"""


def _termini_parts(sites, tids, status, use, colours) -> tuple[list[str], str, str]:
    """The termini table's rows, the note on termini without a location, and the map's URI."""
    from ..config import Z0_ERROR_M
    from .figures import plot_termini_map

    site_rows = []
    for s in sites:
        sel = tids == s.terminus_id
        where = ("" if s.lon is None else f"{s.lon:.3f}", "" if s.lat is None else f"{s.lat:.3f}")
        cls = "" if s.lon is not None else ' class="unlocated"'
        site_rows.append(
            f"<tr{cls}><td>{escape(s.terminus_id)}</td><td>{escape(s.name)}</td>"
            f"<td>{escape(s.region)}</td><td class='num'>{int(sel.sum())}</td>"
            f"<td class='num'>{int((sel & (status == 'ok')).sum())}</td>"
            f"<td class='num'>{int((use['terminus_id'].astype(str) == s.terminus_id).sum())}</td>"
            f"<td class='num'>{escape(where[0])}</td><td class='num'>{escape(where[1])}</td>"
            f"<td class='num'>{(Z0_ERROR_M if s.z0_error_m is None else s.z0_error_m):g}</td>"
            f"<td>{escape(s.located_from)}</td></tr>")
    unlocated = [s.terminus_id for s in sites if s.lon is None]
    which = "1 terminus" if len(unlocated) == 1 else f"{len(unlocated)} termini"
    note = (f'<p class="warn">No location found for {which} '
            f'({escape(", ".join(unlocated))}): listed below without a marker.</p>'
            if unlocated else "")
    map_uri = _figure_uri(plot_termini_map, sites, colours=colours, fmt="png")
    return site_rows, note, map_uri


def _series_parts(catalog, sites, tids) -> list[str]:
    """Each terminus's heading and its Z0/H0/F/W figure (or why strips are left out)."""
    import numpy as np
    import pandas as pd

    from .figures import plot_terminus_series

    series = []
    t = pd.to_datetime(catalog["acquisition_time"], utc=True, format="ISO8601", errors="coerce")
    z0 = pd.to_numeric(catalog["z0_m"], errors="coerce")
    for s in sites:
        sel = (tids == s.terminus_id).to_numpy()
        plotted = sel & t.notna().to_numpy() & np.isfinite(z0.to_numpy())
        head = f"{s.terminus_id}" + (f" — {s.name}" if s.name else "")
        series.append(f'<h3 id="series-{escape(s.terminus_id)}">{escape(head)}</h3>')
        if plotted.any():
            uri = _figure_uri(plot_terminus_series, catalog[plotted], title=head,
                              z0_error_m=s.z0_error_m, fmt="png")
            series.append(f'<img src="{uri}" alt="Z0, H0 and F/W of {escape(s.terminus_id)} '
                          f'against time">')
        left = int(sel.sum() - plotted.sum())
        if left:
            series.append(f'<p class="note">{left} of {int(sel.sum())} strip(s) not plotted '
                          "(no Z0 or no acquisition time: see the strips table).</p>")
    return series


def write_page(path: str | Path, page: str) -> None:
    """Write the page (UTF-8) straight to ``path``, a temporary of the caller's OutputSet."""
    Path(path).write_text(page, encoding="utf-8")


_CSS = """
body { font: 15px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; color: #1d2429;
       margin: 0 auto; max-width: 1440px; padding: 0 24px 48px; background: #fbfbfa; }
h1 { font-size: 1.6em; margin: 24px 0 4px; }
h2 { font-size: 1.25em; border-bottom: 2px solid #d8dde1; padding-bottom: 4px; margin-top: 36px; }
h3 { font-size: 1.05em; margin: 24px 0 4px; }
header p, section > p { max-width: 900px; }
nav a { color: #0b5cad; }
code { font-size: 0.9em; }
ul.catalogs { margin: 4px 0 10px; }
img { max-width: 100%; height: auto; display: block; margin: 8px 0; background: white;
      border: 1px solid #e2e5e8; }
.scroll { overflow: auto; max-height: 640px; border: 1px solid #d8dde1; background: white; }
table { border-collapse: collapse; font-size: 13px; width: 100%; }
th, td { padding: 3px 8px; border-bottom: 1px solid #eceff1; text-align: left;
         vertical-align: top; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
thead th { position: sticky; top: 0; background: #eef1f4; white-space: nowrap; z-index: 1; }
table.sortable thead th { cursor: pointer; user-select: none; }
table.sortable thead th:hover { background: #dde3e9; }
table.sortable thead th::after { content: " ↕"; color: #9aa5af; }
table.sortable thead th[aria-sort="ascending"]::after { content: " ▲"; color: #1d2429; }
table.sortable thead th[aria-sort="descending"]::after { content: " ▼"; color: #1d2429; }
td.c-strip_id { word-break: break-all; min-width: 14em; max-width: 26em; }
td.c-acquisition_time { white-space: nowrap; }
td.c-reason { min-width: 18em; max-width: 34em; }
tbody tr:nth-child(even) { background: #f7f8f9; }
tr.status-failed td { background: #fdecea; }
tr.status-flagged td { background: #fff6dc; }
tr.status-skipped td { color: #6b757d; }
tr.unlocated td { color: #8a4b00; }
p.warn { background: #fff6dc; border-left: 4px solid #e0a800; padding: 6px 10px; }
p.note { color: #5a636b; font-size: 0.9em; }
#selftest { display: block; font-family: monospace; margin: 12px 0; }
"""

# Sorting from the cells' data-v (numeric when every non-empty value of the column is a number;
# empty cells last in both directions; stable, so ties keep the previous order). The page runs
# a self-test of the sort when opened as page.html#selftest and writes the result into
# <output id="selftest">, for a headless browser to read back.
_JS = r"""
(function () {
  "use strict";
  function key(cell) {
    var v = cell.getAttribute("data-v");
    return v === null ? cell.textContent : v;
  }
  function isNumeric(rows, col) {
    return rows.every(function (r) {
      var k = key(r.cells[col]);
      return k === "" || !isNaN(Number(k));
    });
  }
  function sortTable(table, col, dir) {
    var body = table.tBodies[0];
    var rows = Array.prototype.slice.call(body.rows);
    var numeric = isNumeric(rows, col);
    rows.sort(function (a, b) {
      var x = key(a.cells[col]), y = key(b.cells[col]);
      if (x === "" || y === "") { return (x === "") - (y === ""); }
      return dir * (numeric ? Number(x) - Number(y) : x.localeCompare(y));
    });
    rows.forEach(function (r) { body.appendChild(r); });
    Array.prototype.forEach.call(table.tHead.rows[0].cells, function (th, i) {
      if (i === col) { th.setAttribute("aria-sort", dir > 0 ? "ascending" : "descending"); }
      else { th.removeAttribute("aria-sort"); }
    });
  }
  function onHeader(table, th) {
    var dir = th.getAttribute("aria-sort") === "ascending" ? -1 : 1;
    sortTable(table, th.cellIndex, dir);
  }
  document.querySelectorAll("table.sortable").forEach(function (table) {
    Array.prototype.forEach.call(table.tHead.rows[0].cells, function (th) {
      th.addEventListener("click", function () { onHeader(table, th); });
      th.addEventListener("keydown", function (e) {
        if (e.key === "Enter" || e.key === " ") { e.preventDefault(); onHeader(table, th); }
      });
    });
  });

  function column(table, name) {
    var th = table.querySelector('thead th[data-col="' + name + '"]');
    if (!th) { throw new Error("no column " + name); }
    var values = Array.prototype.map.call(table.tBodies[0].rows, function (r) {
      return key(r.cells[th.cellIndex]);
    });
    return { th: th, values: values };
  }
  function ordered(values, numeric, dir) {
    var filled = values.filter(function (v) { return v !== ""; });
    if (values.slice(0, filled.length).some(function (v) { return v === ""; })) { return false; }
    for (var i = 1; i < filled.length; i++) {
      var c = numeric ? Number(filled[i]) - Number(filled[i - 1])
                      : filled[i].localeCompare(filled[i - 1]);
      if (dir * c < 0) { return false; }
    }
    return true;
  }
  function selftest() {
    var table = document.getElementById("strip-table");
    var checks = [["z0_m", true, 1], ["z0_m", true, -1], ["terminus_id", false, 1],
                  ["status", false, 1]];
    var failed = [];
    checks.forEach(function (c) {
      var col = column(table, c[0]);
      if (c[2] < 0 && col.th.getAttribute("aria-sort") !== "ascending") { col.th.click(); }
      col.th.click();
      var after = column(table, c[0]);
      var want = c[2] > 0 ? "ascending" : "descending";
      if (after.th.getAttribute("aria-sort") !== want || !ordered(after.values, c[1], c[2])) {
        failed.push(c[0] + " " + want);
      }
    });
    var out = document.createElement("output");
    out.id = "selftest";
    var n = table.tBodies[0].rows.length;
    out.textContent = failed.length ? "selftest FAILED: " + failed.join(", ")
                                    : "selftest ok: " + checks.length + " sorts of " + n + " rows";
    document.body.insertBefore(out, document.body.firstChild);
    console.log("melange " + out.textContent);
  }
  if (window.location.hash === "#selftest") { selftest(); }
})();
"""
