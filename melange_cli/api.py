"""The Python API: the pipeline of ``melange run`` and ``melange catalog`` for notebooks.

Every function here calls the pipeline functions the commands call (``melange run``:
:func:`melange_cli.pipeline.run.run_source`; ``melange catalog``:
:func:`melange_cli.pipeline.catalog.run_catalog`), so the numbers are the commands' own. The
heavy imports (rasterio, numba, xarray, pandas) happen inside the functions: ``import
melange_cli`` stays cheap. Problems with the inputs raise
:class:`melange_cli.errors.MelangeError`, whose ``path`` names the file. See ``docs/api.md``.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import MelangeError

if TYPE_CHECKING:
    import pandas
    import xarray

    from .config import TerminusConfig
    from .simulate.config import SimConfig
    from .sources import Source

__all__ = ["RunResult", "catalog", "load_terminus_config", "open_source", "run", "simulate"]

log = logging.getLogger("melange_cli")

PathLike = str | os.PathLike


@dataclass(frozen=True, repr=False)
class RunResult:
    """The four records of one run, as ``melange run`` writes them.

    Attributes
    ----------
    registration, thickness, force : dict
        The JSON records (``registration.json``, ``thickness.json``, ``force.json``), with
        their keys: heights in m (``offset_m``, ``z0_m``, ``h0_m`` and bounds), forces per
        width in N/m (``fw_n_per_m`` and bounds), densities in kg/m³.
    profile : xarray.Dataset
        ``profile.nc``'s content: ``density``, ``mode_profile`` (Z(x), m), ``count`` on the
        bin centres ``distance`` and ``elevation`` (m), ``z0`` and ``z0_spread`` (m), the
        profile record's scalar keys as attributes (``z0_m``, ``n_points``, ...).
    summary : dict
        What ``melange run --json`` prints: ``z0_m``, ``h0_m`` (m), ``fw_n_per_m`` (N/m),
        ``offset_m`` (m), ``status``.
    """

    registration: dict
    thickness: dict
    force: dict
    profile: xarray.Dataset
    summary: dict

    def __repr__(self) -> str:
        s = self.summary
        return (f"RunResult(Z0 {s['z0_m']:.2f} m, H0 {s['h0_m']:.1f} m, "
                f"F/W {s['fw_n_per_m']:.3g} N/m, status {s['status']!r})")


def load_terminus_config(path: PathLike) -> TerminusConfig:
    """Read and validate a terminus config (``config/termini/<id>.toml``).

    Parameters
    ----------
    path : str or os.PathLike
        The TOML file; the paths in it are relative to its folder.

    Returns
    -------
    melange_cli.config.TerminusConfig
        With every path made absolute.

    Raises
    ------
    MelangeError
        The file is missing or not TOML, or the config has problems (all of them named; ``path``
        is the file).
    """
    from .io.configs import read_terminus_config

    return read_terminus_config(path)


def _terminus_config(config: PathLike | TerminusConfig) -> TerminusConfig:
    from .config import TerminusConfig

    if isinstance(config, TerminusConfig):
        return config
    if isinstance(config, str | os.PathLike):
        return load_terminus_config(config)
    raise MelangeError(f"config must be a terminus config path or a TerminusConfig, not "
                       f"{type(config).__name__}")


def open_source(path: PathLike, *, kind: str | None = None, **options: Any) -> Source:
    """Open a source (a DEM strip, a gridded scan, LAS/LAZ, text points, an ATL06 granule, a
    profile table) as the pipeline reads it; use it as a context manager.

    Parameters
    ----------
    path : str or os.PathLike
        The file (or a raster URL).
    kind : str, optional
        ``raster``, ``las``, ``atl06``, ``csv`` or ``profile_table``; default: from the file's
        bytes.
    **options
        :class:`melange_cli.sources.SourceOptions` fields: ``src_crs``, ``band``, ``beams``,
        ``subsample``, ``flowline``, ``date``, ...

    Returns
    -------
    melange_cli.sources.Source
    """
    from .sources import KINDS, SourceOptions
    from .sources import open_source as _open_source

    known = {f.name for f in fields(SourceOptions)}
    if set(options) - known:
        raise MelangeError(f"unknown source option(s) {', '.join(sorted(set(options) - known))} "
                           f"(known: {', '.join(sorted(known))})", path)
    if kind is not None and kind not in KINDS:
        raise MelangeError(f"unknown source kind {kind!r} (known: {', '.join(KINDS)})", path)
    return _open_source(path, SourceOptions(**options), kind)


def run(source: PathLike, config: PathLike | TerminusConfig, *, time: str | None = None,
        out_dir: PathLike | None = None, overwrite: bool = False, plot: bool = False,
        source_options: dict | None = None) -> RunResult:
    """Register, profile, thickness and force of one source with a terminus config: ``melange
    run SOURCE --terminus-config CONFIG [--time TIME] [-o OUT_DIR]``.

    Parameters
    ----------
    source : str or os.PathLike
        Any source ``melange run`` takes (a DEM strip, a gridded scan, LAS/LAZ, text points,
        ATL06, a profile table with ``source_options={"date": ...}``).
    config : str, os.PathLike or melange_cli.config.TerminusConfig
        The terminus config (its fjord, seaward point, rock, mosaic, terminus lines, geoid,
        tide and step settings).
    time : str, optional
        The acquisition time, ISO 8601 (UTC without a zone; a date alone is 12:00 UTC), over
        the source's own, as ``--time``: the tide is taken and the terminus line chosen at it.
    out_dir : str or os.PathLike, optional
        Also write ``registration.json``, ``profile.nc``, ``thickness.json`` and
        ``force.json`` there (made if missing), all or none. Without it nothing is written.
    overwrite : bool
        Replace records already in ``out_dir``.
    plot : bool
        Also draw ``profile.png`` in ``out_dir``.
    source_options : dict, optional
        :class:`melange_cli.sources.SourceOptions` fields (``band``, ``subsample``, ...); a
        profile table's ``flowline`` defaults to the config's.

    Returns
    -------
    RunResult
        The records as dicts (``registration``, ``thickness``, ``force``), the profile as an
        ``xarray.Dataset`` and the summary (Z0, H0 in m, F/W in N/m). Without ``out_dir`` the
        records name ``"in-memory record"`` where the written ones name each other's files.

    Raises
    ------
    MelangeError
        A missing or bad input (``path`` names it), a failed step.
    """
    from .extras import require
    from .io.profile_nc import profile_dataset
    from .pipeline.run import (
        measure_run,
        options_from_config,
        run_source_with_profile,
        run_summary,
        with_time,
    )
    from .pipeline.run import source_options as make_source_options

    require("xarray", "melange_cli.run (the profile as an xarray Dataset)")
    if plot and out_dir is None:
        raise MelangeError("plot=True draws profile.png into out_dir: give out_dir")
    cfg = _terminus_config(config)
    opts = with_time(options_from_config(cfg), time)
    src_opts = make_source_options(cfg, **(source_options or {}))
    if out_dir is None:
        recs, prof = measure_run(str(source), opts, src_opts)
    else:
        recs, prof = run_source_with_profile(str(source), opts, out_dir, src_opts, plot=plot,
                                             overwrite=overwrite)
    return RunResult(recs["registration"], recs["thickness"], recs["force"],
                     profile_dataset(prof, recs["profile"]), run_summary(recs))


def catalog(sources: PathLike | list[PathLike] | None, config: PathLike | TerminusConfig, *,
            jobs: int = 1, out: PathLike | None = None, resume: bool = False,
            force: bool = False) -> pandas.DataFrame:
    """Catalog strips for one terminus: ``melange catalog SOURCES --terminus CONFIG -o OUT``.

    Parameters
    ----------
    sources : str, os.PathLike, list of them, or None
        Folders (searched recursively for SETSM ``*_dem.tif``), strip files or glob patterns;
        None: the config's ``strips`` folder.
    config : str, os.PathLike or melange_cli.config.TerminusConfig
        The terminus config.
    jobs : int
        Worker processes on this machine.
    out : str or os.PathLike, optional
        The catalog CSV to write (its records go to ``<stem>_records/``, its config to
        ``<csv>.meta.json``). Default: a temporary folder, removed on return (the
        ``records`` column is then empty).
    resume : bool
        Continue ``out``: keep its rows, run the strips without one.
    force : bool
        Redo every strip, replacing ``out``.

    Returns
    -------
    pandas.DataFrame
        One row per strip, sorted by acquisition time, with the CSV's columns and dtypes
        (counts nullable ``Int64``, flags nullable ``boolean``, text ``object``, the rest
        ``float64``; heights m, forces N/m).

    Raises
    ------
    MelangeError
        A bad config or shared input, no strips, ``out`` exists without ``resume``/``force``.
        A failing strip is a ``failed`` row, not an error.
    """
    import tempfile

    from .pipeline.catalog import catalog_frame, catalog_inputs, run_catalog

    cfg = _terminus_config(config)
    if not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1:
        raise MelangeError(f"jobs must be a whole number >= 1, not {jobs!r}")
    inputs = catalog_inputs(sources, cfg)
    if out is not None:
        return catalog_frame(run_catalog(inputs, cfg, out, jobs=jobs, resume=resume, force=force))
    if resume:
        raise MelangeError("resume continues a catalog CSV: give it as out")
    with tempfile.TemporaryDirectory(prefix="melange_catalog_") as d:
        rows = run_catalog(inputs, cfg, Path(d) / f"{cfg.id or 'catalog'}.csv", jobs=jobs)
    return catalog_frame([{**r, "records": None} for r in rows])


def _simulate_overrides(overrides: dict) -> dict:
    """``{"section.key": value}`` from ``section.key=value``, ``section__key=value`` or
    ``section={key: value}``."""
    flat = {}
    for key, value in overrides.items():
        if "." not in key and "__" not in key and isinstance(value, dict):
            flat.update({f"{key}.{k}": v for k, v in value.items()})
        else:
            flat[key.replace("__", ".", 1)] = value
    out = {}
    for key, value in flat.items():
        sec, _, name = key.partition(".")
        if not sec or not name or "." in name:
            raise MelangeError(f"override {key!r}: expected SECTION.KEY (or SECTION__KEY)=VALUE")
        out[key] = list(value) if isinstance(value, tuple) else value  # a TOML array is a list
    return out


def simulate(config: PathLike | dict | SimConfig, **overrides: Any) -> xarray.Dataset:
    """Run the discrete element model (``melange simulate RUN.toml --set SECTION.KEY=VALUE``)
    and return its run file's content.

    Parameters
    ----------
    config : str, os.PathLike, dict or melange_cli.simulate.config.SimConfig
        A run configuration (``config/simulate/*.toml``; every key of the paper's Table 1),
        as a file, a nested dict or a SimConfig.
    **overrides
        Configuration keys to change, as ``--set`` does: ``**{"protocol.duration_days": 2.0}``,
        ``protocol__duration_days=2.0`` or ``protocol={"duration_days": 2.0}`` (Python values;
        lengths m, times s or days as the key says).

    Returns
    -------
    xarray.Dataset
        The run file (``run.nc``): time series of F/W (N/m), H0 (m), φ0, snapshots, the
        summary in ``attrs["summary_json"]``.

    Raises
    ------
    MelangeError
        An unknown key, a wrong type or an unphysical value, before any step runs.

    Notes
    -----
    The kernels are numba-compiled on the first run (about a minute on a cold cache).
    """
    from .extras import require
    from .io.simrun import to_dataset
    from .simulate.config import SimConfig, apply_overrides, from_dict, load
    from .simulate.protocol import Run

    require("xarray", "melange_cli.simulate")
    over = _simulate_overrides(overrides)
    if isinstance(config, SimConfig):
        cfg = from_dict(apply_overrides(config.to_dict(), over))
    elif isinstance(config, dict):
        cfg = from_dict(apply_overrides(config, over))
    elif isinstance(config, str | os.PathLike):
        cfg = load(config, over)
    else:
        raise MelangeError("config must be a run configuration path, dict or SimConfig, not "
                           f"{type(config).__name__}")
    sim = Run(cfg)
    for w in sim.warnings:
        log.warning("simulate: %s", w)
    sim.run()
    return to_dataset(sim.record())
