"""The master's macro step run in C (executor.c), compiled from the master's own plan.

`NativeExecutor.create(master)` turns the micro-step plan of a Master (which instance
steps when, each input's rule, the propagation order) into executor.c's program, and
hands it the FMUs' fmi2 or fmi3 functions from FMPy's table (each instance says which
standard: their signatures differ). The Python loop
(Master._micro_steps) stays the reference: both give the same numbers (a test checks).

Under step control (`NativeParts`), the FMU calls run in C the same way: the adaptive
part's communication step of any length, and the fixed-period part's samples (a batch of
them per call), each a program compiled once per master; the step rule, the landings and
the rejections stay in Python (step_control.Controlled), once per communication step. The
history lives in this executor's arrays (`history`, `restore_history` for step doubling).

Without a C compiler, for FMUs FMPy did not load through its function table, with
iterative coupling, or with an FMI 3 instance that may return early (the master then rolls
back: Master.advance_fixed), there is no executor and the master runs its Python loop.
Event Mode is handled in C (executor.c's handle_event, the calls RawCalls.handle_event
makes), in both.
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
 END, WHOLE, PREDICT, COMMIT, END_SOME, RETURN, PREDICT_BENT, NORM) = range(18)
# how a micro step computes one input from its connection's source (executor.c's
# write_by_rules; master.py's Python loop uses the same codes)
HOLD, EXTRAPOLATE, FRESH, FRESH_MIDPOINT, INTERPOLATE = range(5)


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
                ("recent", POINTER(c_double)),
                # a trailing part's quadratic interpolation (step_control.Controlled)
                ("bend", POINTER(c_double)), ("pivot", POINTER(c_double)),
                # the step-control indicator's norm (NORM)
                ("atol", c_double), ("rtol", c_double), ("norm_sum", c_double),
                ("range_scale", c_int)]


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
            _library.cosim_run_parts.restype = c_int
            _library.cosim_run_parts.argtypes = [POINTER(_Executor), POINTER(c_int), c_int,
                                                 POINTER(c_int), POINTER(c_double), c_int,
                                                 POINTER(c_int)]
            _library.cosim_trailing.restype = c_int
            _library.cosim_trailing.argtypes = [POINTER(_Executor), POINTER(c_int), c_int,
                                                c_int, c_double, c_double, c_double, c_int,
                                                c_int, POINTER(c_int), POINTER(c_int)]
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
        self.current, self.when, self.slope, self.fresh, self.values, self.bend, \
            self.pivot = (np.zeros(max(1, n)) for _ in range(7))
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

        self._master = master
        self._batches: list[_Batch] = []
        self._batch_kinds: list[str] = []
        # per writer (by id): whether it was written, and what
        self._written: dict[int, np.ndarray] = {}
        self._last: dict[int, np.ndarray] = {}
        self._plain: dict[int, int] = {}  # a reader's or writer's batch without rules

        program: list[tuple[int, int]] = []
        seidel = master.settings.algorithm == "gauss-seidel"
        for j, plan in enumerate(master._plan):
            program.append((MICRO, j))
            for ports in plan.reads:
                program += [(SAMPLE, self._batch(reader)) for reader in ports.readers]
            program += self._turns([(turn.name, turn.batches) for turn in plan.turns],
                                   seidel)
        program += [*self._propagation(), (END, 0)]
        self.program = program
        self.code: list[tuple[int, int]] = []  # the parts' programs (NativeParts)
        self._parts: dict[tuple, NativeParts] = {}
        flat = _ints([x for pair in program for x in pair])
        self._keep += [flat]
        self.state = _Executor(
            connection_count=n, micro_count=master._micro_count,
            macro_step=master.settings.macro_step, current=_pointer(self.current),
            when=_pointer(self.when), slope=_pointer(self.slope), fresh=_pointer(self.fresh),
            values=_pointer(self.values), instances=self.instances,
            bend=_pointer(self.bend), pivot=_pointer(self.pivot),
            program=flat, program_length=len(program), no_set_prior=int(master.no_set_prior))
        self._real_buffer = np.zeros(0)
        self._install()
        self.rule_order = np.array(master._rule_order or [0.0])
        self.indicator = master.indicator  # its arrays: the C side updates them
        self.state.rule_order = _pointer(self.rule_order)
        for name in self.indicator.FIELDS:
            setattr(self.state, name, _pointer(getattr(self.indicator, name)))
        self._failed = c_int(-1)

    # ---- compiling programs --------------------------------------------------------------
    def _batch(self, io: _Reader | _Writer, rules: list[int] | None = None,
               fractions: list[float] | None = None) -> int:
        """A batch for a reader, or a writer (by `rules`, or from `values` without)."""
        if rules is None and id(io) in self._plain:
            return self._plain[id(io)]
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
        self._batches.append(b)
        self._batch_kinds.append(io.kind)
        if rules is None:
            self._plain[id(io)] = len(self._batches) - 1
        return len(self._batches) - 1

    def _connections(self, idx: list[int]) -> int:
        """A batch that only names connections (COMMIT, END_SOME)."""
        b = _Batch(instance=0, kind=0, count=len(idx))
        array = _ints(idx)
        b.connections = array
        self._keep.append(array)
        self._batches.append(b)
        self._batch_kinds.append("Real")
        return len(self._batches) - 1

    def _turns(self, turns: list[tuple[str, list]], seidel: bool,
               whole: bool = False) -> list[tuple[int, int]]:
        """Instances stepping one after the other: (name, its input batches (master's
        _Batch: a writer and each value's rule)); whole: over the span t .. t_end."""
        program = [(FRESH_COPY, 0)] if seidel else []
        ports = self._master.ports
        for name, batches in turns:
            i = self._number[name]
            program += [(WHOLE, i)] if whole else []
            program.append((TURN, i))
            program += [(WRITE, self._batch(b.writer, b.rules, b.fractions)) for b in batches]
            program.append((STEP, i))
            if seidel:
                program += [(READ_FRESH, self._batch(r)) for r in ports[name].readers]
        return program

    def _propagation(self, names: set[str] | None = None) -> list[tuple[int, int]]:
        """Master.propagate's writes and reads into `values` (of `names`, or all)."""
        m, program = self._master, []
        for ports in m._order_ports:
            if names is None or ports.name in names:
                program += [(PROP_WRITE, self._batch(w)) for w in ports.through_writers]
                program += [(PROP_READ, self._batch(r)) for r in ports.readers]
        for ports in m._backward_ports:
            if names is None or ports.name in names:
                program += [(PROP_WRITE, self._batch(w)) for w in ports.through_writers]
        return program

    def parts(self, adaptive: list[str], own: list[int],
              periods: dict[str, float]) -> NativeParts:
        """The programs of a step-controlled run (compiled once per master): the adaptive
        part `adaptive` (its sources' connections `own`), and the instances of a fixed
        sample period (s) `periods`."""
        key = (tuple(adaptive), tuple(own))
        if key not in self._parts:
            self._parts[key] = NativeParts(self, adaptive, own)
        for name, period in periods.items():
            self.instances[self._number[name]].h = period
        return self._parts[key]

    def add_program(self, program: list[tuple[int, int]]) -> int:
        """A part's program (NativeParts) into `code`, ending in RETURN; its entry."""
        entry = len(self.code)
        self.code += [*program, (RETURN, 0)]
        self._install()
        return entry

    def _install(self) -> None:
        """The batches and the parts' code where the C side looks for them."""
        self.batches = (_Batch * max(1, len(self._batches)))(*self._batches)
        self.state.batches = self.batches
        self.code_array = _ints([x for pair in self.code for x in pair])
        self._fit_buffers(max([b.count for b in self._batches], default=1))

    def fail(self, program: list[tuple[int, int]], at: int, status: int) -> None:
        """Raise the FMI error of the call at pair `at` of `program`, as the Python loop's
        calls do; the failing instance's state machine must know (what it may still be
        called)."""
        op, arg = program[at]
        if status == TERMINATE:  # a STEP's: the FMU asked to end the run
            entry = self.instances[arg]
            raise TerminateSimulation(self._calls[arg].name, entry.event_time,
                                      EVENT_CALLS[entry.event_call])
        calls = self._calls[arg if op == STEP else self._batches[arg].instance]
        calls.failed(status)
        if op == STEP and calls.version == 3:  # fmi3DoStep or a call of its Event Mode
            function = EVENT_CALLS[self.instances[arg].event_call]
        else:
            function = (calls.do_step_name if op == STEP else calls.function(
                "Set" if op in (WRITE, PROP_WRITE) else "Get", self._batch_kinds[arg]))
        raise FMICallException(function=function, status=status)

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
        if master.settings.iterative or not all(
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
            self.fail(self.program, self._failed.value, status)
        return self.current[:self.state.connection_count].tolist()

    def history(self):
        """The coupled values' history and the indicator (Master.history's, in C's arrays)."""
        return (self.current.copy(), self.when.copy(), self.slope.copy(),
                self.indicator.snapshot())

    def restore_history(self, saved) -> None:
        current, when, slope, indicator = saved
        self.current[:], self.when[:], self.slope[:] = current, when, slope
        self.indicator.restore(indicator)


class NativeParts:
    """A step-controlled run's FMU calls in C (step_control.Controlled): the adaptive
    part's communication step from t to any t_end, and the fixed-period part's samples,
    each a program of executor.c; a batch of samples is one call. The step rule, the
    landings and the rejections stay in Python, once per communication step. The history
    (current, when, slope) is the executor's arrays; the order of the arithmetic is the
    Python loop's (Controlled._step, _fixed_due), so both give the same bits."""

    def __init__(self, executor: NativeExecutor, adaptive: list[str], own: list[int]):
        self.x = x = executor
        m = x._master
        seidel = m.settings.algorithm == "gauss-seidel"
        linear = m.settings.extrapolation == "linear"
        turns, stepped = [], set()
        for name in adaptive:  # Controlled._write_inputs's rules, fresh with Gauss-Seidel
            batches = []
            for writer in m.ports[name].writers:
                rules = [HOLD if m.discrete[i] else
                         (FRESH_MIDPOINT if linear else FRESH)
                         if seidel and m.connections[i].source in stepped
                         else EXTRAPOLATE if linear else HOLD for i in writer.idx]
                batches.append(_Rules(writer, rules))
            turns.append((name, batches))
            stepped.add(name)
        body = [*x._turns(turns, seidel, whole=True), (PROPAGATE, 0),
                *x._propagation(set(adaptive))]
        # committed: its sources' values new at t_end; or not (step doubling's full step)
        self._own = own
        self._step = {True: x.add_program([*body, (END_SOME, x._connections(own))]),
                      False: x.add_program(body)}
        self._body = body
        self._norms: dict[tuple[int, ...], int] = {}  # step_norm's programs
        self._samples: dict[tuple[tuple[str, ...], bool], int] = {}
        self._now: dict[tuple[str, ...], int] = {}  # propagate_at's programs
        self._fit(1)
        self._failed, self._k = c_int(-1), c_int(0)

    def _fit(self, n: int) -> None:
        """The arrays of a call's items, for n items."""
        self._entries, self._times = np.zeros(n, np.int32), np.zeros(2 * n)
        self._pointers = (_pointer(self._entries, c_int), _pointer(self._times))

    def _sample_program(self, due: tuple[str, ...], bent: bool = False) -> int:
        """Controlled._fixed_due at t: every connection's rule at t, propagated through
        the due instances, their sources' values new at t; then each due instance steps
        its period, its inputs by the rules at its step's midpoint (no fresh values).
        bent: each line plus its bend (a trailing part's quadratic interpolation)."""
        x = self.x
        m = x._master
        if (due, bent) not in self._samples:
            sources = [i for i, c in enumerate(m.connections) if c.source in due]
            line = INTERPOLATE if bent else EXTRAPOLATE
            turns = [(name, [_Rules(w, [line if m._rule_order[i] else HOLD
                                        for i in w.idx]) for w in m.ports[name].writers])
                     for name in due]
            program = [(PREDICT_BENT if bent else PREDICT, 0), *x._propagation(set(due)),
                       (COMMIT, x._connections(sources)), *x._turns(turns, False)]
            self._samples[due, bent] = x.add_program(program)
        return self._samples[due, bent]

    def step(self, t: float, t_end: float, commit: bool) -> np.ndarray:
        """The adaptive part's step from t to t_end; the coupled values at t_end (the
        fixed-period instances' as they were)."""
        self._run([self._step[commit]], [t, t_end])
        return self.x.values[:self.x.state.connection_count].copy()

    def step_norm(self, t: float, t_end: float, norm: tuple[int, ...]) -> float:
        """The adaptive part's committed step from t to t_end, and before its commit the
        indicator's weighted squares over the connections `norm` (executor.c's NORM; the
        weights from `weights`)."""
        x = self.x
        if norm not in self._norms:
            self._norms[norm] = x.add_program([*self._body, (NORM, x._connections(list(norm))),
                                               (END_SOME, x._connections(self._own))])
        self._run([self._norms[norm]], [t, t_end])
        return x.state.norm_sum

    def weights(self, atol: float, rtol: float, range_scale: bool) -> None:
        state = self.x.state
        state.atol, state.rtol, state.range_scale = atol, rtol, int(range_scale)

    def samples(self, items: list[tuple[float, tuple[str, ...]]], bent: bool = False) -> None:
        """The fixed-period instances' samples (instant, the instances due), in order."""
        self._run([self._sample_program(due, bent) for _, due in items],
                  [v for s, _ in items for v in (s, s)])

    def propagate_at(self, due: tuple[str, ...], t: float, bent: bool = False) -> None:
        """Controlled._trailing_now: the rules at t (bent: plus the bends), propagated
        through `due` (their direct-feedthrough inputs written, their outputs read); no
        history, no step."""
        self._run([self._now_program(due, bent)], [t, t])

    def _now_program(self, due: tuple[str, ...], bent: bool) -> int:
        x = self.x
        if (due, bent) not in self._now:
            self._now[due, bent] = x.add_program([(PREDICT_BENT if bent else PREDICT, 0),
                                                  *x._propagation(set(due))])
        return self._now[due, bent]

    def trailing(self, due: tuple[str, ...], start: float, period: float, t_end: float,
                 last: bool, k: int, bent: bool = False, now: bool = False) -> int:
        """A trailing part of one period (instances `due`): from its sample k on, every
        sample whose step ends by t_end (`last`, at the stop time: every one before it),
        in one call; the next sample's k (Controlled._fixed_behind's loop, in C). now:
        then propagate_at the part's time, in the same call."""
        x, entry = self.x, self._sample_program(due, bent)
        at = self._now_program(due, bent) if now else -1
        self._k.value = k
        status = x._lib.cosim_trailing(ctypes.byref(x.state), x.code_array, len(x.code),
                                       entry, start, period, t_end, int(last), at,
                                       ctypes.byref(self._k), ctypes.byref(self._failed))
        if status:
            x.fail(x.code, self._failed.value, status)
        return self._k.value

    def _run(self, entries: list[int], times: list[float]) -> None:
        n = len(entries)
        if n > len(self._entries):
            self._fit(2 * n)
        self._entries[:n] = entries
        self._times[:2 * n] = times
        x = self.x
        status = x._lib.cosim_run_parts(ctypes.byref(x.state), x.code_array, len(x.code),
                                        *self._pointers, n, ctypes.byref(self._failed))
        if status:
            x.fail(x.code, self._failed.value, status)


class _Rules:
    """An input batch for a part's program: a writer and each value's rule."""

    def __init__(self, writer: _Writer, rules: list[int]):
        self.writer, self.rules = writer, rules
        self.fractions = [0.5] * len(rules)  # FRESH_MIDPOINT: both step the same span
