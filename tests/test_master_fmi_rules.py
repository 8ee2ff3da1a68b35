"""The master against the FMI 2.0 rules it must keep as an importer:
- after fmi2Error an instance is only freed (no fmi2Terminate); after fmi2Fatal only
  fmi2FreeInstance, for every instance of that FMU;
- noSetFMUStatePriorToCurrentPoint is false exactly when the master may restore a state
  from before the current communication point (iterative coupling);
- an output whose Unknown has no `dependencies` depends on every input (an empty
  attribute: on none);
- connected inputs are set in initialisation mode, so initial unknowns that depend on
  inputs are consistent in the first recorded row;
- the stop time's row is recorded whatever the output interval, and the metadata say how
  far the FMUs were stepped."""

from __future__ import annotations

import ctypes
import dataclasses
import textwrap
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import ORCHESTRATION, fmu_path
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from cosim.fmi.build import FmuSpec, build
from cosim.master import Connection, FmuInstance, Master, MasterSettings
from cosim.master.master import RunFailedError
from cosim.master.system import System, feedthrough_inputs

# An FMU whose initial output is computed from its input: y starts at u (as a state
# initialised from an input does), then holds. Its output has no direct feedthrough in step
# mode, but its InitialUnknown depends on u (the base class lists only the parameters).
FOLLOWER = textwrap.dedent('''
    from cosim.fmi.slave import INITIALIZATION, CosimSlave


    class FollowerCore:
        def __init__(self, y):
            self.y = y


    class Follower(CosimSlave):
        author = "cosim tests"
        description = "y starts at the input u, then holds"

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.u = 0.0
            self.input("u", lambda: self.u, lambda v: setattr(self, "u", v), None, "input")
            self.output("y", lambda: self.u if self.mode == INITIALIZATION
                        else self._core().y, None, "u at the start")

        def build_core(self):
            return FollowerCore(self.u)

        def advance(self, current_time, step_size):
            pass

        def to_xml(self, model_options=None):
            root = super().to_xml(model_options)
            index = {node.get("name"): str(k)
                     for k, node in enumerate(root.find("ModelVariables"), start=1)}
            for unknown in root.find("ModelStructure/InitialUnknowns"):
                if unknown.get("index") == index["y"]:
                    unknown.set("dependencies", index["u"])
                    unknown.set("dependenciesKind", "dependent")
            return root
''')


@pytest.fixture(scope="module")
def follower(tmp_path_factory) -> Path:
    scripts = tmp_path_factory.mktemp("scripts")
    (scripts / "follower.py").write_text(FOLLOWER)
    return build("Follower", tmp_path_factory.mktemp("fmus"), spec=FmuSpec("follower.py", ()),
                 script_dir=scripts)


def two_apes() -> System:
    """Two instances of one FMU, not connected, at their sample period of 0.02 s."""
    path = fmu_path("PointingElectronics")
    system = System({"a": FmuInstance(path, "a"), "b": FmuInstance(path, "b")}, [])
    system.initialize()
    return system


def boom_loop() -> System:
    """The pointing mechanism and the boom it shakes (a feedback loop), driven by a
    wobbling attitude."""
    instances = {name: FmuInstance(fmu_path(fmu), name) for name, fmu in (
        ("ramp", "AttitudeRamp"), ("apm", "PointingMechanism"), ("boom", "BoomMode"))}
    system = System(instances, [
        Connection("ramp", "attitude_acceleration", "boom", "attitude_acceleration"),
        Connection("apm", "drive_torque", "boom", "drive_torque"),
        Connection("boom", "tip_angular_acceleration", "apm", "tip_angular_acceleration")])
    system.initialize({"ramp": {"amplitude": 1e-3, "frequency": 0.5}})
    return system


def ramp(rate: float = 0.25) -> System:
    system = System({"ramp": FmuInstance(fmu_path("AttitudeRamp"), "ramp")}, [])
    system.initialize({"ramp": {"rate": rate}})
    return system


# ---- 1. no fmi2Terminate after fmi2Error, only fmi2FreeInstance after fmi2Fatal ---------
@pytest.fixture
def life_calls(monkeypatch) -> list[tuple[str, str]]:
    """(instance, FMI function) of every terminate and freeInstance, in order."""
    calls: list[tuple[str, str]] = []
    for method in ("terminate", "freeInstance"):
        original = getattr(FMU2Slave, method)

        def recorded(self, *args, _original=original, _method=method):
            calls.append((self.instanceName, _method))
            return _original(self, *args)
        monkeypatch.setattr(FMU2Slave, method, recorded)
    return calls


@pytest.mark.parametrize("native", [True, False], ids=["C", "Python"])
def test_an_instance_that_returned_fmi2error_is_freed_not_terminated(life_calls, native,
                                                                     crasher_fmu):
    """Two Crashers; a's doStep returns fmi2Error from t = 0.5 s on (value = fail_value).
    It is freed without fmi2Terminate; b, which never failed, is terminated, then freed.
    (Two APEs at a 0.03 s step failed here before the master landed on their announced
    samples.)"""
    system = System({"a": FmuInstance(crasher_fmu, "a"), "b": FmuInstance(crasher_fmu, "b")},
                    [])
    try:
        system.initialize({"a": {"value": -2.0}, "b": {"value": 1.0}})
        with pytest.raises(RunFailedError) as info:  # what ran is kept: a failed run
            Master(system, MasterSettings(0.1, native=native)).run(1.0, [("a", "y")])
        error = info.value.error
        assert isinstance(error, FMICallException) and error.status == 3
    finally:
        system.free()
    failed = error.instance
    assert failed == "a"
    sound = "b"
    assert (failed, "terminate") not in life_calls, life_calls
    assert (failed, "freeInstance") in life_calls
    assert life_calls.index((sound, "terminate")) < life_calls.index((sound, "freeInstance"))


def failing_do_step(inst: FmuInstance, status: int, after: int) -> None:
    """The instance's doStep (the Python loop's) returns `status` from its call `after` on,
    without calling the FMU."""
    real, count = inst.calls._do_step, [0]

    def do_step(component, t, h, flag):
        count[0] += 1
        return status if count[0] > after else real(component, t, h, flag)
    inst.calls._do_step = do_step


@pytest.mark.parametrize(("status", "terminated"), [(3, {"b"}), (4, set())],
                         ids=["error", "fatal"])
def test_after_fmi2fatal_only_free_instance(life_calls, status, terminated):
    """a's third doStep returns `status` (fmi2Error: b is still terminated; fmi2Fatal
    corrupts every instance of the FMU: both are only freed)."""
    system = two_apes()
    try:
        failing_do_step(system.instances["a"], status, after=2)
        with pytest.raises(RunFailedError) as info:
            Master(system, MasterSettings(0.02, native=False)).run(0.2, [("a", "drive_command")])
        assert info.value.metadata["failed"]["time"] == pytest.approx(0.04)
    finally:
        system.free()
    assert {name for name, call in life_calls if call == "terminate"} == terminated
    assert {name for name, call in life_calls if call == "freeInstance"} == {"a", "b"}


# ---- 2. noSetFMUStatePriorToCurrentPoint ------------------------------------------------
DO_STEP = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                           ctypes.c_int)


def spy_on_do_step(inst: FmuInstance, flags: list[int]):
    """Route the instance's fmi2DoStep (for the Python loop and the C executor alike)
    through a recorder of its last argument. Returns the callback: keep it alive."""
    table = inst.calls._table
    real = table["fmi2DoStep"]

    def do_step(component, t, h, flag):
        flags.append(flag)
        return real(component, t, h, flag)
    spy = DO_STEP(do_step)
    table["fmi2DoStep"] = inst.calls._do_step = spy
    return spy


@pytest.mark.parametrize(("settings", "flag"), [
    ({"algorithm": "jacobi"}, 1),
    ({"algorithm": "jacobi", "native": False}, 1),
    ({"algorithm": "gauss-seidel", "extrapolation": "linear", "substeps": {"apm": 2}}, 1),
    ({"algorithm": "gauss-seidel", "native": False, "substeps": {"boom": 3}}, 1),
    ({"iterative": True, "extrapolation": "linear"}, 0),
    ({"iterative": True, "substeps": {"apm": 2}}, 0),
], ids=["jacobi-C", "jacobi-Python", "seidel-multirate-C", "seidel-multirate-Python",
        "iterative", "iterative-substeps"])
def test_no_set_state_prior_to_current_point_is_true_only_without_rollback(
        settings, flag):
    """Explicit schemes never restore a state: true. Iterative coupling restores the states
    saved at the macro step's start, behind the current point after every step: false."""
    system = boom_loop()
    flags: list[int] = []
    try:
        spies = [spy_on_do_step(inst, flags) for inst in system.instances.values()]
        master = Master(system, MasterSettings(0.02, **settings))
        master.run(0.2, [("apm", "drive_angle")])
        assert master.settings.iterative or (master.executor is not None) == settings.get(
            "native", True)
    finally:
        system.free()
    assert len(flags) >= 30 and spies
    assert set(flags) == {flag}


# ---- 3. absent dependencies: direct feedthrough on every input -------------------------
MODEL = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Probe" guid="{{probe}}"
    variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Probe"/>
  <ModelVariables>
    <ScalarVariable name="u1" valueReference="1" causality="input" variability="continuous">
      <Real start="0"/></ScalarVariable>
    <ScalarVariable name="u2" valueReference="2" causality="input" variability="continuous">
      <Real start="0"/></ScalarVariable>
    <ScalarVariable name="k" valueReference="3" causality="parameter" variability="fixed"
        initial="exact"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="4" causality="output" variability="continuous">
      <Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>{structure}</ModelStructure>
</fmiModelDescription>
"""


@pytest.mark.parametrize(("structure", "through"), [
    ('<Outputs><Unknown index="4"/></Outputs>', {"u1", "u2"}),
    ("", {"u1", "u2"}),  # the output not listed at all: nothing is known of it
    ('<Outputs><Unknown index="4" dependencies="" dependenciesKind=""/></Outputs>', set()),
    ('<Outputs><Unknown index="4" dependencies="2 3" dependenciesKind="dependent fixed"/>'
     '</Outputs>', {"u2"}),
], ids=["absent", "not-listed", "empty", "listed"])
def test_absent_dependencies_mean_feedthrough_on_every_input(tmp_path, structure, through):
    """FMI 2.0: an Unknown without `dependencies` depends on all knowns; `dependencies=""`
    on none. An output missing from <Outputs> is treated as unknown, so as dependent on
    all inputs (the safe reading)."""
    path = tmp_path / "modelDescription.xml"
    path.write_text(MODEL.format(structure=structure))
    instance = SimpleNamespace(description=read_model_description(str(path), validate=False))
    assert feedthrough_inputs(instance) == through


# ---- 4. consistent initialisation ----------------------------------------------------
@pytest.mark.parametrize("native", [True, False], ids=["C", "Python"])
def test_initial_outputs_that_depend_on_inputs_are_consistent(follower, native):
    """f.y starts at its input u, fed by the ramp's rate, a parameter (0.25): the first
    row shows 0.25 (it showed 0.0, u's own start value: u was set only after
    exitInitializationMode, and y does not depend on u directly in step mode)."""
    instances = {"ramp": FmuInstance(fmu_path("AttitudeRamp"), "ramp"),
                 "f": FmuInstance(follower, "f")}
    system = System(instances, [Connection("ramp", "attitude_rate", "f", "u")])
    try:
        system.initialize({"ramp": {"rate": 0.25}})
        columns, _ = Master(system, MasterSettings(0.1, native=native)).run(
            0.3, [("f", "y"), ("f", "u")])
    finally:
        system.free()
    assert columns["f.u"][0] == 0.25
    assert np.all(columns["f.y"] == 0.25)  # then it holds


# ---- 5. the stop time's row, and the time simulated ----------------------------------
@pytest.mark.parametrize("native", [True, False], ids=["C", "Python"])
def test_the_stop_time_is_recorded_whatever_the_output_interval(native):
    """outputInterval 30 s over a 100 s run: rows at 0, 30, 60, 90 and 100 s, and the
    metadata say 100 s were reached (they said 90 s, the FMUs having been stepped to 100)."""
    system = ramp(0.25)
    try:
        columns, meta = Master(system, MasterSettings(10.0, native=native)).run(
            100.0, [("ramp", "attitude")], 30.0)
    finally:
        system.free()
    assert columns["time"].tolist() == [0.0, 30.0, 60.0, 90.0, 100.0]
    assert columns["ramp.attitude"].tolist() == [0.0, 7.5, 15.0, 22.5, 25.0]
    assert meta["reached_time"] == 100.0


def test_an_interrupted_run_reports_the_time_its_fmus_reached():
    system = ramp()
    try:
        columns, meta = Master(system, MasterSettings(10.0)).run(
            100.0, [("ramp", "attitude")], 30.0, progress=lambda t: t < 50.0)
    finally:
        system.free()
    assert meta["interrupted"] is True
    assert columns["time"].tolist() == [0.0, 30.0]
    assert meta["reached_time"] == 50.0  # stepped to 50 s, last recorded at 30 s


def test_the_scenario_runner_records_the_stop_time(tmp_path):
    """The deployment scenario (steps of 0.5 s), recorded every 1.5 s over 5 s."""
    from cosim.scenarios import runner
    from cosim.ssp import read_ssd

    scenario = dataclasses.replace(read_ssd(ORCHESTRATION / "deployment.ssd"),
                                   output_interval=1.5)
    columns, meta = runner.run(scenario, stop_time=5.0)
    assert columns["time"].tolist() == [0.0, 1.5, 3.0, 4.5, 5.0]
    assert meta["reached_time"] == 5.0
    assert meta["stop_time"] == 5.0


def test_cosim_run_initialises_connected_inputs_in_initialisation_mode(follower, tmp_path):
    """The scenario runner (`cosim run`, studies) initialises through System.initialize:
    its first row is consistent too (it initialised each instance on its own)."""
    from cosim.scenarios import runner
    from cosim.ssp import Component, Scenario

    scenario = Scenario(
        "follow", tmp_path / "follow.ssd",
        {"ramp": Component("ramp", fmu_path("AttitudeRamp"), {"rate": 0.25}, kinds={
            "rate": "Real"}),
         "f": Component("f", follower)},
        [("ramp", "attitude_rate", "f", "u")], 0.0, 0.3, 0.1,
        outputs=[("f", "y"), ("f", "u")])
    columns, _ = runner.run(scenario)
    assert columns["f.u"][0] == 0.25
    assert np.all(columns["f.y"] == 0.25)
