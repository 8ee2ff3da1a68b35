"""One FMU instance on FMPy's FMU2Slave or FMU3Slave (by the model description's
fmiVersion), addressed by variable name, with its log kept.

The master knows FMI, not physics: this is where names become value references and FMI
statuses become exceptions that say which instance and which call failed. The master
speaks of the three types it carries as FMI 2.0 and SSP 1.0 name them (Real, Integer,
Boolean): an FMI 3 instance's Float64 and Int32 variables are Real and Integer there
(`kind`), and its calls are fmi3GetFloat64, fmi3GetInt32, ... (`FUNCTION_TYPES`).

FMI 3.0's early return (fmi3DoStep's earlyReturn, lastSuccessfulTime) is asked for at
instantiation when the FMU declares mightReturnEarlyFromDoStep and the caller allows it
(`early_return`); a step that returns early raises EarlyReturn, which the master turns
into a communication point for every instance (Master.advance_fixed).

FMI 3.0's Event Mode is used (eventModeUsed) on an FMI 3 FMU that declares hasEventMode
unless the caller says not to (`event_mode`): after a step that reports
eventHandlingNeeded (and after initialisation, which then ends in Event Mode) the
instance is settled before anything else is asked of it: fmi3EnterEventMode,
fmi3UpdateDiscreteStates until discreteStatesNeedUpdate is false, fmi3EnterStepMode
(RawCalls.handle_event; executor.c the same). An FMU asking there to terminate the
simulation raises TerminateSimulation, which ends the run cleanly (Master.run).
"""

from __future__ import annotations

import copy
import ctypes
import functools
import itertools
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
from fmpy.fmi3 import (
    FMU3Slave,
    fmi3Boolean,
    fmi3Float64,
    fmi3InstanceEnvironment,
    fmi3Int32,
    fmi3IntermediateUpdateCallback,
    fmi3LogMessageCallback,
    fmi3ValueReference,
)
from fmpy.model_description import ModelDescription, ScalarVariable

from cosim.ssp import typed_value

NEXT_EVENT = "next_event_time"  # the announced-events output (docs/fmi-contract.md)

STATUS_NAMES = ["ok", "warning", "discard", "error", "fatal", "pending"]
ERROR, FATAL = 3, 4  # fmi2Error, fmi2Fatal (fmi3Error, fmi3Fatal alike)
# per FMI major version: the C type of each kind's values, and the type in its functions'
# names (fmi2GetReal, fmi3GetFloat64)
C_TYPES = {2: {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean},
           3: {"Real": fmi3Float64, "Integer": fmi3Int32, "Boolean": fmi3Boolean}}
FUNCTION_TYPES = {2: {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean"},
                  3: {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}}
KINDS_OF_FMI3 = {"Float64": "Real", "Int32": "Integer"}  # Boolean is Boolean


def kind(variable) -> str:
    """The variable's type as this master and SSP 1.0 name it (Real, Integer, Boolean):
    FMI 3.0's Float64 and Int32 are FMI 2.0's Real and Integer; other FMI 3 types keep
    their names (and are refused where set or connected)."""
    return KINDS_OF_FMI3.get(variable.type, variable.type)


def fmi_version(description: ModelDescription) -> int:
    return 3 if description.fmiVersion.startswith("3") else 2


def function_name(version: int, verb: str, kind_name: str) -> str:
    """The FMI function that gets or sets (verb) values of a kind: fmi2GetReal, ..."""
    return f"fmi{version}{verb}{FUNCTION_TYPES[version][kind_name]}"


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


class _StatusMemory:
    """A slave remembering the worst status any of its FMI calls returned (`worst`): FMI
    2.0 allows only getters, FMU-state calls, reset and freeInstance after fmi2Error, and
    only freeInstance after fmi2Fatal (FMI 3.0 the same after fmi3Error, fmi3Fatal).
    FMPy's calls all go through `_call`; the raw calls (RawCalls, the C executor) report
    theirs with `failed`."""

    worst = 0

    def failed(self, status: int) -> None:
        self.worst = max(self.worst, status)

    def _call(self, fname: str, *args):
        try:
            return super()._call(fname, *args)
        except FMICallException as error:
            self.failed(error.status)
            raise


class FMU2SlaveWithStatus(_StatusMemory, FMU2Slave):
    """FMU2Slave with its worst status. (FMPy picks the FMI version of its functions by
    the class name's prefix: FMU2.)"""


class EarlyReturn(Exception):  # noqa: N818 (not an error: a step that ended early)
    """An FMI 3 doStep returned early (earlyReturn) at `time` (lastSuccessfulTime), inside
    the step asked for: the instance is there, the others are not."""

    def __init__(self, instance: str, time: float):
        super().__init__(f"{instance} returned early from fmi3DoStep at t = {time!r} s")
        self.instance, self.time = instance, time


class TerminateSimulation(Exception):  # noqa: N818 (not an error: the FMU's request)
    """An FMI 3 instance asked to end the simulation (terminateSimulation from
    fmi3UpdateDiscreteStates, or from a doStep it took) at `time`."""

    def __init__(self, instance: str, time: float, function: str):
        super().__init__(f"{instance} asked to terminate the simulation at t = {time!r} s "
                         f"({function} returned terminateSimulation)")
        self.instance, self.time, self.function = instance, time, function


# fmi3UpdateDiscreteStates calls at one event before the master gives up on the FMU
MAX_EVENT_ITERATIONS = 100
UNSETTLED = (f"fmi3UpdateDiscreteStates (discrete states still changing after "
             f"{MAX_EVENT_ITERATIONS} calls)")


class FMU3SlaveWithStatus(_StatusMemory, FMU3Slave):
    """FMU3Slave with its worst status, its log filed under the instance's name (through
    the instance environment: FMI 3.0's logMessage gets no instance name), and the FMI 2
    spelling of the FMU-state calls the master makes of any instance (getFMUstate,
    setFMUstate, freeFMUstate). (FMU3: FMPy's prefix for fmi3 functions.)"""

    def instantiate_with(self, environment: int, logging_on: bool, early_return: bool,
                         event_mode: bool = False) -> None:
        """fmi3InstantiateCoSimulation (eventModeUsed: `event_mode`), with the shared
        logger; the instance's messages carry `environment` (a key of _ENVIRONMENTS)."""
        self.logMessage = _shared_fmi3_logger()
        self.intermediateUpdate = fmi3IntermediateUpdateCallback()  # none: NULL
        resources = str(Path(self.unzipDirectory) / "resources") + "/"
        self.component = self.fmi3InstantiateCoSimulation(
            self.instanceName.encode(), self.guid.encode(), resources.encode(),
            fmi3Boolean(False), fmi3Boolean(logging_on), fmi3Boolean(event_mode),
            fmi3Boolean(early_return), (fmi3ValueReference * 0)(), 0,
            fmi3InstanceEnvironment(environment), self.logMessage, self.intermediateUpdate)
        if not self.component:
            raise RuntimeError("fmi3InstantiateCoSimulation returned NULL")

    def getFMUstate(self):  # FMI 2.0's spelling, as the master calls it
        return self.getFMUState()

    def setFMUstate(self, state) -> None:
        self.setFMUState(state)

    def freeFMUstate(self, state) -> None:
        self.freeFMUState(state)


class RawCalls:
    """The hot FMI calls (doStep, get/set of Real, Integer, Boolean) straight through
    ctypes, with prepared arrays and the status check FMPy's wrapper makes. FMPy 0.3's
    per-call wrapper costs microseconds in Python; this uses its function table
    (`_functions`, pinned version), and the public methods where that table is missing.
    `version`: the FMI major version (2 or 3), whose functions these are. `name`: the
    instance's, for EarlyReturn; `returns_early`: earlyReturnAllowed was given (FMI 3);
    `event_mode`: eventModeUsed was (FMI 3): a step reporting eventHandlingNeeded is
    followed by Event Mode (handle_event). `entered`: the fmi3EnterEventMode calls made
    here; `next_event`: the last fmi3UpdateDiscreteStates' nextEventTime (None: not
    defined)."""

    KINDS = ("Real", "Integer", "Boolean")

    def __init__(self, slave, version: int = 2, name: str = "",
                 returns_early: bool = False, event_mode: bool = False):
        self.slave, self.version, self.name = slave, version, name
        self.returns_early, self.event_mode = returns_early, event_mode
        self.entered, self.next_event = 0, None
        self.c_types = C_TYPES[version]
        table = getattr(slave, "_functions", None)
        self.do_step_name = f"fmi{version}DoStep"
        names = [self.do_step_name] + [function_name(version, a, k)
                                       for a in ("Get", "Set") for k in self.KINDS]
        self.raw = table is not None and all(name in table for name in names)
        if self.raw:
            self._do_step = table[self.do_step_name]
            self._table = table
        # fmi3DoStep's outputs: eventHandlingNeeded, terminateSimulation, earlyReturn,
        # lastSuccessfulTime
        self._outputs = (fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64())
        self._output_refs = tuple(byref(x) for x in self._outputs)

    def address(self, function: str) -> int:
        """Where the FMU's `function` (e.g. "fmi2DoStep") is, for a caller in C."""
        return ctypes.cast(self._table[function], ctypes.c_void_p).value

    def function(self, verb: str, kind_name: str) -> str:
        return function_name(self.version, verb, kind_name)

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
        """no_set_prior: doStep's noSetFMUStatePriorToCurrentPoint, the promise that no
        state from before t + h will be set (false for a master that rolls back). An FMI 3
        step that returns early (allowed only with returns_early) raises EarlyReturn."""
        if self.version == 2:
            if self.raw:
                self._check("fmi2DoStep", self._do_step(self.slave.component, t, h,
                                                        no_set_prior))
            else:
                self.slave.doStep(t, h, noSetFMUStatePriorToCurrentPoint=no_set_prior)
            return
        if self.raw:
            self._check("fmi3DoStep", self._do_step(self.slave.component, t, h,
                                                    bool(no_set_prior), *self._output_refs))
            event, terminate, early, last = (x.value for x in self._outputs)
        else:
            event, terminate, early, last = self.slave.doStep(
                t, h, noSetFMUStatePriorToCurrentPoint=no_set_prior)
        # earlyReturn with lastSuccessfulTime at the step's end is a whole step
        if early and self.returns_early and last < t + h:
            if not last > t:
                raise FMICallException(function="fmi3DoStep (returned early at "
                                       f"{last!r} s, not after the step's start {t!r} s)",
                                       status=ERROR)
            # no Event Mode here: the master restores every instance to the step's start
            # and steps to `last` again, which step ends on the event and settles it
            raise EarlyReturn(self.name, last)
        if terminate:
            raise TerminateSimulation(self.name, last, "fmi3DoStep")
        if event and self.event_mode:
            self.handle_event(last)

    def handle_event(self, time: float) -> None:
        """Event Mode at `time` (a step ended there with eventHandlingNeeded):
        fmi3EnterEventMode, then the discrete states settled, then fmi3EnterStepMode."""
        self.entered += 1
        self.slave.enterEventMode()
        self.settle(time)

    def settle(self, time: float) -> None:
        """In Event Mode (after fmi3EnterEventMode, or fmi3ExitInitializationMode with
        eventModeUsed): fmi3UpdateDiscreteStates until discreteStatesNeedUpdate is false,
        then fmi3EnterStepMode. TerminateSimulation if the FMU asks for it (the instance
        stays in Event Mode, where fmi3Terminate is allowed)."""
        for _ in range(MAX_EVENT_ITERATIONS):
            again, terminate, _, _, defined, next_time = self.slave.updateDiscreteStates()
            self.next_event = next_time if defined else None
            if terminate:
                raise TerminateSimulation(self.name, time, "fmi3UpdateDiscreteStates")
            if not again:
                break
        else:  # the master gives up on the instance as on an fmi3Error (executor.c too)
            self.failed(ERROR)
            raise FMICallException(function=UNSETTLED, status=ERROR)
        self.slave.enterStepMode()

    def getter(self, kind_name: str, refs: list[int]):
        """A function returning the current values of `refs` (of type `kind_name`) as a
        list (Booleans as 0 and 1, whichever standard)."""
        name = self.function("Get", kind_name)
        if not self.raw:
            method = getattr(self.slave, "get" + name[len("fmi2Get"):])
            if kind_name == "Boolean":
                return lambda: [int(v) for v in method(refs)]
            return lambda: method(refs)
        vr = (fmi2ValueReference * len(refs))(*refs)
        values = (self.c_types[kind_name] * len(refs))()
        n, component, call = len(refs), self.slave.component, self._table[name]
        if self.version == 2:
            def get():
                self._check(name, call(component, vr, n, values))
                return values[:]
        elif kind_name == "Boolean":
            def get():
                self._check(name, call(component, vr, n, values, n))
                return [int(v) for v in values]
        else:
            def get():
                self._check(name, call(component, vr, n, values, n))
                return values[:]
        return get

    def setter(self, kind_name: str, refs: list[int]):
        """A function setting `refs` (of type `kind_name`) to a sequence of values."""
        convert = float if kind_name == "Real" else int
        name = self.function("Set", kind_name)
        if not self.raw:
            method = getattr(self.slave, "set" + name[len("fmi2Set"):])
            if kind_name == "Boolean":
                return lambda values: method(refs, [bool(v) for v in values])
            return lambda values: method(refs, [convert(v) for v in values])
        vr = (fmi2ValueReference * len(refs))(*refs)
        n, component, call = len(refs), self.slave.component, self._table[name]
        buffer_type = self.c_types[kind_name] * n
        extra = (n,) if self.version == 3 else ()  # FMI 3.0: nValues after the values

        if kind_name == "Real":
            def put(values):
                self._check(name, call(component, vr, n, buffer_type(*values), *extra))
        else:
            def put(values):
                self._check(name, call(component, vr, n,
                                       buffer_type(*[convert(v) for v in values]), *extra))
        return put


class InstantiationError(ValueError):
    """The FMU refused to instantiate; the message holds the reason it logged."""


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


# FMI 3.0's logMessage gets the instance environment, not the instance's name, and a
# plain message (no format): one logger, immortal as the FMI 2 one, files each message
# under the name its environment (a number given at instantiation) stands for.
_ENVIRONMENTS: dict[int, str] = {}
_NEXT_ENVIRONMENT = itertools.count(1)


@functools.cache
def _shared_fmi3_logger():
    def logger(environment, status, category, message):
        name = _ENVIRONMENTS.get(environment or 0, "?")
        _LOGS.setdefault(name, []).append(LogMessage(
            name, STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else str(status),
            (category or b"").decode(errors="replace"),
            (message or b"").decode(errors="replace")))

    thunk = fmi3LogMessageCallback(logger)
    ctypes.pythonapi.Py_IncRef(ctypes.py_object(thunk))
    return thunk


@functools.cache
def model_description(path: str) -> ModelDescription:
    return read_model_description(path)


def _renamed_type(variable: ScalarVariable) -> ScalarVariable:
    """A copy of an FMI 3 variable with its type as the master names it (`kind`); FMPy's
    cached description keeps its own."""
    out = copy.copy(variable)
    out.type = kind(variable)
    return out


@dataclass
class FmuInstance:
    """An instantiated FMU, FMI 2.0 or 3.0 co-simulation (`version`, from its model
    description). `log` collects everything the FMU said. Given `unzipped` (the FMU
    extracted already, e.g. once for many instances), it uses that folder and leaves it;
    otherwise it extracts the FMU itself and deletes the copy when freed. `event_mode`:
    whether an FMI 3 FMU that declares hasEventMode is instantiated with eventModeUsed
    (`uses_event_mode`; default yes, as FMI 3.0 co-simulation intends: the face's Event
    Mode changes no number). `early_return`:
    whether an FMI 3 FMU that declares mightReturnEarlyFromDoStep is instantiated with
    earlyReturnAllowed (`returns_early`). True: it is; False (a master that cannot take
    an early return: step control): it is not, and steps as its FMI 2 twin would; None
    (the default): only if it does not announce its events (a `next_event_time` output,
    which the master reads and lands on: its steps then end on the FMU's events already,
    and being ready for an early return would cost a saved state of every instance per
    step for nothing)."""

    path: Path
    name: str
    log: list[LogMessage] = field(default_factory=list)
    unzipped: Path | None = None
    early_return: bool | None = None
    event_mode: bool = True

    def __post_init__(self):
        self.path = Path(self.path)
        if not self.path.is_file():
            raise FileNotFoundError(f"FMU not found: {self.path}")
        self.description = model_description(str(self.path))
        self.version = fmi_version(self.description)
        # an FMI 3 array (the twins' vector outputs) repeats scalars the master has: the
        # master connects, sets and records scalars only (docs/fmi3.md, "Arrays")
        self.variables: dict[str, ScalarVariable] = {
            v.name: v for v in self.description.modelVariables if not v.dimensions}
        if self.version == 3:  # Float64 and Int32 as the master names them (`kind`)
            self.variables = {name: _renamed_type(v) for name, v in self.variables.items()}
        cs = self.description.coSimulation
        if cs is None:
            raise ValueError(f"{self.name}: {self.path.name} is not a co-simulation FMU")
        announced = self.variables.get(NEXT_EVENT)
        wanted = (self.early_return if self.early_return is not None else
                  announced is None or announced.causality != "output")
        self.returns_early = bool(self.version == 3 and wanted
                                  and cs.mightReturnEarlyFromDoStep)
        self.uses_event_mode = bool(self.version == 3 and self.event_mode
                                    and cs.hasEventMode)
        self._owns_unzipped = self.unzipped is None
        self._unzipped = (tempfile.mkdtemp() if self._owns_unzipped else str(self.unzipped))
        self.slave = None
        try:  # any failure from here on (an extraction cut short, a library that does
            # not load, an instantiation refused) removes what this extracted
            if self._owns_unzipped:
                extract(str(self.path), unzipdir=self._unzipped)
            slave_type = FMU3SlaveWithStatus if self.version == 3 else FMU2SlaveWithStatus
            self.slave = slave_type(
                guid=self.description.guid, unzipDirectory=self._unzipped,
                modelIdentifier=cs.modelIdentifier, instanceName=self.name)
            _LOGS[self.name] = self.log
            try:
                if self.version == 3:
                    environment = next(_NEXT_ENVIRONMENT)
                    _ENVIRONMENTS[environment] = self.name
                    self.slave.instantiate_with(environment, True, self.returns_early,
                                                self.uses_event_mode)
                else:
                    self._callbacks = _shared_callbacks()
                    self.slave.instantiate(callbacks=self._callbacks, loggingOn=True)
            except Exception as error:  # FMPy's "Failed to instantiate model": say why
                said = "; ".join(m.message for m in self.log if m.status in ("error", "fatal"))
                raise InstantiationError(f"{self.name}: {self.path.name} refused to "
                                         f"instantiate: {said or error}") from None
        except BaseException:
            self._abandon()
            raise
        self.calls = RawCalls(self.slave, self.version, self.name, self.returns_early,
                              self.uses_event_mode)
        self._initialized = False  # FMI allows terminate only in step mode
        self._freed = False
        self._log_seen = 0

    def _abandon(self) -> None:
        """After a failed construction: the extracted copy removed (a loaded library stays
        loaded, as free() leaves it). The log stays registered under the instance's name:
        it says why, and the next instance of that name replaces it."""
        if self._owns_unzipped:
            shutil.rmtree(self._unzipped, ignore_errors=True)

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
                        else typed_value(v.type, value, f"{self.name}.{name}",
                                         function_name(self.version, "", "Integer")))
        for kind_name, (refs, vals) in by_type.items():
            self._method("set", kind_name)(refs, vals)

    def _method(self, verb: str, kind_name: str):
        """FMPy's get or set method of a kind: getReal (FMI 2), getFloat64 (FMI 3), ..."""
        if kind_name not in RawCalls.KINDS:
            raise ValueError(f"{self.name}: {kind_name} variables are not supported "
                             "(Real/Float64, Integer/Int32 and Boolean are)")
        return getattr(self.slave, verb + FUNCTION_TYPES[self.version][kind_name])

    def get(self, names) -> list[float]:
        return [float(self._method("get", self.variable(name).type)(
            [self.variable(name).valueReference])[0]) for name in names]

    # ---- life cycle ---------------------------------------------------------------------
    def initialize(self, parameters: dict[str, float] | None = None, start_time: float = 0.0,
                   stop_time: float | None = None) -> None:
        """Initialise alone: its inputs keep their start values (a connected system sets
        them in initialisation mode: System.initialize)."""
        self.enter_initialization(parameters, start_time, stop_time)
        self.exit_initialization(start_time)

    def enter_initialization(self, parameters: dict[str, float] | None = None,
                             start_time: float = 0.0, stop_time: float | None = None) -> None:
        """Set up the experiment and the parameters, and enter initialisation mode, where
        inputs may be set and outputs read before exit_initialization."""
        try:
            if self.version == 2:
                self.slave.setupExperiment(startTime=start_time, stopTime=stop_time)
            if parameters:  # FMI 3.0: in Instantiated, before the experiment's times
                self._set(parameters)
            if self.version == 3:
                self.slave.enterInitializationMode(startTime=start_time, stopTime=stop_time)
            else:
                self.slave.enterInitializationMode()
        except Exception as error:
            raise explained(error, [self]) from None

    def exit_initialization(self, start_time: float = 0.0) -> None:
        """With Event Mode used, the instance leaves initialisation in Event Mode (FMI 3.0),
        which is settled here (RawCalls.settle at `start_time`): it is in Step Mode after."""
        try:
            self.slave.exitInitializationMode()
            self._initialized = True
            if self.uses_event_mode:
                self.calls.settle(start_time)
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
        """The worst status an FMI call of this instance returned (0: fmi2OK, fmi3OK)."""
        return self.slave.worst

    def free(self, terminate: bool = True) -> None:
        """Terminate and free. Not terminated (only freed): before initialisation ends,
        after an Error or Fatal status (FMI 2.0 and 3.0 forbid it then), or if
        `terminate` is False (another instance of the FMU returned Fatal). A failed terminate does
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
