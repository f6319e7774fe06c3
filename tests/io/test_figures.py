"""Figures people can read: termini told apart, units on the force axis, the Z0 window marked."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from melange_cli.io import figures
from melange_cli.science.profile import Profile


@pytest.fixture
def captured(monkeypatch):
    figs = []
    monkeypatch.setattr(figures, "_save", lambda fig, *a, **k: figs.append(fig))
    return figs


def _catalog(termini=("helheim", "kanger", "store")) -> pd.DataFrame:
    rows = []
    for t in termini:
        for i, state in enumerate(("advance", "retreat") * 3):
            z0 = 20.0 if state == "advance" else 4.0
            rows.append(dict(terminus_id=t, status="ok", state=state, z0_m=z0,
                             acquisition_time=f"2019-{i + 1:02d}-15T12:00:00Z", fw_n_per_m=1e7, h0_m=100.0,
                             h0_low_m=80.0, h0_high_m=120.0, strip_id=f"{t}{i}"))  # fmt: skip
    return pd.DataFrame(rows)


def test_summary_tells_termini_apart_and_labels_the_force_unit(captured):
    figures.plot_summary(_catalog(), "summary.png")
    (fig,) = captured
    ax = fig.axes[0]
    points = [ln for ln in ax.get_lines() if ln.get_linestyle() == "None" and len(ln.get_xdata())]
    assert len({ln.get_color() for ln in points}) == 3  # one colour per terminus
    assert {ln.get_marker() for ln in points} == {"^", "o"}  # advance / retreat
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert {"helheim", "kanger", "store", "terminus advancing", "terminus retreating"} <= set(labels)
    means = [ln for ln in ax.get_lines() if ln.get_linestyle() in ("-", "--")]
    assert sorted(round(float(ln.get_xdata()[0]), 6) for ln in means) == [4.0, 20.0]
    force_axis = [a for a in ax.child_axes if "F/W" in a.get_xlabel()]
    assert force_axis and "N/m" in force_axis[0].get_xlabel() and "10$^{" in force_axis[0].get_xlabel()


def test_profile_marks_the_terminus_and_the_z0_window(captured):
    xe, ze = np.arange(0, 1001, 50.0), np.arange(-2, 30.5, 0.5)
    dens = np.ones((xe.size - 1, ze.size - 1))
    prof = Profile(xe, ze, dens, np.full(xe.size - 1, 12.0), dens.sum(axis=1), 12.0, 0.1, "max",
                   z0_within_m=200.0)
    figures.plot_profile(prof, "profile.png")
    ax = captured[0].axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "terminus" in labels
    assert any(lb.startswith("Z0 window: highest Z(x) within 200 m") for lb in labels)
    assert ax.get_xlim()[0] < 0.0  # the terminus line is inside the axes
