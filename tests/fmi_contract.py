"""Shared by the FMI contract tests: every project FMU with a step it accepts and inputs
to drive it, and an instance of either twin (FMI 2.0, `build/fmus/NAME.fmu`, or FMI 3.0,
`build/fmus/fmi3/NAME.fmu`: `standard`) whose calls return FMI statuses instead of raising
(`status_of`). The contract tests name the calls the standards share by FMPy's names
(doStep, enterInitializationMode, ...) and the others by a verb of their own (`CALLS`:
get_real is fmi2GetReal or fmi3GetFloat64)."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import pytest
from conftest import FMU_DIR, current_bridge, fmu_path
from fmpy import extract
from fmpy.fmi1 import FMICallException

from cosim.fmi.build import FMI3_FOLDER
from cosim.master import FmuInstance

OK, WARNING, DISCARD, ERROR, FATAL = range(5)


@dataclass(frozen=True)
class Case:
    step: float  # a communication step the FMU accepts
    inputs: dict[str, float]  # values that make its outputs move


CASES = {
    "TetherSpacecraft": Case(0.5, {"torque_1": 1e-3, "torque_3": -2e-3}),
    "RfSensor": Case(0.02, {"attitude": 1e-4, "drive_angle": -2e-4, "tip_rotation": 1e-5,
                            "tip_displacement": 1e-4}),
    "PointingElectronics": Case(0.02, {"measured_error": 1e-5}),
    "PointingMechanism": Case(0.02, {"drive_command": 1e-3, "tip_angular_acceleration": 0.01}),
    "BoomMode": Case(0.02, {"drive_torque": 0.01, "attitude_acceleration": 1e-4}),
    "AttitudeControl": Case(0.1, {"att_roll": 1e-3, "att_pitch": -2e-3, "rate_yaw": -1e-5}),
    "AttitudeRamp": Case(0.02, {}),
}
NAMES = list(CASES)
STANDARDS = ("fmi2", "fmi3")
# the calls whose names differ: the harness's verb -> FMPy's FMU2Slave and FMU3Slave method
CALLS = {
    "get_real": ("getReal", "getFloat64"), "set_real": ("setReal", "setFloat64"),
    "get_integer": ("getInteger", "getInt32"), "set_integer": ("setInteger", "setInt32"),
    "get_boolean": ("getBoolean", "getBoolean"), "set_boolean": ("setBoolean", "setBoolean"),
    "get_state": ("getFMUstate", "getFMUState"), "set_state": ("setFMUstate", "setFMUState"),
    "free_state": ("freeFMUstate", "freeFMUState"),
    "serialize": ("serializeFMUstate", "serializeFMUState"),
    "deserialize": ("deSerializeFMUstate", "deserializeFMUState"),
}
# the model description's type of a variable -> the kind the tests and the master call it
KIND = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean",
        "Float64": "Real", "Int32": "Integer"}


def status_of(slave, method: str, *args) -> int:
    """FMPy's call `method` on `slave` (an FMU2Slave or FMU3Slave), as its FMI status."""
    try:
        getattr(slave, method)(*args)
    except FMICallException as error:
        return error.status
    return OK


def fmpy_method(call: str, standard: str) -> str:
    """FMPy's method for a verb of `CALLS`, or `call` itself (a name both share)."""
    return CALLS[call][standard == "fmi3"] if call in CALLS else call


def path_of(name: str, standard: str = "fmi2") -> Path:
    """The FMU of that standard: the FMI 2 twin or the FMI 3 one beside it."""
    if standard == "fmi2":
        return fmu_path(name)
    path = FMU_DIR / FMI3_FOLDER / f"{name}.fmu"
    if not path.exists():
        pytest.fail(f"{path} is missing: run `make fmus` (make test does)")
    return path


@functools.cache
def unzipped(name: str, bridge: str, standard: str = "fmi2") -> Path:
    """The FMU extracted once per test session, bridge and standard (instances are many,
    extraction is slow; the shim in a folder keeps the bridge it first loaded)."""
    return Path(extract(str(path_of(name, standard))))


class Instance(FmuInstance):
    """An FmuInstance of either standard whose FMI calls return the status (0 OK ... 4
    fatal): fmi2OK ... fmi2Fatal or fmi3OK ... fmi3Fatal, the same numbers."""

    def __init__(self, name: str, instance_name: str, standard: str = "fmi2"):
        # the contract without Event Mode (eventModeUsed false): what a plain importer
        # asks for; the Event Mode calls are tests/test_fmi3.py's
        super().__init__(path_of(name, standard), instance_name,
                         unzipped=unzipped(name, current_bridge(), standard),
                         event_mode=False)
        self.model, self.standard = name, standard
        assert self.version == int(standard[-1]), f"{self.path} is FMI {self.version}"
        self.outputs = [v for v in self.variables.values() if v.causality == "output"]
        self.reals = [v.valueReference for v in self.outputs if v.type == "Real"]

    def call(self, call: str, *args) -> int:
        return status_of(self.slave, fmpy_method(call, self.standard), *args)

    def do(self, call: str, *args):
        """The call's result; an FMICallException if it fails."""
        return getattr(self.slave, fmpy_method(call, self.standard))(*args)

    def enter(self, start: float = 0.0, stop: float | None = None) -> int:
        """Into Initialization Mode with the experiment's times: fmi2SetupExperiment then
        fmi2EnterInitializationMode, or fmi3EnterInitializationMode(tolerance, start,
        stop) (FMI 3.0 has no setupExperiment). The first status that is not OK."""
        if self.standard == "fmi3":
            return self.call("enterInitializationMode", None, start, stop)
        return self.call("setupExperiment", None, start, stop) or self.call(
            "enterInitializationMode")

    def setup(self, start: float = 0.0) -> None:
        assert self.enter(start) == OK
        assert self.call("exitInitializationMode") == OK

    def step_on(self, t: float, h: float) -> None:
        """A step it must take. fmi3DoStep also says how the step ended: no event to handle
        (no eventModeUsed), no request to terminate, no early return (not allowed unless
        asked for: FmuInstance's default), lastSuccessfulTime t + h."""
        if self.standard == "fmi3":
            assert self.do("doStep", t, h) == (False, False, False, t + h)
        else:
            assert self.call("doStep", t, h) == OK

    def real_outputs(self) -> tuple[int, list[float] | None]:
        try:
            return OK, self.do("get_real", self.reals)
        except FMICallException as error:
            return error.status, None

    def errors_since(self, seen: int) -> list[str]:
        return [m.message for m in self.log[seen:] if m.status in ("error", "fatal")]
