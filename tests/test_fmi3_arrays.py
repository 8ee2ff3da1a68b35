"""The FMI 3 twins' arrays (issue 19, docs/fmi3.md "Arrays"): each vector output (the
attitude controller's torque, the spacecraft's body rates and its payload's position in
LVLH) is also a Float64 array of dimension 3, beside its three scalars; getting it gets the
scalars through the FMI 2 instance, so its values are theirs to the bit; nValues is the sum
of the sizes asked, and a wrong one is fmi3Error with a message."""

from __future__ import annotations

import struct

import pytest
from fmi_contract import CASES, ERROR, NAMES, OK
from fmpy import read_model_description
from fmpy.validation import validate_fmu
from test_fmi3 import Instance3, fmu3_path, twin_runs

# name -> array -> (unit, displayUnit): what the faces' x/y/z output groups are
ARRAYS = {"AttitudeControl": {"torque": ("N.m", None)},
          "TetherSpacecraft": {"omega": ("rad/s", "deg/s"), "payload_lvlh": ("m", None)}}
STEPS = 20


def components(array: str) -> list[str]:
    return [f"{array}_{k}" for k in (1, 2, 3)]


def bits(values: list[float]) -> bytes:
    return struct.pack(f"<{len(values)}d", *values)


@pytest.mark.parametrize("name", NAMES)
def test_the_vector_outputs_are_arrays_of_three_with_their_scalars_units_and_dependencies(
        name):
    assert validate_fmu(str(fmu3_path(name))) == []  # FMPy checks the FMI 3.0 schema too
    md = read_model_description(str(fmu3_path(name)))
    by_name = {v.name: v for v in md.modelVariables}
    arrays = {v.name: v for v in md.modelVariables if v.dimensions}
    assert set(arrays) == set(ARRAYS.get(name, {}))
    references = [v.valueReference for v in md.modelVariables]
    assert len(set(references)) == len(references)
    outputs = {u.variable.name: u for u in md.outputs}
    initial = {u.variable.name: u for u in md.initialUnknowns}
    for array, (unit, display) in ARRAYS.get(name, {}).items():
        v = arrays[array]
        assert [d.start for d in v.dimensions] == [3] and v.shape == (3,)
        assert (v.type, v.causality, v.unit, v.displayUnit) == ("Float64", "output", unit,
                                                                display)
        parts = [by_name[c] for c in components(array)]
        assert all((p.type, p.causality, p.variability, p.unit, p.displayUnit, p.shape)
                   == ("Float64", "output", v.variability, unit, display, ())
                   for p in parts)
        for unknowns in (outputs, initial):
            union = {d.valueReference for p in parts for d in unknowns[p.name].dependencies}
            assert {d.valueReference for d in unknowns[array].dependencies} == union
    if name == "AttitudeControl":  # the torque's: all six attitude and rate inputs
        assert {d.name for d in outputs["torque"].dependencies} == {
            f"{kind}_{axis}" for kind in ("att", "rate") for axis in ("roll", "pitch", "yaw")}


@pytest.mark.parametrize("name", list(ARRAYS))
def test_each_array_reads_its_scalars_bit_for_bit_after_steps(name):
    case = CASES[name]
    fmu = Instance3(name)
    fmu.initialize(**case.inputs)
    arrays = list(ARRAYS[name])
    scalar = [fmu.vr[c] for a in arrays for c in components(a)]
    array = [fmu.vr[a] for a in arrays]
    moved = set()
    t = 0.0
    for _ in range(STEPS):
        fmu.slave.doStep(t, case.step)
        t += case.step
        expected = fmu.slave.getFloat64(scalar)
        got = fmu.slave.getFloat64(array, 3 * len(array))
        assert bits(got) == bits(expected), t
        moved |= {k for k, x in enumerate(expected) if x != 0.0}
        # scalars, arrays and time mixed: in the order asked, each array's three in a row
        mixed = [fmu.vr["time"], array[0], scalar[0], *array[1:]]
        assert bits(fmu.slave.getFloat64(mixed, 3 * len(array) + 2)) == bits(
            [t, *expected[:3], expected[0], *expected[3:]])
    assert moved, "all components zero: the test compares nothing"
    assert fmu.errors() == []
    fmu.slave.freeInstance()


@pytest.mark.parametrize("name", list(ARRAYS))
def test_the_arrays_of_an_fmpy_run_are_its_scalar_columns(name):
    _, fmi3 = twin_runs(name)
    for array in ARRAYS[name]:
        parts = [fmi3[c] for c in components(array)]
        assert fmi3[array].shape == (len(fmi3), 3)
        for k, column in enumerate(parts):
            assert fmi3[array][:, k].tobytes() == column.tobytes(), (array, k)


def test_a_wrong_nvalues_or_setting_an_array_is_fmi3error_with_a_message(capfd):
    fmu = Instance3("TetherSpacecraft")
    fmu.initialize(**CASES["TetherSpacecraft"].inputs)
    fmu.slave.doStep(0.0, 0.5)
    omega = fmu.vr["omega"]
    before = fmu.slave.getFloat64([omega], 3)
    for values, references in ((1, [omega]), (2, [omega]), (4, [omega]),
                               (5, [omega, fmu.vr["length"]]), (2, [omega, fmu.vr["length"]]),
                               (6, [omega, fmu.vr["payload_lvlh"], fmu.vr["length"]])):
        held = sum(1 if r == fmu.vr["length"] else 3 for r in references)
        fmu.log.clear()
        assert fmu.call("getFloat64", references, values) == ERROR
        assert fmu.errors() == [f"fmi3GetFloat64: {values} values for {len(references)} value "
                                f"references holding {held} (an array has 3)"]
    fmu.log.clear()
    assert fmu.call("setFloat64", [omega], [1.0, 2.0, 3.0]) == ERROR
    assert fmu.errors() == [f"fmi3SetFloat64: value reference {omega} is an output array "
                            "(of 3 outputs): it cannot be set"]
    assert bits(fmu.slave.getFloat64([omega], 3)) == bits(before)
    assert fmu.call("doStep", 0.5, 0.5) == OK  # the instance goes on
    fmu.slave.freeInstance()
    assert capfd.readouterr() == ("", "")  # nothing printed
