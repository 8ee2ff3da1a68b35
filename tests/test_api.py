"""The Python API as a notebook user drives it (issue 20): run the pointing scenario, read
a column with its unit, change a parameter, run again, compare; bad input raises the
documented exception, with the line the command line prints."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import ORCHESTRATION, fmu_path
from test_studies import crash_folder  # noqa: F401 - the fixture: the Crasher FMU's scenario

import cosim

POINTING = ORCHESTRATION / "pointing.ssd"
QUIET = {"sensor.noise_std": 0.0}  # Eq. (1) is the noise-free loop's velocity error
RAMP = math.radians(0.001)  # rad/s, orchestration/pointing/ramp.ssv


def cosim_line(*args) -> tuple[int, str]:
    done = subprocess.run([sys.executable, "-m", "cosim.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=300)
    return done.returncode, done.stderr


@pytest.fixture(scope="module")
def pointing() -> cosim.Result:
    fmu_path("PointingElectronics")
    return cosim.run(POINTING, stop_time=6.0, parameters=QUIET)


def settled(result: cosim.Result) -> float:
    values, unit = result.display("sensor.pointing_error")
    assert unit == "deg"
    return float(values[result["time"] > 3.0].mean())


def test_a_run_gives_a_structured_array_with_units(pointing):
    values = pointing.values
    assert values.dtype.names[0] == "time" and "sensor.pointing_error" in values.dtype.names
    assert len(values) == round(6.0 / 0.02) + 1 and values["time"][-1] == pytest.approx(6.0)
    assert pointing.unit("sensor.pointing_error") == "rad"  # the FMU's, SI
    assert pointing.unit("apm.drive_torque") == "N.m"
    unit = pointing.units["sensor.pointing_error"]
    assert unit.display_unit == "deg" and unit.factor == pytest.approx(180 / math.pi)
    degrees, _ = pointing.display("sensor.pointing_error")
    np.testing.assert_allclose(degrees, np.degrees(pointing["sensor.pointing_error"]))
    assert settled(pointing) == pytest.approx(math.degrees(RAMP / (2 * math.pi)), rel=0.02)
    with pytest.raises(KeyError, match=r"no column 'sensor\.nope'"):
        pointing.unit("sensor.nope")


def test_a_changed_parameter_changes_the_run_as_eq1_says(pointing):
    faster = cosim.run(POINTING, stop_time=6.0,
                       parameters=QUIET | {"ape.control_frequency": 2.0})
    assert faster.metadata["overrides"]["ape"] == {"control_frequency": 2.0}
    assert settled(faster) / settled(pointing) == pytest.approx(0.5, rel=0.02)


def test_the_coupling_error_estimate_is_there(pointing):
    summary = pointing.coupling_error
    assert {e["connection"] for e in summary} >= {"sensor.measured_error -> ape.measured_error"}
    worst = pointing.worst_connections(2)
    assert len(worst) == 2 and worst[0]["max_relative"] >= worst[1]["max_relative"] > 0


def test_settings_reach_the_master():
    run = cosim.run(POINTING, stop_time=0.2, parameters=QUIET,
                    settings=cosim.RunSettings(algorithm="gauss-seidel",
                                               extrapolation="linear"))
    assert run.metadata["settings"]["algorithm"] == "gauss-seidel"
    assert run.metadata["settings"]["extrapolation"] == "linear"
    with pytest.raises(cosim.ParameterError, match="algorithm 'newton' is not one of"):
        cosim.run(POINTING, stop_time=0.2, settings=cosim.RunSettings(algorithm="newton"))
    # FMI 3's early return and Event Mode (the FMI 2 FMUs here take neither)
    assert (run.metadata["early_return"], run.metadata["event_mode"]) == ("auto", "on")
    told = cosim.run(POINTING, stop_time=0.2, parameters=QUIET,
                     settings=cosim.RunSettings(early_return="never", event_mode="off"))
    assert (told.metadata["early_return"], told.metadata["event_mode"]) == ("never", "off")
    with pytest.raises(cosim.ParameterError) as bad:
        cosim.run(POINTING, stop_time=0.2, settings=cosim.RunSettings(
            early_return="sometimes", event_mode="maybe"))
    assert str(bad.value) == ("settings: early_return 'sometimes' is not one of auto, "
                              "always, never; event_mode 'maybe' is not one of on, off")


def test_step_control_settings_reach_the_master_from_python_and_the_command_line(tmp_path):
    """trailing_interpolation, error_outputs and sampled, which the scenario's cosim:Run
    carries, are RunSettings fields and `cosim run` options too."""
    settings = cosim.RunSettings(step_control="indicator", extrapolation="linear",
                                 trailing_interpolation="quadratic", error_outputs="all",
                                 sampled=("ape", "apm", "boom"))
    run = cosim.run(POINTING, stop_time=0.2, parameters=QUIET, settings=settings)
    told = run.metadata["settings"]
    assert (told["trailing_interpolation"], told["error_outputs"]) == ("quadratic", "all")
    assert set(told["sample_periods"]) == {"ape", "apm", "boom"}
    status, err = cosim_line("run", str(POINTING), "--stop-time", "0.2", "--step-control",
                             "indicator", "--trailing-interpolation", "quadratic",
                             "--sampled", "ape,apm boom", "--output", str(tmp_path))
    assert status == 2 and "trailing interpolation 'quadratic' needs extrapolation 'linear'" \
        in err  # pointing.ssd's own extrapolation is zoh
    with pytest.raises(cosim.ParameterError) as bad:
        cosim.run(POINTING, stop_time=0.2, settings=cosim.RunSettings(
            trailing_interpolation="cubic", sampled="ape"))
    assert str(bad.value) == ("settings: trailing_interpolation 'cubic' is not one of "
                              "linear, quadratic; sampled 'ape' must be a sequence of "
                              "component names")
    with pytest.raises(cosim.ParameterError, match=r"sampled component 'nobody' is not a "
                                                   r"component of pointing\.ssd"):
        cosim.run(POINTING, stop_time=0.2, settings=cosim.RunSettings(sampled=["nobody"]))


@pytest.mark.parametrize(("name", "value", "says"), [
    ("ape.no_such_gain", "1", "--set: unknown parameter ape.no_such_gain"),
    ("ape.control_frequency", "fast", "'fast' is not a number"),
    ("nobody.gain", "1", "--set: no component 'nobody' in pointing.ssd"),
])
def test_a_bad_parameter_raises_parameter_error_with_the_command_lines_line(
        name, value, says, tmp_path):
    fmu_path("PointingElectronics")
    with pytest.raises(cosim.ParameterError) as raised:
        cosim.run(POINTING, stop_time=1.0, parameters={name: value})
    assert says in str(raised.value)
    assert isinstance(raised.value, cosim.ScenarioError | cosim.CosimError)
    status, stderr = cosim_line("run", POINTING, "--stop-time", "1", "--set",
                                f"{name}={value}", "--output", tmp_path)
    assert status == 2
    assert stderr == f"cosim: {raised.value}\n"


def test_a_bad_scenario_or_stop_time_is_refused_as_the_command_line_refuses_it(tmp_path):
    with pytest.raises(cosim.ScenarioError) as raised:
        cosim.run(tmp_path / "nothing.ssd")
    assert not isinstance(raised.value, cosim.ParameterError)
    status, stderr = cosim_line("run", tmp_path / "nothing.ssd", "--output", tmp_path)
    assert (status, stderr) == (2, f"cosim: {raised.value}\n")
    with pytest.raises(cosim.ParameterError, match="--stop-time must be after the start"):
        cosim.run(POINTING, stop_time=-1.0)
    with pytest.raises(cosim.ParameterError, match=r"expects instance\.param=value"):
        cosim.run(POINTING, parameters={"gain": 1})


def test_an_fmu_failing_mid_run_raises_fmu_error_with_what_was_recorded(crash_folder):  # noqa: F811
    ssd = crash_folder / "scenarios" / "crash.ssd"
    with pytest.raises(cosim.FmuError) as raised:  # its doStep fails from t = 0.5 s
        cosim.run(ssd, parameters={"x.value": -2.0, "x.fail_value": -2.0})
    partial = raised.value.result
    assert str(raised.value).startswith("run failed at t = 0.5 s")
    assert partial.failed and 0 < partial["time"][-1] <= 0.5
    np.testing.assert_allclose(partial["x.y"], -2.0 * partial["time"])  # y = value t


def test_a_packed_scenario_runs_as_its_ssd(pointing, tmp_path):
    archive = cosim.pack(POINTING, tmp_path / "pointing.ssp")
    packed = cosim.run(archive, stop_time=6.0, parameters=QUIET)
    assert packed.names == pointing.names and packed.metadata["scenario"] == str(archive)
    for name in pointing.names:  # the same FMUs, the same master: the same numbers
        np.testing.assert_array_equal(packed[name], pointing[name])
    with pytest.raises(cosim.PackError, match=r"nothing\.ssd"):
        cosim.pack(tmp_path / "nothing.ssd")


def test_plot_draws_what_cosim_run_draws(pointing, tmp_path):
    assert [p.name for p in pointing.plot(tmp_path)] == ["pointing.png",
                                                         "pointing_pointing_error.png"]


def test_to_pandas_or_a_clear_import_error(pointing):
    try:
        import pandas  # noqa: F401 - not a dependency: either branch is the contract
    except ImportError:
        with pytest.raises(ImportError, match="needs pandas, which is not installed"):
            pointing.to_pandas()
        return
    frame = pointing.to_pandas()
    assert list(frame.columns) == pointing.names[1:]
    assert frame.attrs["units"]["sensor.pointing_error"] == "rad"


def test_a_study_from_python_objects_runs_and_resumes(crash_folder, tmp_path):  # noqa: F811
    study = {"study": {"name": "api", "scenario": "scenarios/crash.ssd", "stop_time": 1.0},
             "fixed": {"x.crash_value": -1.0, "x.fail_value": -2.0},
             "design": {"parameters": {"x.value": {"values": [1.0, 3.0]}}},
             "metrics": [{"name": "y_end", "kind": "final", "variable": "x.y", "unit": "1"}]}
    first = cosim.run_study(study, tmp_path, workers=1, base=crash_folder)
    assert first.outcome.ran == 2 and first.folder == tmp_path / "api"
    assert sorted(first.column("y_end")) == pytest.approx([1.0, 3.0])  # y = value t at 1 s
    again = cosim.run_study(study, tmp_path, workers=1, base=crash_folder)
    assert (again.outcome.ran, again.outcome.skipped) == (0, 2)  # resumed: nothing to run
    with pytest.raises(cosim.ParameterError, match="--workers must be >= 1"):
        cosim.run_study(study, tmp_path, workers=0, base=crash_folder)
    with pytest.raises(cosim.StudyError, match="no stop_time"):
        cosim.run_study({**study, "study": {"name": "x", "scenario": "scenarios/crash.ssd"}},
                        tmp_path, base=crash_folder)
