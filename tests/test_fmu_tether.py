"""The TetherSpacecraft FMU as a product: valid, honest structure, units, two importers
agree, independent instances, errors as fmi2Error, rollback, clean exits."""

from __future__ import annotations

import math

import fmu_checks
import numpy as np
import pytest
from conftest import fmu_path
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException

from cosim.master import FmuInstance
from cosim.tether import Mode, TetherModel, TetherParameters

NAME = "TetherSpacecraft"
OUTPUTS = ["tension", "length", "in_plane_angle", "att_pitch", "rate_pitch", "omega_3",
           "payload_lvlh_1", "payload_lvlh_2"]


@pytest.fixture(scope="module")
def fmu():
    return fmu_path(NAME)


def test_validate_is_clean(fmu):
    fmu_checks.assert_valid(fmu)


def test_model_structure_has_no_false_feedthrough(fmu):
    """Every output is a state function, but the announcement: in mode 2 it is the
    insertion under the rate command as set now (docs/fmi-contract.md)."""
    fmu_checks.assert_model_structure(
        fmu, feedthrough={"next_event_time": {"length_rate_command"}})


def test_units_are_declared(fmu):
    fmu_checks.assert_units(fmu, fmu_checks.DIMENSIONLESS_OK)


def run_instance(fmu, name: str, steps: int, step: float = 0.5, **params) -> np.ndarray:
    with FmuInstance(fmu, name) as inst:
        inst.initialize(params)
        rows = []
        for k in range(steps):
            inst.step(k * step, step)
            rows.append(inst.get(OUTPUTS))
    return np.array(rows)


def test_fmu_reproduces_the_core(fmu):
    fmu_rows = run_instance(fmu, "a", 400)
    model = TetherModel(TetherParameters())
    model.advance(200.0)
    out = model.outputs()
    assert fmu_rows[-1][0] == pytest.approx(out.tension, rel=1e-12)
    assert fmu_rows[-1][2] == pytest.approx(out.in_plane_angle, rel=1e-12)


def test_fmu_takes_the_rk4_step_rule(fmu):
    """rk4_omega_h reaches the core: stationkeeping, n = 4, 20 s at omega_max h = 1 (with
    max_substep lifted) is the core's run with the same parameters bit for bit, and not
    the default run (the steps differ 10-fold)."""
    changed = {"mode": 1, "rk4_omega_h": 1.0, "max_substep": 1.0}
    fmu_rows = run_instance(fmu, "rule", 40, **changed)
    default_rows = run_instance(fmu, "default", 40, mode=1)
    model = TetherModel(TetherParameters(mode=Mode.STATIONKEEPING, rk4_omega_h=1.0,
                                         max_substep=1.0))
    for k in range(40):
        model.advance(0.5 * (k + 1))
    assert fmu_rows[-1][0] == model.outputs().tension
    assert fmu_rows[-1][0] != default_rows[-1][0]


def test_fmpy_and_libcosim_agree(fmu):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    steps, step = 2000, 0.5
    expected = run_instance(fmu, "fmpy", steps, alpha=0.75)
    execution = CosimExecution.from_step_size(step_size=int(step * 1e9))
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmu), instance_name="lc"))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    with FmuInstance(fmu, "names") as names:
        execution.real_initial_value(index, names.variable("alpha").valueReference, 0.75)
        refs = names.refs(OUTPUTS)
    got = []
    for _ in range(4):
        execution.step(steps // 4)
        got.append(observer.last_real_values(index, refs))
    for k, row in enumerate(got):
        assert np.allclose(row, expected[(k + 1) * steps // 4 - 1], rtol=1e-12, atol=1e-15)


def test_instances_in_one_process_are_independent(fmu):
    alone_slow = run_instance(fmu, "slow", 200, alpha=0.5)
    alone_fast = run_instance(fmu, "fast", 200, alpha=0.9)
    with FmuInstance(fmu, "s") as slow, FmuInstance(fmu, "f") as fast:
        slow.initialize({"alpha": 0.5})
        fast.initialize({"alpha": 0.9})
        for k in range(200):  # interleaved
            slow.step(k * 0.5, 0.5)
            fast.step(k * 0.5, 0.5)
        assert slow.get(OUTPUTS) == pytest.approx(alone_slow[-1].tolist(), rel=1e-14)
        assert fast.get(OUTPUTS) == pytest.approx(alone_fast[-1].tolist(), rel=1e-14)
    assert not np.allclose(alone_slow[-1], alone_fast[-1])


@pytest.mark.parametrize(("name", "value", "says"), [
    ("payload_mass", math.nan, "payload_mass = nan is not finite"),
    ("payload_mass", -3.0, "payload_mass = -3.0 must be > 0"),
    ("spacecraft_mass", 0.0, "must be > 0"),
    ("n_segments", 0, "n_segments = 0 must be > 0"),
    ("mode", 7, "mode = 7 must be one of (0, 1, 2)"),
    ("rk4_omega_h", 2.9, "rk4_omega_h = 2.9 must be <= 2.8"),
    ("rk4_omega_h", 0.0, "rk4_omega_h = 0.0 must be > 0"),
])
def test_bad_parameter_is_an_fmi_error_with_a_message(fmu, name, value, says):
    with FmuInstance(fmu, "bad") as inst:
        with pytest.raises(FMICallException) as info:
            inst.set({name: value})
        assert info.value.status == 3  # fmi2Error, not fmi2Fatal
        assert any(says in m for m in inst.errors()), inst.errors()
        # the instance is still usable, with the old value
        inst.initialize()
        inst.step(0.0, 0.5)
        assert all(math.isfinite(x) for x in inst.get(OUTPUTS))


def test_inconsistent_parameters_fail_initialization(fmu):
    with FmuInstance(fmu, "bad") as inst:
        inst.slave.setupExperiment(startTime=0.0)
        inst.set({"l2": 100.0})
        inst.slave.enterInitializationMode()
        with pytest.raises(FMICallException) as info:
            inst.slave.exitInitializationMode()
        assert info.value.status == 3
        assert any("l1 <= l2" in m for m in inst.errors())
        inst.set({"l2": 750.0})  # mended, it initialises
        inst.slave.exitInitializationMode()
        inst.step(0.0, 0.5)


@pytest.mark.parametrize(("what", "action", "says"), [
    ("zero step", lambda i: i.step(0.0, 0.0), "must be > 0"),
    ("negative step", lambda i: i.step(0.0, -0.5), "must be > 0"),
    ("NaN torque", lambda i: i.set({"torque_2": math.nan}), "torque_2 = nan is not finite"),
    ("inf rate", lambda i: i.set({"length_rate_command": math.inf}), "is not finite"),
    ("wrong time", lambda i: i.step(3.0, 0.5), "but the current communication point is"),
    ("parameter after initialisation", lambda i: i.set({"alpha": 0.5}), "fixed parameter"),
    ("an output set", lambda i: i.set({"tension": 1.0}), "tension is an output"),
])
def test_bad_calls_are_fmi_errors_and_leave_the_instance_usable(fmu, what, action, says):
    with FmuInstance(fmu, "calls") as inst:
        inst.initialize()
        with pytest.raises(FMICallException) as info:
            action(inst)
        assert info.value.status == 3, what
        assert any(says in m for m in inst.errors()), inst.errors()
        inst.step(0.0, 0.5)
        values = inst.get(OUTPUTS)
        assert all(math.isfinite(x) for x in values)


def test_a_set_call_with_one_bad_value_stores_none(fmu):
    with FmuInstance(fmu, "atomic") as inst:
        inst.initialize()
        with pytest.raises(FMICallException):
            inst.set({"torque_1": 0.25, "torque_2": math.nan})
        assert inst.get(["torque_1", "torque_2"]) == [0.0, 0.0]
        inst.set({"torque_1": 0.25, "torque_2": 0.5})
        assert inst.get(["torque_1", "torque_2"]) == [0.25, 0.5]


def test_diverged_motion_is_an_error_not_nan(fmu):
    """fmi2Error (not fmi2Fatal) with the reason, and the instance stays usable: the
    diverged step changed nothing, so with the torque gone it steps on."""
    with FmuInstance(fmu, "wild") as inst:
        # a torque of 1e12 N m spins B up until the state overflows
        inst.initialize()
        inst.set({"torque_1": 1e12, "torque_2": 1e12})
        with pytest.raises(FMICallException) as info:
            for k in range(2000):
                inst.step(k * 0.5, 0.5)
        assert info.value.status == 3
        assert any("diverged" in m for m in inst.errors()), inst.errors()
        inst.set({"torque_1": 0.0, "torque_2": 0.0})
        for j in range(k, k + 4):
            inst.step(j * 0.5, 0.5)
        assert all(math.isfinite(x) for x in inst.get(OUTPUTS))


def test_state_rollback_repeats_the_step(fmu):
    with FmuInstance(fmu, "roll") as inst:
        inst.initialize()
        for k in range(20):
            inst.step(k * 0.5, 0.5)
        state = inst.slave.getFMUstate()
        inst.step(10.0, 0.5)
        first = inst.get(OUTPUTS)
        inst.slave.setFMUstate(state)
        inst.step(10.0, 0.5)
        assert inst.get(OUTPUTS) == first
        inst.slave.freeFMUstate(state)


def test_external_rate_mode_follows_the_command(fmu):
    with FmuInstance(fmu, "ext") as inst:
        inst.initialize({"mode": 2})
        for k in range(100):
            inst.set({"length_rate_command": 0.2})
            inst.step(k * 0.5, 0.5)
        length, rate = inst.get(["length", "length_rate"])
    assert length == pytest.approx(1.0 + 0.2 * 50.0, rel=1e-12)
    assert rate == pytest.approx(0.2)


def test_simulate_fmu_runs_the_default_experiment(fmu):
    result = simulate_fmu(str(fmu), stop_time=100.0, output=["tension", "length"])
    assert result["time"][-1] == pytest.approx(100.0)
    assert np.all(np.isfinite(result["tension"]))


def test_twenty_fresh_processes_exit_cleanly(fmu):
    fmu_checks.assert_clean_exits(fmu, stop_time=50.0, step=0.5)


def test_runs_where_cosim_is_not_installed(fmu):
    fmu_checks.assert_runs_without_package(fmu, stop_time=20.0, step=0.5)
