"""The FMI 3 twins' arrays (issue 19, docs/fmi3.md "Arrays"): each vector quantity (the
attitude controller's torque, the spacecraft's body rates and its payload's position in
LVLH; the spacecraft's torque input, its inertia and its tether exit point) is also a
Float64 array of dimension 3, beside its three scalars: one storage under two names.
Getting an array gets the scalars through the FMI 2 instance, so its values are theirs to
the bit; setting an input or parameter array sets its scalars, and runs as setting them
does, to the bit; nValues is the sum of the sizes asked, and a wrong one is fmi3Error with
one message and changes nothing."""

from __future__ import annotations

import math
import struct

import pytest
from fmi_contract import CASES, ERROR, NAMES, OK
from fmpy import read_model_description
from fmpy.validation import validate_fmu
from test_fmi3 import Instance3, fmu3_path, twin_runs

# name -> array -> (causality, unit, displayUnit): what the faces' _1, _2, _3 groups are
ARRAYS = {"AttitudeControl": {"torque": ("output", "N.m", None),
                               "inertia": ("parameter", "kg.m2", None)},
          "TetherSpacecraft": {"omega": ("output", "rad/s", "deg/s"),
                               "payload_lvlh": ("output", "m", None),
                               "inertia": ("parameter", "kg.m2", None),
                               "exit_offset": ("parameter", "m", None),
                               "torque": ("input", "N.m", None)}}
SETTABLE = ("input", "parameter")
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
    for array, (causality, unit, display) in ARRAYS.get(name, {}).items():
        v = arrays[array]
        assert [d.start for d in v.dimensions] == [3] and v.shape == (3,)
        assert (v.type, v.causality, v.unit, v.displayUnit) == ("Float64", causality, unit,
                                                                display)
        parts = [by_name[c] for c in components(array)]
        assert all((p.type, p.causality, p.variability, p.initial, p.unit, p.displayUnit,
                    p.shape) == ("Float64", causality, v.variability, v.initial, unit,
                                 display, ())
                   for p in parts)
        if causality in SETTABLE:  # its start values are its components', in order
            assert v.start == " ".join(p.start for p in parts)
            # whatever depends on a component depends on the array, and nothing else does
            for unknown in [*md.outputs, *md.initialUnknowns]:
                on = {d.valueReference for d in unknown.dependencies}
                assert (v.valueReference in on) == any(p.valueReference in on
                                                       for p in parts), unknown.variable.name
            continue
        assert v.start is None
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
    for array in [a for a, (causality, *_) in ARRAYS[name].items() if causality == "output"]:
        parts = [fmi3[c] for c in components(array)]
        assert fmi3[array].shape == (len(fmi3), 3)
        for k, column in enumerate(parts):
            assert fmi3[array][:, k].tobytes() == column.tobytes(), (array, k)


def test_a_wrong_nvalues_or_setting_an_output_array_is_fmi3error_with_a_message(capfd):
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
        assert fmu.errors() == [f"TetherSpacecraft: fmi3GetFloat64: {values} values for "
                                f"{len(references)} value references holding {held} (an "
                                "array has 3)"]
    fmu.log.clear()
    assert fmu.call("setFloat64", [omega], [1.0, 2.0, 3.0]) == ERROR
    assert fmu.errors() == [f"TetherSpacecraft: fmi3SetFloat64: value reference {omega} is an "
                            "output array (of 3 outputs): it cannot be set"]
    assert bits(fmu.slave.getFloat64([omega], 3)) == bits(before)
    assert fmu.call("doStep", 0.5, 0.5) == OK  # the instance goes on
    fmu.slave.freeInstance()
    assert capfd.readouterr() == ("", "")  # nothing printed


# ---- input and parameter arrays: one storage with their scalars -----------------------------
TORQUES = [[1e-3 * (k + 1), -2e-3, 5e-4 * k] for k in range(STEPS)]  # a torque per step
INERTIA, EXIT = [45.0, 550.0, 560.0], [-1.5, 0.25, 0.1]  # not the defaults


def tether_outputs(fmu: Instance3) -> bytes:
    """All the spacecraft's Float64 outputs and its arrays (scalars and arrays alike)."""
    names = [v.name for v in fmu.md.modelVariables
             if v.causality == "output" and v.type == "Float64"]
    references = [fmu.vr[n] for n in names]
    size = sum(3 if n in ARRAYS["TetherSpacecraft"] else 1 for n in names)
    return bits(fmu.slave.getFloat64(references, size))


def driven(as_arrays: bool) -> tuple[Instance3, list[bytes]]:
    """The spacecraft with B's inertia and exit point set in initialisation and a torque
    set before every step: as arrays, or as their scalars. Its outputs after each step."""
    fmu = Instance3("TetherSpacecraft")
    vr = fmu.vr

    def put(array: str, values: list[float]) -> None:
        if as_arrays:
            assert fmu.call("setFloat64", [vr[array]], values) == OK, fmu.errors()
        else:
            assert fmu.call("setFloat64", [vr[c] for c in components(array)],
                            values) == OK, fmu.errors()
        assert bits(fmu.slave.getFloat64([vr[array]], 3)) == bits(values)  # a get of both
        assert bits(fmu.slave.getFloat64([vr[c] for c in components(array)])) == bits(values)
    assert fmu.call("enterInitializationMode", None, 0.0) == OK
    put("inertia", INERTIA)
    put("exit_offset", EXIT)
    assert fmu.call("exitInitializationMode") == OK, fmu.errors()
    rows, t = [], 0.0
    for torque in TORQUES:
        put("torque", torque)
        assert fmu.call("doStep", t, 0.5) == OK, fmu.errors()
        t += 0.5
        rows.append(tether_outputs(fmu))
    return fmu, rows


def test_setting_an_input_or_parameter_array_runs_as_setting_its_scalars_to_the_bit(capfd):
    by_array, rows = driven(as_arrays=True)
    by_scalars, expected = driven(as_arrays=False)
    assert rows == expected
    default = Instance3("TetherSpacecraft")  # not a comparison of runs the arrays miss
    default.initialize(torque_1=TORQUES[0][0])
    default.slave.doStep(0.0, 0.5)
    assert tether_outputs(default) != rows[0]
    assert len(set(rows)) == STEPS, "the outputs do not move"
    for fmu in (by_array, by_scalars, default):
        assert fmu.errors() == []
        fmu.slave.freeInstance()
    assert capfd.readouterr() == ("", "")  # nothing printed


def test_a_wrong_nvalues_or_a_bad_value_in_an_input_array_is_refused_and_changes_nothing():
    subject, shadow = Instance3("TetherSpacecraft"), Instance3("TetherSpacecraft")
    for fmu in (subject, shadow):
        fmu.initialize(torque_1=1e-3)
        fmu.slave.doStep(0.0, 0.5)
    vr = subject.vr
    torque, length = vr["torque"], vr["length"]
    # FMPy's setFloat64 gives nValues as the number of values
    for values, references in ((1, [torque]), (2, [torque]), (4, [torque]),
                               (3, [torque, length]), (5, [torque, length]),
                               (7, [torque, vr["inertia"]])):
        held = sum(1 if r == length else 3 for r in references)
        subject.log.clear()
        assert subject.call("setFloat64", references, [0.25] * values) == ERROR
        assert subject.errors() == [f"TetherSpacecraft: fmi3SetFloat64: {values} values for "
                                    f"{len(references)} value references holding {held} (an "
                                    "array has 3)"]
    subject.log.clear()
    assert subject.call("setFloat64", [torque], [2e-3, math.nan, 0.0]) == ERROR
    assert subject.errors() == ["TetherSpacecraft: torque_2 = nan is not finite"]
    subject.log.clear()
    # an output array in the set: refused as a whole, the input array in it not set
    assert subject.call("setFloat64", [torque, vr["omega"]], [0.5] * 6) == ERROR
    assert subject.errors() == [f"TetherSpacecraft: fmi3SetFloat64: value reference "
                                f"{vr['omega']} is an output array (of 3 outputs): it cannot "
                                "be set"]
    assert subject.slave.getFloat64([torque], 3) == [1e-3, 0.0, 0.0]  # as it was
    for fmu in (subject, shadow):
        assert fmu.call("doStep", 0.5, 0.5) == OK
    assert tether_outputs(subject) == tether_outputs(shadow)
    for fmu in (subject, shadow):
        fmu.slave.freeInstance()
