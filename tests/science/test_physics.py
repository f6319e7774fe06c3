"""Thickness and force: closed forms, docs/design.md worked examples and the paper's golden numbers."""

import numpy as np
import pytest

from melange_cli.config import Ranged
from melange_cli.errors import MelangeError
from melange_cli.science import physics


def bounds(h0):
    inp = physics.inputs_from_h0(h0)
    return physics.thickness_bounds(inp), physics.force_bounds(inp)


def test_hydrostatic_roundtrip():
    z0 = np.array([0.0, 1.0, 27.5])
    h = physics.thickness(z0, 910, 1028)
    np.testing.assert_allclose(physics.freeboard(h, 910, 1028), z0)
    np.testing.assert_allclose(h[1], 1 / (1 - 910 / 1028))


def test_eq5_two_forms_agree():
    h0, ri, rw, phi = 120.0, 900.0, 1025.0, 0.8
    direct = 0.5 * ri * (1 - ri / rw) * 9.81 * phi * h0**2
    z0 = physics.freeboard(h0, ri, rw)
    assert physics.force_per_width(z0, ri, rw, phi) == pytest.approx(direct, rel=1e-12)


@pytest.mark.parametrize(
    "h0, z0, h_plus, h_minus, fw, fw_plus, fw_minus",
    [  # docs/design.md, computed exactly
        (60.0, 6.887, 21.1, 22.3, 1.66e6, 1.25e6, 1.06e6),
        (240.0, 27.549, 51.8, 68.6, 2.66e7, 1.11e7, 1.42e7),
    ],
)
def test_design_worked_examples(h0, z0, h_plus, h_minus, fw, fw_plus, fw_minus):
    inp = physics.inputs_from_h0(h0)
    assert inp.z0_m == pytest.approx(z0, abs=5e-4)
    h, f = bounds(h0)
    assert h.value == pytest.approx(h0)
    assert h.high - h.value == pytest.approx(h_plus, abs=0.05)
    assert h.value - h.low == pytest.approx(h_minus, abs=0.05)
    assert f.value == pytest.approx(fw, rel=0.003)
    assert f.high - f.value == pytest.approx(fw_plus, rel=0.005)
    assert f.value - f.low == pytest.approx(fw_minus, rel=0.005)


def _rounds_to(h0_printed, check) -> bool:
    """The paper prints rounded H0: some H0 within its rounding must reproduce the bounds."""
    return any(check(*bounds(h)) for h in np.linspace(h0_printed - 0.5, h0_printed + 0.5, 201))


def _sig(x, exp):
    return round(x / exp, 1)


@pytest.mark.parametrize(
    "h0, h_plus, h_minus, fw, fw_plus, fw_minus",
    [  # paper §1.6 and §2 as printed: thickness to 1 m, force to two digits
        (240, 52, 69, 2.7e7, 1.1e7, 1.4e7),
        (87, 26, 29, 3.5e6, 2.1e6, 2.1e6),
        (119, 31, 37, 6.5e6, 3.4e6, 3.7e6),
        (71, 23, 25, None, None, None),
        (124, 32, 39, None, None, None),
        (135, 34, 42, None, None, None),
        (90, 26, 30, None, None, None),
        (114, 30, 36, None, None, None),
        (98, 27, 32, None, None, None),
    ],
)
def test_paper_golden_values(h0, h_plus, h_minus, fw, fw_plus, fw_minus):
    def check(h, f):
        ok = round(h.high - h.value) == h_plus and round(h.value - h.low) == h_minus
        if fw is not None:
            exp = 10 ** np.floor(np.log10(fw))
            ok &= (_sig(f.value, exp), _sig(f.high - f.value, exp), _sig(f.value - f.low, exp)) \
                == (_sig(fw, exp), _sig(fw_plus, exp), _sig(fw_minus, exp))
        return ok

    assert _rounds_to(h0, check)


def test_paper_60m_within_one_unit():
    # The paper prints 60 (+21, -23) m and 1.7 (+1.3, -1.1) x 10^6 N/m; computed exactly the
    # bounds are +21.1/-22.3 m and +1.25/-1.06 x 10^6 (docs/design.md): equal within the last digit.
    h, f = bounds(60)
    assert abs((h.high - h.value) - 21) <= 1 and abs((h.value - h.low) - 23) <= 1
    assert abs(f.value / 1e6 - 1.7) <= 0.1 and abs((f.high - f.value) / 1e6 - 1.3) <= 0.1


def test_low_bound_clipped_at_zero():
    h, f = bounds(1.0)  # paper: 1 (+11, -1) m
    assert h.low == 0 and f.low == 0
    assert round(h.high - h.value) == 11


def test_correlated_not_stacked():
    """F/W comes from Z0 with the densities shared; feeding H0's bounds in again inflates it."""
    inp = physics.inputs_from_h0(60)
    h = physics.thickness_bounds(inp)
    f = physics.force_bounds(inp)
    ri, rw = 920.0, 1020.0  # the corner that maximises both H0 and F/W
    assert f.high == pytest.approx(0.5 * 9.81 * 1.0 * (inp.z0_m + 1.06) ** 2 * ri * rw / (rw - ri))
    # Stacked: H0's upper bound with the density factor maximised independently (870, 1029).
    stacked_high = 0.5 * 920 * (1 - 870 / 1029) * 9.81 * 1.0 * h.high**2
    assert stacked_high > 1.4 * f.high


def test_montecarlo_inside_interval_and_reproducible():
    inp = physics.inputs_from_h0(120)
    iv = physics.force_bounds(inp)
    mc1 = physics.force_bounds(inp, "montecarlo", seed=3)
    mc2 = physics.force_bounds(inp, "montecarlo", seed=3)
    assert mc1 == mc2
    assert iv.low < mc1.low < mc1.value < mc1.high < iv.high


@pytest.mark.parametrize(
    "kwargs, msg",
    [
        (dict(z0_m=-1), "Z0 must be >= 0"),
        (dict(z0_m=float("nan")), "finite"),
        (dict(z0_m=5, rho_i=Ranged(1030, 1000, 1035)), "below sea-water"),
        (dict(z0_m=5, phi0=Ranged(1.2, 0.64, 1.3)), r"\(0, 1\]"),
        (dict(z0_m=5, phi0=Ranged(0.0, 0.0, 1.0)), r"\(0, 1\]"),
        (dict(z0_m=5, z0_error_m=-1), "error"),
        (dict(z0_m=5, rho_w=Ranged(1028, 1030, 1029)), "range"),
    ],
)
def test_bad_inputs(kwargs, msg):
    with pytest.raises(MelangeError, match=msg):
        physics.make_inputs(**kwargs)
