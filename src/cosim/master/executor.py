"""The master's macro step run in C (executor.c), compiled from the master's own plan.

`NativeExecutor.create(master)` turns the micro-step plan of a Master (which instance
steps when, each input's rule, the propagation order) into executor.c's program, and
hands it the FMUs' fmi2 or fmi3 functions from FMPy's table (each instance says which
standard: their signatures differ). The Python loop
(Master._micro_steps) stays the reference: both give the same numbers (a test checks).

Without a C compiler, for FMUs FMPy did not load through its function table, or with an
FMI 3 instance that may return early (the master then rolls back: Master.advance_fixed),
there is no executor and the master runs its Python loop. Event Mode is handled in C
(executor.c's handle_event, the calls RawCalls.handle_event makes).
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from ctypes import POINTER, c_double, c_int, c_uint, c_void_p
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from fmpy.fmi1 import FMICallException

from cosim import native
from cosim.master.instance import UNSETTLED, RawCalls, TerminateSimulation

if TYPE_CHECKING:
    from cosim.master.master import Master, _Reader, _Writer

SOURCE = Path(__file__).with_name("executor.c")
LIBRARY = Path(__file__).with_name("_executor.so")
KIND_CODE = {kind: code for code, kind in enumerate(RawCalls.KINDS)}  # as executor.c
(MICRO, SAMPLE, FRESH_COPY, TURN, WRITE, STEP, READ_FRESH, PROPAGATE, PROP_WRITE, PROP_READ,
 END) = range(11)


class _Instance(ctypes.Structure):
    _fields_ = [("component", c_void_p), ("do_step", c_void_p), ("get", c_void_p * 3),
                ("set", c_void_p * 3), ("h", c_double), ("fmi3", c_int),
                ("enter_event", c_void_p), ("update", c_void_p), ("enter_step", c_void_p),
                ("entered", c_int), ("event_call", c_int), ("event_time", c_double),
                ("next_event", c_double), ("next_event_defined", c_int)]


# executor.c's Instance.event_call: the FMI 3 call a failure or a terminate came from
EVENT_CALLS = ("fmi3DoStep", "fmi3EnterEventMode", "fmi3UpdateDiscreteStates",
               "fmi3EnterStepMode", UNSETTLED)
TERMINATE = -1  # cosim_macro_step's status for a terminate asked


class _Batch(ctypes.Structure):
    _fields_ = [("instance", c_int), ("kind", c_int), ("count", c_int),
                ("refs", POINTER(c_uint)), ("connections", POINTER(c_int)),
                ("rules", POINTER(c_int)), ("fractions", POINTER(c_double)),
                ("last", POINTER(c_double)),
                ("written", POINTER(c_int))]


class _Executor(ctypes.Structure):
    _fields_ = [("connection_count", c_int), ("micro_count", c_int), ("macro_step", c_double),
                ("current", POINTER(c_double)), ("when", POINTER(c_double)),
                ("slope", POINTER(c_double)), ("fresh", POINTER(c_double)),
                ("values", POINTER(c_double)), ("instances", POINTER(_Instance)),
                ("batches", POINTER(_Batch)), ("program", POINTER(c_int)),
                ("program_length", c_int), ("real_buffer", POINTER(c_double)),
                ("int_buffer", POINTER(c_int)), ("no_set_prior", c_int),
                # the indicator (estimate.Indicator's arrays) and each rule's order
                ("rule_order", POINTER(c_double)), ("largest", POINTER(c_double)),
                ("squares", POINTER(c_double)), ("count", POINTER(c_double)),
                ("low", POINTER(c_double)), ("high", POINTER(c_double)),
                ("recent", POINTER(c_double))]


_library: ctypes.CDLL | None = None
_loaded = False


def library() -> ctypes.CDLL | None:
    global _library, _loaded
    if not _loaded:
        _loaded = True
        _library = native.load(SOURCE, LIBRARY, "the master's C executor")
        if _library is not None:
            _library.cosim_macro_step.restype = c_int
            _library.cosim_macro_step.argtypes = [POINTER(_Executor), c_double, POINTER(c_int)]
            _library.cosim_read_row.restype = c_int
            _library.cosim_read_row.argtypes = [POINTER(_Executor), POINTER(_Batch), c_int,
                                                POINTER(c_double), POINTER(c_int)]
    return _library


def _pointer(array: np.ndarray, c_type=c_double):
    return array.ctypes.data_as(POINTER(c_type))


def _ints(values, c_type=c_int):
    return (c_type * max(1, len(values)))(*values)


class NativeExecutor:
    """Runs a Master's macro steps in C. It keeps its own history (each connection's
    current value, the time it was read, the slope) in numpy arrays the C side updates."""

    def __init__(self, master: Master, lib: ctypes.CDLL):
        self._lib = lib
        self._keep: list = []  # every buffer the C side points into
        names = list(master.system.instances)
        self._number = {n: k for k, n in enumerate(names)}
        n = len(master.connections)
        self.current, self.when, self.slope, self.fresh, self.values = (
            np.zeros(max(1, n)) for _ in range(5))
        self.instances = (_Instance * len(names))()
        self._substeps = [master.settings.substeps.get(name, 1) for name in names]
        self._calls = [master.system.instances[name].calls for name in names]
        step_of = {turn.name: turn.h for turn in master._plan[0].turns}  # all step at 0
        for k, name in enumerate(names):
            calls = master.system.instances[name].calls
            entry = self.instances[k]
            entry.component = calls.slave.component
            entry.do_step = calls.address(calls.do_step_name)
            for code, kind in enumerate(RawCalls.KINDS):
                entry.get[code] = calls.address(calls.function("Get", kind))
                entry.set[code] = calls.address(calls.function("Set", kind))
            entry.h = step_of[name]
            entry.fmi3 = int(calls.version == 3)
            if calls.event_mode:
                entry.enter_event = calls.address("fmi3EnterEventMode")
                entry.update = calls.address("fmi3UpdateDiscreteStates")
                entry.enter_step = calls.address("fmi3EnterStepMode")

        batches: list[_Batch] = []
        self._batch_kinds: list[str] = []
        # per writer (by id): whether it was written, and what
        self._written: dict[int, np.ndarray] = {}
        self._last: dict[int, np.ndarray] = {}

        def batch(io: _Reader | _Writer, rules: list[int] | None = None,
                  fractions: list[float] | None = None) -> int:
            b = self._new_batch(io.instance, io.kind, io.refs, io.idx)
            if rules is not None:
                rule_array = _ints(rules)
                fraction_array = (c_double * len(fractions))(*fractions)
                b.rules, b.fractions = rule_array, fraction_array
                self._keep += [rule_array, fraction_array]  # the C side points into them
            if hasattr(io, "put"):  # a writer: its batches share what was last written
                if id(io) not in self._written:
                    self._written[id(io)] = np.zeros(1, np.int32)
                    self._last[id(io)] = np.zeros(len(io.idx))
                b.last = self._last[id(io)].ctypes.data_as(POINTER(c_double))
                b.written = self._written[id(io)].ctypes.data_as(POINTER(c_int))
            batches.append(b)
            self._batch_kinds.append(io.kind)
            return len(batches) - 1

        program: list[tuple[int, int]] = []
        seidel = master.settings.algorithm == "gauss-seidel"
        for j, plan in enumerate(master._plan):
            program.append((MICRO, j))
            for ports in plan.reads:
                program += [(SAMPLE, batch(reader)) for reader in ports.readers]
            if seidel:
                program.append((FRESH_COPY, 0))
            for turn in plan.turns:
                program.append((TURN, self._number[turn.name]))
                program += [(WRITE, batch(b.writer, b.rules, b.fractions)) for b in turn.batches]
                program.append((STEP, self._number[turn.name]))
                if seidel:
                    program += [(READ_FRESH, batch(r)) for r in turn.ports.readers]
        program.append((PROPAGATE, 0))
        writer_batch: dict[int, int] = {}

        def propagation_write(writer: _Writer) -> tuple[int, int]:
            if id(writer) not in writer_batch:
                writer_batch[id(writer)] = batch(writer)
            return PROP_WRITE, writer_batch[id(writer)]
        for ports in master._order_ports:
            program += [propagation_write(w) for w in ports.through_writers]
            program += [(PROP_READ, batch(r)) for r in ports.readers]
        for ports in master._backward_ports:
            program += [propagation_write(w) for w in ports.through_writers]
        program.append((END, 0))
        self.program = program

        self.batches = (_Batch * max(1, len(batches)))(*batches)
        flat = _ints([x for pair in program for x in pair])
        self._keep += [flat]
        self.state = _Executor(
            connection_count=n, micro_count=master._micro_count,
            macro_step=master.settings.macro_step, current=_pointer(self.current),
            when=_pointer(self.when), slope=_pointer(self.slope), fresh=_pointer(self.fresh),
            values=_pointer(self.values), instances=self.instances, batches=self.batches,
            program=flat, program_length=len(program), no_set_prior=int(master.no_set_prior))
        self.rule_order = np.array(master._rule_order or [0.0])
        self.indicator = master.indicator  # its arrays: the C side updates them
        self.state.rule_order = _pointer(self.rule_order)
        for name in self.indicator.FIELDS:
            setattr(self.state, name, _pointer(getattr(self.indicator, name)))
        self._real_buffer = np.zeros(0)
        self._fit_buffers(max([b.count for b in batches], default=1))
        self._failed = c_int(-1)

    def _new_batch(self, instance: str, kind: str, refs: list[int],
                   connections: list[int]) -> _Batch:
        """A batch of one instance's values of one type; `connections` index what the C
        side reads into or writes from."""
        b = _Batch(instance=self._number[instance], kind=KIND_CODE[kind], count=len(refs))
        ref_array, connection_array = _ints(refs, c_uint), _ints(connections)
        b.refs, b.connections = ref_array, connection_array
        self._keep += [ref_array, connection_array]  # the C side points into them
        return b

    def _fit_buffers(self, longest: int) -> None:
        """The buffers every batch is read and written through, for batches of `longest`."""
        if longest > len(self._real_buffer):
            self._real_buffer = np.zeros(longest)
            self._int_buffer = np.zeros(longest, np.int32)
            self.state.real_buffer = _pointer(self._real_buffer)
            self.state.int_buffer = _pointer(self._int_buffer, c_int)

    @classmethod
    def create(cls, master: Master) -> NativeExecutor | None:
        """The executor for this master, or None when its Python loop must run."""
        if master.settings.iterative or master.settings.step_control != "none" or not all(
                inst.calls.raw and not inst.calls.returns_early
                for inst in master.system.instances.values()):
            return None
        lib = library()
        return None if lib is None else cls(master, lib)

    def recorder(self, groups: list[tuple[str, str, list[int], list[int]]],
                 size: int) -> Callable[[], list[float]]:
        """A function returning a row of `size` recorded values in one call into C: groups
        are (instance, kind, value references, the row's columns)."""
        batches = (_Batch * max(1, len(groups)))(*(self._new_batch(*group) for group in groups))
        self._fit_buffers(max([len(refs) for _, _, refs, _ in groups], default=0))
        row, failed = (c_double * max(1, size))(), c_int(-1)
        self._keep += [batches, row, failed]
        read_row, state, at, count = (self._lib.cosim_read_row, ctypes.byref(self.state),
                                      ctypes.byref(failed), len(groups))

        def read() -> list[float]:
            status = read_row(state, batches, count, row, at)
            if status:
                calls = self._calls[batches[failed.value].instance]
                calls.failed(status)
                raise FMICallException(function=calls.function("Get", groups[failed.value][1]),
                                       status=status)
            return row[:size]
        return read

    def forget(self) -> None:
        """Write every batch at its next turn (the FMUs' inputs may have changed)."""
        for flag in self._written.values():
            flag[0] = 0

    def entered(self, name: str) -> int:
        """The fmi3EnterEventMode calls made in C for instance `name` (since `start`)."""
        return self.instances[self._number[name]].entered

    def start(self, values: list, t: float) -> None:
        for entry in self.instances:
            entry.entered = 0
        self.current[:len(values)] = values
        self.when[:] = t
        self.slope[:] = 0.0

    def macro_step(self, t: float, H: float) -> list:
        """One macro step from t; the coupled values at t + H. An FMI call that fails
        raises FMICallException, as the Python loop's calls do."""
        if self.state.macro_step != H:  # a step cut at an event
            self.state.macro_step = H
            for entry, n in zip(self.instances, self._substeps, strict=True):
                entry.h = H / n
        status = self._lib.cosim_macro_step(ctypes.byref(self.state), t,
                                            ctypes.byref(self._failed))
        if status:
            op, arg = self.program[self._failed.value]
            if status == TERMINATE:  # a STEP's
                entry = self.instances[arg]
                raise TerminateSimulation(self._calls[arg].name, entry.event_time,
                                          EVENT_CALLS[entry.event_call])
            # the failing instance's state machine must know (what it may still be called)
            calls = self._calls[arg if op == STEP else self.batches[arg].instance]
            calls.failed(status)
            if op == STEP and calls.version == 3:
                function = EVENT_CALLS[self.instances[arg].event_call]
            else:
                function = (calls.do_step_name if op == STEP else calls.function(
                    "Set" if op in (WRITE, PROP_WRITE) else "Get", self._batch_kinds[arg]))
            raise FMICallException(function=function, status=status)
        return self.current[:self.state.connection_count].tolist()
