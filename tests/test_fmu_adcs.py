"""The ADCS FMUs as products: valid, honest feedthrough, units, two importers agree,
independent instances, bad values as fmi2Error, rollback, clean exits, self-contained."""

from __future__ import annotations

import math

import fmu_checks
import numpy as np
import pytest
from conftest import fmu_path
from fmpy.fmi1 import FMICallException

from cosim.master import FmuInstance

# name: (feedthrough, constant inputs for a run, outputs to compare, a bad parameter)
FMUS = {
    "RfSensor": (
        {n: {"attitude", "drive_angle", "tip_rotation", "tip_displacement"}
         for n in ("pointing_error", "measured_error", "valid")},
        {"attitude": 1e-4, "drive_angle": -2e-4, "tip_rotation": 1e-5, "tip_displacement": 1e-4},
        ["pointing_error", "measured_error"], ("linear_range", -1.0, "must be > 0")),
    "PointingElectronics": (
        {}, {"measured_error": 1e-5}, ["drive_command"],
        ("sample_period", 0.0, "sample_period = 0.0 must be > 0")),
    "PointingMechanism": (
        {"drive_torque": {"drive_command"}}, {"drive_command": 1e-3,
                                              "tip_angular_acceleration": 0.01},
        ["drive_angle", "drive_rate", "drive_torque"],
        ("reflector_inertia", math.nan, "is not finite")),
    "BoomMode": (
        {"tip_angular_acceleration": {"drive_torque", "attitude_acceleration"}},
        {"drive_torque": 0.01, "attitude_acceleration": 1e-4},
        ["modal_coordinate", "tip_rotation", "tip_displacement", "tip_angular_acceleration"],
        ("frequency", -2.0, "frequency = -2.0 must be > 0")),
    "AttitudeControl": (
        {"torque_1": {"att_yaw", "rate_yaw"}, "torque_2": {"att_roll", "rate_roll"},
         "torque_3": {"att_pitch", "rate_pitch"}},
        {"att_roll": 1e-3, "att_pitch": -2e-3, "att_yaw": 5e-4, "rate_roll": 1e-5,
         "rate_pitch": 0.0, "rate_yaw": -1e-5},
        ["torque_1", "torque_2", "torque_3"], ("torque_limit", 0.0, "must be > 0")),
}
NAMES = list(FMUS)
DIMENSIONLESS = {"drive_ratio", "damping", "servo_damping", "modal_slope", "modal_displacement",
                 "participation", "modal_coordinate", "proportional_gain", "seed", "valid"}
STEP = 0.02


@pytest.mark.parametrize("name", NAMES)
def test_validate_is_clean(name):
    fmu_checks.assert_valid(fmu_path(name))


@pytest.mark.parametrize("name", NAMES)
def test_model_structure_declares_the_real_feedthrough(name):
    fmu_checks.assert_model_structure(fmu_path(name), FMUS[name][0])


@pytest.mark.parametrize("name", NAMES)
def test_units_are_declared(name):
    fmu_checks.assert_units(fmu_path(name), DIMENSIONLESS)


def run_fmpy(name: str, steps: int, inputs: dict, outputs: list[str]) -> list[float]:
    with FmuInstance(fmu_path(name), "fmpy") as inst:
        inst.initialize()
        inst.set(inputs)
        for k in range(steps):
            inst.step(k * STEP, STEP)
        return inst.get(outputs)


@pytest.mark.parametrize("name", NAMES)
def test_fmpy_and_libcosim_agree(name):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    _, inputs, outputs, _ = FMUS[name]
    steps = 150
    expected = run_fmpy(name, steps, inputs, outputs)
    execution = CosimExecution.from_step_size(step_size=int(STEP * 1e9))
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmu_path(name)),
                                                      instance_name="lc"))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    with FmuInstance(fmu_path(name), "names") as names:
        for var, value in inputs.items():
            execution.real_initial_value(index, names.variable(var).valueReference, value)
        refs = names.refs(outputs)
    execution.step(steps)
    got = observer.last_real_values(index, refs)
    scale = max(abs(v) for v in expected)
    assert np.allclose(got, expected, rtol=1e-12, atol=1e-12 * scale)
    assert any(abs(v) > 0 for v in expected)  # the comparison is not of zeros


@pytest.mark.parametrize("name", NAMES)
def test_bad_parameter_is_an_fmi_error_with_a_message(name):
    parameter, value, says = FMUS[name][3]
    with FmuInstance(fmu_path(name), "bad") as inst:
        with pytest.raises(FMICallException) as info:
            inst.set({parameter: value})
        assert info.value.status == 3
        assert any(says in m for m in inst.errors()), inst.errors()
        inst.initialize()
        inst.step(0.0, STEP)
        assert all(math.isfinite(x) for x in inst.get(FMUS[name][2]))


@pytest.mark.parametrize("name", NAMES)
def test_non_finite_input_and_bad_step_are_fmi_errors(name):
    _, inputs, outputs, _ = FMUS[name]
    with FmuInstance(fmu_path(name), "bad") as inst:
        inst.initialize()
        first = next(iter(inputs))
        with pytest.raises(FMICallException) as info:
            inst.set({first: math.inf})
        assert info.value.status == 3
        with pytest.raises(FMICallException) as info:
            inst.step(0.0, -STEP)
        assert info.value.status == 3
        assert any("must be > 0" in m for m in inst.errors())
        inst.set(inputs)
        inst.step(0.0, STEP)
        assert all(math.isfinite(x) for x in inst.get(outputs))


@pytest.mark.parametrize("name", NAMES)
def test_instances_in_one_process_are_independent(name):
    _, inputs, outputs, _ = FMUS[name]
    doubled = {k: 2 * v for k, v in inputs.items()}
    alone = run_fmpy(name, 50, inputs, outputs)
    alone_doubled = run_fmpy(name, 50, doubled, outputs)
    with FmuInstance(fmu_path(name), "a") as a, FmuInstance(fmu_path(name), "b") as b:
        a.initialize()
        b.initialize()
        a.set(inputs)
        b.set(doubled)
        for k in range(50):
            a.step(k * STEP, STEP)
            b.step(k * STEP, STEP)
        assert a.get(outputs) == pytest.approx(alone, rel=1e-14)
        assert b.get(outputs) == pytest.approx(alone_doubled, rel=1e-14)


@pytest.mark.parametrize("name", NAMES)
def test_state_rollback_repeats_the_step(name):
    _, inputs, outputs, _ = FMUS[name]
    with FmuInstance(fmu_path(name), "roll") as inst:
        inst.initialize()
        inst.set(inputs)
        for k in range(10):
            inst.step(k * STEP, STEP)
        state = inst.slave.getFMUstate()
        inst.step(10 * STEP, STEP)
        first = inst.get(outputs)
        inst.slave.setFMUstate(state)
        inst.step(10 * STEP, STEP)
        assert inst.get(outputs) == first
        inst.slave.freeFMUstate(state)


@pytest.mark.parametrize("name", NAMES)
def test_twenty_fresh_processes_exit_cleanly(name):
    fmu_checks.assert_clean_exits(fmu_path(name), stop_time=1.0, step=STEP)


def test_no_invalid_memory_access_through_process_exit():
    """The FMU binaries (the status shim in front of pythonfmu's) touch no freed memory,
    the exit included; one FMU is enough, the shim is the same in all."""
    assert fmu_checks.invalid_accesses_in_fmu_code(fmu_path("BoomMode"), 0.1, STEP) == []


@pytest.mark.parametrize("name", NAMES)
def test_runs_where_cosim_is_not_installed(name):
    fmu_checks.assert_runs_without_package(fmu_path(name), stop_time=1.0, step=STEP)
