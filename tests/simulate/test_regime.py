"""The paper's regime: Table 1's soft contacts, the real drag at any speed-up, run progress."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from melange_cli.cli.simulate import simulate
from melange_cli.errors import MelangeError
from melange_cli.simulate import kernels as K
from melange_cli.simulate.build import make_engine
from melange_cli.simulate.config import load
from melange_cli.simulate.diagnostics import overlap_distribution
from melange_cli.simulate.preflight import overlap_check, run_warnings, timestep_check
from melange_cli.simulate.protocol import Run

CONFIGS = Path(__file__).resolve().parents[2] / "config" / "simulate"

# A small thick pile at Table 1's modulus and time step: 300 icebergs of 35.4 and 50 m in a
# 250 m x 250 m box hold 290 m of ice per unit area, about the paper's thick pile (336 m).
SOFT_PILE = """
[run]
name = "soft_pile"
seed = 2
[particles]
distribution = "custom"
sizes = [35.4, 50.0]
ratios = [8190, 2045]
count = 300
[geometry]
width = 250.0
length = 250.0
walls = "straight"
floor_depth = 1500.0
[contact]
regime = "soft"
youngs_modulus = 2.6e6
[water]
buoyancy = "surrogate"
buoyancy_interval = 5.0
[protocol]
duration_days = 0.5
speedup = 400.0
batch_time_max = 1500.0
[numerics]
dt = 0.1
max_overlap_fraction = 1.75
threads = 1
[output]
sample_days = 0.05
"""


@pytest.fixture
def soft_pile(tmp_path):
    p = tmp_path / "soft_pile.toml"
    p.write_text(SOFT_PILE)
    return p


def test_table1s_buoyancy_interval_warns_of_the_smallest_icebergs_heave_and_names_the_fix():
    """Table 1's 5 s update is long against a 35.4 m iceberg's 11.2 s heave; 0.5 s is not."""
    cfg = load(CONFIGS / "paper_table1_straight.toml")
    sizes = np.array([35.4, 100.0])
    (msg,) = [w for w in run_warnings(cfg, sizes) if "buoyancy_interval" in w]
    assert "heave period 11.2 s" in msg and "(35.4 m)" in msg
    assert "lower water.buoyancy_interval" in msg and "measured" not in msg
    cfg.water.buoyancy_interval = 0.5
    assert not [w for w in run_warnings(cfg, sizes) if "buoyancy_interval" in w]


@pytest.mark.parametrize("walls", ["straight", "rugged"])
def test_the_table1_configs_are_the_papers_regime(walls):
    cfg = load(CONFIGS / f"paper_table1_{walls}.toml")
    c, w, pr, nu = cfg.contact, cfg.water, cfg.protocol, cfg.numerics
    assert (c.youngs_modulus, c.poisson_ratio, c.damping_ratio, c.local_damping) == (2.6e6, 0.3, 0.7, 0.0)
    assert (c.friction_particle, c.friction_wall) == (1.0, 0.3)
    assert (w.buoyancy, w.buoyancy_interval, w.drag_coefficient) == ("surrogate", 5.0, 0.5)
    assert nu.dt == 0.1 and pr.speedup == 1.0 and not pr.speedup_scales_drag
    assert cfg.n_particles == 10900 and cfg.geometry.walls == walls
    crit = timestep_check(cfg)  # Table 1's dt is within the stiffness limit at the guard's overlap
    assert 0.1 <= crit["stiffness_limit_s"] < 0.101
    est = overlap_check(cfg)  # soft: deep overlaps are reported, not refused
    assert est["regime"] == "soft" and est["predicted_max_overlap"] > nu.max_overlap_fraction
    cfg.contact.regime = "stiff"
    with pytest.raises(MelangeError, match='contacts too soft.*contact.regime = "soft"'):
        overlap_check(cfg)


def test_the_soft_regime_refuses_a_pile_whose_mean_overlap_is_beyond_the_guard(soft_pile):
    cfg = load(soft_pile)
    mean = overlap_check(cfg)["mean_static_overlap"]
    cfg.numerics.max_overlap_fraction = 0.9 * mean
    with pytest.raises(MelangeError, match="even in the soft regime"):
        overlap_check(cfg)
    cfg.numerics.overlap_check = False
    assert overlap_check(cfg)["mean_static_overlap"] == pytest.approx(mean)


def test_an_unknown_regime_is_refused(soft_pile):
    soft_pile.write_text(SOFT_PILE.replace('regime = "soft"', 'regime = "squishy"'))
    with pytest.raises(MelangeError, match="contact.regime must be 'stiff' or 'soft'"):
        load(soft_pile)


@pytest.mark.parametrize("scaled", [False, True])
def test_the_drag_is_not_scaled_by_the_speedup_unless_asked(soft_pile, scaled):
    cfg = load(soft_pile, {"protocol.speedup_scales_drag": scaled} if scaled else None)
    assert cfg.protocol.speedup_scales_drag is scaled  # default: false
    run = Run(cfg)
    run.engine = make_engine(cfg, np.array([35.4]), np.array([[100.0, 100.0, -10.0]]))
    run._push_settings()
    assert run.engine.params[K.P_DRAGH] == pytest.approx(1 / 400 if scaled else 1.0)


def test_a_frictionless_deposit_gets_table1s_friction_back_for_the_push(soft_pile):
    cfg = load(soft_pile, {"protocol.deposit_friction": 0.0})
    run = Run(cfg)
    run.engine = make_engine(cfg, np.array([35.4]), np.array([[100.0, 100.0, -10.0]]))
    run._deposit_settings()
    assert run.engine.params[K.P_MU_P] == 0.0
    run._push_settings()
    assert run.engine.params[K.P_MU_P] == cfg.contact.friction_particle == 1.0
    default = Run(load(soft_pile))
    default.engine = make_engine(default.cfg, np.array([35.4]), np.array([[100.0, 100.0, -10.0]]))
    default._deposit_settings()
    assert default.engine.params[K.P_MU_P] == 1.0
    with pytest.raises(MelangeError, match="deposit_friction must be >= 0"):
        load(soft_pile, {"protocol.deposit_friction": -0.5})


def test_overlap_distribution():
    d = overlap_distribution(np.array([0.0, 0.1, 0.2, 0.3, 0.0, 0.4]))
    assert d == {"median": pytest.approx(0.25), "p95": pytest.approx(0.385), "max": 0.4, "n": 4}
    assert overlap_distribution(np.zeros(3))["n"] == 0


def test_a_soft_pile_settles_stably_and_reports_its_overlaps(soft_pile, tmp_path):
    """Table 1's E = 2.6 MPa and dt = 0.1 s on a thick pile: it deposits, settles to rest and is
    pushed without tripping a guard; the summary gives the overlap distribution, and progress lines
    go to stderr.  The stiff regime refuses the same run before its first step."""
    out = tmp_path / "soft.nc"
    res = CliRunner().invoke(simulate, [str(soft_pile), "-o", str(out), "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["status"] == "complete" and summary["contact_regime"] == "soft"
    assert not summary["drag_scaled_by_speedup"]
    ini = summary["initial"]
    assert ini["settle_max_speed_m_s"] < 0.02  # at rest (protocol.settle_speed) before the push
    volume = 300 * np.mean([35.4**3, 50.0**3])  # roughly: the paper's phi_ini = V / (H_ini L W)
    assert ini["phi_ini"] == pytest.approx(volume / (ini["H_ini_mean_m"] * 250.0 * 250.0), rel=0.3)
    assert not [w for w in summary["warnings"] if "still moved" in w]  # each batch came to rest
    for ov in (ini["overlap_settled"], summary["overlap_end"]):
        assert ov["n"] > 300 and 0 < ov["median"] < ov["p95"] < ov["max"] < 1.75
    # deep contacts (measured: median 0.22, 95 % 0.57, max 0.90 of the radius when settled); at 90 x
    # the modulus the overlaps are 20 x smaller (Hertz: E^(-2/3))
    assert ini["overlap_settled"]["max"] > 0.4
    assert 0 < summary["overlap_median_mean"] < summary["overlap_p95_mean"] <= summary["max_overlap"]
    assert summary["phi0_mean"] > 0 and summary["F_W_mean"] > 0
    # progress: the batches, the settling and each simulated day, with F/W, H0, phi0 and the time left
    err = res.stderr
    for line in ("deposit batch 1 of 3", "deposit batch 3 of 3", "settle, t", "push day 0 of 0.5",
                 "done after 0.5"):  # fmt: skip
        assert f"simulate: {line}" in err, err
    push = [s for s in err.splitlines() if s.startswith("simulate: push day")]
    shape = r"F/W [\d.e+]+ N/m, H0 \d+ m, phi0 0\.\d\d, max overlap [\d.]+ r \(wall \d+ s, ~\d+ s left\)"
    assert re.search(shape, push[0]), push
    assert "push day" not in res.stdout

    res = CliRunner().invoke(simulate, [str(soft_pile), "-o", str(tmp_path / "stiff.nc"),
                                        "--set", "contact.regime=stiff"])  # fmt: skip
    assert res.exit_code == 1 and "contacts too soft" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "stiff.nc").exists()
