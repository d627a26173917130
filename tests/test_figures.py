"""The figures as a reader sees them: legends, units, no offset ticks, no dead space.

Built from real detector runs (a shipped log, a paper case at a low rate so it
is quick) and inspected as matplotlib objects; one PNG is written to check the
file itself.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mavfdi import report
from mavfdi.mavlink import read_log
from mavfdi.monitor import Detector
from mavfdi.paper import CASES, ONSET_S, run_case
from mavfdi.tuning import Tuning
from mavfdi.vehicle import load_vehicle

pytestmark = pytest.mark.xdist_group("figures")   # one worker: the module's flights once

LOGS = Path(__file__).resolve().parents[1] / "logs"
VERDICT = "motor 1 lost thrust: f = 0.79 (79 % thrust left) from 12.16 s"
VEHICLE = "quad-x-450 (rotor1-0.8.toml beside the log)"


@pytest.fixture(scope="module")
def faulty_run():
    log = LOGS / "rotor1-0.8.tlog"
    if not log.exists():
        pytest.skip("logs/rotor1-0.8.tlog not shipped")
    data = read_log(log, load_vehicle(LOGS / "rotor1-0.8.toml"))
    det = Detector(data.vehicle)
    for s in data.arrays.iter_samples():
        det.feed(s)
    return det.history.arrays(), det.alerts, data.arrays


def _figure(faulty_run, **kw):
    hist, alerts, arr = faulty_run
    args = dict(title="rotor1-0.8.tlog", verdict=VERDICT, vehicle=VEHICLE, alerts=alerts,
                z_threshold=Tuning().z_threshold, gyro_t=arr.gyro_t, gyro=arr.gyro)
    args.update(kw)
    fig = report.history_figure(hist, **args)
    fig.canvas.draw()
    return fig


def _axes(fig):
    return [ax for ax in fig.axes if ax.get_visible()]


def _assert_no_offsets(fig):
    for ax in _axes(fig):
        for axis in (ax.xaxis, ax.yaxis):
            assert axis.get_offset_text().get_text() == "", (ax.get_ylabel(), axis.get_offset_text().get_text())


def _assert_legends_off_the_data(fig):
    for ax in _axes(fig):
        leg = ax.get_legend()
        if leg is not None:
            assert not leg.get_window_extent().overlaps(ax.get_window_extent()), ax.get_ylabel()


def _by_ylabel(fig, text):
    (ax,) = [ax for ax in _axes(fig) if text in ax.get_ylabel()]
    return ax


def test_analysis_figure_reads_on_its_own(faulty_run):
    hist, alerts, _ = faulty_run
    fig = _figure(faulty_run)
    title = fig._suptitle.get_text()
    assert VERDICT in title and "rotor1-0.8.tlog" in title and VEHICLE in title
    # one legend entry per alert kind that occurs, in the status panel
    kinds = sorted({a.severity for a in alerts})
    assert kinds == ["CRITICAL", "WARNING"]
    status = _by_ylabel(fig, "status")
    labels = [t.get_text() for t in status.get_legend().get_texts()]
    assert sorted(lb.split()[0] for lb in labels if lb.endswith(" alert")) == kinds
    assert report.NOT_TESTING_LABEL in labels
    # the residual panel: linear, in thresholds, with the detection line at 1.0
    res = _by_ylabel(fig, "residual / threshold")
    assert res.get_yscale() == "linear" and res.get_ylim()[0] == 0.0
    assert any(np.allclose(ln.get_ydata(), 1.0) for ln in res.get_lines() if len(ln.get_ydata()) == 2)
    z = [ln for ln in res.get_lines() if ln.get_label().startswith("test statistic z")][0].get_ydata()
    assert np.nanmax(z) > 1.0 > np.nanmax(z[hist["t_s"] < 12.0])  # crosses the line at the fault only
    # no gains panel by default; no offset ticks; legends beside, not over, the data
    assert not [ax for ax in _axes(fig) if "eq 1" in ax.get_ylabel()]
    _assert_no_offsets(fig)
    _assert_legends_off_the_data(fig)
    # no blank band under the title
    assert _axes(fig)[0].get_position().y1 > 0.9


def test_analysis_figure_gains_have_units(faulty_run):
    fig = _figure(faulty_run, gains=True)
    assert report.K_UNIT in _by_ylabel(fig, "k (eq 13)").get_ylabel()
    assert report.L_UNIT in _by_ylabel(fig, "l (eq 14)").get_ylabel()
    _assert_no_offsets(fig)
    _assert_legends_off_the_data(fig)


def test_analysis_png_is_modest(faulty_run, tmp_path):
    hist, alerts, arr = faulty_run
    out = report.plot_history(hist, tmp_path / "a.png", title="rotor1-0.8.tlog", verdict=VERDICT, vehicle=VEHICLE,
                              alerts=alerts, z_threshold=5.0, gyro_t=arr.gyro_t, gyro=arr.gyro)
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) < 200_000
    width = int.from_bytes(data[16:20], "big")
    assert width == 10 * report.DPI


def test_empty_history_still_draws(faulty_run):
    hist, _, _ = faulty_run
    empty = {k: v[:0] for k, v in hist.items()}
    fig = report.history_figure(empty, title="x.tlog", verdict="no verdict: no gyro", z_threshold=5.0)
    fig.canvas.draw()
    assert "no verdict" in fig._suptitle.get_text()


@pytest.fixture(scope="module")
def paper_figures():
    res = run_case(CASES[0], rate_hz=200.0)
    figs = dict(report.paper_case_figures(res, {"errors": 2, "gains": 3, "residuals": 4, "f": 5},
                                          Tuning().z_threshold))
    for fig in figs.values():
        fig.canvas.draw()
    return res, figs


def test_paper_figures_mark_the_onset_and_use_no_offsets(paper_figures):
    res, figs = paper_figures
    assert sorted(figs) == ["case1_fig2_errors.png", "case1_fig3_gains.png", "case1_fig4_residuals.png",
                            "case1_fig5_f.png"]
    for name, fig in figs.items():
        for ax in _axes(fig):
            onset = [ln for ln in ax.get_lines() if ln.get_label().startswith("fault onset")]
            assert len(onset) == 1 and np.allclose(onset[0].get_xdata(), ONSET_S), name
        _assert_no_offsets(fig)
        _assert_legends_off_the_data(fig)
    # Fig 3's l hardly moves with mavfdi's lambda (500.0004 -> 500.0006): the axis says so, in units
    ax_l = _by_ylabel(figs["case1_fig3_gains.png"], "l (eq 14)")
    assert report.L_UNIT in ax_l.get_ylabel()
    assert any("moves only from" in t.get_text() for t in ax_l.texts)
    # Figs 4 and 5 also mark when the fault was declared
    delay = res["record"]["detect_delay_s"]
    for name in ("case1_fig4_residuals.png", "case1_fig5_f.png"):
        (ax,) = _axes(figs[name])
        declared = [ln for ln in ax.get_lines() if ln.get_label().startswith("fault declared")]
        assert len(declared) == 1 and np.allclose(declared[0].get_xdata(), ONSET_S + delay)
    assert _by_ylabel(figs["case1_fig4_residuals.png"], "residual / threshold").get_yscale() == "linear"
