"""A trailing part's interpolation (docs/master.md, "Fixed sample periods and multi-rate"):
under step control a fixed-period part that feeds nothing back reads the adaptive part's
outputs inside the step just taken, along the line through their last two points
(`trailing_interpolation = "linear"`) or the parabola through their last three
("quadratic"). Here the attitude ramp (a sine, no inputs: exact at every communication
point) is adaptive and an EventClock sampled at 0.02 s integrates it (y += u T, u at
its sample's midpoint), so b.y's error against the same sum of the exact sine is the
interpolation's alone."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import fmu_path
from test_step_control import CLOCKS_SSD, _same_run

from cosim.fmi.build import FmuSpec, build
from cosim.master import Connection, FmuInstance, Master, MasterSettings, System
from cosim.ssp import read_ssd

HERE = Path(__file__).parent
AMPLITUDE, FREQUENCY, PERIOD, STOP = 1.0, 0.2, 0.02, 5.0  # rad, Hz, s, s


@pytest.fixture(scope="module")
def clock_fmu(tmp_path_factory) -> Path:
    return build("EventClock", tmp_path_factory.mktemp("fmus"),
                 spec=FmuSpec("event_clock.py", (), ()), script_dir=HERE / "fmus")


def integrated(clock: Path, interpolation: str, control: str = "indicator",
               hmax: float | None = None, native: bool = True) -> tuple[float, dict, dict]:
    """The ramp adaptive (rtol 1 with hmax: every step hmax, but the first ones), b
    trailing; the largest |b.y - the midpoint sum of the exact sine| over the 0.2 s rows."""
    instances = {"ramp": FmuInstance(fmu_path("AttitudeRamp"), "ramp"),
                 "b": FmuInstance(clock, "b")}
    system = System(instances, [Connection("ramp", "attitude", "b", "u")])
    system.initialize({"ramp": {"amplitude": AMPLITUDE, "frequency": FREQUENCY},
                       "b": {"count": 0}})
    try:
        master = Master(system, MasterSettings(
            0.01, step_control=control, extrapolation="linear", atol=1e-9,
            rtol=1.0 if hmax else 1e-3, error_scale="range", hmax=hmax, native=native,
            sample_periods={"b": PERIOD}, trailing_interpolation=interpolation))
        columns, meta = master.run(STOP, [("b", "y")], 0.2)
        assert master.stepper.trailing
    finally:
        system.free()
    w = 2 * math.pi * FREQUENCY
    exact = [sum(AMPLITUDE * math.sin(w * (k + 0.5) * PERIOD) * PERIOD
                 for k in range(round(t / PERIOD))) for t in columns["time"]]
    return float(np.max(np.abs(columns["b.y"] - exact))), meta, columns


def test_the_parabola_is_third_order_where_the_line_is_second(clock_fmu):
    """Steps of 0.2 s and 0.1 s (hmax): halving the step divides the line's error by about
    4 (measured 3.8) and the parabola's by about 8 (9.5); at 0.2 s the parabola's is a
    tenth of the line's (7.7e-4 against 8.0e-3). The steps are the same: the trailing
    part feeds nothing back."""
    errors, steps = {}, {}
    for interpolation in ("linear", "quadratic"):
        for hmax in (0.2, 0.1):
            error, meta, _ = integrated(clock_fmu, interpolation, hmax=hmax)
            errors[interpolation, hmax] = error
            steps[interpolation, hmax] = meta["step_control"]["accepted_steps"]
    assert steps["linear", 0.2] == steps["quadratic", 0.2] < steps["linear", 0.1]
    assert 3.0 < errors["linear", 0.2] / errors["linear", 0.1] < 5.0
    assert errors["quadratic", 0.2] / errors["quadratic", 0.1] > 6.0
    assert errors["quadratic", 0.2] < 0.15 * errors["linear", 0.2]


def test_step_doubling_interpolates_through_its_half_step(clock_fmu):
    """Under step doubling the parabola goes through the step's start, its middle and its
    end: an interpolation over the whole step, where the line (through the middle and the
    end) extrapolates back over the first half. 2.1e-6 against 4.0e-3 measured."""
    quadratic, _, _ = integrated(clock_fmu, "quadratic", "richardson", hmax=0.2)
    linear, _, _ = integrated(clock_fmu, "linear", "richardson", hmax=0.2)
    assert quadratic < 1e-3 * linear


@pytest.mark.parametrize("control", ["indicator", "richardson"])
def test_the_parabola_in_c_gives_the_python_loops_numbers(clock_fmu, control):
    runs = [integrated(clock_fmu, "quadratic", control, native=native)
            for native in (True, False)]
    _same_run(*[(columns, meta) for _, meta, columns in runs])


@pytest.mark.parametrize("control", ["indicator", "richardson"])
def test_the_parabola_across_events_in_c_gives_the_python_loops_numbers(clock_fmu,
                                                                         control):
    """a's y jumps at its announced events (every 0.1 s): the step after one takes the
    line (no parabola across the jump), in both paths alike."""
    runs = []
    for native in (True, False):
        instances = {n: FmuInstance(clock_fmu, n) for n in ("a", "b")}
        system = System(instances, [Connection("a", "y", "b", "u")])
        system.initialize({"a": {"jump": 0.5}})
        try:
            master = Master(system, MasterSettings(
                0.01, step_control=control, sample_periods={"b": 0.04}, native=native,
                extrapolation="linear", rtol=1e-3, atol=1e-3,
                trailing_interpolation="quadratic"))
            runs.append(master.run(1.0, [("a", "y"), ("b", "y"), ("b", "steps")], 0.1))
            assert master.stepper.trailing and master.stepper.quadratic
        finally:
            system.free()
    _same_run(*runs)
    assert runs[0][0]["b.steps"][-1] == 25


def test_bad_trailing_interpolations_are_refused_in_one_line():
    assert MasterSettings(0.1, trailing_interpolation="cubic").problems([]) == [
        "trailing interpolation 'cubic' is not one of linear, quadratic"]
    assert MasterSettings(0.1, trailing_interpolation="quadratic").problems([]) == [
        "trailing interpolation 'quadratic' needs extrapolation 'linear'"]
    assert MasterSettings(0.1, extrapolation="linear",
                          trailing_interpolation="quadratic").problems([]) == []


def test_the_scenario_annotation_sets_the_trailing_interpolation(tmp_path, clock_fmu):
    path = tmp_path / "clocks.ssd"
    path.write_text(CLOCKS_SSD.format(fmu=clock_fmu, run='trailingInterpolation="quadratic"'))
    assert read_ssd(path).trailing_interpolation == "quadratic"
    path.write_text(CLOCKS_SSD.format(fmu=clock_fmu, run=""))
    assert read_ssd(path).trailing_interpolation == "linear"
