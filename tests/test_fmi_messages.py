"""The words of the FMUs' messages (docs/fmi3.md, "Messages"): a refused call logs one message
naming the call the host made in its standard's words. An FMI 2 instance says what it always
said (getReal, setupExperiment, doStep, Real, Integer, ...: the exact texts below); its FMI 3
twin names the FMI 3 call and types (fmi3GetFloat64, fmi3EnterInitializationMode,
fmi3DoStep, Float64, Int32, ...) and no FMI 2 word at all. Each kind of refusal the slave
base, the bridge and the master make, on both standards."""

from __future__ import annotations

import math
import re

import pytest
from fmi_contract import ERROR, STANDARDS, Instance, status_of
from fmpy.fmi1 import FMICallException

from cosim.master import FmuInstance

pytestmark = [pytest.mark.usefixtures("fmu_bridge"),
              pytest.mark.parametrize("standard", STANDARDS)]

# What an FMI 3 instance never says: FMI 2's calls (as FMPy names them, or fmi2...), the
# slave's method names, FMI 2's type names and modes
FMI2_WORDS = re.compile(r"fmi2|\b(get|set)(Real|Integer|Boolean|String)\b|\bdoStep\b|"
                        r"\bsetupExperiment\b|\b(enter|exit)InitializationMode\b|"
                        r"\bterminate\b|FMUstate|_fmu_state|\b(get|set|do)_\w+|"
                        r"\b(Real|Integer)\b|\b(step|initialization) mode\b|\binstantiated\b")


def words(standard: str, fmi2: str, fmi3: str) -> str:
    return fmi2 if standard == "fmi2" else fmi3


def refused(inst: Instance, call: str, *args) -> list[str]:
    """The messages of a call that must be refused (fmi2Error, fmi3Error)."""
    seen = len(inst.log)
    assert inst.call(call, *args) == ERROR, call
    said = inst.errors_since(seen)
    if inst.standard == "fmi3":
        assert not [m for m in said if FMI2_WORDS.search(m)], said
    return said


def ref(inst: Instance, name: str) -> list[int]:
    return [inst.variables[name].valueReference]


# (FMU, variable, its getter and setter verbs of fmi_contract.CALLS, a value, FMI 2's type
# name in get/set calls, FMI 3's call suffix)
TYPED = [("AttitudeRamp", "attitude", "real", 0.0, "Real", "Float64"),
         ("TetherSpacecraft", "n_particles", "integer", 1, "Integer", "Int32"),
         ("PointingElectronics", "valid", "boolean", True, "Boolean", "Boolean")]


@pytest.mark.parametrize(("fmu", "name", "verb", "value", "fmi2_type", "fmi3_type"), TYPED)
def test_a_get_before_initialisation_names_the_get_call(fmu, name, verb, value, fmi2_type,
                                                        fmi3_type, standard):
    with Instance(fmu, "early", standard) as inst:
        assert refused(inst, f"get_{verb}", ref(inst, name)) == [words(
            standard, f"early: get{fmi2_type} is not allowed before enterInitializationMode",
            f"early: fmi3Get{fmi3_type} is not allowed before fmi3EnterInitializationMode")]


# inputs to set after terminate, one per type
SETTABLE = [("TetherSpacecraft", "torque_1", "real", 0.0, "Real", "Float64"),
            ("TetherSpacecraft", "mode", "integer", 1, "Integer", "Int32"),
            ("PointingElectronics", "valid", "boolean", True, "Boolean", "Boolean")]


@pytest.mark.parametrize(("fmu", "name", "verb", "value", "fmi2_type", "fmi3_type"),
                         SETTABLE)
def test_a_set_after_terminate_names_the_set_and_terminate_calls(
        fmu, name, verb, value, fmi2_type, fmi3_type, standard):
    with Instance(fmu, "late", standard) as inst:
        inst.setup()
        assert inst.call("terminate") == 0
        assert refused(inst, f"set_{verb}", ref(inst, name), [value]) == [words(
            standard, f"late: set{fmi2_type} is not allowed after terminate",
            f"late: fmi3Set{fmi3_type} is not allowed after fmi3Terminate")]


@pytest.mark.parametrize(("fmu", "name", "verb", "value"), [
    ("AttitudeRamp", "rate", "real", 0.5), ("RfSensor", "seed", "integer", 3)])
def test_a_fixed_parameter_set_in_step_mode_names_exit_initialization(
        fmu, name, verb, value, standard):
    with Instance(fmu, "fixed", standard) as inst:
        inst.setup()
        assert refused(inst, f"set_{verb}", ref(inst, name), [value]) == [words(
            standard, f"fixed: {name} is a fixed parameter: set it before "
            "exitInitializationMode",
            f"fixed: {name} is a fixed parameter: set it before fmi3ExitInitializationMode")]


@pytest.mark.parametrize(("verb", "reference", "fmi2_type", "fmi3_type"), [
    ("set_real", 999, "Real", "Float64"), ("get_real", 999, "Real", "Float64"),
    ("get_integer", "length", "Integer", "Int32"), ("set_integer", 999, "Integer", "Int32"),
    ("get_boolean", "length", "Boolean", "Boolean")])
def test_an_unknown_value_reference_names_the_standards_type(verb, reference, fmi2_type,
                                                             fmi3_type, standard):
    with Instance("TetherSpacecraft", "vr", standard) as inst:
        inst.setup()
        vr = ref(inst, reference) if isinstance(reference, str) else [reference]
        args = (vr, [0]) if verb.startswith("set") else (vr,)
        assert refused(inst, verb, *args) == [words(
            standard, f"vr: no {fmi2_type} variable has value reference {vr[0]}",
            f"vr: no {fmi3_type} variable has value reference {vr[0]}")]


@pytest.mark.parametrize(("start", "stop", "says"), [
    (math.nan, None, "start time nan is not finite"),
    (1.0, 0.5, "stop time 0.5 must be finite and not before the start time 1.0")])
def test_a_bad_experiment_names_the_call_that_carried_it(start, stop, says, standard):
    """FMI 2's times come with fmi2SetupExperiment, FMI 3's with
    fmi3EnterInitializationMode."""
    with Instance("AttitudeRamp", "experiment", standard) as inst:
        if standard == "fmi3":
            said = refused(inst, "enterInitializationMode", None, start, stop)
        else:
            said = refused(inst, "setupExperiment", None, start, stop)
        assert said == [words(standard, f"experiment: setupExperiment: {says}",
                              f"experiment: fmi3EnterInitializationMode: {says}")]


def test_a_step_off_the_communication_point_names_do_step(standard):
    with Instance("BoomMode", "off", standard) as inst:
        inst.setup()
        assert refused(inst, "doStep", 0.5, 0.02) == [words(
            standard, "off: doStep at t = 0.5 s, but the current communication point is 0.0 s",
            "off: fmi3DoStep at t = 0.5 s, but the current communication point is 0.0 s")]


def test_a_diverged_step_names_do_step(standard):
    with Instance("TetherSpacecraft", "wild", standard) as inst:
        inst.setup()
        inst.set({"torque_1": 1e308})
        [said] = refused(inst, "doStep", 0.0, 0.5)
        assert said.startswith(words(standard, "wild: doStep at t = 0.0 s: ",
                                     "wild: fmi3DoStep at t = 0.0 s: ")), said
        assert "diverged" in said


def test_enter_initialization_in_step_mode_names_the_call_and_the_modes(standard):
    """FMI 2's state machine is the slave's (its modes in its words); FMI 3's the face's."""
    with Instance("BoomMode", "twice", standard) as inst:
        inst.setup()
        if standard == "fmi3":
            said = refused(inst, "enterInitializationMode", None, 0.0, None)
        else:
            said = refused(inst, "enterInitializationMode")
        assert said == [words(standard, "twice: enterInitializationMode is not allowed in step "
                              "mode (only in instantiated)",
                              "twice: fmi3EnterInitializationMode is not allowed in Step Mode "
                              "(only in Instantiated)")]


def test_damaged_state_bytes_name_the_deserialize_call(standard):
    """The bridge's own message (the bytes fail state_codec's checks, not a refusal of the
    slave): FMI 2's names the slave's method, as it always did; FMI 3's the FMI 3 call."""
    with Instance("BoomMode", "bytes", standard) as inst:
        inst.setup()
        state = inst.do("get_state")
        data = bytearray(inst.do("serialize", state))
        inst.do("free_state", state)
        data[-3] ^= 0xFF
        assert refused(inst, "deserialize", bytes(data)) == [words(
            standard, "bytes: _fmu_state_from_bytes: BadStateError: the state is damaged "
            "(truncated, or its bytes changed)",
            "bytes: fmi3DeserializeFMUState: BadStateError: the state is damaged (truncated, "
            "or its bytes changed)")]


@pytest.fixture(scope="module")
def crashers(crasher_fmu, tmp_path_factory):
    from cosim.fmi.build import build_fmi3

    return {"fmi2": crasher_fmu,
            "fmi3": build_fmi3(crasher_fmu, tmp_path_factory.mktemp("crasher3"))}


def test_a_bug_in_the_fmus_python_names_do_step(crashers, standard):
    """A TypeError in the Crasher's step (value = bug_value): the slave base logs it with the
    method (FMI 2) or the call (FMI 3) it escaped from."""
    with FmuInstance(crashers[standard], "bug") as inst:
        inst.set({"value": -3.0})
        inst.initialize()
        assert status_of(inst.slave, "doStep", 0.0, 0.5) == 0
        seen = len(inst.log)
        status = status_of(inst.slave, "doStep", 0.5, 0.5)
        assert status == ERROR
        said = [m.message for m in inst.log[seen:] if m.status == "error"]
        assert said == [words(standard, "bug: do_step: TypeError: a bug at t = 0.5 s",
                              "bug: fmi3DoStep: TypeError: a bug at t = 0.5 s")]


def test_an_integer_out_of_range_names_the_standards_integer_type(standard):
    """The master's check, before the FMU sees the value: fmi2Integer's range is fmi3Int32's,
    named as the instance's standard names it."""
    with Instance("RfSensor", "range", standard) as inst, \
            pytest.raises(ValueError, match=words(
                standard, r"range.seed: 4294967297 is outside the 32-bit fmi2Integer range",
                r"range.seed: 4294967297 is outside the 32-bit fmi3Int32 range")):
        inst.set({"seed": 2**32 + 1})


def test_an_integer_output_beyond_32_bits_is_an_error_naming_it(crashers, standard):
    """The slave's getter gives a Python int of any size; the binary hands the host 32 bits.
    Beyond them the get is an error naming the output and the standard's type, not a
    silently truncated number."""
    with FmuInstance(crashers[standard], "wide") as inst:
        inst.set({"value": 2.0**31})
        inst.initialize()
        seen = len(inst.log)
        with pytest.raises(FMICallException):
            inst.get(["whole"])
        said = [m.message for m in inst.log[seen:] if m.status == "error"]
        assert said == [words(standard,
                              "wide: getInteger: whole = 2147483648 is outside the 32-bit "
                              "Integer range",
                              "wide: fmi3GetInt32: whole = 2147483648 is outside the 32-bit "
                              "Int32 range")]
    with FmuInstance(crashers[standard], "edge") as inst:
        inst.set({"value": 2.0**31 - 1})
        inst.initialize()
        assert inst.get(["whole"]) == [2.0**31 - 1]
