"""The FMI 2.0 contract kept to the letter, on every project FMU: the call sequence of the
standard's state machine, doStep only at the current communication point, a refused call
changes nothing, never fmi2OK on a non-finite state, states of other models refused,
serialized states that round-trip, exact Integer and Boolean values at the master."""

from __future__ import annotations

import math

import pytest
from conftest import fmu_path
from fmi_contract import CASES, ERROR, NAMES, OK, Instance
from fmpy.fmi1 import FMICallException

from cosim.master import FmuInstance

pytestmark = pytest.mark.usefixtures("fmu_bridge")  # every test on both bridges


def stepped(name: str, label: str, steps: int = 4) -> Instance:
    """An instance in step mode, its inputs set, `steps` steps taken."""
    inst = Instance(name, label)
    inst.setup()
    if CASES[name].inputs:
        inst.set(CASES[name].inputs)
    h = CASES[name].step
    for k in range(steps):
        assert inst.call("doStep", k * h, h) == OK
    return inst


# ---- the call sequence ------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_calls_out_of_turn_are_refused_with_a_reason(name):
    h = CASES[name].step
    with Instance(name, "order") as inst:
        refused = [("getReal before initialisation", "getReal", inst.reals[:1]),
                   ("doStep before initialisation", "doStep", 0.0, h),
                   ("exitInitializationMode before enter", "exitInitializationMode"),
                   ("terminate before initialisation", "terminate")]
        for what, method, *args in refused:
            seen = len(inst.log)
            assert inst.call(method, *args) == ERROR, what
            assert inst.errors_since(seen), f"{what}: nothing logged"
        inst.setup()
        for what, method, *args in [("setupExperiment in step mode", "setupExperiment"),
                                    ("enterInitializationMode twice", "enterInitializationMode"),
                                    ("exitInitializationMode twice", "exitInitializationMode")]:
            assert inst.call(method, *args) == ERROR, what
        assert inst.call("doStep", 0.0, h) == OK  # the refusals left it usable
        assert inst.call("terminate") == OK
        for what, method, *args in [("doStep after terminate", "doStep", h, h),
                                    ("terminate twice", "terminate"),
                                    ("setReal after terminate", "setReal", inst.reals[:1],
                                     [0.0])]:
            assert inst.call(method, *args) == ERROR, what
        assert inst.real_outputs()[0] == OK  # getters stay allowed after terminate
        assert inst.call("reset") == OK  # and reset starts again
        inst.setup()
        assert inst.call("doStep", 0.0, h) == OK


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("when", ["ahead", "behind", "nan"])
def test_do_step_only_at_the_current_communication_point(name, when):
    h = CASES[name].step
    with stepped(name, "time") as inst:
        now = 4 * h
        wrong = {"ahead": now + h, "behind": now - h, "nan": math.nan}[when]
        before = inst.real_outputs()
        assert inst.call("doStep", wrong, h) == ERROR
        assert any("communication point" in m for m in inst.errors()), inst.errors()
        assert inst.real_outputs() == before
        assert inst.call("doStep", now, h) == OK


@pytest.mark.parametrize("name", NAMES)
def test_start_time_reaches_the_fmu(name):
    """setupExperiment's start time is the first communication point."""
    h = CASES[name].step
    with Instance(name, "start") as inst:
        inst.setup(start=10.0)
        assert inst.call("doStep", 0.0, h) == ERROR
        assert inst.call("doStep", 10.0, h) == OK


def test_the_ramp_starts_at_the_start_time():
    with Instance("AttitudeRamp", "ramp") as inst:
        inst.set({"rate": 0.5})
        inst.setup(start=10.0)
        assert inst.get(["attitude"]) == [5.0]


# ---- a failed call changes nothing ------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("step", [1e308, math.inf, math.nan, 0.0, -0.5])
def test_a_refused_step_changes_nothing(name, step):
    """Found: doStep(t, 1e308) on TetherSpacecraft returned fmi2Error yet moved the model to
    t = 11031 s; BoomMode returned fmi2OK with a NaN state. Every FMU must either take the
    step or refuse it and stay as it was; the instance then steps as one that never got it."""
    h = CASES[name].step
    with stepped(name, "subject") as subject, stepped(name, "shadow") as shadow:
        status = subject.call("doStep", 4 * h, step)
        if status == OK:  # a step it can take (a stable lag, a stateless law, a signal)
            assert step == 1e308 and name in ("RfSensor", "AttitudeControl", "AttitudeRamp")
            assert subject.real_outputs()[0] in (OK, ERROR)  # never a crash; outputs checked
            return
        assert status == ERROR, "a refused step is fmi2Error, never fmi2Fatal"
        assert subject.errors(), "nothing logged"
        assert subject.real_outputs() == shadow.real_outputs()
        for k in range(4, 8):
            assert subject.call("doStep", k * h, h) == OK
            assert shadow.call("doStep", k * h, h) == OK
        assert subject.real_outputs() == shadow.real_outputs()


def test_huge_step_of_the_tether_is_refused_at_once():
    with stepped("TetherSpacecraft", "huge") as inst:
        assert inst.call("doStep", 2.0, 1e308) == ERROR
        assert any("sub-steps" in m for m in inst.errors()), inst.errors()


def test_after_a_diverged_step_the_tether_steps_on():
    """Found: after a diverged step (torque 1e308) every later step failed, even with the
    torque set back to 0. Now the diverged step changes nothing, and once the torque is
    back the instance steps as one that never saw it."""
    with stepped("TetherSpacecraft", "wild") as subject, \
            stepped("TetherSpacecraft", "calm") as shadow:
        subject.set({"torque_1": 1e308})
        assert subject.call("doStep", 2.0, 0.5) == ERROR
        assert any("diverged" in m or "not finite" in m for m in subject.errors())
        subject.set(CASES["TetherSpacecraft"].inputs | {"torque_1": 1e-3})
        for k in range(4, 10):
            assert subject.call("doStep", k * 0.5, 0.5) == OK
            assert shadow.call("doStep", k * 0.5, 0.5) == OK
        assert subject.real_outputs() == shadow.real_outputs()


def test_a_boom_step_that_overflows_is_an_error_and_prints_nothing(capfd):
    """Found: BoomMode doStep(0, 1e308) returned fmi2OK with a NaN state, and numpy's
    overflow warning appeared on the host's stderr."""
    with stepped("BoomMode", "boom") as inst:
        assert inst.call("doStep", 0.08, 1e308) == ERROR
        assert inst.real_outputs()[0] == OK
    captured = capfd.readouterr()
    assert captured.out == "" and captured.err == ""


@pytest.mark.parametrize("name", NAMES)
def test_a_set_with_a_non_finite_value_changes_nothing(name):
    inputs = CASES[name].inputs
    if not inputs:
        pytest.skip(f"{name} has no inputs")
    with stepped(name, "subject") as subject, stepped(name, "shadow") as shadow:
        values = dict.fromkeys(inputs, 0.5) | {next(iter(inputs)): math.nan}
        refs = subject.refs(values)
        # straight to the FMU (the master would refuse the NaN before it)
        assert subject.call("setReal", refs, list(values.values())) == ERROR
        h = CASES[name].step
        assert subject.call("doStep", 4 * h, h) == shadow.call("doStep", 4 * h, h) == OK
        assert subject.real_outputs() == shadow.real_outputs()


# ---- FMU states -------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_rollback_restores_the_inputs_too(name):
    inputs = CASES[name].inputs
    h = CASES[name].step
    with stepped(name, "roll") as inst:
        state = inst.slave.getFMUstate()
        before = inst.real_outputs()
        if inputs:
            inst.set({k: 2 * v + 1e-3 for k, v in inputs.items()})
        assert inst.call("doStep", 4 * h, h) == OK
        inst.slave.setFMUstate(state)
        assert inst.real_outputs() == before
        assert inst.call("doStep", 4 * h, h) == OK  # at the restored time
        inst.slave.freeFMUstate(state)


@pytest.mark.parametrize("name", NAMES)
def test_serialized_state_round_trips(name):
    h = CASES[name].step
    with stepped(name, "ser") as inst:
        state = inst.slave.getFMUstate()
        data = inst.slave.serializeFMUstate(state)
        assert inst.call("doStep", 4 * h, h) == OK
        after_one = inst.real_outputs()
        restored = inst.slave.deSerializeFMUstate(data)
        inst.slave.setFMUstate(restored)
        assert inst.call("doStep", 4 * h, h) == OK
        assert inst.real_outputs() == after_one
        for s in (state, restored):
            inst.slave.freeFMUstate(s)


@pytest.mark.parametrize("damage", ["flip a byte", "truncate", "not a state"])
def test_corrupted_serialized_state_is_refused(damage):
    with stepped("BoomMode", "ser") as inst:
        state = inst.slave.getFMUstate()
        data = bytearray(inst.slave.serializeFMUstate(state))
        inst.slave.freeFMUstate(state)
        if damage == "flip a byte":
            data[-3] ^= 0xFF
        elif damage == "truncate":
            data = data[: len(data) // 2]
        else:
            data = bytearray(b"hello, world" * 8)
        before, seen = inst.real_outputs(), len(inst.log)
        with pytest.raises(FMICallException) as info:  # refused at once, with the reason
            inst.slave.deSerializeFMUstate(bytes(data))
        assert info.value.status == ERROR
        reason = "not a serialized cosim FMU state" if damage == "not a state" else "damaged"
        assert any(reason in m for m in inst.errors_since(seen)), inst.log
        assert inst.real_outputs() == before
        assert inst.call("doStep", 0.08, 0.02) == OK


def test_a_serialized_state_of_another_model_is_refused():
    with stepped("BoomMode", "boom") as boom, stepped("PointingMechanism", "apm") as apm:
        state = boom.slave.getFMUstate()
        data = boom.slave.serializeFMUstate(state)
        boom.slave.freeFMUstate(state)
        before, seen = apm.real_outputs(), len(apm.log)
        with pytest.raises(FMICallException) as info:
            apm.slave.deSerializeFMUstate(data)
        assert info.value.status == ERROR
        assert any("a state of BoomMode, not of PointingMechanism" in m
                   for m in apm.errors_since(seen)), apm.log
        assert apm.real_outputs() == before
        assert apm.call("doStep", 0.08, 0.02) == OK


def test_a_state_of_another_model_is_refused():
    with stepped("BoomMode", "boom") as boom, stepped("PointingMechanism", "apm") as apm:
        foreign = boom.slave.getFMUstate()
        before = apm.real_outputs()
        seen = len(apm.log)
        with pytest.raises(FMICallException) as info:
            apm.slave.setFMUstate(foreign)
        assert info.value.status == ERROR
        # the shim's registry refuses it before Python sees it
        assert any("not an FMU state this instance handed out" in m
                   for m in apm.errors_since(seen)), apm.log
        assert apm.real_outputs() == before
        boom.slave.freeFMUstate(foreign)


# ---- exact Integer and Boolean values at the master -------------------------------------
@pytest.mark.parametrize(("fmu", "name", "value", "says"), [
    ("TetherSpacecraft", "mode", 1.99, "is not a whole number"),
    ("RfSensor", "seed", 1.5, "is not a whole number"),
    ("RfSensor", "seed", 2**32 + 1, "outside the 32-bit fmi2Integer range"),
    ("RfSensor", "seed", 1e30, "outside the 32-bit fmi2Integer range"),
    ("RfSensor", "seed", math.nan, "is not finite"),
    ("PointingElectronics", "valid", 0.5, "is not a Boolean"),
    ("PointingElectronics", "valid", 2, "is not a Boolean"),
])
def test_integer_and_boolean_values_are_exact_at_the_master(fmu, name, value, says):
    """Found: mode = 1.99 ran stationkeeping (truncated) while the CSV recorded 1.99; a seed
    of 1.5 became 1, 2^32 + 1 became 1 and 1e30 became 0."""
    with FmuInstance(fmu_path(fmu), "exact") as inst, pytest.raises(ValueError, match=says):
        inst.set({name: value})


def test_whole_floats_are_accepted_as_integers():
    with FmuInstance(fmu_path("RfSensor"), "whole") as inst:
        inst.set({"seed": 7.0})
        inst.initialize()
        assert inst.get(["seed"]) == [7.0]


def test_outputs_during_initialisation_follow_the_parameters():
    """Found by the property tests: an output read in initialisation mode built the core,
    and a parameter set afterwards did not reach the outputs until exit."""
    with Instance("AttitudeRamp", "init") as inst:
        assert inst.call("setupExperiment", None, 2.0) == OK
        assert inst.call("enterInitializationMode") == OK
        assert inst.get(["attitude"]) == [0.0]
        inst.set({"rate": 0.25})
        assert inst.get(["attitude"]) == [0.5]
    with Instance("BoomMode", "init") as inst:
        assert inst.call("enterInitializationMode") == OK
        inst.set({"drive_torque": 1.0})
        first = inst.get(["tip_angular_acceleration"])
        inst.set({"modal_slope": 2 * 1.7320508075688772})
        assert inst.get(["tip_angular_acceleration"])[0] == pytest.approx(4 * first[0])


def test_two_extractions_of_one_fmu_side_by_side(tmp_path):
    """Found while merging: a second extraction of one FMU replaced the bundle's modules
    that the first one's live instances used. Their states could no longer be serialized
    (their classes were not those in sys.modules), and the class-wide shim path sent the
    first instance's failures to the second one's shim (fmi2OK for a refused call)."""
    from fmpy import extract

    folders = [extract(str(fmu_path("BoomMode")), str(tmp_path / name)) for name in "xy"]
    first = FmuInstance(fmu_path("BoomMode"), "first", unzipped=folders[0])
    second = FmuInstance(fmu_path("BoomMode"), "second", unzipped=folders[1])
    with first, second:
        first.initialize()
        second.initialize()
        state = first.slave.getFMUstate()
        assert len(first.slave.serializeFMUstate(state)) > 0
        first.slave.freeFMUstate(state)
        with pytest.raises(FMICallException) as info:
            first.step(1.0, 0.02)  # not the current communication point
        assert info.value.status == ERROR
        first.step(0.0, 0.02)
        second.step(0.0, 0.02)
