"""Nuth–Kääb co-registration: ours (melange_cli.science.stable_terrain) against xdem's NuthKaab.

```
.venv/bin/python benchmarks/bench_coregister_xdem.py                # ours only (no xdem in .venv)
PYTHONPATH=. /path/to/xdem-venv/bin/python benchmarks/bench_coregister_xdem.py   # both
```

xdem does not install with requirements/lock.txt (every release that supports numpy 2 needs
geoutils with pandas < 3; the lock has pandas 3.1.2), so it is run from a separate virtual
environment (``pip install xdem``) with this checkout on ``PYTHONPATH``. Appends one row per
back end to ``results/coregister_xdem.csv``.

The scene is xdem-data's Longyearbyen crop in ../shared/realdata, whose georeferencing was moved
+20 m east and north (pixels untouched); the reference is the same pixels 20 m back (as in
tests/test_stable_terrain.py), all of it stable terrain. ``shift_x_m``/``shift_y_m``: what is
added to the shifted DEM's coordinates to align it (truth −20, −20); ``dz_m``: the vertical
shift, reference − aligned (truth 0). ``nmad_after_m``: NMAD of reference − aligned over the
reference's valid pixels, the aligned DEM sampled bilinearly (``Grid.bilinear``) at the
fitted shift for both back ends; ``nmad_after_own_m``: the back end's own figure.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
from _results import append_rows  # noqa: E402

CROP = ROOT.parent / "shared" / "realdata" / "dem" / "xdem_longyearbyen"
SHIFTED = CROP / "shifted_reprojected_xoff20.0_yoff20.0.tif"
TRUTH = (-20.0, -20.0, 0.0)


def load():
    """The shifted crop and the reference, as Grids (EPSG:25833, NaN for no data)."""
    import rasterio

    from melange_cli.io.rasters import Grid

    with rasterio.open(SHIFTED) as src:
        v = src.read(1).astype(float)
        v[v == src.nodata] = np.nan
        t, crs = src.transform, src.crs.to_string()
    return Grid(v, t.c, t.f, t.a, -t.e, crs), Grid(v, t.c - 20, t.f - 20, t.a, -t.e, crs)


def nmad_after(ref, shifted, sx: float, sy: float) -> float:
    """NMAD (m) of reference − shifted DEM moved by (sx, sy), at the reference's pixels."""
    from melange_cli.science.register import nmad

    x, y = np.meshgrid(*ref.centres())
    dh = ref.values - shifted.bilinear(x - sx, y - sy)
    return nmad(dh[np.isfinite(dh)])


def ours(ref, shifted) -> dict:
    from melange_cli.science import stable_terrain as st

    gx, gy = st.gradient(ref.values, ref.dx)
    x, y = np.meshgrid(*ref.centres())
    ok = np.isfinite(gx) & np.isfinite(gy)
    co = st.nuth_kaab(x[ok], y[ok], ref.values[ok], gx[ok], gy[ok], shifted.bilinear)
    import scipy

    return dict(backend="ours", version=f"numpy {np.__version__}, scipy {scipy.__version__}",
                shift_x_m=co.shift_x_m, shift_y_m=co.shift_y_m,
                dz_m=co.dz_m, nmad_before_m=co.nmad_before_m,
                nmad_after_own_m=co.nmad_after_m)


def xdem_nuth_kaab(ref, shifted) -> dict:
    import xdem
    from rasterio.transform import from_origin

    from melange_cli.science.register import nmad

    def dem(g):
        return xdem.DEM.from_array(g.values.astype("float32"), from_origin(g.x0, g.y0, g.dx, g.dy),
                                   g.crs, nodata=-9999.0)

    r, s = dem(ref), dem(shifted)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # affine's `*` deprecation, from rasterio/geoutils
        nk = xdem.coreg.NuthKaab()
        nk.fit(r, s, random_state=42)
        out = nk.meta["outputs"]["affine"]
        after = (r - nk.apply(s).reproject(r)).data.compressed()
        before = (r - s.reproject(r)).data.compressed()
    import geoutils
    import pandas

    version = f"xdem {xdem.__version__}, geoutils {geoutils.__version__}, pandas {pandas.__version__}"
    return dict(backend="xdem", version=version, shift_x_m=float(out["shift_x"]),
                shift_y_m=float(out["shift_y"]), dz_m=float(out["shift_z"]),
                nmad_before_m=nmad(before), nmad_after_own_m=nmad(after))


def main() -> int:
    if not SHIFTED.exists():
        print(f"{SHIFTED} is absent: nothing to compare")
        return 1
    shifted, ref = load()
    backends = [ours]
    try:
        import xdem  # noqa: F401

        backends.append(xdem_nuth_kaab)
    except ImportError:
        print("xdem is not installed here: ours only")
    rows = []
    for fn in backends:
        r = fn(ref, shifted)
        r["nmad_after_m"] = nmad_after(ref, shifted, r["shift_x_m"], r["shift_y_m"])
        r["error_m"] = float(np.hypot(r["shift_x_m"] - TRUTH[0], r["shift_y_m"] - TRUTH[1]))
        rows.append({k: (round(v, 6) if isinstance(v, float) else v) for k, v in r.items()})
        print(rows[-1])
    append_rows(ROOT / "benchmarks" / "results" / "coregister_xdem.csv", rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
