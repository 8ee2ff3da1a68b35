"""One FMU instance on FMPy's FMU2Slave, addressed by variable name, with its log kept.

The master knows FMI, not physics: this is where names become value references and FMI
statuses become exceptions that say which instance and which call failed.
"""

from __future__ import annotations

import functools
import shutil
from ctypes import byref
from dataclasses import dataclass, field
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.model_description import ModelDescription, ScalarVariable

STATUS_NAMES = ["ok", "warning", "discard", "error", "fatal", "pending"]


@dataclass
class LogMessage:
    instance: str
    status: str
    category: str
    message: str


@functools.cache
def model_description(path: str) -> ModelDescription:
    return read_model_description(path)


@dataclass
class FmuInstance:
    """An instantiated FMU. `log` collects everything the FMU said."""

    path: Path
    name: str
    log: list[LogMessage] = field(default_factory=list)

    def __post_init__(self):
        self.path = Path(self.path)
        if not self.path.is_file():
            raise FileNotFoundError(f"FMU not found: {self.path}")
        self.description = model_description(str(self.path))
        self.variables: dict[str, ScalarVariable] = {
            v.name: v for v in self.description.modelVariables}
        self._unzipped = extract(str(self.path))
        self.slave = FMU2Slave(guid=self.description.guid, unzipDirectory=self._unzipped,
                               modelIdentifier=self.description.coSimulation.modelIdentifier,
                               instanceName=self.name)
        self._callbacks = self._make_callbacks()
        self.slave.instantiate(callbacks=self._callbacks, loggingOn=True)
        self._freed = False

    def _make_callbacks(self) -> fmi2CallbackFunctions:
        from fmpy import calloc, free
        from fmpy.logging import addLoggerProxy

        def logger(component, instance, status, category, message):
            self.log.append(LogMessage(instance.decode(), STATUS_NAMES[status],
                                       category.decode(), message.decode()))

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(callbacks))
        return callbacks

    # ---- values by name -----------------------------------------------------------------
    def variable(self, name: str) -> ScalarVariable:
        try:
            return self.variables[name]
        except KeyError:
            raise KeyError(f"{self.name}: no variable '{name}' in "
                           f"{self.description.modelName}") from None

    def refs(self, names) -> list[int]:
        return [self.variable(n).valueReference for n in names]

    def set(self, values: dict[str, float]) -> None:
        by_type: dict[str, tuple[list[int], list]] = {}
        for name, value in values.items():
            v = self.variable(name)
            refs, vals = by_type.setdefault(v.type, ([], []))
            refs.append(v.valueReference)
            vals.append(value)
        for kind, (refs, vals) in by_type.items():
            if kind == "Real":
                self.slave.setReal(refs, [float(x) for x in vals])
            elif kind == "Integer":
                self.slave.setInteger(refs, [int(x) for x in vals])
            elif kind == "Boolean":
                self.slave.setBoolean(refs, [bool(x) for x in vals])
            else:
                raise TypeError(f"{self.name}: cannot set {kind} variables")

    def get(self, names) -> list[float]:
        out = []
        for name in names:
            v = self.variable(name)
            if v.type == "Real":
                out.append(self.slave.getReal([v.valueReference])[0])
            elif v.type == "Integer":
                out.append(float(self.slave.getInteger([v.valueReference])[0]))
            else:
                out.append(float(self.slave.getBoolean([v.valueReference])[0]))
        return out

    # ---- life cycle ---------------------------------------------------------------------
    def initialize(self, parameters: dict[str, float] | None = None, start_time: float = 0.0,
                   stop_time: float | None = None) -> None:
        self.slave.setupExperiment(startTime=start_time, stopTime=stop_time)
        if parameters:
            self.set(parameters)
        self.slave.enterInitializationMode()
        self.slave.exitInitializationMode()

    def step(self, time: float, step: float) -> None:
        self.slave.doStep(currentCommunicationPoint=time, communicationStepSize=step)

    def errors(self) -> list[str]:
        return [m.message for m in self.log if m.status in ("error", "fatal")]

    def free(self) -> None:
        if not self._freed:
            self._freed = True
            try:
                self.slave.terminate()
            finally:
                self.slave.freeInstance()
                shutil.rmtree(self._unzipped, ignore_errors=True)

    def __enter__(self) -> FmuInstance:
        return self

    def __exit__(self, *exc) -> None:
        self.free()
