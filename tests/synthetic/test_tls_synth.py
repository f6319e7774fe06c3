"""The synthetic TLS scanner: geometry, range-dependent density and noise, shadows, CRS, files."""



import json  # noqa: E402
from pathlib import Path  # noqa: E402

import laspy  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from melange_cli.synthetic.tls import (  # noqa: E402
    BERG,
    MELANGE,
    ROCK,
    TLSScene,
    TLSSpec,
    TruthAccumulator,
    make_atl06_tracks,
)
from melange_cli.synthetic.write_tls import write_tls_scene  # noqa: E402


@pytest.fixture(scope="module")
def sample():
    sc = TLSScene(TLSSpec(seed=5, n_points=80_000))
    return sc, sc.sample(80_000, 0)


def test_deterministic_and_chunked(sample):
    sc, c = sample
    again = TLSScene(TLSSpec(seed=5)).sample(80_000, 0)
    np.testing.assert_array_equal(c["z_ell"], again["z_ell"])
    acc = TruthAccumulator(1000.0)
    for ch in sc.iter_chunks(20_000, 60_000):
        acc.add(ch)
    assert acc.result()["n_returned"] > 50_000


def test_density_falls_with_range(sample):
    _, c = sample
    r = c["range"]
    near = np.count_nonzero((r > 500) & (r < 1000)) / (1000**2 - 500**2)
    far = np.count_nonzero((r > 3000) & (r < 3500)) / (3500**2 - 3000**2)
    assert near > 20 * far  # ~ H / r^3 per unit area
    assert r.max() <= 6000.0


def test_noise_grows_with_range(sample):
    sc, c = sample
    resid = c["z_ell"] - c["z_sea"] - sc.geoid(c["x"], c["y"])
    floating = (c["cls"] == MELANGE) | (c["cls"] == BERG)
    resid = resid - np.where(floating, sc.tide(c["t"]), 0.0)
    r = c["range"]
    s_near = resid[r < 800].std()
    s_far = resid[r > 4000].std()
    assert s_near == pytest.approx(0.02 + 0.03 * 0.5, abs=0.015)
    assert s_far > 2.5 * s_near


def test_shadows_behind_tall_icebergs(sample):
    sc, c = sample
    b = sc.bergs
    su, sv = sc.scanner_uv
    u, v = sc.to_uv(c["x"], c["y"])
    az = np.arctan2(v - sv, u - su)
    rr = np.hypot(u - su, v - sv)
    hidden = visible = 0
    for k in np.flatnonzero(b["top"] > 32):
        cu, cv = b["u"][k] - su, b["v"][k] - sv
        rc, ac = np.hypot(cu, cv), np.arctan2(cv, cu)
        half = 0.5 * np.arcsin(min(b["radius"][k] / rc, 1.0))
        cone = np.abs(np.angle(np.exp(1j * (az - ac)))) < half
        a = b["radius"][k]
        # a ray over the berg's near edge comes down to the mélange (< 20 m) this far out
        end = (rc - a) * (sc.scanner_h - 20) / (sc.scanner_h - b["top"][k])
        length = end - (rc + a)
        if length < 20:
            continue
        behind = cone & (rr > rc + a + 5) & (rr < rc + a + 0.8 * length)
        front = cone & (rr < rc - a - 5) & (rr > rc - a - 5 - 0.8 * length)
        hidden += np.count_nonzero(behind & (c["cls"] == MELANGE))
        visible += np.count_nonzero(front)
    assert visible > 30 and hidden <= 0.02 * visible


def test_known_freeboard_and_classes(sample):
    sc, c = sample
    mel = (c["cls"] == MELANGE) & (c["d_true"] < 50)
    assert np.median(c["z_sea"][mel]) == pytest.approx(sc.spec.z0_m, abs=0.3)
    assert np.count_nonzero(c["cls"] == ROCK) > 0 and np.count_nonzero(c["cls"] == BERG) > 0
    small = c["cls"] == BERG
    assert np.all((c["z_sea"][small] <= 27.0) | (c["z_sea"][small] >= 32.0))  # never near 30 m


def test_written_files(tmp_path):
    truth = write_tls_scene(tmp_path, TLSSpec(seed=2, n_points=3000), formats=("laz", "csv"))
    with laspy.open(truth["files"]["laz"]) as r:
        assert r.header.parse_crs().to_epsg() == 32624
        assert r.header.point_count == truth["n_returned"]
        assert r.header.global_encoding.gps_time_type == laspy.header.GpsTimeType.STANDARD
    head = Path(truth["files"]["csv"]).read_text()[:200]
    assert head.startswith("# crs: EPSG:32624\nx,y,z,time\n")
    t = json.loads((tmp_path / "truth.json").read_text())
    assert t["z0_m"] == pytest.approx(truth["z0_m"]) and t["scan_crs"] == "EPSG:32624"
    for name in ("fjord.geojson", "terminus.geojson", "rock_segments.geojson", "seaward.txt",
                 "mosaic_20m.tif", "geoid_3413.tif", "tide.csv"):
        assert (tmp_path / name).exists()
    assert not list(tmp_path.glob(".*partial"))


def test_atl06_tracks_truth():
    sc = TLSScene(TLSSpec(seed=4))
    tr = make_atl06_tracks(sc)
    assert tr["truth"]["crossing_beams"] == ["gt1l", "gt1r", "gt2l", "gt2r", "gt3l", "gt3r"]
    assert tr["truth"]["n_within_strong"] > 50
    assert abs(tr["truth"]["z0_strong_m"] - sc.spec.z0_m) < 1.5
    b = tr["beams"]["gt2r"]
    assert b["strength"] == "strong" and np.all(np.diff(b["x_atc"]) > 0)
