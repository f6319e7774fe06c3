"""The ``melange simulate`` run file (netCDF via xarray), its snapshots, and figures of the run.

Layout of ``run.nc``:

* time series on ``time``: ``time_s`` (s), ``days`` (terminus-equivalent days since the push
  started), ``phase`` (0 deposit, 1 settle, 2 push, 3 done), ``F_W`` (N/m, mean over the sampling
  interval), ``F_W_inst``, ``F_W_side`` (side walls and bulges), ``F_W_bulge`` (the bulges' part of
  it), ``F_W_drag``, ``F_W_glacio`` (the glaciostatic force of the
  icebergs within 200 m, Eq. 5 on the particles), ``H0``/``H0_min``/``H0_max`` (m), ``phi0``,
  ``length`` (m), ``ke`` (J), ``max_overlap`` (fraction of radius), ``inertial_number``,
  ``n_contacts``, ``max_speed`` (m/s), ``x_terminus`` (m);
* profiles on ``(time, xbin)``: ``phi_x``, ``H_x`` (m), ``u_x`` (m/s), with ``x_edges`` (m from the
  terminus, 67 m intervals);
* particle snapshots on ``(snap, iceberg)``: ``snap_x/y/z`` (m), ``snap_u/v/w`` (m/s),
  ``snap_quat`` (snap, iceberg, 4), ``size`` (m), NaN for icebergs not yet deposited;
* the restart state of the last snapshot (``restart_*`` variables, full precision, incl. the
  contact history);
* attributes: ``config_toml``, ``config_json``, ``version``, ``library_versions_json``, ``status``,
  ``summary_json``, ``log``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import MelangeError
from ..extras import require
from ..simulate.engine import RESTART_ARRAYS as _RESTART_ARRAYS
from .records import NETCDF_LOCK, jsonable, write_netcdf


def to_dataset(rec: dict):
    """The run record (from :meth:`melange_cli.simulate.protocol.Run.record`) as an xarray Dataset."""
    xr = require("xarray", "writing a simulate run file")

    ser = rec["series"]
    nt = len(ser["time_s"])
    data = {}
    for k, v in ser.items():
        data[k] = ("time", np.asarray(v, float).reshape(nt))
    nb = len(rec["x_edges"]) - 1
    for k, v in rec["profiles"].items():
        arr = np.asarray(v, np.float32).reshape(nt, nb) if nt else np.zeros((0, nb), np.float32)
        data[k] = (("time", "xbin"), arr)
    data["x_edges"] = ("xedge", np.asarray(rec["x_edges"], float))
    sizes_all = np.asarray(rec["sizes_all"], float)
    ntot = sizes_all.size
    data["sizes_all"] = ("iceberg", sizes_all)
    snaps = rec["snapshots"]
    ns = len(snaps)
    arrs = {k: np.full((ns, ntot), np.nan, np.float32) for k in ("x", "y", "z", "u", "v", "w")}
    quat = np.full((ns, ntot, 4), np.nan, np.float32)
    for i, s in enumerate(snaps):
        n = s["n"]
        for j, k in enumerate("xyz"):
            arrs[k][i, :n] = s["pos"][:n, j]
        for j, k in enumerate("uvw"):
            arrs[k][i, :n] = s["vel"][:n, j]
        quat[i, :n] = s["quat"][:n]
    for k, a in arrs.items():
        data[f"snap_{k}"] = (("snap", "iceberg"), a)
    data["snap_quat"] = (("snap", "iceberg", "four"), quat)
    data["snap_time_s"] = ("snap", np.array([s["time_s"] for s in snaps], float))
    data["snap_days"] = ("snap", np.array([s["days"] for s in snaps], float))
    data["snap_phase"] = ("snap", np.array([s["phase"] for s in snaps], np.int32))
    data["snap_n"] = ("snap", np.array([s["n"] for s in snaps], np.int32))
    size = np.asarray(rec["size"], float)
    data["size"] = ("iceberg_now", size)
    rs = rec.get("restart")
    attrs = {
        "title": "melange simulate run",
        "version": rec["version"],
        "library_versions_json": json.dumps(rec.get("library_versions", {})),
        "status": rec["status"],
        "config_toml": rec["config_toml"],
        "config_json": json.dumps(jsonable(rec["config"])),
        "summary_json": json.dumps(jsonable(rec["summary"])),
        "log": rec.get("log", ""),
        "wall_time_s": float(rec.get("wall_time_s", 0.0)),
        "Conventions": "CF-1.8",
        "has_restart": int(rs is not None),
    }
    if rs is not None:
        for k in _RESTART_ARRAYS:
            a = np.asarray(rs[k])
            dims = tuple(f"r_{k}_{d}" for d in range(a.ndim))
            data[f"restart_{k}"] = (dims, a)
        attrs["restart_time_s"] = float(rs["time"])
        attrs["restart_x_t"] = float(rs["x_t"])
        attrs["restart_run_state"] = rs["run_state"]
        attrs["restart_counters"] = rs["counters"]
    ds = xr.Dataset(data, attrs=attrs)
    units = {
        "time_s": "s",
        "days": "d",
        "F_W": "N m-1",
        "F_W_inst": "N m-1",
        "F_W_side": "N m-1",
        "F_W_drag": "N m-1",
        "F_W_bulge": "N m-1",
        "F_W_glacio": "N m-1",
        "H0": "m",
        "H0_min": "m",
        "H0_max": "m",
        "length": "m",
        "ke": "J",
        "max_speed": "m s-1",
        "x_terminus": "m",
        "H_x": "m",
        "u_x": "m s-1",
        "x_edges": "m",
        "snap_x": "m",
        "snap_y": "m",
        "snap_z": "m",
        "snap_u": "m s-1",
        "snap_v": "m s-1",
        "snap_w": "m s-1",
        "size": "m",
        "sizes_all": "m",
        "snap_time_s": "s",
        "snap_days": "d",
    }
    for k, u in units.items():
        ds[k].attrs["units"] = u
    ds["F_W"].attrs["long_name"] = "normal force of the melange on the terminus per fjord width"
    if "F_W_glacio" in ds:
        ds["F_W_glacio"].attrs["long_name"] = (
            "glaciostatic force per width of the icebergs within 200 m of the terminus: "
            "sum(net weight x height) / area"
        )
    ds["days"].attrs["long_name"] = "terminus-equivalent days since the push started (time x speedup)"
    ds["phi_x"].attrs["long_name"] = "packing density on 67 m intervals from the terminus"
    return ds


def write_run(path: str | Path, rec: dict, overwrite: bool = True) -> None:
    """Write the run file atomically (a run rewrites its own file at every snapshot)."""
    write_netcdf(path, to_dataset(rec), overwrite=overwrite)


def read_run(path: str | Path) -> dict:
    """Read a run file back into the record layout used by the driver."""
    xr = require("xarray", "reading a simulate run file")

    p = Path(path)
    if not p.exists():
        raise MelangeError("run file not found", p)
    try:
        with NETCDF_LOCK:
            ds = xr.load_dataset(p, engine="netcdf4")
    except (OSError, ValueError) as exc:
        raise MelangeError(f"not a readable netCDF run file: {exc}", p) from None
    if "config_json" not in ds.attrs:
        raise MelangeError("not a melange simulate run file (no config_json attribute)", p)
    series = {k: ds[k].values.tolist() for k in ds.data_vars if ds[k].dims == ("time",)}
    profiles = {k: list(ds[k].values) for k in ("phi_x", "H_x", "u_x")}
    snaps = []
    for i in range(ds.sizes.get("snap", 0)):
        n = int(ds["snap_n"].values[i])
        pos = np.stack([ds[f"snap_{k}"].values[i, :n] for k in "xyz"], 1)
        vel = np.stack([ds[f"snap_{k}"].values[i, :n] for k in "uvw"], 1)
        snaps.append(
            {
                "time_s": float(ds["snap_time_s"].values[i]),
                "days": float(ds["snap_days"].values[i]),
                "phase": int(ds["snap_phase"].values[i]),
                "n": n,
                "pos": pos,
                "vel": vel,
                "quat": ds["snap_quat"].values[i, :n],
            }
        )
    rs = None
    if int(ds.attrs.get("has_restart", 0)):
        rs = {k: ds[f"restart_{k}"].values for k in _RESTART_ARRAYS}
        for k in ("rowptr", "pj", "bid"):
            rs[k] = rs[k].astype(np.int64)
        rs["time"] = float(ds.attrs["restart_time_s"])
        rs["x_t"] = float(ds.attrs["restart_x_t"])
        rs["run_state"] = ds.attrs["restart_run_state"]
        rs["counters"] = ds.attrs["restart_counters"]
    return {
        "config": json.loads(ds.attrs["config_json"]),
        "config_toml": ds.attrs["config_toml"],
        "version": ds.attrs["version"],
        "library_versions": json.loads(ds.attrs.get("library_versions_json", "{}")),
        "status": ds.attrs["status"],
        "series": series,
        "profiles": profiles,
        "x_edges": ds["x_edges"].values,
        "snapshots": snaps,
        "size": ds["size"].values,
        "restart": rs,
        "summary": json.loads(ds.attrs["summary_json"]),
        "log": ds.attrs.get("log", ""),
        "wall_time_s": float(ds.attrs.get("wall_time_s", 0.0)),
        "sizes_all": ds["sizes_all"].values,
    }


# ---------------------------------------------------------------------------- figures
def plot_force(rec: dict, path: str | Path, label: str | None = None) -> None:
    """F/W on the terminus against terminus-equivalent days (paper Fig. 5a) with Eq. 5 bounds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = {k: np.asarray(v) for k, v in rec["series"].items()}
    push = s["phase"] >= 2
    summ = rec.get("summary") or {}
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(s["days"][push], s["F_W"][push], "-", lw=1.2, label=label or summ.get("walls", "F/W"))
    if "F_W_glacio" in s and np.isfinite(s["F_W_glacio"][push]).any():
        ax.plot(s["days"][push], s["F_W_glacio"][push], "-", color="0.5", lw=0.8,
                label="glaciostatic force of the icebergs within 200 m")  # fmt: skip
    if "eq5_F_W_phi0_0.5" in summ:
        for k, ls in (("eq5_F_W_phi0_0.5", ":"), ("eq5_F_W_phi0_1.0", "--")):
            ax.axhline(
                summ[k],
                color="k",
                ls=ls,
                lw=0.8,
                label=f"Eq. 5, phi0 = {k[-3:]}, H0 = {summ['H0_mean']:.0f} m",
            )
        w0, w1 = summ["steady_window_days"]
        ax.axvspan(w0, w1, color="0.9", zorder=0)
    ax.set_xlabel("terminus-equivalent time (days)")
    ax.set_ylabel("F/W (N/m)")
    ax.set_title(
        f"{summ.get('name', '')}: {summ.get('n_icebergs', '')} icebergs, {summ.get('walls', '')} walls, "
        f"speedup {summ.get('speedup', 1):g}"
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_views(rec: dict, path: str | Path, snap: int = -1) -> None:
    """Side (x-z) and top (x-y) views of a snapshot, icebergs coloured by speed (paper Fig. 4)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Rectangle

    sn = rec["snapshots"][snap]
    n = sn["n"]
    a = np.asarray(rec["sizes_all"], float)[:n] if len(rec["size"]) < n else np.asarray(rec["size"])[:n]
    pos = np.asarray(sn["pos"], float)
    sp = np.linalg.norm(np.asarray(sn["vel"], float), axis=1) * 86400.0
    cfg = rec["config"]
    W = cfg["geometry"]["width"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 6), gridspec_kw={"height_ratios": [1, 1.3]})
    order = np.argsort(pos[:, 1])
    vmax = np.nanpercentile(sp, 98) if np.isfinite(sp).any() else 1.0
    for ax, (i, j), order_ in ((ax1, (0, 2), order), (ax2, (0, 1), np.argsort(pos[:, 2]))):
        rects = [Rectangle((pos[k, i] - a[k] / 2, pos[k, j] - a[k] / 2), a[k], a[k]) for k in order_]
        pc = PatchCollection(rects, cmap="viridis", edgecolor="k", linewidth=0.1)
        pc.set_array(sp[order_])
        pc.set_clim(0, vmax)
        ax.add_collection(pc)
        ax.set_xlim(np.nanmin(pos[:, 0]) - 200, np.nanmax(pos[:, 0]) + 200)
        ax.set_aspect("equal")
    ax1.axhline(0, color="b", lw=0.6)
    ax1.set_ylim(np.nanmin(pos[:, 2]) - 100, np.nanmax(pos[:, 2]) + 100)
    ax1.set_ylabel("z (m)")
    ax2.set_ylim(-20, W + 20)
    ax2.axhline(0, color="saddlebrown")
    ax2.axhline(W, color="saddlebrown")
    ax2.set_xlabel("x (m)")
    ax2.set_ylabel("y (m)")
    fig.colorbar(pc, ax=[ax1, ax2], label="speed (m/day)")
    d = sn["days"]
    ax1.set_title(f"side and top view at {'settling' if not np.isfinite(d) else f'day {d:.1f}'}")
    fig.savefig(path, dpi=130)
    plt.close(fig)
