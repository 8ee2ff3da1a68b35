"""Base class of the project's FMUs: declared ports, checked values, honest model description.

pythonfmu 0.7 writes a ModelStructure without InitialUnknowns and without dependencies
(importers then assume every output depends on every input), marks Integer and Boolean
variables continuous (FMPy refuses to load that), and has no units. `CosimSlave.to_xml`
writes all of that properly from what each FMU declares:

- `parameter(...)`, `input(...)`, `output(...)` with SI units and descriptions;
- `output(..., depends_on=[inputs])`: the direct feedthrough (default: none). A getter
  only reads: the cosim bridge may call it before the host asks, or for an output the host
  did not ask for (docs/fmi-bridge.md). `of_core(name)` reads a core attribute without a
  Python frame; `shared(function, n)` gives n outputs computed by one call;
- every value set is checked (finite, in range); a bad one is refused, logged, and the
  call returns fmi2Error, leaving the FMU's state as it was.

The FMI 2.0 co-simulation state machine is kept here, for every FMU: setupExperiment and
enterInitializationMode only when instantiated, exitInitializationMode only in
initialisation, doStep only in step mode and only at the current communication point,
terminate only in step mode, nothing but getters, state calls and reset after it. A call
out of turn is refused with fmi2Error and the instance is as it was. A doStep that fails
(a diverged step, a step the model cannot take) changes nothing either: the cores step
atomically (they commit a new state only once it is computed and finite).

FMU states (fmi2GetFMUstate) carry the FMI mode, the time, the inputs and the core's
state, tagged with the model's name: a state of another model is refused. Serialized
states are data, never code (state_codec.py): a header naming the model and the build,
checked before anything else is read, then tagged values; objects are rebuilt from this
package's own classes without calling them. Bytes that do not check out are refused.

Failures travel in-band, as exceptions, to the cosim bridge (bridge.c), which returns
fmi2Error from the very call the host made: a refusal is logged here and raised as
FmiCallError (the bridge logs nothing more), any other Exception is logged by the bridge.
A refusal's message names the call in the words of the instance's standard: FMI 2's by
default, FMI 3's (`FMI3_WORDS`) once the bridge of an FMI 3 instance says so
(`_use_fmi_standard`). A BaseException that is not an Exception (KeyboardInterrupt,
SystemExit) is never caught here: the cores leave their state as it was, and the bridge
hands the interrupt back to a Python host. The bridge checks `_cosim_protocol` at
instantiate: a slave and a bridge that do not speak the same protocol refuse to start,
never fall back to a slower path.
"""

from __future__ import annotations

import copy
import functools
import math
import operator
import warnings
from collections.abc import Callable, Iterable
from typing import Any
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Initial, Fmi2Status

from cosim.fmi import state_codec
from cosim.fmi.units import DISPLAY, unit_definitions

Check = Callable[[float], str | None]  # returns what is wrong, or None


def finite(value: float) -> str | None:
    return None if math.isfinite(value) else "is not finite"


def positive(value: float) -> str | None:
    return finite(value) or (None if value > 0 else "must be > 0")


def non_negative(value: float) -> str | None:
    return finite(value) or (None if value >= 0 else "must be >= 0")


def one_of(*allowed: int) -> Check:
    def check(value: float) -> str | None:
        return None if value in allowed else f"must be one of {allowed}"
    return check


class FmiCallError(Exception):
    """An FMI call was refused; the reason is already in the FMU's log."""


class Shared:
    """The getter of one of several outputs computed together: `function()` returns all of
    them (a tuple), this output is item `index`. The cosim bridge calls `function` once for
    all of them; called alone (pythonfmu's binary, the thin path), it computes them all."""

    __slots__ = ("function", "index")

    def __init__(self, function: Callable[[], tuple], index: int):
        self.function, self.index = function, index

    def __call__(self) -> Any:
        return self.function()[self.index]


# The FMI 2.0 co-simulation modes this base keeps (reset is pythonfmu's: a new instance)
INSTANTIATED, INITIALIZATION, STEP, TERMINATED = range(4)
MODE_NAMES = ("instantiated", "initialization mode", "step mode", "terminated")
INT32_MIN, INT32_MAX = -2**31, 2**31 - 1  # fmi2Integer, fmi3Int32
TIME_TOLERANCE = 1e-9  # relative (floor 1 s): "doStep at the current communication point"
# The bridge (bridge.c, COSIM_PROTOCOL) and this base agree on this: _bridge_ports' layout,
# failures raised (FmiCallError already logged), states through state_codec, and
# _use_fmi_standard(3) called on an FMI 3 instance's slave
PROTOCOL = 2
# What the messages of an FMI 3 instance call the calls, types and modes they name: the FMI
# 3 host's words (docs/fmi3.md, "Messages"). An FMI 2 instance's messages keep theirs (the
# words on the left: FMI 2 calls as FMPy names them, this base's methods, FMI 2's types).
FMI3_WORDS = {
    "setupExperiment": "fmi3EnterInitializationMode",  # FMI 3 has no setupExperiment
    "enterInitializationMode": "fmi3EnterInitializationMode",
    "exitInitializationMode": "fmi3ExitInitializationMode",
    "terminate": "fmi3Terminate", "doStep": "fmi3DoStep", "setFMUstate": "fmi3SetFMUState",
    "getReal": "fmi3GetFloat64", "getInteger": "fmi3GetInt32",
    "getBoolean": "fmi3GetBoolean", "getString": "fmi3GetString",
    "setReal": "fmi3SetFloat64", "setInteger": "fmi3SetInt32",
    "setBoolean": "fmi3SetBoolean", "setString": "fmi3SetString",
    "Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String",
    # the methods (FMI_METHODS), as a failure in one names it
    "setup_experiment": "fmi3EnterInitializationMode",
    "enter_initialization_mode": "fmi3EnterInitializationMode",
    "exit_initialization_mode": "fmi3ExitInitializationMode", "do_step": "fmi3DoStep",
    "get_real": "fmi3GetFloat64", "get_integer": "fmi3GetInt32",
    "get_boolean": "fmi3GetBoolean", "get_string": "fmi3GetString",
    "set_real": "fmi3SetFloat64", "set_integer": "fmi3SetInt32",
    "set_boolean": "fmi3SetBoolean", "set_string": "fmi3SetString",
    "_get_fmu_state": "fmi3GetFMUState", "_set_fmu_state": "fmi3SetFMUState",
}
FMI3_MODE_NAMES = ("Instantiated", "Initialization Mode", "Step Mode", "Terminated")
# The FMI methods of a slave: each is guarded (a failure is logged and raised in-band)
FMI_METHODS = ("setup_experiment", "enter_initialization_mode", "exit_initialization_mode",
               "do_step", "terminate", "get_real", "get_integer", "get_boolean",
               "get_string", "set_real", "set_integer", "set_boolean", "set_string",
               "_get_fmu_state", "_set_fmu_state")


def _guarded(name: str, method: Callable) -> Callable:
    @functools.wraps(method)
    def call(self: CosimSlave, *args: Any) -> Any:
        try:
            return method(self, *args)
        except Exception as error:  # a bug or a model failure: logged, raised as a refusal
            raise self._failure(name, error)  # noqa: B904 (the cause is set)

    call.guarded = True
    return call


def _hot(method: Callable) -> Callable:
    """Marks a method that guards itself (the value accessors and doStep, called several
    times per step: one Python frame fewer than `_guarded`)."""
    method.guarded = True
    return method


def state_problem(state: Any, model: str) -> str | None:
    """What makes `state` unusable as a state of `model`, or None."""
    if not isinstance(state, dict) or "model" not in state:
        return "not an FMU state of this model"
    if state["model"] != model:
        return f"a state of {state['model']}, not of {model}"
    if "refused" in state:
        return state["refused"]
    missing = {"mode", "time", "start_time", "values", "core"} - set(state)
    return f"the state lacks {', '.join(sorted(missing))}" if missing else None


def _read(getters: dict[int, Callable[[], Any]], vrs, convert: type) -> list:
    """The values of `vrs`, converted; a shared getter's function called once for all of
    its outputs in the call (pythonfmu's binary reads every value through here)."""
    values, shared = [], {}
    for vr in vrs:
        getter = getters[vr]
        if type(getter) is Shared:
            results = shared.get(getter.function)
            if results is None:
                results = shared[getter.function] = getter.function()
            values.append(convert(results[getter.index]))
        else:
            values.append(convert(getter()))
    return values


def _plain_store(store: Callable[[Any], None]) -> tuple:
    """(owner, name, False) for attribute's store, (mapping, key, True) for item's,
    else (store,)."""
    if isinstance(store, functools.partial) and len(store.args) == 2 and not store.keywords:
        if store.func is setattr:
            return (*store.args, False)
        if store.func is operator.setitem:
            return (*store.args, True)
    return (store,)


class CosimSlave(Fmi2Slave):
    """Subclasses declare ports in __init__ and say how to build their core (`build_core`,
    from the parameters, when initialisation ends) and how to step it (`advance`)."""

    _cosim_protocol = PROTOCOL  # what the bridge checks at instantiate
    _cosim_refusal = FmiCallError  # raised for a failure already logged

    def __init_subclass__(cls, **kwargs: Any):
        super().__init_subclass__(**kwargs)
        for name in FMI_METHODS:
            method = cls.__dict__.get(name)
            if method is not None and not getattr(method, "guarded", False):
                setattr(cls, name, _guarded(name, method))

    def __init__(self, **kwargs: Any):
        super().__init__(**kwargs)
        self._units: dict[str, str] = {}
        self._feedthrough: dict[str, list[str]] = {}
        self._output_refs: set[int] = set()
        # value reference -> accessor, per type ("Real", ...): the hot path of get/set
        kinds = ("Real", "Integer", "Boolean", "String")
        self._getters: dict[str, dict[int, Callable[[], Any]]] = {k: {} for k in kinds}
        self._setters: dict[str, dict[int, tuple[Callable, Callable]]] = {k: {} for k in kinds}
        self.mode = INSTANTIATED
        self.start_time = 0.0
        self.time = 0.0  # the current communication point
        self.core: Any = None
        self._words: dict[str, str] = {}  # FMI 2's words: each its own
        self._mode_names = MODE_NAMES

    def _use_fmi_standard(self, version: int) -> None:
        """The bridge of an FMI `version` instance says so: its messages name that
        standard's calls and types (FMI 2's unless told)."""
        if version not in (2, 3):
            raise ValueError(f"FMI {version}: this slave speaks FMI 2 and FMI 3")
        self._words = FMI3_WORDS if version == 3 else {}
        self._mode_names = FMI3_MODE_NAMES if version == 3 else MODE_NAMES

    def said(self, word: str) -> str:
        """`word` (a call, a method, a type) as this instance's standard names it."""
        return self._words.get(word, word)

    @property
    def initialized(self) -> bool:
        return self.mode >= STEP

    def _failure(self, name: str, error: Exception) -> FmiCallError:
        """The FMI call `name` failed with `error`: the refusal to raise, its reason logged
        (a refusal's was logged already)."""
        if isinstance(error, FmiCallError):
            return error
        refusal = self._refusal(f"{self.said(name)}: {type(error).__name__}: {error}")
        refusal.__cause__ = error
        return refusal

    def require_mode(self, call: str, *allowed: int) -> None:
        """Refuse `call` unless the FMI state machine allows it now."""
        if self.mode not in allowed:
            names = self._mode_names
            where = " or ".join(names[m] for m in allowed)
            self.reject(f"{self.said(call)} is not allowed in {names[self.mode]} (only in "
                        f"{where})")

    # ---- declaring ports ----------------------------------------------------------------
    def parameter(self, name: str, owner: Any, attribute: str, unit: str | None,
                  description: str, check: Check = finite, integer: bool = False) -> None:
        """A fixed parameter bound to owner.attribute, checked when set."""
        kind = Integer if integer else Real
        check_value = self._validator(name, check, integer) or self._finite(name)

        def validate(value: Any) -> Any:
            if self.initialized:  # the core is built from it: FMI allows no change now
                self.reject(f"{name} is a fixed parameter: set it before "
                            f"{self.said('exitInitializationMode')}")
            return check_value(value)

        def store(value: Any) -> None:
            setattr(owner, attribute, value)
            self.core = None  # outputs read during initialisation follow the new value
        self._register(kind(name, causality=Fmi2Causality.parameter,
                            variability=Fmi2Variability.fixed, initial=Fmi2Initial.exact,
                            description=description, getter=lambda: getattr(owner, attribute),
                            setter=self._checked_store(name, validate, store)),
                       unit, validate, store)

    def input(self, name: str, getter: Callable[[], float], setter: Callable[[float], None],
              unit: str | None, description: str, check: Check = finite,
              kind: type = Real) -> None:
        """An input read by `getter` and stored by `setter` (see `attribute` and `item`),
        checked when set."""
        variability = (Fmi2Variability.continuous if kind is Real
                       else Fmi2Variability.discrete)
        validate = self._validator(name, check, kind is Integer)
        self._register(kind(name, causality=Fmi2Causality.input, variability=variability,
                            description=description, getter=getter,
                            setter=self._checked_store(name, validate, setter)),
                       unit, validate, setter)

    @staticmethod
    def attribute(owner: Any, name: str) -> tuple[Callable[[], Any], Callable[[Any], None]]:
        """Getter and setter of owner.name. Built-in partials: no Python frame per call,
        which counts at several calls per step."""
        return functools.partial(getattr, owner, name), functools.partial(setattr, owner, name)

    def of_core(self, name: str) -> Callable[[], Any]:
        """Getter of the core's attribute `name`: a built-in call, no Python frame. The
        getters run only with the core built (`_core()` first, in get_real and _get)."""
        return functools.partial(operator.attrgetter(f"core.{name}"), self)

    @staticmethod
    def shared(function: Callable[[], tuple], count: int) -> list[Shared]:
        """Getters of `count` outputs that `function` computes together (see Shared)."""
        return [Shared(function, index) for index in range(count)]

    @staticmethod
    def item(mapping: Any, key: Any) -> tuple[Callable[[], Any], Callable[[Any], None]]:
        """Getter and setter of mapping[key] (a dict or a list kept in place). operator's
        functions, not the bound __setitem__: a partial calls them without a tuple."""
        return (functools.partial(operator.getitem, mapping, key),
                functools.partial(operator.setitem, mapping, key))

    def output(self, name: str, getter: Callable[[], Any], unit: str | None, description: str,
               kind: type = Real, depends_on: Iterable[str] = (),
               variability: Fmi2Variability | None = None,
               initial: Fmi2Initial | None = None) -> None:
        """`initial`: written only when given (FMI 2.0's default for an output is
        calculated)."""
        if variability is None:
            variability = (Fmi2Variability.continuous if kind is Real
                           else Fmi2Variability.discrete)
        variable = kind(name, causality=Fmi2Causality.output, variability=variability,
                        description=description, getter=getter, initial=initial)
        self._register(variable, unit)
        self._feedthrough[name] = list(depends_on)
        self._output_refs.add(variable.value_reference)

    def _register(self, variable, unit: str | None,
                  validate: Callable[[Any], Any] | None = None,
                  store: Callable[[Any], None] | None = None) -> None:
        if unit is not None:
            self._units[variable.name] = unit
        self.register_variable(variable, nested=False)
        kind = type(variable).__name__
        self._getters[kind][variable.value_reference] = variable.getter
        if store is not None:
            self._setters[kind][variable.value_reference] = (validate, store)

    def _validator(self, name: str, check: Check, integer: bool) -> Callable[[Any], Any] | None:
        """A function returning the value to store, or refusing it (FmiCallError). None for
        the common case, a finite real: the setters check that inline."""
        if check is finite and not integer:
            return None

        def validate_any(value: Any) -> Any:
            if integer and int(value) != value:
                self.reject(f"{name} = {value} must be a whole number")
            problem = check(float(value))
            if problem:
                self.reject(f"{name} = {value} {problem}")
            return int(value) if integer else value
        return validate_any

    def _finite(self, name: str) -> Callable[[Any], Any]:
        def validate(value: Any) -> Any:
            if not math.isfinite(value):
                self.reject(f"{name} = {value} is not finite")
            return value
        return validate

    def _checked_store(self, name: str, validate: Callable[[Any], Any] | None,
                       store: Callable[[Any], None]) -> Callable[[Any], None]:
        """The variable's setter for pythonfmu (rollback, its own calls): check, store."""
        validate = validate or self._finite(name)
        return lambda value: store(validate(value))

    def reject(self, message: str) -> None:
        """Fail the current FMI call with fmi2Error and `message` in the log."""
        raise self._refusal(message)

    def _refusal(self, message: str) -> FmiCallError:
        """The error for a refused call, its message logged."""
        self.log(f"{self.instance_name}: {message}", Fmi2Status.error)
        return FmiCallError(message)

    # ---- the core's life cycle ----------------------------------------------------------
    def build_core(self) -> Any:
        raise NotImplementedError

    def advance(self, current_time: float, step_size: float) -> None:
        raise NotImplementedError

    def _core(self) -> Any:
        """The core, built from the parameters as they are (outputs may be asked for during
        initialisation, before the parameters are final)."""
        if self.core is None:
            self.core = self.run_guarded("parameters", self._build_core_logging_warnings)
        return self.core

    def _build_core_logging_warnings(self) -> Any:
        """build_core, with any Python warning sent to the FMI logger: nothing of ours
        prints on the host's stderr."""
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            core = self.build_core()
        for warning in caught:
            self.log(f"{self.instance_name}: {warning.message}", Fmi2Status.warning)
        return core

    # ---- the FMI state machine ----------------------------------------------------------
    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        self.require_mode("setupExperiment", INSTANTIATED)
        if not math.isfinite(start_time):
            self.reject(f"{self.said('setupExperiment')}: start time {start_time} is not "
                        "finite")
        if stop_time is not None and not (math.isfinite(stop_time) and stop_time >= start_time):
            self.reject(f"{self.said('setupExperiment')}: stop time {stop_time} must be "
                        f"finite and not before the start time {start_time}")
        self.start_time = self.time = start_time  # the stop time is checked, not needed

    def enter_initialization_mode(self) -> None:
        self.require_mode("enterInitializationMode", INSTANTIATED)
        self.mode = INITIALIZATION

    def exit_initialization_mode(self) -> None:
        self.require_mode("exitInitializationMode", INITIALIZATION)
        self.core = None  # parameters are fixed from here on
        self._core()
        self.mode = STEP

    def terminate(self) -> None:
        self.require_mode("terminate", STEP)
        self.mode = TERMINATED

    @_hot
    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            if not (self.mode == STEP and 0 < step_size < math.inf
                    and abs(current_time - self.time)
                    <= TIME_TOLERANCE * max(1.0, abs(current_time))):
                self.check_step(current_time, step_size)
            self.advance(current_time, step_size)  # atomic: a failure changes nothing
            self.time = current_time + step_size
        except Exception as error:
            self._step_failed(current_time, error)
        return True

    def _step_failed(self, current_time: float, error: Exception) -> None:
        """doStep at current_time failed with `error` (the instance is as it was): log it,
        raise the refusal. The bridge calls this too, when `advance` raised on its step
        path."""
        if isinstance(error, (ValueError, RuntimeError, ArithmeticError)):  # the model's
            refusal = self._refusal(f"{self.said('doStep')} at t = {current_time} s: {error}")
            refusal.__cause__ = error
            raise refusal
        raise self._failure("do_step", error)

    def check_step(self, current_time: float, step_size: float) -> None:
        """Refuse a doStep the state machine or the communication point does not allow."""
        self.require_mode("doStep", STEP)
        if not (math.isfinite(step_size) and step_size > 0):
            self.reject(f"communication step {step_size} s must be > 0")
        if not math.isfinite(current_time) or abs(current_time - self.time) > (
                TIME_TOLERANCE * max(1.0, abs(current_time))):
            self.reject(f"{self.said('doStep')} at t = {current_time} s, but the current "
                        f"communication point is {self.time} s")

    # ---- FMU states (fmi2Get/SetFMUstate, serialization) --------------------------------
    # A state holds everything a later call can see: the mode, the time, every settable
    # value (parameters change until initialisation ends) and the core's state.
    def save_core(self) -> Any:
        return copy.deepcopy(self.core)

    def restore_core(self, saved: Any) -> None:
        self.core = copy.deepcopy(saved)

    def _get_fmu_state(self):
        values = {(kind, vr): self._getters[kind][vr]()
                  for kind, setters in self._setters.items() for vr in setters}
        return {"model": self.modelName, "mode": self.mode, "time": self.time,
                "start_time": self.start_time,
                "values": values, "core": self.save_core()}

    def _set_fmu_state(self, state):
        problem = state_problem(state, self.modelName)
        if problem:
            self.reject(f"{self.said('setFMUstate')}: {problem}")
        for (kind, vr), value in state["values"].items():
            self._setters[kind][vr][1](value)  # checked when first set
        self.mode, self.time = state["mode"], state["time"]
        self.start_time = state["start_time"]
        self.restore_core(state["core"])

    @classmethod
    def _fmu_state_to_bytes(cls, state) -> bytes:
        return state_codec.encode(state, cls.__name__, state_codec.PACKAGE)

    @classmethod
    def _fmu_state_from_bytes(cls, data: bytes):
        """The state, or BadStateError with the reason (nothing in the bytes runs)."""
        state = state_codec.decode(bytes(data), cls.__name__, state_codec.PACKAGE)
        problem = state_problem(state, cls.__name__)
        if problem:
            raise state_codec.BadStateError(problem)
        return state

    # ---- FMI calls with checks ----------------------------------------------------------
    def run_guarded(self, what: str, action: Callable[[], Any]) -> Any:
        """Run `action`; a model error (bad values, diverged motion) fails the FMI call."""
        try:
            return action()
        except (ValueError, RuntimeError, ArithmeticError) as error:
            self.reject(f"{what}: {error}")

    # ---- the value accessors pythonfmu calls, each guarding itself ----------------------
    # Written for speed (they run several times per FMU step): one table lookup per value.
    # Every value is checked before any is stored: a call with a bad value changes nothing.
    def _accessor_failed(self, name: str, kind: str, vrs, error: Exception) -> FmiCallError:
        known = self._setters[kind] if name.startswith("set") else self._getters[kind]
        missing = [vr for vr in vrs if vr not in known]
        if isinstance(error, KeyError) and missing:
            variable = self.vars.get(missing[0])
            if variable is None or type(variable).__name__ != kind:
                error = self._refusal(f"no {self.said(kind)} variable has value reference "
                                      f"{missing[0]}")
            else:
                error = self._refusal(f"{variable.name} is an {variable.causality.name}: "
                                      "it cannot be set")
        return self._failure(name, error)

    def _check_readable(self, kind: str) -> None:
        if self.mode == INSTANTIATED:
            self.reject(f"{self.said('get' + kind)} is not allowed before "
                        f"{self.said('enterInitializationMode')}")

    @_hot
    def get_real(self, vrs):
        try:
            if self.mode == INSTANTIATED:
                self._check_readable("Real")
            if self.core is None and not self._output_refs.isdisjoint(vrs):
                self._core()  # output getters read the core (of_core)
            getters = self._getters["Real"]
            values = _read(getters, vrs, float)
            if not math.isfinite(sum(values)):  # one test for all; then find the culprit
                for vr, value in zip(vrs, values, strict=True):
                    if not math.isfinite(value):
                        self.reject(f"{self.vars[vr].name} is not finite ({value})")
            return values
        except Exception as error:
            raise self._accessor_failed("get_real", "Real", vrs, error)  # noqa: B904 (the cause is set)

    def _get(self, kind: str, convert: type, vrs) -> list:
        try:
            if self.mode == INSTANTIATED:
                self._check_readable(kind)
            if self.core is None and not self._output_refs.isdisjoint(vrs):
                self._core()  # output getters read the core (of_core)
            getters = self._getters[kind]
            return _read(getters, vrs, convert)
        except Exception as error:
            raise self._accessor_failed(f"get_{kind.lower()}", kind, vrs, error)  # noqa: B904 (the cause is set)

    @_hot
    def get_integer(self, vrs):
        values = self._get("Integer", int, vrs)
        if not all(INT32_MIN <= value <= INT32_MAX for value in values):
            # the binary would cast to 32 bits and hand the host a wrong number
            try:
                for vr, value in zip(vrs, values, strict=True):
                    if not INT32_MIN <= value <= INT32_MAX:
                        self.reject(f"{self.said('getInteger')}: {self.vars[vr].name} = "
                                    f"{value} is outside the 32-bit {self.said('Integer')} "
                                    "range")
            except Exception as error:
                raise self._accessor_failed("get_integer", "Integer", vrs, error)  # noqa: B904 (the cause is set)
        return values

    @_hot
    def get_boolean(self, vrs):
        return self._get("Boolean", bool, vrs)

    @_hot
    def get_string(self, vrs):
        return self._get("String", str, vrs)

    def _set(self, kind: str, vrs, values) -> None:
        try:
            if self.mode == TERMINATED:
                self.reject(f"{self.said('set' + kind)} is not allowed after "
                            f"{self.said('terminate')}")
            setters = self._setters[kind]
            checked = []
            for vr, value in zip(vrs, values, strict=True):
                validate, store = setters[vr]
                if validate is None:  # a finite real
                    if not math.isfinite(value):
                        self.reject(f"{self.vars[vr].name} = {value} is not finite")
                else:
                    value = validate(value)
                checked.append((store, value))
            for store, value in checked:
                store(value)
        except Exception as error:
            raise self._accessor_failed(f"set_{kind.lower()}", kind, vrs, error)  # noqa: B904 (the cause is set)

    @_hot
    def set_real(self, vrs, values):
        self._set("Real", vrs, values)

    @_hot
    def set_integer(self, vrs, values):
        self._set("Integer", vrs, values)

    @_hot
    def set_boolean(self, vrs, values):
        self._set("Boolean", vrs, values)

    @_hot
    def set_string(self, vrs, values):
        self._set("String", vrs, values)

    # ---- the cosim bridge's step path (bridge.c) ----------------------------------------
    def _bridge_ports(self) -> tuple:
        """What the bridge may do without the methods above, in step mode:
        - the value of `mode` in step mode;
        - ((vr, store), ...): the Real inputs whose only check is finiteness, which the
          bridge checks; it calls the stores before the next call that can see them. A
          store of `attribute` or `item` comes as (vr, owner, name or key, is an item): the
          bridge sets it itself;
        - ((vr, getter, has direct feedthrough, kind, index), ...): the outputs, kind 0
          Real, 1 Integer, 2 Boolean; index -1, or the item of a Shared getter's tuple (then
          getter is its function, called once for all its outputs). The bridge calls the
          getters after a step, converting as get_real/_get do;
        - (advance, _step_failed, TIME_TOLERANCE): a doStep that do_step's guard would let
          through (step mode, 0 < h < inf, at the current communication point `time`, the
          bridge keeping it) calls `advance`, then sets `time`; a failure goes to
          `_step_failed`, as in do_step.
        Anything else, and any value these refuse, goes through the methods above."""
        inputs = tuple((vr, *_plain_store(store))
                       for vr, (validate, store) in self._setters["Real"].items()
                       if validate is None and self.vars[vr].causality == Fmi2Causality.input)
        outputs = []
        for kind, name in enumerate(("Real", "Integer", "Boolean")):
            for vr, getter in self._getters[name].items():
                if self.vars[vr].causality != Fmi2Causality.output:
                    continue
                feedthrough = bool(self._feedthrough[self.vars[vr].name])
                if isinstance(getter, Shared):
                    outputs.append((vr, getter.function, feedthrough, kind, getter.index))
                else:
                    outputs.append((vr, getter, feedthrough, kind, -1))
        return (STEP, inputs, tuple(outputs),
                (self.advance, self._step_failed, TIME_TOLERANCE))

    # ---- model description --------------------------------------------------------------
    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        # pythonfmu reads the start values through the FMI getters (at build time only)
        mode, self.mode = self.mode, INITIALIZATION
        try:
            root = super().to_xml(model_options or {})
        finally:
            self.mode = mode
        variables = root.find("ModelVariables")
        index_of: dict[str, int] = {}
        for index, node in enumerate(variables, start=1):
            name = node.get("name")
            index_of[name] = index
            type_node = node[0]
            if type_node.tag in ("Integer", "Boolean") and node.get("variability") in (
                    None, "continuous"):
                node.set("variability", "discrete")
            unit = self._units.get(name)
            if unit is not None and type_node.tag == "Real":
                type_node.set("unit", unit)
                if unit in DISPLAY:
                    type_node.set("displayUnit", DISPLAY[unit])
        # UnitDefinitions go right after CoSimulation (FMI 2.0 schema order)
        if self._units:
            position = list(root).index(root.find("CoSimulation")) + 1
            root.insert(position, unit_definitions(set(self._units.values())))
        root.remove(root.find("ModelStructure"))
        structure = SubElement(root, "ModelStructure")
        outputs = [name for name in index_of if name in self._feedthrough]
        if outputs:
            node = SubElement(structure, "Outputs")
            for name in outputs:
                self._unknown(node, index_of[name], self._feedthrough[name], index_of)
            # At initialisation every output is computed from the parameters (and its
            # feedthrough inputs).
            parameters = [v.name for v in self.vars.values()
                          if v.causality == Fmi2Causality.parameter]
            node = SubElement(structure, "InitialUnknowns")
            for name in outputs:
                self._unknown(node, index_of[name], self._feedthrough[name] + parameters,
                              index_of)
        return root

    @staticmethod
    def _unknown(parent: Element, index: int, depends_on: list[str],
                 index_of: dict[str, int]) -> None:
        deps = sorted(index_of[d] for d in depends_on)
        SubElement(parent, "Unknown", index=str(index),
                   dependencies=" ".join(map(str, deps)),
                   dependenciesKind=" ".join("dependent" for _ in deps))


for _name in FMI_METHODS:
    _method = CosimSlave.__dict__.get(_name)
    if _method is not None and not getattr(_method, "guarded", False):
        setattr(CosimSlave, _name, _guarded(_name, _method))

__all__ = [
    "Boolean",
    "CosimSlave",
    "Fmi2Status",
    "FmiCallError",
    "Integer",
    "Real",
    "finite",
    "non_negative",
    "one_of",
    "positive",
]
