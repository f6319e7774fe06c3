"""``melange simulate``: configuration errors, the run file, summary, plots and --resume."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from melange_cli.cli.simulate import simulate
from melange_cli.errors import MelangeError
from melange_cli.io.simrun import read_run, write_run
from melange_cli.simulate import kernels as K
from melange_cli.simulate.build import make_engine, make_walls
from melange_cli.simulate.config import SimConfig, load
from melange_cli.simulate.preflight import overlap_check, timestep_check
from melange_cli.simulate.protocol import Run

TINY = """
[run]
name = "tiny"
seed = 3
[particles]
distribution = "half"
count = 36
[geometry]
width = 250.0
length = 300.0
walls = "rugged"
floor_depth = 300.0
[protocol]
duration_days = 1.0
speedup = 400.0
batch_time_min = 30.0
[numerics]
dt = 0.05
[output]
sample_days = 0.05
snapshot_days = 0.25
settle_sample_s = 30.0
"""


@pytest.fixture
def tiny(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(TINY)
    return p


@pytest.mark.parametrize(
    "extra, message",
    [
        ("[particles]\ncolour = 1\n", "unknown key 'colour' in [particles]"),
        ("[numerics]\ndt = 0.1\n[wind]\nspeed = 3\n", "unknown section [wind]"),
        (
            "[particles]\ndistribution = 'custom'\nsizes = [-5.0, 10.0]\nratios = [1.0, 1.0]\ncount = 10\n",
            "sizes must be positive",
        ),
        ("[particles]\ndensity = 1030.0\n", "must be below sea-water density"),
        ("[geometry]\nwidth = 200.0\n", "narrower than the largest iceberg"),
        ("[particles]\ncount = 200000\n", "do not fit"),
        ("[numerics]\ndt = 2.0\n", "is not safe"),
        ("[contact]\nlocal_damping = 1.5\n", "contact.local_damping must be in"),
        ("[geometry]\nwidth = 1000.0\nbulge_clearance = -10.0\n", "geometry.bulge_clearance must be >= 0"),
        ("[particles]\nshape = 'disk'\n", "particles.shape must be 'sphere', 'cube' or 'box'"),
    ],
)
def test_bad_input_is_refused_before_any_step(tmp_path, extra, message):
    p = tmp_path / "bad.toml"
    base = "[geometry]\nwidth = 1000.0\nlength = 3000.0\n" if "width" not in extra else ""
    p.write_text(base + extra)
    with pytest.raises(MelangeError, match=message.replace("[", r"\[").replace("]", r"\]")):
        cfg = load(p)
        timestep_check(cfg)
    res = CliRunner().invoke(simulate, [str(p), "-o", str(tmp_path / "x.nc")])
    assert res.exit_code != 0
    assert message in res.output and "Traceback" not in res.output
    assert not (tmp_path / "x.nc").exists()


def test_timestep_check_reports_numbers():
    cfg = SimConfig()
    crit = timestep_check(cfg)
    assert crit["rayleigh_s"] == pytest.approx(2.2486, rel=1e-3)  # 35.4 m cube, E = 2.6 MPa
    assert cfg.numerics.dt / crit["critical_s"] < 0.05  # the paper's 0.1 s is 4.4 %


def test_soft_contacts_are_refused_with_the_modulus_that_passes(tmp_path):
    cfg = SimConfig()  # paper thick melange, Table 1 E = 2.6 MPa, sphere contacts
    with pytest.raises(MelangeError, match="contacts too soft") as err:
        overlap_check(cfg)
    est = overlap_check(SimConfig(numerics=type(cfg.numerics)(overlap_check=False)))
    # phi H = ice volume per area: 10,900 icebergs in 3 km x 1 km
    a, _ = cfg.size_classes()
    assert est["ice_volume_per_area_m"] == pytest.approx(np.sum(cfg.class_counts() * a**3) / 3e6)
    assert f"{est['youngs_modulus_needed_pa']:.2g}" in str(err.value)
    cfg.contact.youngs_modulus = est["youngs_modulus_needed_pa"] * 1.01
    assert overlap_check(cfg)["predicted_max_overlap"] < cfg.numerics.max_overlap_fraction
    # overlap ~ E^(-2/3) (Hertz)
    cfg.contact.youngs_modulus *= 8
    assert overlap_check(cfg)["predicted_max_overlap"] == pytest.approx(
        est["predicted_max_overlap"] * (est["youngs_modulus_needed_pa"] * 8.08 / 2.6e6) ** (-2 / 3)
    )
    p = tmp_path / "soft.toml"
    p.write_text("[particles]\ncount = 10900\n")
    res = CliRunner().invoke(simulate, [str(p), "-o", str(tmp_path / "x.nc")])
    assert res.exit_code != 0 and "contacts too soft" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "x.nc").exists()


def test_a_pile_too_deep_for_the_floor_is_refused_before_depositing():
    cfg = load(Path(__file__).resolve().parents[2] / "config" / "simulate" / "paper_thick_rugged.toml")
    Run(cfg)  # 1.5 km deep: fits
    cfg.geometry.floor_depth = 1200.0  # measured: batch 3 hit the floor while rising at 1.2 km
    with pytest.raises(MelangeError, match="batch 3 of 3 needs .* below sea level"):
        Run(cfg)


@pytest.mark.slow
def test_cli_run_summary_plots_and_resume(tiny, tmp_path):
    out = tmp_path / "run.nc"
    figs = tmp_path / "figs"
    args = [str(tiny), "-o", str(out), "--plot", str(figs), "--json", "--speedup", "300"]
    res = CliRunner().invoke(simulate, [*args, "--set", "protocol.batch_time_min=31"])
    assert res.exit_code == 0, res.output
    assert "simulate: push day 0 of 1: F/W" in res.output and "simulate: done after 1" in res.output
    summary = json.loads(res.output[res.output.index("{") :])
    assert summary["status"] == "complete" and summary["speedup"] == 300
    for k in ("F_W_mean", "F_W_min", "F_W_max", "H0_mean", "phi0_mean", "F_W_over_eq5", "eq5_F_W",
              "F_W_glacio_mean", "terminus_stress_ratio", "glacio_over_eq5", "F_W_bulge_mean"):  # fmt: skip
        assert np.isfinite(summary[k]), k
    assert summary["F_W_mean"] > 0
    # the particles' glaciostatic force: >= 0, and below Eq. 5 at (phi0, H0) for this near-monolayer
    # (an iceberg floating alone carries no glaciostatic stress to its neighbours)
    assert 0.0 <= summary["glacio_over_eq5"] < 0.5
    ini = summary["initial"]
    assert ini["F_W_settled"] >= 0 and np.isfinite(ini["F_W_glacio_settled"])
    assert (figs / "force.png").stat().st_size > 1000 and (figs / "views.png").stat().st_size > 1000
    rec = read_run(out)
    assert rec["config"]["protocol"]["speedup"] == 300 and rec["config"]["protocol"]["batch_time_min"] == 31
    assert "dangerous builds" in rec["log"] and "neighbour" in rec["log"]
    s = rec["series"]
    assert len(s["F_W"]) > 10 and np.nanmax(s["days"]) == pytest.approx(1.0, abs=0.06)
    assert len(s["F_W_bulge"]) == len(s["F_W"])
    assert len(rec["snapshots"]) >= 5
    # refusing to overwrite
    res = CliRunner().invoke(simulate, [str(tiny), "-o", str(out)])
    assert res.exit_code != 0 and "--overwrite" in res.output


def stopped_mid_push(cfg_path, tmp_path, days: float):
    """Run ``cfg_path`` until the push passes ``days`` and stop it there, as a killed run stops;
    returns its run file, which holds the last snapshot."""
    part = tmp_path / "part.nc"

    class Stop(Exception):
        pass

    def stop(p):
        if p.phase == "push" and p.days > days:
            raise Stop

    run = Run(load(cfg_path), writer=lambda r: write_run(part, r), progress=stop)
    with pytest.raises(Stop):
        run.run()
    return part


@pytest.mark.parametrize("shape", ["sphere", "box"])
def test_resume_continues_exactly(tiny, tmp_path, shape):
    """A run stopped mid-push and resumed from its file gives the uninterrupted run's series; with
    ``shape = "box"`` this is also the true-cube contacts' whole protocol on rugged walls."""
    tiny.write_text(TINY.replace("count = 36", f'count = 36\nshape = "{shape}"'))
    cfg = load(tiny)
    assert cfg.particles.shape == shape
    full = Run(cfg)
    ref = full.run()

    part = stopped_mid_push(tiny, tmp_path, 0.55)
    rec = read_run(part)
    t_restart = rec["restart"]["time"]
    assert 0 < t_restart < full.engine.time
    res = CliRunner().invoke(simulate, ["--resume", str(part), "--json"])
    assert res.exit_code == 0, res.output
    rec2 = read_run(part)
    assert rec2["status"] == "complete"
    a, b = np.asarray(full.series["F_W"]), np.asarray(rec2["series"]["F_W"])
    assert a.size == b.size
    np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-6)
    summary = json.loads(res.output[res.output.index("{") :])
    assert summary["F_W_mean"] == pytest.approx(ref["F_W_mean"], rel=1e-9)
    assert summary["F_W_mean"] > 0 and np.isfinite(summary["F_W_bulge_mean"])


def test_a_signal_stops_with_the_state_kept_and_resume_continues_exactly(tiny, tmp_path, monkeypatch):
    """SIGTERM mid-push, between two snapshots (a batch system's time limit), stops ``melange
    simulate`` with exit 143 and a line that says how to go on; the run file is resumable from that
    very step, and ``--resume`` gives the uninterrupted run's series and snapshots."""
    import os
    import signal

    from melange_cli.cli import simulate as cli_simulate

    full = Run(load(tiny))
    full.run()
    sent = []
    update = cli_simulate._ProgressLines.update

    def update_and_signal(self, p):
        if not sent and p.phase == "push" and p.days >= 0.6:  # snapshots at 0.5 and 0.75
            sent.append(p.days)
            os.kill(os.getpid(), signal.SIGTERM)
        update(self, p)

    monkeypatch.setattr(cli_simulate._ProgressLines, "update", update_and_signal)
    out = tmp_path / "run.nc"
    res = CliRunner().invoke(simulate, [str(tiny), "-o", str(out)])
    assert res.exit_code == 143, res.output
    assert "stopped by SIGTERM at day 0.6" in res.output and f"--resume {out}" in res.output
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handler is the command's only
    rec = read_run(out)
    assert rec["status"] == "running"
    push_t0 = json.loads(rec["restart"]["run_state"])["push_t0"]
    stopped_at = (rec["restart"]["time"] - push_t0) * load(tiny).protocol.speedup / 86400.0
    assert 0.6 <= stopped_at < 0.62  # the next force sample, not the last snapshot (0.5)
    assert np.nanmax([s["days"] for s in rec["snapshots"]]) == pytest.approx(0.5)

    monkeypatch.undo()
    res = CliRunner().invoke(simulate, ["--resume", str(out)])
    assert res.exit_code == 0, res.output
    rec = read_run(out)
    assert rec["status"] == "complete"
    np.testing.assert_allclose(rec["series"]["F_W"], full.series["F_W"], rtol=1e-9, atol=1e-6)
    assert [s["time_s"] for s in rec["snapshots"]] == pytest.approx([s["time_s"] for s in full.snapshots])


def test_a_run_killed_outright_resumes_exactly_from_its_last_checkpoint(tiny, tmp_path):
    """Between two snapshots the restart state is written on a wall-clock interval
    (``Run.checkpoint_s``, ``--checkpoint-minutes``); a run that dies without a word (SIGKILL)
    resumes from the last such write to the uninterrupted run's series and snapshots."""

    class Killed(Exception):
        pass

    full = Run(load(tiny))
    full.run()
    out = tmp_path / "run.nc"

    def progress(p):
        if p.phase == "push" and p.days >= 0.55:
            run.checkpoint_s = 0.0  # from here on, a write at every force sample
        if p.phase == "push" and p.days >= 0.6:
            raise Killed

    run = Run(load(tiny), writer=lambda r: write_run(out, r, overwrite=True), progress=progress)
    run.checkpoint_s = 3600.0
    with pytest.raises(Killed):
        run.run()
    rec = read_run(out)
    push_t0 = json.loads(rec["restart"]["run_state"])["push_t0"]
    kept_at = (rec["restart"]["time"] - push_t0) * load(tiny).protocol.speedup / 86400.0
    assert 0.55 <= kept_at < 0.6
    assert np.nanmax([s["days"] for s in rec["snapshots"]]) == pytest.approx(0.5)

    res = CliRunner().invoke(simulate, ["--resume", str(out), "--checkpoint-minutes", "0"])
    assert res.exit_code == 0, res.output
    rec = read_run(out)
    assert rec["status"] == "complete"
    np.testing.assert_allclose(rec["series"]["F_W"], full.series["F_W"], rtol=1e-9, atol=1e-6)
    assert [s["time_s"] for s in rec["snapshots"]] == pytest.approx([s["time_s"] for s in full.snapshots])


def test_checkpoint_minutes_reach_the_run_and_a_negative_one_is_refused(tiny, tmp_path, monkeypatch):
    seen = []

    def record_and_fail(self):
        seen.append(self.checkpoint_s)
        raise MelangeError("stopped by the test")

    monkeypatch.setattr(Run, "run", record_and_fail)
    for minutes, expected in (("2.5", 150.0), ("0", None)):
        res = CliRunner().invoke(
            simulate, [str(tiny), "-o", str(tmp_path / f"{minutes}.nc"), "--checkpoint-minutes", minutes]
        )
        assert res.exit_code == 1 and "stopped by the test" in res.output
        assert seen[-1] == expected
    res = CliRunner().invoke(
        simulate, [str(tiny), "-o", str(tmp_path / "n.nc"), "--checkpoint-minutes", "-1"]
    )
    assert res.exit_code == 2 and "--checkpoint-minutes" in res.output


def test_bulge_clearance_is_at_least_the_largest_contact_diameter(tiny):
    cfg = load(tiny)
    sizes = np.array([20.0, 40.0])
    pos = np.array([[100.0, 100.0, -5.0], [200.0, 100.0, -5.0]])
    diameter = 2 * (3 * 40.0**3 / (4 * np.pi)) ** (1 / 3)  # volume-equivalent sphere of the 40 m cube
    for asked, used in ((0.0, diameter), (10.0, diameter), (350.0, 350.0)):
        cfg.geometry.bulge_clearance = asked
        e = make_engine(cfg, sizes, pos, walls=make_walls(cfg))
        assert e.params[K.P_BCLEAR] == pytest.approx(used)


@pytest.mark.slow
@pytest.mark.parametrize("shape", ["sphere", "box"])
def test_worst_contact_names_the_icebergs_or_the_wall(tiny, shape):
    cfg = load(tiny)
    cfg.particles.shape = shape
    cfg.numerics.overlap_check = False
    z_floor = -cfg.geometry.floor_depth
    # a 20 m iceberg 1 m into the floor, two 30 m icebergs 3 m into each other mid-fjord
    sizes = np.array([20.0, 30.0, 30.0])
    r = 0.5 * sizes if shape == "box" else (3 * sizes**3 / (4 * np.pi)) ** (1 / 3)
    pos = np.array(
        [[60.0, 125.0, z_floor + r[0] - 1.0], [150.0, 125.0, -50.0], [150.0 + 2 * r[1] - 3.0, 125.0, -50.0]]
    )
    e = make_engine(cfg, sizes, pos, walls=make_walls(cfg))
    e.step(1)
    overlap, where = e.worst_contact()
    assert overlap == pytest.approx(3.0 / r[1], rel=0.01) == e.max_overlap()
    assert where.startswith("between icebergs 1 (30.0 m, at x 150 y 125 z -50) and 2 (30.0 m"), where
    e.pos[2, 0] += 2.5  # the pair is now 0.5 m apart, the floor contact 1 m deep
    e.step(1)
    overlap, where = e.worst_contact()
    assert overlap == pytest.approx(1.0 / r[0], rel=0.03) == e.max_overlap()  # it rose over 2 steps
    assert where.startswith("between iceberg 0 (20.0 m") and where.endswith("and the floor"), where


def test_a_tripped_guard_names_the_contact_and_keeps_the_last_snapshot(tiny, tmp_path):
    """The guard stops with one line that names the contact, the run file keeps its last good
    snapshot, and ``--resume --set`` continues from it with changed settings (here the guard and a
    longer push)."""
    part = stopped_mid_push(tiny, tmp_path, 0.3)
    t_restart = read_run(part)["restart"]["time"]
    strict = ["--set", "numerics.max_overlap_fraction=1e-4", "--set", "numerics.overlap_check=false"]
    res = CliRunner().invoke(simulate, ["--resume", str(part), *strict])
    assert res.exit_code == 1 and "Traceback" not in res.output
    errors = [line for line in res.output.splitlines() if line.startswith("Error")]
    assert len(errors) == 1 and "contact overlap" in errors[0] and "between iceberg" in errors[0], res.output
    rec = read_run(part)
    assert rec["status"].startswith("failed: contact overlap") and rec["restart"]["time"] == t_restart
    assert rec["config"]["numerics"]["max_overlap_fraction"] == 1e-4

    more = ["--set", "numerics.max_overlap_fraction=0.8", "--set", "numerics.overlap_check=true"]
    more += ["--set", "protocol.duration_days=1.25"]
    res = CliRunner().invoke(simulate, ["--resume", str(part), *more, "--json"])
    assert res.exit_code == 0, res.output
    rec = read_run(part)
    assert rec["status"] == "complete" and rec["config"]["protocol"]["duration_days"] == 1.25
    assert np.nanmax(rec["series"]["days"]) == pytest.approx(1.25, abs=0.06)
    # a finished run continues when its push is made longer
    res = CliRunner().invoke(simulate, ["--resume", str(part), "--set", "protocol.duration_days=1.5"])
    assert res.exit_code == 0, res.output
    assert np.nanmax(read_run(part)["series"]["days"]) == pytest.approx(1.5, abs=0.06)
    for bad, message in (
        ("particles.count=5", "[particles] cannot change in a resumed run"),
        ("protocol.duration_days", "expected SECTION.KEY=VALUE"),
        ("protocol.colour=1", "unknown key 'colour' in [protocol]"),
    ):
        res = CliRunner().invoke(simulate, ["--resume", str(part), "--set", bad])
        assert res.exit_code != 0 and message in res.output and "Traceback" not in res.output, res.output


@pytest.mark.parametrize("moving, hint", [(0.5, "batch 1 was still moving at 0.5 m/s"), (0.0, "; deepen")])
def test_a_batch_below_the_floor_says_whether_the_last_one_had_settled(tiny, moving, hint):
    run = Run(load(tiny))
    run._place_next_batch()
    run.engine.pos[:, 2] -= 250.0  # batch 1 still deep (rising) near the 300 m floor
    run.st["moving"] = moving
    with pytest.raises(MelangeError, match="batch 2 does not fit above the floor") as err:
        run._place_next_batch()
    assert hint in str(err.value)


@pytest.mark.parametrize("cached", [False, True])
def test_a_first_run_says_that_it_compiles(tiny, tmp_path, monkeypatch, cached):
    monkeypatch.setattr(K, "step_kernels_cached", lambda box: cached)
    res = CliRunner().invoke(simulate, [str(tiny), "-o", str(tmp_path / "r.nc"), "--set", "numerics.dt=50"])
    assert res.exit_code != 0 and "dt" in res.output  # refused before the first step
    assert ("compiling the simulator's kernels, first run only, ~" in res.output) is not cached
