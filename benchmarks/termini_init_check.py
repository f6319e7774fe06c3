"""`melange termini init` against the hand-made configs (issue: nothing drawn by hand).

```
.venv/bin/python benchmarks/termini_init_check.py      # the sample scene and seven generated ones, ~1 min
```

For each scene: a config from one point on the mélange (the truth's seaward point, as lon/lat),
the fjord found compared with the scene's true water and mélange (coverage, and the polygon's
fraction on rock or glacier), and `melange run` on the scene's strip with the found config, the
hand-made one (drawn fjord, seaward point, rock segments, terminus lines) and the hand-made one
with rock = "auto". Appends rows to ``results/termini_init.csv``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
from _results import append_rows  # noqa: E402

from tests.pipeline.test_termini_init import SCENES, hand_config, lonlat, overlap_with_truth  # noqa: E402

MELANGE = str(ROOT / ".venv" / "bin" / "melange")
EXTRA = {"oblique_8m_north": ["--seed", "5", "--angle", "75", "--obliquity", "-25",
                              "--strip-resolution", "8"],
         "curved_2m_bergy": ["--seed", "6", "--angle", "-20", "--curvature", "-0.08",
                             "--strip-resolution", "2"],
         "straight_4m_west": ["--seed", "7", "--angle", "180", "--obliquity", "20",
                              "--strip-resolution", "4"]}


def melange(*args) -> str:
    out = subprocess.run([MELANGE, *map(str, args)], capture_output=True, text=True)
    if out.returncode:
        raise SystemExit(f"melange {' '.join(map(str, args))}: {out.stderr.strip()}")
    return out.stdout


def check(name: str, scene: Path, work: Path) -> dict:
    truth = json.loads((scene / "truth.json").read_text())
    sx, sy = truth["seaward_xy"]
    t0 = time.perf_counter()
    found = json.loads(melange("termini", "init", "--at", lonlat(sx, sy, truth["crs"]), "--mosaic",
                               scene / "mosaic_10m.tif", "--geoid", scene / "geoid_egm_like.tif",
                               "--tide", scene / "tide.csv", "--id", "found", "--json",
                               "-o", work / "cfg"))
    init_s = time.perf_counter() - t0
    ov = overlap_with_truth(scene, work / "cfg" / "found_fjord.geojson", (sx, sy), 10_000)
    strip = next(scene.glob("*_dem.tif"))
    runs = {}
    for key, cfg in (("found", work / "cfg" / "found.toml"),
                     ("hand", hand_config(scene, work / "hand.toml")),
                     ("hand_rock_auto", hand_config(scene, work / "hra.toml", "auto"))):
        runs[key] = json.loads(melange("run", strip, "--terminus-config", cfg, "-o", work / key,
                                       "--no-plot", "--json"))
    return {"scene": name, "coverage": round(ov["coverage"], 4),
            "on_land": round(ov["on_land"], 4), "on_glacier": round(ov["on_glacier"], 4),
            "area_km2": found["area_km2"], "confidence": found["confidence"],
            "init_s": round(init_s, 2), "z0_truth": round(truth["z0_m"], 3),
            "z0_found": round(runs["found"]["z0_m"], 3), "z0_hand": round(runs["hand"]["z0_m"], 3),
            "z0_hand_rock_auto": round(runs["hand_rock_auto"]["z0_m"], 3),
            "offset_truth": round(truth["offset_m"], 4),
            "offset_found": round(runs["found"]["offset_m"], 4),
            "offset_hand": round(runs["hand"]["offset_m"], 4),
            "offset_hand_rock_auto": round(runs["hand_rock_auto"]["offset_m"], 4),
            "terminus_found": runs["found"].get("terminus", ""),
            "terminus_confidence_found": runs["found"].get("terminus_confidence", "")}


def main() -> None:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        rows.append(check("sample_data/scene_small", ROOT / "sample_data" / "scene_small",
                          tmp / "sample"))
        for name, opts in {**SCENES, **EXTRA}.items():
            scene = tmp / name / "scene"
            melange("synth", "strips", scene, *opts)
            rows.append(check(name, scene, tmp / name))
            print(rows[-1], flush=True)
    append_rows(ROOT / "benchmarks" / "results" / "termini_init.csv", rows)
    for r in rows:
        print(f"{r['scene']:24s} coverage {r['coverage']:.3f} on land {r['on_land']:.3f}  "
              f"Z0 found {r['z0_found']:.3f} hand {r['z0_hand']:.3f} (truth {r['z0_truth']:.3f})"
              f"  offset found {r['offset_found']:.4f} hand {r['offset_hand']:.4f} "
              f"(truth {r['offset_truth']:.4f})")


if __name__ == "__main__":
    main()
