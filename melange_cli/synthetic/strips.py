"""Synthetic ArcticDEM-like scenes of a mélange-filled fjord with known truth (no file I/O).

A scene is placed at Helheim Glacier / Sermilik fjord in EPSG:3413 (``hemisphere="south"``: the
same scene, drawn from the same seed, at a Pine Island-like terminus near 75°S, 100°W in
EPSG:3031, REMA's CRS). Every surface is an analytic
function of (x, y) built in local fjord coordinates: ``u`` (m) along the fjord axis from the glacier
towards the sea and ``v`` (m) across it, rotated by ``fjord_angle_deg`` from the x axis and bent by
``curvature_per_km`` (the centreline is then an arc of radius ``1 / curvature``), so that every
feature is oblique to the raster grid.

Surfaces (heights in metres):

* open water: 0 plus tiny waves (|waves| <= 0.04 m);
* mélange between the terminus and the mélange front: a freeboard wedge
  ``Z(d) = z_far + (z0 - z_far) exp(-d / lambda)``, ``d`` the Euclidean distance (m) to the true
  terminus polyline, plus a symmetric roughness (std ~0.3 m), small bergs (2-15 m bumps covering
  ~12 % of the mélange) and a few tall icebergs (40-60 m freeboard, 50-200 m across);
* glacier upstream of the terminus: a 60-80 m cliff rising to 150-200 m a couple of km upstream;
* bedrock beyond the shores: ~5 m at the shoreline rising to several hundred metres, smooth relief.

Floating surfaces (water, mélange, icebergs) are heights above the instantaneous sea surface, so
their ellipsoidal height is ``h = s + N + tide``; land (rock and glacier) is fixed to the geoid,
``h = topo + N``. The strip is ``h - offset + noise`` and the mosaic ``h`` (tide 0, a different,
thin mélange) so that ``offset = mosaic - strip`` exactly on land.

Only :mod:`melange_cli.synthetic.write_strips` writes files; the modules of a scene return arrays,
shapely geometries and the truth dictionary:

* :mod:`~melange_cli.synthetic.strip_spec`: SceneSpec, the sizes, the CRS constants;
* :mod:`~melange_cli.synthetic.frames`: fjord coordinates, raster and lon/lat grids;
* :mod:`~melange_cli.synthetic.features`: textures, bergs, holes and their placement;
* :mod:`~melange_cli.synthetic.surface_params`: the surfaces' parameters, the tide, the textures;
* :mod:`~melange_cli.synthetic.strip_geometry`: terminus lines, fjord, footprint, rock, grids;
* :mod:`~melange_cli.synthetic.strip_scene`: Scene (surfaces, classes, rendering);
* :mod:`~melange_cli.synthetic.strip_truth`: the truth, and the strip's pixel statistics;
* this module: :func:`make_scene`, which runs the steps in order.
"""

from __future__ import annotations

from .features import place_holes, place_small_bergs, place_tall_icebergs
from .frames import LonLatGrid
from .strip_geometry import (
    attach_geoid_lonlat,
    fjord_frame,
    fjord_polygon,
    fjord_u_limits,
    footprint_params,
    footprint_polygon,
    geoid_xy_grid_over,
    latitude_fit_over,
    melange_region,
    mosaic_grid_around,
    rock_segments,
    seaward_point,
    strip_grid_over,
    terminus_lines,
)
from .strip_scene import GLACIER, MELANGE, ROCK, WATER, Scene
from .strip_spec import SceneSpec
from .strip_truth import analytic_truth
from .surface_params import draw_surface_parameters, melange_length, texture_waves, tide_samples

__all__ = ["GLACIER", "MELANGE", "ROCK", "WATER", "Scene", "SceneSpec", "make_scene"]


def make_scene(spec: SceneSpec) -> Scene:
    """Build a scene (geometries, analytic surfaces, truth) from its spec; cheap (< 1 s).

    Parameters
    ----------
    spec : SceneSpec
        The scene definition.

    Returns
    -------
    Scene
        Everything :func:`melange_cli.synthetic.write_strips.write_scene` needs to write the files.
    """
    sp = spec.params
    frame = fjord_frame(spec)
    pars = draw_surface_parameters(spec)
    terminus_xy, terminus_uv, termini = terminus_lines(spec, frame, pars)
    fjord = fjord_polygon(sp, frame, pars)
    pars["footprint"] = footprint_params(sp, pars)
    pars["u_limits_m"] = fjord_u_limits(frame)
    footprint = footprint_polygon(frame, pars["footprint"])
    segments = rock_segments(spec, frame, pars["shore"], pars["footprint"])
    region = melange_region(pars, terminus_uv)
    tall = place_tall_icebergs(spec, frame, region)
    bergs = place_small_bergs(spec, frame, region, melange_length(pars))
    holes = place_holes(spec, frame, footprint, pars["footprint"], segments, termini[0][1], tall)
    strip_grid = strip_grid_over(spec, footprint)
    mosaic_grid = mosaic_grid_around(spec, strip_grid)
    tide = tide_samples(spec)
    scene = Scene(
        spec=spec,
        frame=frame,
        pars=pars,
        terminus_uv=terminus_uv,
        terminus_xy=terminus_xy,
        termini=termini,
        fjord=fjord,
        footprint=footprint,
        rock_segments=segments,
        seaward_xy=seaward_point(frame, pars, terminus_uv),
        bergs=bergs,
        tall=tall,
        holes=holes,
        strip_grid=strip_grid,
        mosaic_grid=mosaic_grid,
        geoid_lonlat_grid=LonLatGrid(0, 0, 0.02, 0, 0),  # set by attach_geoid_lonlat
        geoid_xy_grid=geoid_xy_grid_over(mosaic_grid),
        tide_epoch_s=tide.epoch_s,
        tide_m=tide.tide_m,
        truth={},
        waves=texture_waves(spec),
        latitude_fit=latitude_fit_over(mosaic_grid, spec.crs),
    )
    attach_geoid_lonlat(scene)
    scene.truth = analytic_truth(scene, tide)
    return scene
