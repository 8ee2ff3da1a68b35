"""The coupling-error indicator every run reports (docs/master.md): on the split two-mass
oscillator it is nonzero, shrinks with the macro step at the order of the extrapolation
it judges (zoh: H, linear: H^2), the C executor and the Python loop give the same numbers,
and `cosim run` states the worst connections."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from test_master import mass_fmu, oscillator_run  # noqa: F401 (the fixture)
from test_step_control import clock_fmu, clocks_scenario  # noqa: F401 (the fixture)

from cosim import results


def largest(fmu, step: float, **settings) -> float:
    _, meta = oscillator_run(fmu, macro_step=step, **settings)
    (first, second) = meta["coupling_error"]
    return max(first["max"], second["max"])


@pytest.mark.parametrize(("extrapolation", "order"), [("zoh", 1), ("linear", 2)])
def test_the_indicator_shrinks_at_the_extrapolations_order(mass_fmu, extrapolation, order):  # noqa: F811
    steps = [0.04, 0.02, 0.01]
    errors = [largest(mass_fmu, h, extrapolation=extrapolation) for h in steps]
    assert min(errors) > 0
    slope = float(np.polyfit(np.log(steps), np.log(errors), 1)[0])
    assert slope == pytest.approx(order, abs=0.1)


def test_the_indicator_is_the_held_values_distance_to_the_source(mass_fmu):  # noqa: F811
    """zoh: each sample's indicator is |y(t + H) - y(t)|, so the largest is the largest
    change of the recorded source over one step."""
    columns, meta = oscillator_run(mass_fmu, macro_step=0.01, record=(("m1", "x"),))
    entry = meta["coupling_error"][0]
    assert entry["connection"] == "m1.x -> m2.x_other"
    assert entry["max"] == pytest.approx(np.max(np.abs(np.diff(columns["m1.x"]))), rel=1e-12)
    assert entry["range"] == pytest.approx(np.ptp(columns["m1.x"]), rel=1e-12)
    assert entry["max_relative"] == pytest.approx(entry["max"] / entry["range"])
    assert 0 < entry["rms"] < entry["max"]
    assert entry["samples"] == 400


@pytest.mark.parametrize("settings", [
    {"extrapolation": "zoh"}, {"extrapolation": "linear", "algorithm": "gauss-seidel"},
    {"extrapolation": "linear", "substeps": {"m1": 4, "m2": 2}, "macro_step": 0.04}])
def test_c_and_python_indicators_are_identical(mass_fmu, settings):  # noqa: F811
    settings = {"macro_step": 0.02} | settings
    _, c_meta = oscillator_run(mass_fmu, 1.0, native=True, error_columns=True, **settings)
    c_columns, _ = oscillator_run(mass_fmu, 1.0, native=True, error_columns=True, **settings)
    py_columns, py_meta = oscillator_run(mass_fmu, 1.0, native=False, error_columns=True,
                                         **settings)
    assert c_meta["coupling_error"] == py_meta["coupling_error"]
    name = "coupling_error[m2.x -> m1.x_other]"
    assert np.array_equal(c_columns[name], py_columns[name])
    assert c_columns[name][0] == 0 and np.all(c_columns[name][1:] > 0)


def test_cosim_run_states_the_worst_connections(tmp_path, clock_fmu):  # noqa: F811
    ssd = clocks_scenario(tmp_path, clock_fmu, 'errorColumns="true"')
    run = subprocess.run([sys.executable, "-m", "cosim.cli", "run", ssd, "--output",
                          str(tmp_path / "out")], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    start = lines.index("coupling error (largest, relative to the source's range):")
    assert lines[start + 1].startswith("  b.y -> a.u: largest ") or \
        lines[start + 1].startswith("  a.y -> b.u: largest ")
    assert "% of its range" in lines[start + 2]
    columns, meta = results.read_csv(tmp_path / "out" / "clocks.csv")
    assert [e["connection"] for e in meta["coupling_error"]] == ["a.y -> b.u", "b.y -> a.u"]
    assert "coupling_error[a.y -> b.u]" in columns
    # the events at 0.05 + 0.1 k fall inside steps of 0.02 s: each step was split at them
    assert meta["events_landed"] == pytest.approx([0.05 + 0.1 * k for k in range(10)],
                                                  abs=1e-15)
    assert columns["b.crossed"][-1] == 0
