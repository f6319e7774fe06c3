"""Batch catalog: every strip of a terminus through register → profile → thickness → force.

One CSV row per strip (the steps' JSON keys plus status and reason), per-strip records in a
predictable tree beside the CSV, failure isolation (a bad strip gets a failed row), early
skipping of strips that miss the fjord (from the raster bounds), resumable and interrupt-safe
(the CSV is rewritten atomically after every strip), and the same results whether strips run in
one process, in ``-j N`` worker processes or on a Dask distributed cluster.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import PHI0, RHO_I, RHO_W, Z0_ERROR_M, Ranged, TerminusConfig
from .errors import MelangeError

COLUMNS = (
    "terminus_id", "terminus_name", "region", "strip_id", "sensor", "acquisition_time",
    "time_source", "state", "state_detail", "offset_m", "offset_std_m", "offset_nmad_m",
    "n_samples", "geoid_m", "tide_m", "sea_level_peak_m", "sea_level_ok", "z0_m", "z0_spread_m",
    "h0_m", "h0_low_m", "h0_high_m", "fw_n_per_m", "fw_low_n_per_m", "fw_high_n_per_m", "method",
    "n_points", "status", "reason", "run_time_s", "version", "strip", "bitmask", "records",
)
STRIP_GLOB = "*_dem.tif"


def find_strips(dirs: Iterable[str | Path]) -> list[Path]:
    """SETSM ``*_dem.tif`` strips under the given folders (recursive), sorted, de-duplicated."""
    found: set[Path] = set()
    for d in dirs:
        p = Path(d)
        if not p.is_dir():
            raise MelangeError("not a folder of strips", p)
        found.update(q.resolve() for q in p.rglob(STRIP_GLOB))
    return sorted(found)


@dataclass(frozen=True)
class Positions:
    """Terminus-position series for the advance/retreat classification."""

    times_s: np.ndarray
    positions_m: np.ndarray
    source: str


def _ranged(sec: dict, name: str, default: Ranged) -> Ranged:
    value = sec.get(name, default.value)
    lo, hi = sec.get(f"{name}_range", (default.low, default.high))
    return Ranged(float(value), float(lo), float(hi))


def _empty_row(cfg: TerminusConfig, strip: Path) -> dict:
    from .io.strips import parse_strip_name
    from .versions import package_version

    name = parse_strip_name(strip)
    row = dict.fromkeys(COLUMNS)
    row.update(terminus_id=cfg.id, terminus_name=cfg.name, region=cfg.region,
               strip_id=name.strip_id if name else strip.stem,
               sensor=name.sensor if name else None, strip=str(strip), version=package_version())
    return row


def _pick_mosaic(cfg: TerminusConfig, rock_bounds) -> str:
    """The first mosaic tile that covers the rock segments' bounds (else the first listed)."""
    from .io.rasters import open_raster, raster_bounds

    for m in cfg.mosaic:
        with open_raster(m, "mosaic") as src:
            b = raster_bounds(src)
        if b[0] <= rock_bounds[0] and b[1] <= rock_bounds[1] and b[2] >= rock_bounds[2] \
                and b[3] >= rock_bounds[3]:
            return m
    return cfg.mosaic[0]


def fill_row(row: dict, reg: dict | None, prof: dict, thick: dict, force: dict) -> dict:
    """Copy the four step records' keys into a catalog row (status and reason from register)."""
    for rec in (prof, thick, force, reg or {}):  # the registration's time and source win
        row.update({k: rec[k] for k in COLUMNS if k in rec and k not in ("status", "reason")})
    row["status"] = (reg or {}).get("status", "ok")
    row["reason"] = (reg or {}).get("reason")
    return row


def run_report(directory: str, output: str, truth: str | None = None,
               overwrite: bool = False) -> dict:
    """One catalog row from a folder holding registration.json, profile.nc, thickness.json and
    force.json (as `make demo` writes), with truth_* and error_* columns from a truth.json."""
    import pandas as pd

    from .io import records
    from .versions import package_version

    records.check_output(output, overwrite)
    d = Path(directory)
    reg_path = d / "registration.json"
    reg = (records.read_json(reg_path, ("offset_m",), "registration record")
           if reg_path.exists() else None)
    prof = records.read_netcdf_attrs(d / "profile.nc", ("z0_m",))
    thick = records.read_json(d / "thickness.json", ("h0_m",), "thickness record")
    force = records.read_json(d / "force.json", ("fw_n_per_m",), "force record")
    row = dict.fromkeys(COLUMNS)
    row.update(strip=(reg or {}).get("strip"), strip_id=(reg or {}).get("strip_id"),
               version=package_version(), records=str(d))
    fill_row(row, reg, prof, thick, force)
    if truth:
        t = records.read_json(truth, ("z0_m",), "truth file")
        for key in ("offset_m", "tide_m", "geoid_m", "z0_m"):
            if key in t and row.get(key) is not None:
                row[f"truth_{key}"] = t[key]
                row[f"error_{key}"] = row[key] - t[key]
    with records.atomic_path(output, overwrite) as tmp:
        pd.DataFrame([row]).to_csv(tmp, index=False)
    return row


def process_strip(strip: str | Path, cfg: TerminusConfig, records_root: str | Path,
                  positions: Positions | None = None, overwrite: bool = False) -> dict:
    """Run the four steps on one strip and return its catalog row; never raises for bad input.

    Records go to ``records_root/<strip_id>/``; a MelangeError becomes a ``failed`` row with the
    reason, a strip whose bounds miss the fjord a ``skipped`` row (no pixel read).
    """
    from .classify import classify
    from .io.rasters import open_raster, raster_bounds
    from .io.vectors import read_lines, read_polygon
    from .steps import (
        _overlaps,
        parse_time,
        run_force,
        run_profile,
        run_register,
        run_thickness,
    )

    t0 = time.perf_counter()
    strip = Path(strip)
    row = _empty_row(cfg, strip)
    out = Path(records_root) / row["strip_id"]
    row["records"] = str(out)
    try:
        fjord = read_polygon(cfg.fjord)
        with open_raster(strip, "strip") as src:
            covers = _overlaps(raster_bounds(src), fjord.bounds)
        if not covers:
            row.update(status="skipped", reason="strip bounds do not reach the fjord")
            return row
        out.mkdir(parents=True, exist_ok=True)
        rock_bounds = np.array([f.geometry.bounds for f in read_lines(cfg.rock)])
        mosaic = _pick_mosaic(cfg, (*rock_bounds[:, :2].min(0), *rock_bounds[:, 2:].max(0)))
        reg = run_register(
            str(strip), mosaic, cfg.rock, cfg.fjord, str(out / "registration.json"),
            geoid=cfg.geoid, geoid_height=cfg.geoid_height, tide=cfg.tide,
            tide_height=cfg.tide_height, overwrite=overwrite, **cfg.register)
        pr = dict(cfg.profile)
        prof = run_profile(
            str(strip), cfg.terminus, cfg.fjord, cfg.seaward, str(out / "profile.nc"),
            registration=str(out / "registration.json"), terminus_where=cfg.terminus_where,
            plot=str(out / "profile.png"), overwrite=overwrite, **pr)
        ph = cfg.physics
        rho_i, rho_w = _ranged(ph, "rho_i", RHO_I), _ranged(ph, "rho_w", RHO_W)
        th = run_thickness(str(out / "profile.nc"), None, str(out / "thickness.json"),
                           z0_error=ph.get("z0_error", Z0_ERROR_M), rho_i=rho_i, rho_w=rho_w,
                           overwrite=overwrite)
        fo = run_force(str(out / "thickness.json"), None, None, str(out / "force.json"),
                       phi0=_ranged(ph, "phi0", PHI0), method=ph.get("method", "interval"),
                       overwrite=overwrite)
        fill_row(row, reg, prof, th, fo)
        if positions is not None:
            when = parse_time(reg["acquisition_time"])
            st = classify(positions.times_s, positions.positions_m, when, **cfg.classify)
            row["state"], row["state_detail"] = st.state, st.detail
        else:
            row["state"], row["state_detail"] = "unknown", "no terminus-position series"
    except MelangeError as exc:
        row.update(status="failed", reason=str(exc))
    except Exception as exc:  # a batch never dies on one strip; the reason is kept
        row.update(status="failed", reason=f"unexpected {type(exc).__name__}: {exc}")
    finally:
        row["run_time_s"] = round(time.perf_counter() - t0, 3)
    return row


def load_positions(cfg: TerminusConfig) -> Positions | None:
    """The terminus-position series of a config: a CSV, or dated lines along a flowline."""
    if cfg.positions:
        from .io.tables import read_time_series

        secs, vals = read_time_series(cfg.positions, "position_m", "terminus-position")
        return Positions(secs, vals, cfg.positions)
    if cfg.positions_lines:
        import pandas as pd

        from .classify import positions_from_lines
        from .io.vectors import read_lines
        from .profile import _feature_date

        feats = read_lines(cfg.positions_lines, "terminus lines")
        flow = read_lines(cfg.flowline, "flowline")[0].geometry
        dates = [_feature_date(f.properties) for f in feats]
        keep = [i for i, d in enumerate(dates) if d is not None]
        if len(keep) < 2:
            raise MelangeError("fewer than two dated terminus lines", cfg.positions_lines)
        pos = positions_from_lines([feats[i].geometry for i in keep], flow)
        secs = np.array([pd.Timestamp(dates[i]).timestamp() for i in keep])
        order = np.argsort(secs)
        return Positions(secs[order], pos[order], cfg.positions_lines)
    return None


def _sort_rows(rows: list[dict]) -> list[dict]:
    return sorted(rows, key=lambda r: (str(r.get("acquisition_time") or ""), r["strip_id"],
                                       r["strip"]))


def write_catalog(path: str | Path, rows: list[dict]) -> None:
    """Rewrite the catalog CSV atomically (an interrupted run leaves the previous valid file)."""
    import pandas as pd

    from .io.records import atomic_path

    df = pd.DataFrame(_sort_rows(rows), columns=list(COLUMNS))
    with atomic_path(path, overwrite=True) as tmp:
        df.to_csv(tmp, index=False)


def read_catalog(path: str | Path) -> list[dict]:
    """Rows of an existing catalog CSV (for --resume)."""
    import pandas as pd

    try:
        df = pd.read_csv(path, dtype={"strip_id": str, "strip": str})
    except Exception as exc:  # pandas raises several parser errors
        raise MelangeError(f"cannot read catalog: {exc}", path) from None
    missing = {"strip", "status"} - set(df.columns)
    if missing:
        raise MelangeError(f"not a melange catalog (no {', '.join(sorted(missing))} column)", path)
    df = df.astype(object).where(df.notna(), None)
    return df.to_dict("records")


def run_catalog(
    dirs: Iterable[str | Path],
    cfg: TerminusConfig,
    output: str | Path,
    jobs: int = 1,
    scheduler: str | None = None,
    resume: bool = False,
    force: bool = False,
    progress: Callable[[dict], None] | None = None,
    on_start: Callable[[int], None] | None = None,
) -> list[dict]:
    """Catalog every strip under ``dirs`` for terminus ``cfg`` into ``output`` (CSV).

    ``jobs`` > 1 runs strips in worker processes; ``scheduler`` (an address such as
    ``tcp://host:8786``, or a ``dask.distributed.Client``) runs them on a Dask cluster. Rows are
    sorted by acquisition time, so the CSV is the same whatever the parallelism. ``on_start``
    is called with the number of strips to run once the inputs are checked, ``progress`` with
    each finished row.
    """
    out = Path(output)
    if resume and force:
        raise MelangeError("--resume and --force exclude each other")
    if out.exists() and not (resume or force):
        raise MelangeError("catalog exists; use --resume to continue it or --force to redo it", out)
    if not out.parent.exists():
        raise MelangeError("output directory does not exist", out.parent)
    strips = find_strips(dirs)
    if not strips:
        raise MelangeError(f"no {STRIP_GLOB} strips under {', '.join(map(str, dirs))}")
    positions = load_positions(cfg)
    records_root = out.with_name(out.stem + "_records")
    rows: list[dict] = []
    if resume and out.exists():
        wanted = {str(s) for s in strips}
        rows = [r for r in read_catalog(out) if r["strip"] in wanted]
    done = {r["strip"] for r in rows}
    todo = [s for s in strips if str(s) not in done]
    write_catalog(out, rows)
    if on_start:
        on_start(len(todo))

    def finished(row: dict) -> None:
        rows.append(row)
        write_catalog(out, rows)
        if progress:
            progress(row)

    args = dict(cfg=cfg, records_root=str(records_root), positions=positions, overwrite=True)
    if scheduler is not None:
        _run_dask(todo, scheduler, args, finished)
    elif jobs > 1 and len(todo) > 1:
        _run_processes(todo, jobs, args, finished)
    else:
        for s in todo:
            finished(process_strip(s, **args))
    return _sort_rows(rows)


def _run_processes(todo, jobs, args, finished) -> None:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # Workers fork from a clean server process that has imported the steps once (cheap start);
    # forking this process could inherit GDAL or numba/OpenMP threads.
    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(["melange_cli.steps", "melange_cli.profile",
                                    "melange_cli.catalog"])
    else:
        ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        futures = [pool.submit(process_strip, s, **args) for s in todo]
        try:
            for f in as_completed(futures):
                finished(f.result())
        except BaseException:
            for f in futures:
                f.cancel()
            raise


def _run_dask(todo, scheduler, args, finished) -> None:
    try:
        from dask.distributed import Client, as_completed
    except ImportError:
        raise MelangeError("--scheduler needs dask.distributed (pip install 'distributed')") from None
    client = scheduler if isinstance(scheduler, Client) else None
    own = client is None
    if own:
        try:
            client = Client(scheduler, timeout=20)
        except (OSError, TimeoutError) as exc:
            raise MelangeError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
    try:
        futures = [client.submit(process_strip, s, pure=False, **args) for s in todo]
        for f in as_completed(futures):
            finished(f.result())
    finally:
        if own:
            client.close()
