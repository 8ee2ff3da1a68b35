"""Shared by the FMI contract tests: every project FMU with a step it accepts and inputs
to drive it, and an instance whose calls return FMI statuses instead of raising (for
either standard: `status_of`)."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

from conftest import current_bridge, fmu_path
from fmpy import extract
from fmpy.fmi1 import FMICallException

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


def status_of(slave, method: str, *args) -> int:
    """FMPy's call `method` on `slave` (an FMU2Slave or FMU3Slave), as its FMI status."""
    try:
        getattr(slave, method)(*args)
    except FMICallException as error:
        return error.status
    return OK


@functools.cache
def unzipped(name: str, bridge: str) -> Path:
    """The FMU extracted once per test session and bridge (instances are many, extraction is
    slow; the shim in a folder keeps the bridge it first loaded)."""
    return Path(extract(str(fmu_path(name))))


class Instance(FmuInstance):
    """An FmuInstance whose FMI calls return the status (0 OK ... 4 fatal)."""

    def __init__(self, name: str, instance_name: str):
        super().__init__(fmu_path(name), instance_name, unzipped=unzipped(name, current_bridge()))
        self.model = name
        md = self.description
        self.outputs = [v for v in md.modelVariables if v.causality == "output"]
        self.reals = [v.valueReference for v in self.outputs if v.type == "Real"]

    def call(self, method: str, *args) -> int:
        return status_of(self.slave, method, *args)

    def setup(self, start: float = 0.0) -> None:
        assert self.call("setupExperiment", None, start) == OK
        assert self.call("enterInitializationMode") == OK
        assert self.call("exitInitializationMode") == OK

    def real_outputs(self) -> tuple[int, list[float] | None]:
        try:
            return OK, self.slave.getReal(self.reals)
        except FMICallException as error:
            return error.status, None

    def errors_since(self, seen: int) -> list[str]:
        return [m.message for m in self.log[seen:] if m.status in ("error", "fatal")]
