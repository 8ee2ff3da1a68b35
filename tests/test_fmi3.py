"""The FMI 3.0 twins (issue 19, docs/fmi3.md): each FMU's FMI 3 co-simulation face gives
its FMI 2 twin's numbers to the bit, validates, keeps FMI 3.0's state machine (a call out
of turn is fmi3Error with a message), round-trips FMU states bit for bit in the trust
issue's format (an FMI 3 state's bytes restore the FMI 2 twin too), and refuses bad values
with fmi3Error and a message."""

from __future__ import annotations

import ctypes
import dataclasses
import json
import math
import os
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import host_checks as hc
import numpy as np
import pytest
from conftest import FMU_DIR, fmu_path
from fmi_contract import CASES, ERROR, NAMES, OK, status_of
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu
from test_trust_boundary import bare_venv, last_json, run_python  # noqa: F401 (a fixture)

from cosim import native
from cosim.fmi import build

STEPS = 50
# Parameters that make an FMU's outputs move where its inputs alone do not (defaults: 0)
MOVING = {"AttitudeRamp": {"rate": 1e-3, "amplitude": 2e-3, "frequency": 0.5}}


def fmu3_path(name: str) -> Path:
    path = FMU_DIR / build.FMI3_FOLDER / f"{name}.fmu"
    if not path.exists():
        pytest.fail(f"{path} is missing: run `make fmus` (make test does)")
    return path


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def twin_runs(name: str, values: dict[str, float] | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
    """simulate_fmu on both twins, the same start values (the case's unless `values`)."""
    case = CASES[name]
    if values is None:
        values = case.inputs | MOVING.get(name, {})
    kwargs = dict(stop_time=STEPS * case.step, output_interval=case.step,
                  start_values=values)
    return (simulate_fmu(str(fmu_path(name)), **kwargs),
            simulate_fmu(str(fmu3_path(name)), **kwargs))


# ---- the twin's numbers -------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_the_fmi3_twin_gives_the_fmi2_numbers_to_the_bit(name):
    fmi2, fmi3 = twin_runs(name)
    # the FMI 3 twin's columns: the FMI 2 twin's, and its arrays' (test_fmi3_arrays.py)
    assert [c for c in fmi3.dtype.names if fmi3[c].ndim == 1] == list(fmi2.dtype.names)
    assert len(fmi3) == STEPS + 1
    for column in fmi2.dtype.names:
        assert same_bits(fmi2[column], fmi3[column]), column
    # not a comparison of zeros: the inputs (or the ramp) drive some output
    assert any(np.any(fmi3[c] != 0) for c in fmi3.dtype.names[1:]), "all outputs zero"


def test_a_parameter_changes_both_twins_alike():
    fmi2, fmi3 = twin_runs("BoomMode", {"drive_torque": 0.01, "damping": 0.05})
    assert same_bits(fmi2["tip_displacement"], fmi3["tip_displacement"])
    default, _ = twin_runs("BoomMode")
    assert not same_bits(default["tip_displacement"], fmi3["tip_displacement"])


# ---- the model description ----------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_the_fmi3_twin_validates_and_describes_the_same_variables(name):
    assert validate_fmu(str(fmu3_path(name))) == []
    md2, md3 = (read_model_description(str(p)) for p in (fmu_path(name), fmu3_path(name)))
    assert md3.fmiVersion == "3.0"
    assert md3.instantiationToken == md2.guid
    with zipfile.ZipFile(fmu3_path(name)) as archive:
        cs = ElementTree.fromstring(archive.read("modelDescription.xml")).find("CoSimulation")
    assert cs.get("canGetAndSetFMUState") == cs.get("canSerializeFMUState") == "true"
    assert cs.get("modelIdentifier") == name
    types = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}

    def signature(v, kind):
        return (v.name, v.valueReference, kind, v.causality, v.variability, v.initial,
                v.start, v.unit, v.displayUnit, v.description)
    variables = [v for v in md3.modelVariables  # arrays: test_fmi3_arrays.py
                 if v.causality != "independent" and not v.dimensions]
    assert [signature(v, v.type) for v in variables] == [
        signature(v, types[v.type]) for v in md2.modelVariables]
    (time,) = [v for v in md3.modelVariables if v.causality == "independent"]
    assert (time.name, time.unit, time.type) == ("time", "s", "Float64")
    assert [u.name for u in md3.unitDefinitions] == sorted(
        {u.name for u in md2.unitDefinitions} | {"s"})

    def structure(unknowns):
        return [(u.variable.valueReference,  # the arrays' dependencies: test_fmi3_arrays.py
                 sorted(d.valueReference for d in u.dependencies if not d.dimensions))
                for u in unknowns if not u.variable.dimensions]
    assert structure(md3.outputs) == structure(md2.outputs)
    assert structure(md3.initialUnknowns) == structure(md2.initialUnknowns)


def test_the_fmi3_archive_holds_the_fmi2_resources_and_only_its_own_binaries():
    with zipfile.ZipFile(fmu_path("RfSensor")) as two, zipfile.ZipFile(
            fmu3_path("RfSensor")) as three:
        resources = sorted(n for n in two.namelist() if n.startswith("resources/"))
        assert sorted(n for n in three.namelist() if n.startswith("resources/")) == resources
        for member in resources:
            assert two.read(member) == three.read(member), member
        assert sorted(n for n in three.namelist() if n.startswith("binaries/")) == [
            "binaries/x86_64-linux/RfSensor.so", "binaries/x86_64-linux/cosim_bridge.so"]
        assert three.read("binaries/x86_64-linux/cosim_bridge.so") == two.read(
            "binaries/linux64/cosim_bridge.so")
        assert ElementTree.fromstring(three.read("modelDescription.xml")).get(
            "fmiVersion") == "3.0"


# ---- an instance, driven call by call -----------------------------------------------------
class Instance3:
    """An FMU3Slave whose calls return the status, and its log."""

    def __init__(self, name: str, folder: str | None = None, **instantiate):
        self.folder = folder or extract(str(fmu3_path(name)))
        self.md = read_model_description(self.folder)
        self.log: list[tuple[int, str]] = []
        self.slave = FMU3Slave(guid=self.md.instantiationToken, unzipDirectory=self.folder,
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=name)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.slave.instantiate(logMessage=self.logger, **instantiate)

    def logger(self, env, status, category, message):
        self.log.append((status, message.decode()))

    def call(self, method: str, *args) -> int:
        return status_of(self.slave, method, *args)

    def errors(self) -> list[str]:
        return [message for status, message in self.log if status >= ERROR]

    def initialize(self, start: float = 0.0, **values) -> None:
        assert self.call("enterInitializationMode", None, start) == OK, self.errors()
        for name, value in values.items():
            assert self.call("setFloat64", [self.vr[name]], [value]) == OK, self.errors()
        assert self.call("exitInitializationMode") == OK, self.errors()

    def outputs(self) -> list[float]:
        return self.slave.getFloat64([u.variable.valueReference for u in self.md.outputs
                                      if u.variable.type == "Float64"
                                      and not u.variable.dimensions])

    def steps(self, t: float, h: float, n: int) -> tuple[float, list[list[float]]]:
        rows = []
        for _ in range(n):
            flags = self.slave.doStep(t, h)
            assert flags == (False, False, False, t + h)
            t += h
            rows.append(self.outputs())
        return t, rows

    def started(self, h: float, n: int) -> list[list[float]]:
        """The outputs of n steps from t = 0 with the defaults."""
        self.initialize()
        return self.steps(0.0, h, n)[1]


def test_the_state_machine_of_fmi3_refuses_calls_out_of_turn_with_a_message(capfd):
    fmu = Instance3("BoomMode")
    h = CASES["BoomMode"].step
    out_of_turn = [
        ("doStep", 0.0, h),  # instantiated
        ("exitInitializationMode",),
        ("enterStepMode",),
        ("enterEventMode",),
        ("enterConfigurationMode",),
        ("getFloat64", [fmu.vr["tip_displacement"]]),
    ]
    for call in out_of_turn:
        seen = len(fmu.errors())
        assert fmu.call(*call) == ERROR, call
        assert len(fmu.errors()) == seen + 1, (call, fmu.errors())
    assert fmu.call("enterInitializationMode", None, 0.0) == OK
    for call in [("enterInitializationMode", None, 0.0), ("doStep", 0.0, h), ("terminate",),
                 ("enterStepMode",)]:
        assert fmu.call(*call) == ERROR, call
    assert fmu.call("exitInitializationMode") == OK
    assert fmu.errors()[-1].startswith("BoomMode: fmi3EnterStepMode: this FMU has no Event "
                                       "Mode")
    for call in [("exitInitializationMode",), ("enterInitializationMode", None, 0.0),
                 ("doStep", 1.0, h), ("doStep", 0.0, -h), ("enterStepMode",),
                 ("enterEventMode",), ("updateDiscreteStates",)]:
        seen = len(fmu.errors())
        assert fmu.call(*call) == ERROR, call
        assert len(fmu.errors()) == seen + 1, (call, fmu.errors())
    t, _ = fmu.steps(0.0, h, 3)
    assert fmu.call("terminate") == OK
    for call in [("doStep", t, h), ("terminate",), ("setFloat64", [fmu.vr["drive_torque"]],
                                                    [0.1])]:
        assert fmu.call(*call) == ERROR, call
    assert fmu.call("getFloat64", [fmu.vr["tip_displacement"]]) == OK  # terminated: readable
    assert fmu.call("reset") == OK  # back to instantiated, as new
    fmu.initialize()
    assert fmu.steps(0.0, h, 3)[1] == Instance3("BoomMode", fmu.folder).started(h, 3)
    fmu.slave.freeInstance()
    assert capfd.readouterr() == ("", "")  # nothing printed: all went to the logger


def test_what_the_fmus_do_not_have_is_fmi3error_with_a_message():
    fmu = Instance3("RfSensor")
    fmu.initialize()
    valid = fmu.vr["valid"]
    lib = fmu.slave.dll
    refs = (ctypes.c_uint32 * 1)(valid)
    floats = (ctypes.c_float * 1)()
    assert lib.fmi3GetFloat32(fmu.slave.component, refs, 1, floats, 1) == ERROR
    assert "no Float32 variables" in fmu.errors()[-1]
    assert lib.fmi3GetFloat32(fmu.slave.component, refs, 0, floats, 0) == OK  # nothing asked
    doubles = (ctypes.c_double * 2)()
    measured = (ctypes.c_uint32 * 1)(fmu.vr["measured_error"])
    assert lib.fmi3GetFloat64(fmu.slave.component, measured, 1, doubles, 2) == ERROR
    assert "scalars" in fmu.errors()[-1]
    assert fmu.slave.getBoolean([valid]) in ([True], [False])
    assert fmu.call("getFloat64", [valid]) == ERROR  # a Boolean's reference
    assert fmu.call("setFloat64", [fmu.vr["time"]], [1.0]) == ERROR
    assert "independent variable" in fmu.errors()[-1]


def test_time_reads_as_the_communication_point_also_after_a_state_is_restored():
    fmu = Instance3("AttitudeRamp")
    time, attitude = fmu.vr["time"], fmu.vr["attitude"]
    assert fmu.call("enterInitializationMode", None, 10.0) == OK
    assert fmu.slave.getFloat64([time]) == [10.0]
    assert fmu.call("exitInitializationMode") == OK
    state = fmu.slave.getFMUState()
    t, _ = fmu.steps(10.0, 0.25, 4)
    values = fmu.slave.getFloat64([attitude, time, attitude])
    assert values[1] == t == 11.0 and values[0] == values[2]
    fmu.slave.setFMUState(state)
    assert fmu.slave.getFloat64([time]) == [10.0]


def test_event_mode_and_a_wrong_token_are_refused_at_instantiate():
    with pytest.raises(Exception, match="Failed to instantiate"):
        Instance3("AttitudeRamp", eventModeUsed=True)
    log = []
    folder = extract(str(fmu3_path("AttitudeRamp")))
    md = read_model_description(folder)
    slave = FMU3Slave(guid="not-this-one", unzipDirectory=folder,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="x")
    with pytest.raises(Exception, match="Failed to instantiate"):
        slave.instantiate(logMessage=lambda env, status, cat, msg: log.append(msg.decode()))
    assert len(log) == 1 and "fmi3InstantiateCoSimulation is not this FMU's" in log[0], log


def test_a_nan_parameter_is_fmi3error_with_a_message_and_changes_nothing():
    fmu = Instance3("PointingMechanism")
    assert fmu.call("enterInitializationMode", None, 0.0) == OK
    parameter = next(v for v in fmu.md.modelVariables if v.causality == "parameter"
                     and v.type == "Float64")
    before = fmu.slave.getFloat64([parameter.valueReference])
    assert fmu.call("setFloat64", [parameter.valueReference], [math.nan]) == ERROR
    assert f"{parameter.name} = nan is not finite" in fmu.errors()[-1]
    assert fmu.slave.getFloat64([parameter.valueReference]) == before
    assert fmu.call("setInt32", [parameter.valueReference], [1]) == ERROR  # not an Int32
    assert fmu.call("exitInitializationMode") == OK


@pytest.mark.parametrize("name", NAMES)
def test_fmu_states_round_trip_bit_for_bit_and_restore_the_fmi2_twin(name):
    case = CASES[name]
    fmu = Instance3(name)
    fmu.initialize(**case.inputs)
    t, _ = fmu.steps(0.0, case.step, 5)
    state = fmu.slave.getFMUState()
    data = fmu.slave.serializeFMUState(state)
    _, ahead = fmu.steps(t, case.step, 5)
    fmu.slave.setFMUState(state)
    assert fmu.steps(t, case.step, 5)[1] == ahead
    fmu.slave.freeFMUState(state)
    assert fmu.call("setFMUState", state) == ERROR  # freed: never valid again
    # the bytes into a new instance: the same continuation
    other = Instance3(name, fmu.folder)
    other.initialize()
    restored = other.slave.deserializeFMUState(data)
    other.slave.setFMUState(restored)
    assert other.steps(t, case.step, 5)[1] == ahead
    assert other.call("setFMUState", ctypes.c_void_p(0xDEADBEEF)) == ERROR
    assert "not an FMU state this instance handed out" in other.errors()[-1]
    # and into the FMI 2 twin: one format for both standards
    folder2 = extract(str(fmu_path(name)))
    md2 = read_model_description(folder2)
    twin = FMU2Slave(guid=md2.guid, unzipDirectory=folder2,
                     modelIdentifier=md2.coSimulation.modelIdentifier, instanceName=name)
    twin.instantiate()
    twin.setupExperiment(startTime=0.0)
    twin.enterInitializationMode()
    twin.exitInitializationMode()
    twin.setFMUstate(twin.deSerializeFMUstate(data))
    refs = [u.variable.valueReference for u in md2.outputs if u.variable.type == "Real"]
    rows = []
    for _ in range(5):
        twin.doStep(t, case.step)
        t += case.step
        rows.append(twin.getReal(refs))
    assert rows == ahead
    for instance in (fmu.slave, other.slave, twin):
        instance.freeInstance()


# ---- a Python with fmpy and the requirements only -----------------------------------------
TWINS_IN_A_BARE_VENV = """
import json, sys
from fmpy import simulate_fmu
same = {}
for name, two, three, step, inputs in json.loads(sys.argv[1]):
    kwargs = dict(stop_time=20 * step, output_interval=step, start_values=inputs)
    a, b = simulate_fmu(two, **kwargs), simulate_fmu(three, **kwargs)
    b2 = b[list(a.dtype.names)]  # the FMI 3 twin's arrays are extra columns
    same[name] = [len(b), all(a[c].dtype == b2[c].dtype and a[c].tobytes() == b2[c].tobytes()
                              for c in a.dtype.names)]
print(json.dumps(same))
"""


def test_the_twins_agree_in_a_venv_with_fmpy_and_the_requirements_only(bare_venv):  # noqa: F811
    plan = [(name, str(fmu_path(name)), str(fmu3_path(name)), CASES[name].step,
             CASES[name].inputs) for name in NAMES]
    script = TWINS_IN_A_BARE_VENV.replace("sys.argv[1]", repr(json.dumps(plan)))
    result = last_json(run_python(script, python=str(bare_venv / "bin" / "python"),
                                  timeout=600, env={"PATH": "/usr/bin:/bin",
                                                    "HOME": str(Path.home())}))
    assert result == {name: [21, True] for name in NAMES}


# ---- plain C hosts, no Python in them ----------------------------------------------------
def test_a_c_host_without_python_runs_the_twins_to_the_same_bits(tmp_path):
    """All 7 FMUs, two instances each, side by side in one process: tests/hosts/fmi_host.c
    on the FMI 2 twins and fmi3_host.c on the FMI 3 ones, in a cleared environment (the
    shim starts the recorded Python), print the same lines, every value in %a."""
    host3 = tmp_path / "fmi3_host"
    subprocess.run([native.compiler(), "-O2", "-std=c99", "-Wall", "-Werror",
                    str(hc.HOSTS / "fmi3_host.c"), "-o", str(host3), "-ldl"], check=True,
                   capture_output=True, text=True)
    plans2 = [dataclasses.replace(hc.default_plan(hc.extract(fmu_path(n), tmp_path / "2" / n)),
                                  instances=2) for n in NAMES]
    plans3 = [dataclasses.replace(plan, folder=hc.extract(fmu3_path(n), tmp_path / "3" / n))
              for plan, n in zip(plans2, NAMES, strict=True)]
    two = hc.run_host(hc.compile_host(tmp_path), plans2)
    three = hc.run_host(host3, plans3)
    assert (two.returncode, two.stderr) == (0, ""), two.stdout[-2000:]
    assert (three.returncode, three.stderr) == (0, ""), three.stdout[-2000:]
    lines = [line for line in three.stdout.splitlines() if line.startswith("OUT ")]
    assert len(lines) == sum(2 * plan.steps for plan in plans3)
    assert lines == [line for line in two.stdout.splitlines() if line.startswith("OUT ")]
    assert three.stdout == two.stdout
    assert np.any(three.values(0, 1) != 0)


# ---- a plain C host: Reference-FMUs' fmusim -----------------------------------------------
# COSIM_FMUSIM: an fmusim built from Reference-FMUs' sources (docs/fmi3.md says how, and the
# one-character fix its --initial/--final-fmu-state-file need); without it, skipped.
FMUSIM = os.environ.get("COSIM_FMUSIM")


def fmusim(fmu: Path, case, values: dict[str, float], folder: Path, steps: int = 20,
           options: tuple[str, ...] = ()) -> tuple[str, bytes]:
    """fmusim's CSV and final serialized FMU state for `steps` steps of `fmu`, started as
    from a clean shell (hc.CLEARED: no PYTHONPATH, no venv, no HOME)."""
    csv, state = folder / f"{fmu.stem}.csv", folder / f"{fmu.stem}.state"
    command = [FMUSIM, "--interface-type", "cs", "--stop-time", repr(steps * case.step),
               "--output-interval", repr(case.step), "--output-file", str(csv),
               "--final-fmu-state-file", str(state), *options]
    for name, value in values.items():
        command += ["--start-value", name, repr(value)]
    run = subprocess.run([*command, str(fmu)], capture_output=True, text=True, timeout=300,
                         env=hc.CLEARED)
    assert run.returncode == 0, run.stdout + run.stderr
    return csv.read_text(), state.read_bytes()


def fmpy_final_state(name: str, values: dict[str, float]) -> bytes:
    """The final serialized state of FMPy's run of the FMI 3 twin, as fmusim runs it."""
    case = CASES[name]
    fmu = Instance3(name)
    fmu.initialize(**values)
    t = 0.0
    for n in range(20):
        fmu.slave.doStep(t, (n + 1) * case.step - t)  # fmusim's and FMPy's grid
        t = (n + 1) * case.step
    state = fmu.slave.getFMUState()
    data = fmu.slave.serializeFMUState(state)
    fmu.slave.freeInstance()
    return data


@pytest.mark.skipif(not FMUSIM, reason="COSIM_FMUSIM names no fmusim")
@pytest.mark.parametrize("name", NAMES)
def test_fmusim_runs_both_twins_to_the_same_bits_as_fmpy(name, tmp_path):
    case = CASES[name]
    values = case.inputs | MOVING.get(name, {})
    (tmp_path / "2").mkdir()
    (tmp_path / "3").mkdir()
    csv2, state2 = fmusim(fmu_path(name), case, values, tmp_path / "2")
    csv3, state3 = fmusim(fmu3_path(name), case, values, tmp_path / "3")
    assert scalar_csv(csv3, fmu3_path(name)) == csv2
    assert state3 == state2  # the whole state, bit for bit, in one format
    assert fmpy_final_state(name, values) == state3
    run = simulate_fmu(str(fmu3_path(name)), stop_time=20 * case.step,
                       output_interval=case.step, start_values=values)
    assert_csv_is(csv3, run)


def scalar_csv(csv: str, fmu: Path) -> str:
    """fmusim's CSV of an FMI 3 twin without its arrays' columns, each of which must hold
    its components' values (fmusim writes an array as its values separated by spaces)."""
    rows = [line.split(",") for line in csv.splitlines()]
    header = [h.strip('"') for h in rows[0]]
    # the arrays fmusim records: every output array (not the parameter arrays)
    variables = read_model_description(str(fmu)).modelVariables
    arrays = [v.name for v in variables if v.dimensions and v.name in header]
    assert {v.name for v in variables if v.dimensions and v.causality == "output"} <= set(arrays)
    for row in rows[1:]:
        for array in arrays:
            parts = [row[header.index(f"{array}_{k}")] for k in (1, 2, 3)]
            assert row[header.index(array)] == " ".join(parts), array
    kept = [k for k, h in enumerate(header) if h not in arrays]
    return "".join(",".join(row[k] for k in kept) + "\n" for row in rows)


def assert_csv_is(csv: str, run: np.ndarray) -> None:
    """fmusim's CSV text is FMPy's result, at fmusim's %.16g (Booleans 1/0; an array its
    values separated by spaces)."""
    def text(v) -> str:
        if np.ndim(v):
            return " ".join(map(text, np.asarray(v).tolist()))
        return f"{v:.16g}" if isinstance(v, float) else str(int(v))
    lines = csv.splitlines()
    header = [h.strip('"') for h in lines[0].split(",")]
    assert header == list(run.dtype.names)
    for line, row in zip(lines[1:], run, strict=True):
        assert line.split(",") == [text(v) for v in row.tolist()]


@pytest.mark.skipif(not FMUSIM, reason="COSIM_FMUSIM names no fmusim")
def test_fmusim_returns_early_in_event_mode_where_fmpy_does(tmp_path):
    """fmusim --event-mode-used --early-return-allowed and FMPy's simulate_fmu with
    use_event_mode and early_return_allowed: the same rows (both record before and after
    each Event Mode); the tether's early returns are the length
    law's events, the APE's its samples off the output grid."""
    from test_announced_events import law_events

    from cosim.tether import TetherParameters

    setups = [("TetherSpacecraft", dataclasses.replace(CASES["TetherSpacecraft"],
                                                       step=TETHER_H, inputs={}), 111),
              ("PointingElectronics", dataclasses.replace(CASES["PointingElectronics"],
                                                          step=APE_H), APE_STEPS)]
    times = {}
    for name, case, steps in setups:
        (tmp_path / name).mkdir()
        csv, _ = fmusim(fmu3_path(name), case, case.inputs, tmp_path / name, steps,
                            ("--event-mode-used", "--early-return-allowed"))
        run = simulate_fmu(str(fmu3_path(name)), stop_time=steps * case.step,
                           output_interval=case.step, start_values=case.inputs,
                           use_event_mode=True, early_return_allowed=True)
        assert_csv_is(csv, run)
        off_grid = sorted({t for t in run["time"]
                           if not math.isclose(t / case.step, round(t / case.step),
                                               rel_tol=0, abs_tol=1e-9)})
        times[name] = off_grid
    assert times["TetherSpacecraft"] == pytest.approx(
        [t for t, _ in law_events(TetherParameters())], rel=1e-12, abs=0)
    samples = [k * APE_T for k in range(1, int(APE_H * APE_STEPS / APE_T) + 1)]
    assert times["PointingElectronics"] == pytest.approx(
        [s for s in samples if not math.isclose(s / APE_H, round(s / APE_H), abs_tol=1e-9)],
        rel=1e-12, abs=0)


# ---- the command line reads FMI 3 archives ----------------------------------------------
def test_cosim_info_and_validate_read_the_fmi3_twins_and_run_hosts_them(tmp_path):
    import sys

    fmu = FMU_DIR / "fmi3" / "BoomMode.fmu"
    cosim = [sys.executable, "-m", "cosim.cli"]
    info = subprocess.run([*cosim, "info", str(fmu)], capture_output=True, text=True,
                          timeout=120)
    assert info.returncode == 0, info.stderr
    assert "(FMI 3.0," in info.stdout.splitlines()[0]
    frequency = next(line for line in info.stdout.splitlines() if line.startswith("frequency"))
    assert frequency.split()[2:4] == ["Float64", "Hz"], frequency
    valid = subprocess.run([*cosim, "validate", str(fmu)], capture_output=True, text=True,
                           timeout=120)
    assert valid.returncode == 0 and valid.stdout.split() == ["BoomMode.fmu", "valid"], \
        (valid.stdout, valid.stderr)
    scenario = tmp_path / "boom.ssd"  # the master hosts FMI 3.0 too (test_master_fmi3.py)
    text = (Path(__file__).parents[1] / "orchestration" / "pointing.ssd").read_text()
    scenario.write_text(text.replace('source="../build/fmus/BoomMode.fmu"',
                                     f'source="{fmu}"')
                        .replace('source="pointing/', 'source="'
                                 f'{Path(__file__).parents[1] / "orchestration" / "pointing"}/')
                        .replace('source="../build/fmus/', f'source="{FMU_DIR}/'))
    run = subprocess.run([*cosim, "run", str(scenario), "--output", str(tmp_path)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, (run.stdout, run.stderr)
    assert (tmp_path / "pointing.csv").is_file()


# ---- events: early return and Event Mode (docs/fmi3.md) -----------------------------------
ANNOUNCERS = ("TetherSpacecraft", "PointingElectronics")  # the `next_event_time` outputs


@dataclasses.dataclass
class EventRun:
    """A run of fmusim's and FMPy's co-simulation loop over an FMI 3 instance: steps to
    the grid points k h, each cut short where the FMU returns early, Event Mode where it
    asks for it. `rows` are (time, Float64 outputs...) after each step."""
    rows: list[list[float]]
    early: list[float]  # lastSuccessfulTime of each early return
    events: list[tuple[float, float | None]]  # (time, nextEventTime) after each Event Mode
    flags: list[tuple[bool, bool, bool]]  # (eventHandlingNeeded, terminate, earlyReturn)
    particles: list[int]  # TetherSpacecraft: n_particles after each step


def event_run(name: str, h: float, n: int, values: dict[str, float] | None = None,
              start: float = 0.0, **instantiate) -> EventRun:
    fmu = Instance3(name, **instantiate)
    event_mode = instantiate.get("eventModeUsed", False)
    early_return = instantiate.get("earlyReturnAllowed", False)
    run = EventRun([], [], [], [], [])
    for key, value in (values or {}).items():
        assert fmu.call("setFloat64", [fmu.vr[key]], [value]) == OK, fmu.errors()
    assert fmu.call("enterInitializationMode", None, start) == OK, fmu.errors()
    assert fmu.call("exitInitializationMode") == OK, fmu.errors()

    def settle(time: float) -> None:
        need, terminate, _, _, defined, next_time = fmu.slave.updateDiscreteStates()
        assert (need, terminate) == (False, False)
        run.events.append((time, next_time if defined else None))
        fmu.slave.enterStepMode()
    if event_mode:
        settle(start)
    t = start
    for k in range(n):
        grid = start + (k + 1) * h
        while True:
            step = grid - t if early_return else h  # as fmusim's and FMPy's loops
            event, terminate, early, last = fmu.slave.doStep(t, step)
            run.flags.append((event, terminate, early))
            t = last if early else grid if early_return else t + step
            run.rows.append([t, *fmu.outputs()])
            if name == "TetherSpacecraft":
                run.particles.append(fmu.slave.getInt32([fmu.vr["n_particles"]])[0])
            if early:
                run.early.append(last)
            if event:
                fmu.slave.enterEventMode()
                settle(t)
            if not early:
                break
    assert fmu.errors() == []
    fmu.slave.freeInstance()
    return run


def announced_run_fmi2(name: str, h: float, n: int, values: dict[str, float] | None = None,
                       honour: bool = True, start: float = 0.0) -> list[list[float]]:
    """The FMI 2 twin under docs/fmi-contract.md's convention: a master that reads
    `next_event_time` after each step and ends the next one there if it falls inside
    (`honour`; else fixed steps t, h)."""
    folder = extract(str(fmu_path(name)))
    md = read_model_description(folder)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    slave.instantiate()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave.setupExperiment(startTime=start)
    slave.enterInitializationMode()
    for key, value in (values or {}).items():
        slave.setReal([vr[key]], [value])
    slave.exitInitializationMode()
    outputs = [u.variable.valueReference for u in md.outputs if u.variable.type == "Real"]
    rows, t = [], start
    for k in range(n):
        grid = start + (k + 1) * h
        while not honour:
            slave.doStep(t, h)
            t += h
            rows.append([t, *slave.getReal(outputs)])
            break
        while honour:
            event = slave.getReal([vr["next_event_time"]])[0]
            early = t < event < grid and not (math.isclose(event, grid, rel_tol=1e-12,
                                                           abs_tol=1e-12)
                                              or math.isclose(event, t, rel_tol=1e-12,
                                                              abs_tol=1e-12))
            step = event - t if early else grid - t
            slave.doStep(t, step)
            t = t + step if early else grid
            rows.append([t, *slave.getReal(outputs)])
            if not early:
                break
    slave.freeInstance()
    return rows


@pytest.mark.parametrize("name", NAMES)
def test_the_announcers_alone_declare_event_mode_and_early_return(name):
    with zipfile.ZipFile(fmu3_path(name)) as archive:
        root = ElementTree.fromstring(archive.read("modelDescription.xml"))
    cs = root.find("CoSimulation")
    announces = any(v.get("name") == "next_event_time" and v.get("causality") == "output"
                    for v in root.find("ModelVariables"))
    assert announces == (name in ANNOUNCERS)
    expected = "true" if announces else "false"
    assert cs.get("hasEventMode") == cs.get("mightReturnEarlyFromDoStep") == expected
    assert cs.get("canReturnEarlyAfterIntermediateUpdate") == "false"  # no such callback
    assert cs.get("providesIntermediateUpdate") == "false"


TETHER_H, TETHER_STEPS = 100.0, 112  # past the note's whole deployment (11 031 s)


@pytest.mark.parametrize("event_mode, start", [(False, 0.0), (True, 0.0), (True, 1000.0)],
                         ids=["early-return", "event-mode", "event-mode-from-1000-s"])
def test_the_tether_returns_early_at_each_insertion_and_join_of_the_length_law(event_mode,
                                                                               start):
    """lastSuccessfulTime = the length law's closed-form joins and insertions (from the
    start time, where the deployment begins) to 1e-12, n_particles steps up exactly there,
    and the numbers are the FMI 2 twin's under a master that honours `next_event_time`,
    to the bit."""
    from test_announced_events import law_events

    from cosim.tether import TetherParameters

    run = event_run("TetherSpacecraft", TETHER_H, TETHER_STEPS, start=start,
                    earlyReturnAllowed=True, eventModeUsed=event_mode)
    expected = [(start + t, what) for t, what in law_events(TetherParameters())]
    assert run.early == pytest.approx([t for t, _ in expected], rel=1e-12, abs=0)
    assert all(t % TETHER_H != 0 for t in run.early)  # off the grid: real early returns
    rows = np.array(run.rows)
    for (_, what), after in zip(expected, run.early, strict=True):
        index = int(np.flatnonzero(rows[:, 0] == after)[0])
        jump = run.particles[index] - run.particles[index - 1]
        assert jump == (1 if what.startswith("insertion") else 0), (what, after)
    assert run.particles[-1] - run.particles[0] == 3
    # event handling asked exactly where it returned early, and only with Event Mode
    assert [f[0] for f in run.flags] == [event_mode and f[2] for f in run.flags]
    if event_mode:
        assert [t for t, _ in run.events] == [start, *run.early]
        nexts = [t for t, _ in run.events]  # each Event Mode names the next event
        assert [n for _, n in run.events[:-1]] == pytest.approx(nexts[1:], rel=1e-12)
        assert run.events[-1][1] is None  # fully out: none ahead
    assert run.rows == announced_run_fmi2("TetherSpacecraft", TETHER_H, TETHER_STEPS,
                                          start=start)


APE_H, APE_STEPS, APE_T = 0.07, 15, 0.02  # steps that straddle the samples k T_s


@pytest.mark.parametrize("start", [0.0, 10.0])
def test_the_ape_returns_early_at_its_samples_and_its_output_changes_only_there(start):
    """Its samples start + k T_s (in the host's time, docs/fmi-contract.md)."""
    values = {"measured_error": 1e-5}
    run = event_run("PointingElectronics", APE_H, APE_STEPS, values, start,
                    earlyReturnAllowed=True, eventModeUsed=True)
    samples = [start + k * APE_T for k in range(1, int(APE_H * APE_STEPS / APE_T) + 1)]
    off_grid = [s for s in samples
                if not any(math.isclose(s, start + g * APE_H, rel_tol=1e-12)
                           for g in range(1, APE_STEPS + 1))]
    assert len(off_grid) >= 40
    assert run.early == pytest.approx(off_grid, rel=1e-12, abs=0)
    rows = np.array(run.rows)
    command = rows[:, 1 + [u.variable.name for u in Instance3(
        "PointingElectronics").md.outputs].index("drive_command")]
    changed = rows[1:, 0][np.diff(command) != 0]
    assert len(changed) > 30
    assert all(any(math.isclose(t, s, rel_tol=1e-12) for s in samples) for t in changed)
    assert run.rows == announced_run_fmi2("PointingElectronics", APE_H, APE_STEPS, values,
                                          start=start)


def test_the_tether_in_mode_2_returns_early_at_the_insertions_of_the_rates_it_holds():
    """Mode 2, the host setting another length_rate_command before every grid step
    (fmusim's and FMPy's loop: a step to the grid point, cut where the FMU returns
    early): it returns early exactly at the insertions the held rates give (the length
    history's, to 1e-12), n_particles steps up at each, and it returns early nowhere
    else. Its step reads the announcement after the host set the rate
    (docs/fmi-contract.md)."""
    from test_announced_events import MODE2_H, MODE2_STEPS, changing_rate, held_insertions

    from cosim.tether import TetherParameters

    fmu = Instance3("TetherSpacecraft", earlyReturnAllowed=True)
    assert fmu.call("setInt32", [fmu.vr["mode"]], [2]) == OK, fmu.errors()
    fmu.initialize()
    rates = [changing_rate(k) for k in range(MODE2_STEPS)]
    particles = [1]
    early, t = [], 0.0
    for k, rate in enumerate(rates):
        assert fmu.call("setFloat64", [fmu.vr["length_rate_command"]], [rate]) == OK
        grid = (k + 1) * MODE2_H
        while t < grid:
            _, _, returned, last = fmu.slave.doStep(t, grid - t)
            t = last if returned else grid
            particles.append(fmu.slave.getInt32([fmu.vr["n_particles"]])[0])
            if returned:
                early.append(last)
                assert particles[-1] == particles[-2] + 1, (t, particles)
            else:
                assert particles[-1] == particles[-2], (t, particles)
    assert fmu.errors() == []
    fmu.slave.freeInstance()
    expected = held_insertions(TetherParameters(), rates, MODE2_H)
    assert len(expected) == 3
    assert early == pytest.approx(expected, rel=1e-12, abs=0)


@pytest.mark.parametrize("name, h, n", [("TetherSpacecraft", TETHER_H, TETHER_STEPS),
                                        ("PointingElectronics", APE_T, 20)])
def test_event_mode_without_early_return_gives_the_fmi2_numbers_to_the_bit(name, h, n):
    """Events inside a step (the tether's, h = 100 s) stay the FMU's own, as in FMI 2; a
    step that ends on one (each of the APE's, h = T_s) asks for Event Mode, which changes
    nothing. Both are the FMI 2 twin's fixed steps, to the bit."""
    values = CASES[name].inputs
    plain = event_run(name, h, n, values)
    with_events = event_run(name, h, n, values, eventModeUsed=True)
    assert plain.rows == announced_run_fmi2(name, h, n, values, honour=False)
    assert with_events.rows == plain.rows
    assert all(f == (False, False, False) for f in plain.flags)
    asked = [f[0] for f in with_events.flags]
    assert asked == [name == "PointingElectronics"] * n
    assert not any(f[2] for f in with_events.flags)  # early return not allowed: never


def test_event_mode_keeps_fmi3s_state_machine_and_refuses_calls_out_of_turn(capfd):
    """With eventModeUsed: Event Mode after initialisation (FMI 3.0), doStep only in Step
    Mode, updateDiscreteStates and enterStepMode only in Event Mode, enterEventMode only
    in Step Mode, terminate from either; each refusal one fmi3Error message naming the
    call and the mode, the instance unchanged."""
    fmu = Instance3("PointingElectronics", eventModeUsed=True, earlyReturnAllowed=True)
    h = APE_T

    def refused(*call, says: str) -> None:
        seen = len(fmu.errors())
        assert fmu.call(*call) == ERROR, call
        assert len(fmu.errors()) == seen + 1, (call, fmu.errors())
        assert says in fmu.errors()[-1], fmu.errors()[-1]
    refused("enterEventMode", says="fmi3EnterEventMode is not allowed in Instantiated")
    refused("updateDiscreteStates", says="not allowed in Instantiated (only in Event Mode)")
    assert fmu.call("enterInitializationMode", None, 0.0) == OK
    refused("enterStepMode", says="fmi3EnterStepMode is not allowed in Initialization Mode")
    assert fmu.call("exitInitializationMode") == OK  # into Event Mode
    refused("doStep", 0.0, h, says="fmi3DoStep is not allowed in Event Mode (only in Step "
                                   "Mode: fmi3EnterStepMode first)")
    refused("enterEventMode", says="not allowed in Event Mode (only in Step Mode)")
    refused("exitInitializationMode", says="not allowed in Event Mode")
    refused("enterInitializationMode", None, 0.0, says="not allowed in Event Mode")
    assert fmu.slave.updateDiscreteStates() == (False, False, False, False, True, h)
    assert fmu.call("enterStepMode") == OK
    refused("enterStepMode", says="not allowed in Step Mode (only in Event Mode)")
    refused("updateDiscreteStates", says="not allowed in Step Mode (only in Event Mode)")
    assert fmu.slave.doStep(0.0, 1.5 * h) == (True, False, True, h)  # early, at T_s
    assert fmu.call("enterEventMode") == OK
    assert fmu.slave.updateDiscreteStates()[4:] == (True, 2 * h)
    assert fmu.call("setFloat64", [fmu.vr["measured_error"]], [2e-5]) == OK  # an input
    assert fmu.call("terminate") == OK  # from Event Mode
    refused("enterEventMode", says="not allowed in Terminated")
    refused("doStep", h, h, says="not allowed in Terminated")
    assert fmu.call("reset") == OK
    refused("doStep", 0.0, h, says="not allowed in Instantiated")
    fmu.slave.freeInstance()
    # an instance made without it, of an FMU that has Event Mode
    plain = Instance3("PointingElectronics")
    plain.initialize()
    assert plain.call("enterEventMode") == ERROR
    assert "eventModeUsed false" in plain.errors()[-1]
    assert plain.call("doStep", 0.0, 1.5 * h) == ERROR  # no early return: the FMI 2 rule
    assert "longer than the sample period" in plain.errors()[-1]
    plain.slave.freeInstance()
    assert capfd.readouterr() == ("", "")


def test_a_restored_state_brings_its_mode_and_event_mode_stays():
    fmu = Instance3("PointingElectronics", eventModeUsed=True, earlyReturnAllowed=True)
    assert fmu.call("enterInitializationMode", None, 0.0) == OK
    initial = fmu.slave.getFMUState()  # in Initialization Mode
    assert fmu.call("exitInitializationMode") == OK
    fmu.slave.updateDiscreteStates()
    fmu.slave.enterStepMode()
    fmu.slave.doStep(0.0, APE_T)
    stepping = fmu.slave.getFMUState()  # in Step Mode, at T_s
    fmu.slave.enterEventMode()
    fmu.slave.setFMUState(stepping)
    assert fmu.call("doStep", APE_T, APE_T) == ERROR  # still in Event Mode
    fmu.slave.enterStepMode()
    assert fmu.slave.doStep(APE_T, APE_T) == (True, False, False, 2 * APE_T)
    fmu.slave.setFMUState(initial)  # back in Initialization Mode
    assert fmu.call("exitInitializationMode") == OK
    assert fmu.call("doStep", 0.0, APE_T) == ERROR  # and from there into Event Mode
    assert fmu.slave.updateDiscreteStates()[5] == APE_T


def test_a_c_host_in_event_mode_returns_early_where_fmpy_does_to_the_bits(tmp_path):
    """tests/hosts/fmi3_host.c --event-mode --early-return, no Python in it, cleared
    environment, two instances each of the tether and the APE side by side: the same
    early returns, Event Modes (with their next event times) and outputs, in %a, as FMPy's
    FMU3Slave in the same loop (event_run)."""
    host3 = tmp_path / "fmi3_host"
    subprocess.run([native.compiler(), "-O2", "-std=c99", "-Wall", "-Werror",
                    str(hc.HOSTS / "fmi3_host.c"), "-o", str(host3), "-ldl"], check=True,
                   capture_output=True, text=True)
    setups = [("TetherSpacecraft", TETHER_H, TETHER_STEPS, {}),
              ("PointingElectronics", APE_H, APE_STEPS, {"measured_error": 1e-5})]
    plans, expected = [], []
    for name, h, n, values in setups:
        folder = hc.extract(fmu3_path(name), tmp_path / name)
        md = read_model_description(str(folder))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        plans.append(hc.Plan(folder, h, n, instances=2,
                             sets={vr[k]: v for k, v in values.items()},
                             outputs=[u.variable.valueReference for u in md.outputs
                                      if u.variable.type == "Float64"
                                      and not u.variable.dimensions]))
        expected.append(event_run(name, h, n, values, eventModeUsed=True,
                                  earlyReturnAllowed=True))
    run = hc.run_host(host3, plans, options=("--event-mode", "--early-return"))
    assert (run.returncode, run.stderr) == (0, ""), run.stdout[-2000:]
    lines = [line.split() for line in run.stdout.splitlines()]
    for f, reference in enumerate(expected):
        for k in range(2):
            assert run.values(f, k).tolist() == reference.rows, (f, k)
            early = [float.fromhex(p[3]) for p in lines
                     if p[0] == "EARLY" and p[1:3] == [str(f), str(k)]]
            assert early == reference.early
            events = [(float.fromhex(p[3]), None if p[4] == "-" else float.fromhex(p[4]))
                      for p in lines if p[0] == "EVENT" and p[1:3] == [str(f), str(k)]]
            assert events == reference.events
    assert len(expected[0].early) == 5 and len(expected[1].early) >= 40
