"""The FMI 2.0 and FMI 3.0 contracts kept to the letter, on every project FMU and its FMI 3
twin (each test once per standard): the call sequence of the standard's state machine,
doStep only at the current communication point, a refused call changes nothing, never OK
on a non-finite state, states of other models refused, serialized states that round-trip,
exact Integer and Boolean values at the master. Where FMI 3.0 defines a call otherwise
(no setupExperiment: the experiment's times go to fmi3EnterInitializationMode), the test
says what FMI 3.0 asks; fmi3Error is fmi2Error's number (3), as FMPy reports both."""

from __future__ import annotations

import math

import pytest
from fmi_contract import (
    CASES,
    ERROR,
    NAMES,
    OK,
    STANDARDS,
    Instance,
    fmpy_method,
    path_of,
)
from fmpy.fmi1 import FMICallException

from cosim.master import FmuInstance

pytestmark = [pytest.mark.usefixtures("fmu_bridge"),  # every test on each contract bridge
              pytest.mark.parametrize("standard", STANDARDS)]  # and on both twins


def stepped(name: str, label: str, standard: str, steps: int = 4) -> Instance:
    """An instance in step mode, its inputs set, `steps` steps taken."""
    inst = Instance(name, label, standard)
    inst.setup()
    if CASES[name].inputs:
        inst.set(CASES[name].inputs)
    h = CASES[name].step
    for k in range(steps):
        inst.step_on(k * h, h)
    return inst


# ---- the call sequence ------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_calls_out_of_turn_are_refused_with_a_reason(name, standard):
    h = CASES[name].step
    with Instance(name, "order", standard) as inst:
        refused = [("get_real before initialisation", "get_real", inst.reals[:1]),
                   ("doStep before initialisation", "doStep", 0.0, h),
                   ("exitInitializationMode before enter", "exitInitializationMode"),
                   ("terminate before initialisation", "terminate")]
        for what, method, *args in refused:
            seen = len(inst.log)
            assert inst.call(method, *args) == ERROR, what
            assert inst.errors_since(seen), f"{what}: nothing logged"
        inst.setup()
        again = [("enterInitializationMode in step mode", "enterInitializationMode"),
                 ("exitInitializationMode twice", "exitInitializationMode")]
        if standard == "fmi2":  # FMI 3.0 has no setupExperiment (its times: enter's)
            again.append(("setupExperiment in step mode", "setupExperiment"))
        else:  # no structural parameters: Configuration Mode is refused, in any mode
            again.append(("enterConfigurationMode", "fmi3EnterConfigurationMode",
                          inst.slave.component))
        for what, method, *args in again:
            seen = len(inst.log)
            assert inst.call(method, *args) == ERROR, what
            assert inst.errors_since(seen), f"{what}: nothing logged"
        assert inst.call("doStep", 0.0, h) == OK  # the refusals left it usable
        assert inst.call("terminate") == OK
        for what, method, *args in [("doStep after terminate", "doStep", h, h),
                                    ("terminate twice", "terminate"),
                                    ("set_real after terminate", "set_real", inst.reals[:1],
                                     [0.0])]:
            assert inst.call(method, *args) == ERROR, what
        # getters stay allowed in Terminated (FMI 2.0 and 3.0), so do FMU states
        assert inst.real_outputs()[0] == OK
        state = inst.do("get_state")
        inst.do("free_state", state)
        assert inst.call("reset") == OK  # and reset starts again, from Instantiated
        assert inst.call("doStep", 0.0, h) == ERROR
        inst.setup()
        assert inst.call("doStep", 0.0, h) == OK


@pytest.mark.parametrize("name", NAMES)
def test_reset_gives_a_fresh_instance(name, standard):
    """FMI 2.0 and 3.0: after reset the instance is as instantiated, the variables at their
    start values; it then runs as a new instance of the FMU does."""
    h = CASES[name].step
    with stepped(name, "used", standard) as used, Instance(name, "new", standard) as new:
        assert used.call("reset") == OK
        for inst in (used, new):
            inst.setup()
            for k in range(3):
                inst.step_on(k * h, h)
        assert used.real_outputs() == new.real_outputs()


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("when", ["ahead", "behind", "nan"])
def test_do_step_only_at_the_current_communication_point(name, when, standard):
    h = CASES[name].step
    with stepped(name, "time", standard) as inst:
        now = 4 * h
        wrong = {"ahead": now + h, "behind": now - h, "nan": math.nan}[when]
        before = inst.real_outputs()
        assert inst.call("doStep", wrong, h) == ERROR
        assert any("communication point" in m for m in inst.errors()), inst.errors()
        assert inst.real_outputs() == before
        inst.step_on(now, h)


@pytest.mark.parametrize("name", NAMES)
def test_start_time_reaches_the_fmu(name, standard):
    """The start time (fmi2SetupExperiment's, fmi3EnterInitializationMode's) is the first
    communication point."""
    h = CASES[name].step
    with Instance(name, "start", standard) as inst:
        inst.setup(start=10.0)
        assert inst.call("doStep", 0.0, h) == ERROR
        assert inst.call("doStep", 10.0, h) == OK


def test_the_ramp_starts_at_the_start_time(standard):
    with Instance("AttitudeRamp", "ramp", standard) as inst:
        inst.set({"rate": 0.5})
        inst.setup(start=10.0)
        assert inst.get(["attitude"]) == [5.0]


@pytest.mark.parametrize(("start", "stop"), [(math.nan, None), (math.inf, None),
                                             (1.0, 0.5)])
def test_a_bad_experiment_is_refused_and_changes_nothing(start, stop, standard):
    """A non-finite start time, or a stop before the start: fmi2SetupExperiment, or
    fmi3EnterInitializationMode (which then stays in Instantiated), is refused; the
    instance then initialises as one that never got it."""
    with Instance("AttitudeRamp", "experiment", standard) as inst:
        seen = len(inst.log)
        assert inst.enter(start, stop) == ERROR
        assert inst.errors_since(seen), "nothing logged"
        inst.set({"rate": 0.5})  # a parameter: still settable (Instantiated)
        inst.setup(start=2.0)
        assert inst.get(["attitude"]) == [1.0]


# ---- a failed call changes nothing ------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("step", [1e308, math.inf, math.nan, 0.0, -0.5])
def test_a_refused_step_changes_nothing(name, step, standard):
    """Found: doStep(t, 1e308) on TetherSpacecraft returned fmi2Error yet moved the model to
    t = 11031 s; BoomMode returned fmi2OK with a NaN state. Every FMU must either take the
    step or refuse it and stay as it was; the instance then steps as one that never got it."""
    h = CASES[name].step
    with stepped(name, "subject", standard) as subject, \
            stepped(name, "shadow", standard) as shadow:
        status = subject.call("doStep", 4 * h, step)
        if status == OK:  # a step it can take (a stable lag, a stateless law, a signal)
            assert step == 1e308 and name in ("RfSensor", "AttitudeControl", "AttitudeRamp")
            assert subject.real_outputs()[0] in (OK, ERROR)  # never a crash; outputs checked
            return
        assert status == ERROR, "a refused step is fmi2Error/fmi3Error, never Fatal"
        assert subject.errors(), "nothing logged"
        assert subject.real_outputs() == shadow.real_outputs()
        for k in range(4, 8):
            subject.step_on(k * h, h)
            shadow.step_on(k * h, h)
        assert subject.real_outputs() == shadow.real_outputs()


def test_huge_step_of_the_tether_is_refused_at_once(standard):
    with stepped("TetherSpacecraft", "huge", standard) as inst:
        assert inst.call("doStep", 2.0, 1e308) == ERROR
        assert any("sub-steps" in m for m in inst.errors()), inst.errors()


def test_after_a_diverged_step_the_tether_steps_on(standard):
    """Found: after a diverged step (torque 1e308) every later step failed, even with the
    torque set back to 0. Now the diverged step changes nothing, and once the torque is
    back the instance steps as one that never saw it."""
    with stepped("TetherSpacecraft", "wild", standard) as subject, \
            stepped("TetherSpacecraft", "calm", standard) as shadow:
        subject.set({"torque_1": 1e308})
        assert subject.call("doStep", 2.0, 0.5) == ERROR
        assert any("diverged" in m or "not finite" in m for m in subject.errors())
        subject.set(CASES["TetherSpacecraft"].inputs | {"torque_1": 1e-3})
        for k in range(4, 10):
            assert subject.call("doStep", k * 0.5, 0.5) == OK
            assert shadow.call("doStep", k * 0.5, 0.5) == OK
        assert subject.real_outputs() == shadow.real_outputs()


def test_a_boom_step_that_overflows_is_an_error_and_prints_nothing(capfd, standard):
    """Found: BoomMode doStep(0, 1e308) returned fmi2OK with a NaN state, and numpy's
    overflow warning appeared on the host's stderr."""
    with stepped("BoomMode", "boom", standard) as inst:
        assert inst.call("doStep", 0.08, 1e308) == ERROR
        assert inst.real_outputs()[0] == OK
    captured = capfd.readouterr()
    assert captured.out == "" and captured.err == ""


@pytest.mark.parametrize("name", NAMES)
def test_a_set_with_a_non_finite_value_changes_nothing(name, standard):
    inputs = CASES[name].inputs
    if not inputs:
        pytest.skip(f"{name} has no inputs")
    with stepped(name, "subject", standard) as subject, \
            stepped(name, "shadow", standard) as shadow:
        values = dict.fromkeys(inputs, 0.5) | {next(iter(inputs)): math.nan}
        refs = subject.refs(values)
        # straight to the FMU (the master would refuse the NaN before it)
        assert subject.call("set_real", refs, list(values.values())) == ERROR
        h = CASES[name].step
        assert subject.call("doStep", 4 * h, h) == shadow.call("doStep", 4 * h, h) == OK
        assert subject.real_outputs() == shadow.real_outputs()


# ---- FMU states -------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_rollback_restores_the_inputs_too(name, standard):
    inputs = CASES[name].inputs
    h = CASES[name].step
    with stepped(name, "roll", standard) as inst:
        state = inst.do("get_state")
        before = inst.real_outputs()
        if inputs:
            inst.set({k: 2 * v + 1e-3 for k, v in inputs.items()})
        assert inst.call("doStep", 4 * h, h) == OK
        inst.do("set_state", state)
        assert inst.real_outputs() == before
        assert inst.call("doStep", 4 * h, h) == OK  # at the restored time
        inst.do("free_state", state)


@pytest.mark.parametrize("name", NAMES)
def test_serialized_state_round_trips(name, standard):
    h = CASES[name].step
    with stepped(name, "ser", standard) as inst:
        state = inst.do("get_state")
        data = inst.do("serialize", state)
        assert inst.call("doStep", 4 * h, h) == OK
        after_one = inst.real_outputs()
        restored = inst.do("deserialize", data)
        inst.do("set_state", restored)
        assert inst.call("doStep", 4 * h, h) == OK
        assert inst.real_outputs() == after_one
        for s in (state, restored):
            inst.do("free_state", s)


@pytest.mark.parametrize("damage", ["flip a byte", "truncate", "not a state"])
def test_corrupted_serialized_state_is_refused(damage, standard):
    with stepped("BoomMode", "ser", standard) as inst:
        state = inst.do("get_state")
        data = bytearray(inst.do("serialize", state))
        inst.do("free_state", state)
        if damage == "flip a byte":
            data[-3] ^= 0xFF
        elif damage == "truncate":
            data = data[: len(data) // 2]
        else:
            data = bytearray(b"hello, world" * 8)
        before, seen = inst.real_outputs(), len(inst.log)
        with pytest.raises(FMICallException) as info:  # refused at once, with the reason
            inst.do("deserialize", bytes(data))
        assert info.value.status == ERROR
        reason = "not a serialized cosim FMU state" if damage == "not a state" else "damaged"
        assert any(reason in m for m in inst.errors_since(seen)), inst.log
        assert inst.real_outputs() == before
        assert inst.call("doStep", 0.08, 0.02) == OK


def test_a_serialized_state_of_another_model_is_refused(standard):
    with stepped("BoomMode", "boom", standard) as boom, \
            stepped("PointingMechanism", "apm", standard) as apm:
        state = boom.do("get_state")
        data = boom.do("serialize", state)
        boom.do("free_state", state)
        before, seen = apm.real_outputs(), len(apm.log)
        with pytest.raises(FMICallException) as info:
            apm.do("deserialize", data)
        assert info.value.status == ERROR
        assert any("a state of BoomMode, not of PointingMechanism" in m
                   for m in apm.errors_since(seen)), apm.log
        assert apm.real_outputs() == before
        assert apm.call("doStep", 0.08, 0.02) == OK


def test_a_state_of_another_model_is_refused(standard):
    with stepped("BoomMode", "boom", standard) as boom, \
            stepped("PointingMechanism", "apm", standard) as apm:
        foreign = boom.do("get_state")
        before = apm.real_outputs()
        seen = len(apm.log)
        with pytest.raises(FMICallException) as info:
            apm.do("set_state", foreign)
        assert info.value.status == ERROR
        # the shim's registry refuses it before Python sees it
        assert any("not an FMU state this instance handed out" in m
                   for m in apm.errors_since(seen)), apm.log
        assert apm.real_outputs() == before
        boom.do("free_state", foreign)


# ---- exact Integer and Boolean values at the master -------------------------------------
@pytest.mark.parametrize(("fmu", "name", "value", "says"), [
    ("TetherSpacecraft", "mode", 1.99, "is not a whole number"),
    ("RfSensor", "seed", 1.5, "is not a whole number"),
    ("RfSensor", "seed", 2**32 + 1, r"outside the 32-bit INTEGER range \[-2147483648, "),
    ("RfSensor", "seed", 1e30, "outside the 32-bit INTEGER range"),
    ("RfSensor", "seed", math.nan, "is not finite"),
    ("PointingElectronics", "valid", 0.5, "is not a Boolean"),
    ("PointingElectronics", "valid", 2, "is not a Boolean"),
])
def test_integer_and_boolean_values_are_exact_at_the_master(fmu, name, value, says,
                                                            standard):
    """Found: mode = 1.99 ran stationkeeping (truncated) while the CSV recorded 1.99; a seed
    of 1.5 became 1, 2^32 + 1 became 1 and 1e30 became 0. The master checks in its own
    (SSP's) types, Integer and Boolean, for both standards: fmi3Int32's range is
    fmi2Integer's, and the message names the instance's (test_fmi_messages.py)."""
    says = says.replace("INTEGER", "fmi2Integer" if standard == "fmi2" else "fmi3Int32")
    with FmuInstance(path_of(fmu, standard), "exact") as inst, \
            pytest.raises(ValueError, match=says):
        inst.set({name: value})


def test_whole_floats_are_accepted_as_integers(standard):
    with FmuInstance(path_of("RfSensor", standard), "whole") as inst:
        inst.set({"seed": 7.0})
        inst.initialize()
        assert inst.get(["seed"]) == [7.0]


def test_outputs_during_initialisation_follow_the_parameters(standard):
    """Found by the property tests: an output read in initialisation mode built the core,
    and a parameter set afterwards did not reach the outputs until exit."""
    with Instance("AttitudeRamp", "init", standard) as inst:
        assert inst.enter(start=2.0) == OK
        assert inst.get(["attitude"]) == [0.0]
        inst.set({"rate": 0.25})
        assert inst.get(["attitude"]) == [0.5]
    with Instance("BoomMode", "init", standard) as inst:
        assert inst.enter() == OK
        inst.set({"drive_torque": 1.0})
        first = inst.get(["tip_angular_acceleration"])
        inst.set({"modal_slope": 2 * 1.7320508075688772})
        assert inst.get(["tip_angular_acceleration"])[0] == pytest.approx(4 * first[0])


def test_two_extractions_of_one_fmu_side_by_side(tmp_path, standard):
    """Found while merging: a second extraction of one FMU replaced the bundle's modules
    that the first one's live instances used. Their states could no longer be serialized
    (their classes were not those in sys.modules), and the class-wide shim path sent the
    first instance's failures to the second one's shim (fmi2OK for a refused call)."""
    from fmpy import extract

    path = path_of("BoomMode", standard)
    folders = [extract(str(path), str(tmp_path / name)) for name in "xy"]
    first = FmuInstance(path, "first", unzipped=folders[0])
    second = FmuInstance(path, "second", unzipped=folders[1])
    with first, second:
        first.initialize()
        second.initialize()
        state = first.slave.getFMUstate()
        assert len(getattr(first.slave, fmpy_method("serialize", standard))(state)) > 0
        first.slave.freeFMUstate(state)
        with pytest.raises(FMICallException) as info:
            first.step(1.0, 0.02)  # not the current communication point
        assert info.value.status == ERROR
        first.step(0.0, 0.02)
        second.step(0.0, 0.02)
