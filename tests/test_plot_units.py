"""Every figure cosim.plots draws says its units (issue 20): each drawn axis's label
carries one in brackets, in the variable's display unit where it declares one (degrees
for angles), scaled (mdeg, µrad) where the values are tiny; panels of one quantity share
an axis."""

from __future__ import annotations

import math
import re
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import ORCHESTRATION, fmu_path

from cosim import plots

UNIT = re.compile(r"\[[^\]]+\]")
DEG = {"unit": "rad", "display_unit": "deg", "factor": 180 / math.pi, "offset": 0.0}


def keep_saved_figures(monkeypatch, module, name: str) -> list:
    """Each figure `module.name(fig, path)` saves, its axes' labels read before it closes.
    An axis counts as drawn if it holds lines, scatter points or bars."""
    drawn = []
    save = getattr(module, name)

    def keep(fig, path):
        drawn.append(SimpleNamespace(path=path, axes=[
            SimpleNamespace(x=ax.get_xlabel(), y=ax.get_ylabel(), ax=ax,
                            drawn=bool(ax.lines or ax.collections or ax.patches))
            for ax in fig.axes]))
        return save(fig, path)
    monkeypatch.setattr(module, name, keep)
    return drawn


@pytest.fixture
def figures(monkeypatch) -> list:
    """The figures cosim.plots saves, kept open for the test to read."""
    return keep_saved_figures(monkeypatch, plots, "_save")


def assert_units(figure) -> None:
    shown = [a for a in figure.axes if a.drawn]
    assert shown, figure.path
    for a in shown:
        assert UNIT.search(a.y), f"{figure.path.name}: y label '{a.y}' has no unit"
    for a in shown:
        if a.x:
            assert UNIT.search(a.x), f"{figure.path.name}: x label '{a.x}' has no unit"
    assert any(a.x for a in shown), f"{figure.path.name}: no x label"


def pointing_columns() -> tuple[dict, dict]:
    t = np.arange(0.0, 120.0, 0.5)
    columns = {"time": t,
               "roll_sensor.pointing_error": 3e-6 * np.sin(t),  # rad: 1.7e-4 deg at most
               "pitch_sensor.pointing_error": 1e-6 * np.cos(t),
               "tether.tension": 0.02 + 0.01 * np.sin(t / 7),
               "tether.n_particles": np.where(t > 40, 2.0, 1.0),
               "tether.length": 10 + t,
               "tether.slack": np.zeros_like(t)}
    units = {"time": {"unit": "s"}, "roll_sensor.pointing_error": DEG,
             "pitch_sensor.pointing_error": DEG, "tether.tension": {"unit": "N"},
             "tether.n_particles": {"unit": ""}, "tether.length": {"unit": "m"},
             "tether.slack": {"unit": ""}}
    return columns, units


def test_time_histories_label_each_panel_with_its_scaled_display_unit(figures, tmp_path):
    columns, units = pointing_columns()
    plots.time_histories(columns, tmp_path / "r.png", "r", units)
    (figure,) = figures
    assert_units(figure)
    labels = {a.y.partition(" [")[0]: a.y for a in figure.axes}
    assert labels["*_sensor.pointing_error"] == "*_sensor.pointing_error [mdeg]"
    assert labels["tether.tension"] == "tether.tension [mN]"  # 0.03 N at most
    assert labels["tether.length"] == "tether.length [m]"
    assert labels["tether.n_particles"] == "tether.n_particles [-]"  # dimensionless
    line = figure.axes[0].ax.lines[0]  # drawn in mdeg: 3e-6 rad is 0.17 mdeg
    assert np.nanmax(np.abs(line.get_ydata())) == pytest.approx(
        math.degrees(3e-6) * 1e3, rel=1e-3)


def test_pointing_figures_share_one_axis_and_unit_across_the_axes(figures, tmp_path):
    columns, units = pointing_columns()
    plots.pointing_figures(columns, tmp_path, "r", units)
    assert [f.path.name for f in figures] == ["r_pointing_error.png", "r_first_insertion.png"]
    for figure in figures:
        assert_units(figure)
        roll, pitch, tension = figure.axes
        assert roll.y.endswith("pointing error [mdeg]") and pitch.y.endswith("[mdeg]")
        assert roll.ax.get_shared_y_axes().joined(roll.ax, pitch.ax)  # one quantity
        assert not roll.ax.get_shared_y_axes().joined(roll.ax, tension.ax)
        assert tension.y == "tether tension [mN]"


def test_without_recorded_units_a_pointing_error_is_still_in_degrees(figures, tmp_path):
    columns, _ = pointing_columns()  # a CSV written before units were recorded
    plots.pointing_figures(columns, tmp_path, "r")
    assert figures[0].axes[0].y.endswith("[mdeg]")


def test_the_studys_and_the_notes_figures_say_their_units(figures, tmp_path):
    t = np.arange(0.0, 3600.0, 10.0)
    plots.deployment_figure({"time": t, "tension": np.sin(t), "in_plane_angle": 0.1 + 0 * t,
                             "length": t, "n_particles": 1 + (t > 100)}, tmp_path / "d.png",
                            "d")
    plots.eq1_figure([{"rate_deg": 0.001, "f_a": f, "simulated_deg": 0.001 / (2 * np.pi * f)}
                      for f in (0.1, 1.0)], tmp_path / "e.png")
    point = lambda r: SimpleNamespace(ratio=r, peak_deg=1e-4 / r, spectral_radius=r)  # noqa: E731
    plots.sweep_figure({"subreflector": [point(0.1), point(0.2)]}, {"subreflector": 0.15},
                       tmp_path / "s.png")
    assert len(figures) == 3
    for figure in figures:
        assert_units(figure)


def test_a_run_draws_its_columns_in_the_fmus_units(figures, tmp_path):
    import cosim

    fmu_path("PointingElectronics")
    result = cosim.run(ORCHESTRATION / "pointing.ssd", stop_time=1.0)
    result.plot(tmp_path)
    for figure in figures:
        assert_units(figure)
    labels = {a.y.partition(" [")[0]: a.y for a in figures[0].axes}
    assert re.fullmatch(r"sensor\.pointing_error \[(m|µ)deg\]",
                        labels["sensor.pointing_error"])
    assert labels["apm.drive_torque"].endswith("N.m]")


@pytest.fixture
def study_figures(monkeypatch) -> list:
    """The figures cosim.studies.plots saves, kept open for the test to read."""
    from cosim.studies import plots as study_plots

    return keep_saved_figures(monkeypatch, study_plots, "save")


def test_every_study_figure_says_its_units(study_figures, tmp_path):
    """The three study pictures (slack boundary, stability map, Monte Carlo histograms),
    drawn from small made-up tables: every drawn axis carries a unit, [-] where the
    quantity is a ratio."""
    from cosim.studies import plots as study_plots

    slack = [{"status": "ok", "tether.exit_offset_1": -1e-6, "tether.alpha": a,
              "first_slack_time": 5000.0 if a > 0.75 else math.nan,
              "peak_in_plane_angle": 40 + 10 * a, "slack_in_exponential_phase": a > 0.75}
             for a in (0.7, 0.75, 0.8, 0.85)]
    stability = [{"status": "ok", "case": case, "boom.damping": z, "ratio": r,
                  "diverged": r > limit}
                 for case, limit in (("subreflector", 0.49), ("main_reflector", 0.26))
                 for z in (0.005, 0.1) for r in (0.2, 0.3, 0.5)]
    monte = [{"status": "ok", "stop_time": 300.0, "roll_worst": 1e-4 * (1 + i / 10),
              "pitch_worst": 1.2e-4 * (1 + i / 10)} for i in range(8)]
    study_plots.draw("slack-boundary", slack, {}, {}, tmp_path)
    study_plots.draw("stability-map", stability, {}, {}, tmp_path)
    study_plots.draw("monte-carlo", monte, {"study": "short"},
                     {"metrics": ["roll_worst", "pitch_worst"], "requirement": 0.001}, tmp_path)
    assert [f.path.name for f in study_figures] == [
        "slack-boundary.png", "stability-map.png", "monte-carlo.png"]
    for figure in study_figures:
        assert_units(figure)
