"""Generate a synthetic Greenland-wide campaign: 32 termini, 3–10 strips each, mixed seasons.

Each terminus is one synthetic fjord (its own seed and geometry, placed at Helheim); its strips
are scenes of that fjord at different dates, with a thick melange (Z0 10–27 m) when the
terminus-position series says the terminus advances and a thin one (2–8 m) when it retreats.
A few strips are broken on purpose: a truncated file, an all-nodata strip, a strip far from the
fjord (skipped) and a strip outside the tide series (failed).

Writes, under OUT (default benchmarks/data/campaign):
  <id>/inputs/   fjord, rock segments, mosaic, geoid, merged tide CSV, dated terminus lines,
                 terminus positions CSV
  <id>/strips/   SETSM strips and their meta.txt
  config/<id>.toml
  truth.csv      one row per strip: terminus, strip, date, state, true Z0 and offset

Usage: python benchmarks/campaign.py [OUT] [--termini 32] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from melange_cli.science.classify import classify
from melange_cli.synthetic.strips import SceneSpec
from melange_cli.synthetic.write_strips import write_scene

REGIONS = ("NW", "CW", "SE", "CE")
DAY = 86400.0


def positions_series(rng, years=range(2013, 2023)):
    """Daily terminus positions (m): advance in winter–spring, retreat in summer–autumn."""
    t = pd.date_range(f"{min(years)}-01-01", f"{max(years)}-12-31", freq="1D", tz="UTC")
    doy = t.day_of_year.to_numpy()
    turn_adv = rng.integers(150, 200)  # day the retreat starts
    turn_ret = rng.integers(280, 320)  # day the advance starts again
    rate_adv, rate_ret = rng.uniform(3, 8), rng.uniform(6, 15)
    step = np.where((doy >= turn_adv) & (doy < turn_ret), -rate_ret, rate_adv)
    pos = np.cumsum(step) + rng.normal(0, 1.0, doy.size)
    return t, pos


def _dates(rng, n, t, pos):
    """n acquisition dates (Mar–Oct 2013–2022), with their terminus state."""
    secs = (t - pd.Timestamp(0, tz="UTC")) / pd.Timedelta(seconds=1)
    out = []
    while len(out) < n:
        d = pd.Timestamp(year=int(rng.integers(2013, 2023)), month=int(rng.integers(3, 11)),
                         day=int(rng.integers(1, 29)), hour=int(rng.integers(12, 17)),
                         minute=int(rng.integers(0, 60)), tz="UTC")
        if any(abs((d - o).days) < 5 for o, _ in out):
            continue
        st = classify(secs.to_numpy(), pos, d.timestamp(), tolerance_m=3.0).state
        out.append((d, st))
    return sorted(out)


def make_terminus(k: int, out: Path, rng) -> list[dict]:
    tid = f"t{k:02d}"
    base = out / tid
    (base / "inputs").mkdir(parents=True, exist_ok=True)
    (base / "strips").mkdir(exist_ok=True)
    geom = dict(seed=100 + k, fjord_angle_deg=float(rng.uniform(-60, 60)),
                curvature_per_km=float(rng.choice([0.0, 0.0, 0.05, -0.05])),
                terminus_obliquity_deg=float(rng.uniform(-20, 20)))
    t, pos = positions_series(rng)
    pd.DataFrame({"time": t.strftime("%Y-%m-%dT%H:%M:%SZ"), "position_m": pos.round(2)}).to_csv(
        base / "inputs" / "terminus_positions.csv", index=False)
    rows, tides, lines = [], [], []
    for d, st in _dates(rng, int(rng.integers(3, 11)), t, pos):
        z0 = float(rng.uniform(10, 27) if st == "advance" else rng.uniform(2, 8)
                   if st == "retreat" else rng.uniform(2, 27))
        spec = SceneSpec(size="small", acquisition=d.strftime("%Y-%m-%dT%H:%M:%SZ"), z0_m=z0,
                         offset_m=float(rng.uniform(-3, 3)), **geom)
        with tempfile.TemporaryDirectory(dir=out) as tmp:
            scene = write_scene(spec, Path(tmp) / "s")
            truth = json.loads((scene / "truth.json").read_text())
            for f in (truth["files"]["strip"], truth["files"]["meta"]):
                shutil.move(scene / f, base / "strips" / f)
            tides.append(pd.read_csv(scene / "tide.csv"))
            lines += json.loads((scene / "terminus.geojson").read_text())["features"]
            if not (base / "inputs" / "fjord.geojson").exists():
                for f in ("fjord", "rock_segments", "mosaic", "geoid_tif"):
                    shutil.move(scene / truth["files"][f], base / "inputs" / truth["files"][f])
                seaward = truth["seaward_xy"]
        rows.append(dict(terminus_id=tid, strip=truth["files"]["strip"], date=d.isoformat(),
                         state=st, z0_m=truth["z0_m"], offset_m=truth["offset_m"], broken=""))
    pd.concat(tides).drop_duplicates("time").sort_values("time").to_csv(
        base / "inputs" / "tide.csv", index=False)
    strip_dates = {r["date"][:10] for r in rows}
    feats, seen = [], set()
    for f in lines:  # true lines at the strip dates, decoys only where they cannot be confused
        date = f["properties"]["date"]
        near = min(abs((pd.Timestamp(date) - pd.Timestamp(s)).days) for s in strip_dates)
        if date in seen or (date not in strip_dates and near < 10):
            continue
        seen.add(date)
        feats.append(f)
    doc = {"type": "FeatureCollection", "features": feats,
           "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::3413"}}}
    (base / "inputs" / "terminus.geojson").write_text(json.dumps(doc))
    cfg = out / "config" / f"{tid}.toml"
    cfg.parent.mkdir(exist_ok=True)
    cfg.write_text("\n".join([
        f'id = "{tid}"', f'name = "Synthetic terminus {k}"', f'region = "{REGIONS[k % 4]}"',
        f'fjord = "../{tid}/inputs/fjord.geojson"', f"seaward = [{seaward[0]}, {seaward[1]}]",
        f'rock = "../{tid}/inputs/rock_segments.geojson"',
        f'mosaic = ["../{tid}/inputs/mosaic_10m.tif"]',
        f'terminus = "../{tid}/inputs/terminus.geojson"',
        f'geoid = "../{tid}/inputs/geoid_egm_like.tif"', f'tide = "../{tid}/inputs/tide.csv"',
        f'positions = "../{tid}/inputs/terminus_positions.csv"', f'strips = "../{tid}/strips"',
        "", "[classify]", "window_days = 60.0", "tolerance_m = 3.0", ""]))
    return rows


def break_some(out: Path, rows: list[dict], rng) -> None:
    """Truncate one strip, blank one, move one away from its fjord, date one beyond its tides."""
    import rasterio

    picks = rng.choice(len(rows), size=4, replace=False)
    kinds = ("truncated", "all-nodata", "far-away", "no-tide")
    for i, kind in zip(picks, kinds, strict=True):
        r = rows[i]
        p = out / r["terminus_id"] / "strips" / r["strip"]
        r["broken"] = kind
        if kind == "truncated":
            p.write_bytes(p.read_bytes()[:5000])
        elif kind in ("all-nodata", "far-away"):
            with rasterio.open(p) as src:
                prof, arr = src.profile, src.read(1)
            if kind == "all-nodata":
                arr[:] = prof["nodata"]
            else:
                t = prof["transform"]
                prof["transform"] = rasterio.Affine(t.a, t.b, t.c + 300_000, t.d, t.e, t.f)
            p.unlink()
            with rasterio.open(p, "w", **prof) as dst:
                dst.write(arr, 1)
        else:
            meta = p.with_name(p.name.replace("_dem.tif", "_meta.txt"))
            meta.write_text(meta.read_text().replace(r["date"][:4], "2030"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", default="benchmarks/data/campaign")
    ap.add_argument("--termini", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    out = Path(a.out)
    if out.exists():
        print(f"{out} exists; remove it to regenerate", file=sys.stderr)
        return 1
    out.mkdir(parents=True)
    rng = np.random.default_rng(a.seed)
    t0 = time.perf_counter()
    rows = []
    for k in range(1, a.termini + 1):
        rows += make_terminus(k, out, rng)
        print(f"\rterminus {k}/{a.termini}: {len(rows)} strips", end="", file=sys.stderr)
    break_some(out, rows, rng)
    pd.DataFrame(rows).to_csv(out / "truth.csv", index=False)
    print(f"\n{len(rows)} strips over {a.termini} termini in {time.perf_counter() - t0:.0f} s "
          f"-> {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
