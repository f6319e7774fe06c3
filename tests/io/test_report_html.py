"""The campaign page of `melange summarize --html`: self-contained, escaped, and rendering in a
real headless browser (Chromium) with a working sort and no console error.

The browser tests skip, saying so, when no Chromium binary is on PATH (.ci/run installs one
when it runs as root with apt-get).
"""

from __future__ import annotations

import csv
import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from click.testing import CliRunner

from melange_cli.cli import cli
from tests.conftest import ROOT, SAMPLE

CONFIG = ROOT / "config" / "termini" / "sample_helheim.toml"
STRIP = next(SAMPLE.glob("SETSM_*_dem.tif"), None)
pytestmark = pytest.mark.skipif(STRIP is None, reason="no sample scene")
BROWSER = next((b for b in (shutil.which(n) for n in ("chromium", "chromium-browser",
                                                      "google-chrome")) if b), None)
needs_browser = pytest.mark.skipif(
    BROWSER is None, reason="no chromium, chromium-browser or google-chrome on PATH: the "
                            "campaign page is not checked in a browser (apt-get install chromium)")
EVIL = 'sea level <script>alert("x")</script> & no rock'
NAME = "Jakobshavn <synthetic> & co"
# terminus, name, region, time, state, status, Z0 (m; None: a failed row)
SYNTHETIC = [
    ("jak_synth", NAME, "CW", "2019-01-10T12:00:00Z", "advance", "ok", 18.2),
    ("jak_synth", NAME, "CW", "2019-03-02T12:00:00Z", "advance", "ok", 19.1),
    ("jak_synth", NAME, "CW", "2019-07-20T12:00:00Z", "retreat", "ok", 11.0),
    ("jak_synth", NAME, "CW", "2019-08-15T12:00:00Z", "retreat", "flagged", 9.5),
    ("jak_synth", NAME, "CW", "2019-09-01T12:00:00Z", "unknown", "ok", 12.0),
    ("kanger_synth", "Kangerlussuaq", "CE", "2019-02-11T12:00:00Z", "advance", "ok", 14.0),
    ("kanger_synth", "Kangerlussuaq", "CE", "2019-06-30T12:00:00Z", "retreat", "ok", 8.0),
    ("kanger_synth", "Kangerlussuaq", "CE", "2019-07-30T12:00:00Z", "retreat", "failed", None),
]
JAKOBSHAVN_FJORD = {"type": "FeatureCollection", "features": [{
    "type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [[
        [-50.0, 69.15], [-49.8, 69.15], [-49.8, 69.22], [-50.0, 69.22], [-50.0, 69.15]]]}}]}


def _cli(*args) -> str:
    r = CliRunner().invoke(cli, [str(a) for a in args])
    assert r.exit_code == 0, r.output
    return r.output


def _synthetic_catalog(sample_csv: Path, folder: Path) -> Path:
    """A catalog of two termini made by editing the sample's row: states advance, retreat and
    unknown, a flagged and a failed row (its reason holding HTML); its sidecar names a config of
    one terminus (located), the other has none (listed without a marker)."""
    with sample_csv.open(newline="") as f:
        base = next(csv.DictReader(f))
    rows = []
    for i, (tid, name, region, t, state, status, z0) in enumerate(SYNTHETIC):
        r = dict(base, terminus_id=tid, terminus_name=name, region=region, acquisition_time=t,
                 state=state, status=status, strip_id=f"SETSM_synth_{i:02d}",
                 strip=f"/data/{tid}/SETSM_synth_{i:02d}_dem.tif", records="",
                 reason="sea-level check failed" if status == "flagged" else "")
        if z0 is None:
            r.update(dict.fromkeys(("z0_m", "z0_spread_m", "h0_m", "h0_low_m", "h0_high_m",
                                    "fw_n_per_m", "fw_low_n_per_m", "fw_high_n_per_m",
                                    "n_points"), ""), reason=EVIL)
        else:
            h = z0 / (1 - 910 / 1028)
            fw = 0.5 * 910 * (1 - 910 / 1028) * 9.81 * 0.9 * h * h
            r.update(z0_m=z0, h0_m=h, h0_low_m=0.75 * h, h0_high_m=1.25 * h, fw_n_per_m=fw,
                     fw_low_n_per_m=0.5 * fw, fw_high_n_per_m=1.6 * fw)
        rows.append(r)
    out = folder / "multi.csv"
    with out.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(base))
        w.writeheader()
        w.writerows(rows)
    (folder / "fjord_jak.geojson").write_text(json.dumps(JAKOBSHAVN_FJORD))
    (folder / "jak_synth.toml").write_text(
        f'id = "jak_synth"\nname = "{NAME}"\nregion = "CW"\nfjord = "fjord_jak.geojson"\n')
    meta = json.loads(Path(f"{sample_csv}.meta.json").read_text())
    meta.update(terminus_id="jak_synth", config=str(folder / "jak_synth.toml"),
                settings={"physics": {"z0_error": 1.5}})
    Path(f"{out}.meta.json").write_text(json.dumps(meta))
    return out


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("campaign")
    sample = d / "sample.csv"
    _cli("catalog", "--terminus", CONFIG, "-o", sample)
    multi = _synthetic_catalog(sample, d)
    page = d / "campaign.html"
    _cli("summarize", sample, multi, "-o", d / "summary.csv", "--html", page)
    return {"dir": d, "sample": sample, "multi": multi, "page": page,
            "html": page.read_text(encoding="utf-8")}


def test_page_is_self_contained_and_escaped(campaign):
    html = campaign["html"]
    assert not re.search(r"""(?:src|href)\s*=\s*["']?\s*(?:https?:)?//""", html, re.I)
    assert "@import" not in html and not re.search(r"url\(\s*['\"]?\s*(?:https?:)?//", html)
    assert "<link" not in html and "<iframe" not in html
    srcs = re.findall(r'\ssrc="([^"]*)"', html)
    assert len(srcs) >= 5 and all(s.startswith("data:image/png;base64,") for s in srcs)
    assert all(h.startswith("#") for h in re.findall(r'\shref="([^"]*)"', html))
    assert "<script>alert" not in html and "&lt;script&gt;alert(&quot;x&quot;)" in html
    assert "Jakobshavn &lt;synthetic&gt; &amp; co" in html and NAME not in html
    strips = html.split('id="strip-table"')[1].split("</table>")[0]
    assert strips.count("<tr") == 1 + 1 + len(SYNTHETIC)  # the header, the sample, the rest
    assert strips.count('class="status-failed"') == 1 and strips.count("status-flagged") == 1
    summary = html.split('id="summary-table"')[1].split("</table>")[0]
    n_summary = len((campaign["dir"] / "summary.csv").read_text().strip().splitlines()) - 1
    assert summary.count("<tr") == 1 + n_summary
    for tid in ("sample_helheim", "jak_synth", "kanger_synth"):
        assert f'id="series-{tid}"' in html
    termini = html.split('id="termini"')[1].split("</table>")[0]
    assert "fjord centroid, jak_synth.toml" in termini
    assert "fjord centroid, sample_helheim.toml" in termini
    assert re.search(r'class="unlocated"><td>kanger_synth</td>.*?no location: no catalog '
                     r"sidecar", termini)
    assert "No location found for 1 terminus (kanger_synth)" in html
    # the map's longitude and latitude: the fjord centroids
    assert re.search(r"<td>jak_synth</td>.*?<td class='num'>-49\.900</td>"
                     r"<td class='num'>69\.18\d</td><td class='num'>1\.5</td>", termini)


def test_html_written_with_the_other_outputs_or_not_at_all(campaign, tmp_path):
    args = ["summarize", str(campaign["sample"]), "-o", str(tmp_path / "s.csv"),
            "--html", str(tmp_path / "p.html")]
    bad = CliRunner().invoke(cli, [*args, "--plot", str(tmp_path / "f.xyz")])
    assert bad.exit_code == 1 and "cannot write .xyz figures" in bad.output
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    _cli(*args)
    assert (tmp_path / "p.html").stat().st_size > 10_000
    again = CliRunner().invoke(cli, [*args[:3], str(tmp_path / "t.csv"), *args[4:]])
    assert again.exit_code != 0 and not (tmp_path / "t.csv").exists()  # p.html exists


def test_a_terminus_whose_config_is_gone_is_listed_without_a_marker(campaign, tmp_path):
    import pandas as pd

    from melange_cli.io.report_html import locate_termini, read_sidecars
    from melange_cli.pipeline.catalog import read_catalog

    df = pd.DataFrame(read_catalog(campaign["sample"]))
    side = read_sidecars([campaign["sample"]])
    (site,) = locate_termini(df, side)
    assert site.lon == pytest.approx(-38.1, abs=0.5) and site.lat == pytest.approx(66.4, abs=0.5)
    side[0]["config"] = str(tmp_path / "moved.toml")
    (site,) = locate_termini(df, side)
    assert site.lon is None and site.located_from.startswith("no location: its config")


def _browser(*args: str, tmp: Path) -> subprocess.CompletedProcess:
    cmd = [BROWSER, "--headless", "--disable-gpu", "--no-sandbox", "--no-first-run",
           f"--user-data-dir={tmp / 'profile'}", "--enable-logging=stderr", "--v=0", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=180, check=False)


@needs_browser
def test_page_renders_and_sorts_in_chromium(campaign, tmp_path):
    url = campaign["page"].resolve().as_uri()
    r = _browser("--dump-dom", f"{url}#selftest", tmp=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    dom = r.stdout
    m = re.search(r'<output id="selftest">([^<]*)</output>', dom)
    assert m, "the page's self-test did not run"
    assert m.group(1) == f"selftest ok: 4 sorts of {1 + len(SYNTHETIC)} rows", m.group(1)
    assert dom.count("SETSM_synth_") >= len(SYNTHETIC) and "&lt;script&gt;alert" in dom
    console = [ln for ln in r.stderr.splitlines() if re.search(r"CONSOLE[:(]", ln)]
    assert any("melange selftest ok" in ln for ln in console), (
        "Chromium's console output was not captured: " + r.stderr[-1000:])
    others = [ln for ln in console if "melange selftest ok" not in ln]
    assert not others and "Uncaught" not in r.stderr, others

    shot = tmp_path / "page.png"
    r = _browser("--hide-scrollbars", f"--screenshot={shot}", "--window-size=1400,3000", url,
                 tmp=tmp_path)
    assert r.returncode == 0 and shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", r.stderr[-2000:]
    assert shot.stat().st_size > 50_000  # a page with figures, not a blank one
