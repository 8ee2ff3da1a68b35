"""One FMU instance on FMPy's FMU2Slave, addressed by variable name, with its log kept.

The master knows FMI, not physics: this is where names become value references and FMI
statuses become exceptions that say which instance and which call failed.
"""

from __future__ import annotations

import ctypes
import functools
import shutil
import tempfile
from ctypes import byref
from dataclasses import dataclass, field
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2Boolean,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Integer,
    fmi2Real,
    fmi2ValueReference,
)
from fmpy.model_description import ModelDescription, ScalarVariable

from cosim.ssp import typed_value

STATUS_NAMES = ["ok", "warning", "discard", "error", "fatal", "pending"]
ERROR, FATAL = 3, 4  # fmi2Error, fmi2Fatal
C_TYPES = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean}


def explained(error: Exception, instances) -> Exception:
    """The FMI call error with what the failing FMU logged about it, naming the instance."""
    if not isinstance(error, FMICallException):
        return error
    for inst in instances:
        fresh = inst.log[inst._log_seen:]
        inst._log_seen = len(inst.log)
        messages = [m.message for m in fresh if m.status in ("error", "fatal")]
        if messages:
            return FmuCallError(inst.name, messages[-1], error)
    return error


class FmuCallError(FMICallException):
    """An FMI call failed; says which instance and what it logged."""

    def __init__(self, instance: str, message: str, cause: FMICallException):
        super().__init__(function=cause.function, status=cause.status)
        self.instance, self.message = instance, message

    def __str__(self) -> str:
        if self.message.startswith(f"{self.instance}: "):
            return self.message
        return f"{self.instance}: {self.message}"


class FMU2SlaveWithStatus(FMU2Slave):
    """FMU2Slave remembering the worst status any of its FMI calls returned (`worst`): FMI
    2.0 allows only getters, FMU-state calls, reset and freeInstance after fmi2Error, and
    only freeInstance after fmi2Fatal. FMPy's calls all go through `_call`; the raw calls
    (RawCalls, the C executor) report theirs with `failed`. (FMPy picks the FMI version
    of its functions by the class name's prefix: FMU2.)"""

    worst = 0

    def failed(self, status: int) -> None:
        self.worst = max(self.worst, status)

    def _call(self, fname: str, *args):
        try:
            return super()._call(fname, *args)
        except FMICallException as error:
            self.failed(error.status)
            raise


class RawCalls:
    """The hot FMI calls (doStep, get/set of Real, Integer, Boolean) straight through
    ctypes, with prepared arrays and the status check FMPy's wrapper makes. FMPy 0.3's
    per-call wrapper costs microseconds in Python; this uses its function table
    (`_functions`, pinned version), and the public methods where that table is missing."""

    KINDS = ("Real", "Integer", "Boolean")

    def __init__(self, slave: FMU2Slave):
        self.slave = slave
        table = getattr(slave, "_functions", None)
        names = ["fmi2DoStep"] + [f"fmi2{a}{k}" for a in ("Get", "Set") for k in self.KINDS]
        self.raw = table is not None and all(name in table for name in names)
        if self.raw:
            self._do_step = table["fmi2DoStep"]
            self._table = table

    def address(self, function: str) -> int:
        """Where the FMU's `function` (e.g. "fmi2DoStep") is, for a caller in C."""
        return ctypes.cast(self._table[function], ctypes.c_void_p).value

    def failed(self, status: int) -> None:
        """A raw call returned `status` (> fmi2Warning): the instance's state machine
        knows it."""
        if hasattr(self.slave, "failed"):
            self.slave.failed(status)

    def _check(self, name: str, status: int) -> None:
        if status > 1:
            self.failed(status)
            raise FMICallException(function=name, status=status)

    def do_step(self, t: float, h: float, no_set_prior: bool = True) -> None:
        """no_set_prior: fmi2DoStep's noSetFMUStatePriorToCurrentPoint, the promise that no
        state from before t + h will be set (false for a master that rolls back)."""
        if self.raw:
            self._check("fmi2DoStep", self._do_step(self.slave.component, t, h, no_set_prior))
        else:
            self.slave.doStep(t, h, noSetFMUStatePriorToCurrentPoint=no_set_prior)

    def getter(self, kind: str, refs: list[int]):
        """A function returning the current values of `refs` (of type `kind`) as a list."""
        if not self.raw:
            method = getattr(self.slave, f"get{kind}")
            return lambda: method(refs)
        vr = (fmi2ValueReference * len(refs))(*refs)
        values = (C_TYPES[kind] * len(refs))()
        n, component, call, name = len(refs), self.slave.component, self._table[
            f"fmi2Get{kind}"], f"fmi2Get{kind}"

        def get():
            self._check(name, call(component, vr, n, values))
            return values[:]
        return get

    def setter(self, kind: str, refs: list[int]):
        """A function setting `refs` (of type `kind`) to a sequence of values."""
        convert = float if kind == "Real" else int
        if not self.raw:
            method = getattr(self.slave, f"set{kind}")
            if kind == "Boolean":
                return lambda values: method(refs, [bool(v) for v in values])
            return lambda values: method(refs, [convert(v) for v in values])
        vr = (fmi2ValueReference * len(refs))(*refs)
        n, component, call, name = len(refs), self.slave.component, self._table[
            f"fmi2Set{kind}"], f"fmi2Set{kind}"
        buffer_type = C_TYPES[kind] * n

        if kind == "Real":
            def put(values):
                self._check(name, call(component, vr, n, buffer_type(*values)))
        else:
            def put(values):
                self._check(name, call(component, vr, n,
                                       buffer_type(*[convert(v) for v in values])))
        return put


class InstantiationError(ValueError):
    """The FMU refused fmi2Instantiate; the message holds the reason it logged."""


@dataclass
class LogMessage:
    instance: str
    status: str
    category: str
    message: str


# FMPy's native logger proxy (which formats the variadic message) keeps one logger for the
# whole process: the last one registered would receive every instance's messages. So all
# instances share one logger, which files each message under the instance that sent it.
# The proxy holds a raw pointer to that logger's ctypes thunk, and FMUs hold one to the
# callbacks struct: both are made immortal (one reference leaked), or interpreter
# teardown frees them first and corrupts the heap (seen: 1 exit in 10 aborted).
_LOGS: dict[str, list[LogMessage]] = {}


@functools.cache
def _shared_callbacks() -> fmi2CallbackFunctions:
    from fmpy import calloc, free
    from fmpy.logging import addLoggerProxy

    def logger(component, instance, status, category, message):
        name = instance.decode()
        _LOGS.setdefault(name, []).append(LogMessage(name, STATUS_NAMES[status],
                                                     category.decode(), message.decode()))

    callbacks = fmi2CallbackFunctions()
    thunk = fmi2CallbackLoggerTYPE(logger)
    for keep in (thunk, callbacks):
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(keep))
    callbacks.logger = thunk
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(byref(callbacks))
    return callbacks


@functools.cache
def model_description(path: str) -> ModelDescription:
    return read_model_description(path)


@dataclass
class FmuInstance:
    """An instantiated FMU. `log` collects everything the FMU said. Given `unzipped` (the
    FMU extracted already, e.g. once for many instances), it uses that folder and leaves
    it; otherwise it extracts the FMU itself and deletes the copy when freed."""

    path: Path
    name: str
    log: list[LogMessage] = field(default_factory=list)
    unzipped: Path | None = None

    def __post_init__(self):
        self.path = Path(self.path)
        if not self.path.is_file():
            raise FileNotFoundError(f"FMU not found: {self.path}")
        self.description = model_description(str(self.path))
        self.variables: dict[str, ScalarVariable] = {
            v.name: v for v in self.description.modelVariables}
        self._owns_unzipped = self.unzipped is None
        self._unzipped = (tempfile.mkdtemp() if self._owns_unzipped else str(self.unzipped))
        self.slave = None
        try:  # any failure from here on (an extraction cut short, a library that does
            # not load, an instantiation refused) removes what this extracted
            if self._owns_unzipped:
                extract(str(self.path), unzipdir=self._unzipped)
            self.slave = FMU2SlaveWithStatus(
                guid=self.description.guid, unzipDirectory=self._unzipped,
                modelIdentifier=self.description.coSimulation.modelIdentifier,
                instanceName=self.name)
            self._callbacks = self._make_callbacks()
            try:
                self.slave.instantiate(callbacks=self._callbacks, loggingOn=True)
            except Exception as error:  # FMPy's "Failed to instantiate model": say why
                said = "; ".join(m.message for m in self.log if m.status in ("error", "fatal"))
                raise InstantiationError(f"{self.name}: {self.path.name} refused to "
                                         f"instantiate: {said or error}") from None
        except BaseException:
            self._abandon()
            raise
        self.calls = RawCalls(self.slave)
        self._initialized = False  # FMI allows terminate only in step mode
        self._freed = False
        self._log_seen = 0

    def _abandon(self) -> None:
        """After a failed construction: the extracted copy removed (a loaded library stays
        loaded, as free() leaves it). The log stays registered under the instance's name:
        it says why, and the next instance of that name replaces it."""
        if self._owns_unzipped:
            shutil.rmtree(self._unzipped, ignore_errors=True)

    def _make_callbacks(self) -> fmi2CallbackFunctions:
        _LOGS[self.name] = self.log
        return _shared_callbacks()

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
        try:
            self._set(values)
        except Exception as error:
            raise explained(error, [self]) from None

    def _set(self, values: dict[str, float]) -> None:
        by_type: dict[str, tuple[list[int], list]] = {}
        for name, value in values.items():
            v = self.variable(name)
            refs, vals = by_type.setdefault(v.type, ([], []))
            refs.append(v.valueReference)
            # Integers and Booleans exactly, or ValueError: ctypes would truncate 1.99 and
            # wrap 2^32 + 1. A Real goes as it is: the FMU refuses a non-finite one itself.
            vals.append(float(value) if v.type == "Real"
                        else typed_value(v.type, value, f"{self.name}.{name}"))
        for kind, (refs, vals) in by_type.items():
            getattr(self.slave, f"set{kind}")(refs, vals)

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
        """Initialise alone: its inputs keep their start values (a connected system sets
        them in initialisation mode: System.initialize)."""
        self.enter_initialization(parameters, start_time, stop_time)
        self.exit_initialization()

    def enter_initialization(self, parameters: dict[str, float] | None = None,
                             start_time: float = 0.0, stop_time: float | None = None) -> None:
        """Set up the experiment and the parameters, and enter initialisation mode, where
        inputs may be set and outputs read before exit_initialization."""
        try:
            self.slave.setupExperiment(startTime=start_time, stopTime=stop_time)
            if parameters:
                self._set(parameters)
            self.slave.enterInitializationMode()
        except Exception as error:
            raise explained(error, [self]) from None

    def exit_initialization(self) -> None:
        try:
            self.slave.exitInitializationMode()
            self._initialized = True
        except Exception as error:
            raise explained(error, [self]) from None

    def step(self, time: float, step: float, no_set_prior: bool = True) -> None:
        try:
            self.calls.do_step(time, step, no_set_prior)
        except Exception as error:
            raise explained(error, [self]) from None

    def errors(self) -> list[str]:
        return [m.message for m in self.log if m.status in ("error", "fatal")]

    @property
    def status(self) -> int:
        """The worst status an FMI call of this instance returned (0: fmi2OK)."""
        return self.slave.worst

    def free(self, terminate: bool = True) -> None:
        """Terminate and free. Not terminated (only freed): before initialisation ends,
        after fmi2Error or fmi2Fatal (FMI 2.0 forbids it then), or if `terminate` is
        False (another instance of the FMU returned fmi2Fatal). A failed terminate does
        not hide the error that led here."""
        if not self._freed:
            self._freed = True
            try:
                if terminate and self._initialized and self.status < ERROR:
                    self.slave.terminate()
            except Exception:
                pass
            finally:
                self.slave.freeInstance()
                if self._owns_unzipped:
                    shutil.rmtree(self._unzipped, ignore_errors=True)
                if _LOGS.get(self.name) is self.log:
                    del _LOGS[self.name]

    def __enter__(self) -> FmuInstance:
        return self

    def __exit__(self, *exc) -> None:
        self.free()
