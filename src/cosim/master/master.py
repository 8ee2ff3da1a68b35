"""The co-simulation master: N FMU instances, a connection graph, one macro step H.

Per macro step [T, T + H]:
- **Multi-rate**: instance i steps every H / n_i (n_i a whole number). The macro step is cut
  into micro steps at the finest rate; at each micro time the instances due to step
  exchange values (in feedthrough order) and step. Instances of one rate are thus coupled
  at their own rate; an input from a slower instance is held, or extrapolated, between
  that instance's steps.
- **Jacobi**: every instance due to step uses the outputs at the start of its step.
- **Gauss-Seidel**: the due instances step in the order their declared direct feedthrough
  gives, each using the outputs at the end of the step of those already stepped (outputs
  of discrete variability, which change at step ends, are taken at the start: they held
  that value during the step).
- **Extrapolation** of an input from a slower instance: `zoh` holds the last value;
  `linear` extrapolates from its last two macro points (in Gauss-Seidel, interpolates
  towards the fresh value) and holds the line's value at the step's midpoint, which is
  what gives FMUs that hold their inputs a second-order coupling.
- **Iterative (strong) coupling**: the macro step is repeated from saved FMU states, each
  pass with inputs interpolated between T and the last pass's values at T + H, until those
  change by less than the tolerance (or `max_iterations` is reached, which is counted).
  It exchanges values at macro points only: use one rate with it.

After each macro step the connected values are made consistent at T + H along the
feedthrough order (System.propagate). The master knows FMI, not physics.
"""

from __future__ import annotations

import math
import time as clock
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from cosim.master.instance import explained
from cosim.master.system import System

ALGORITHMS = ("jacobi", "gauss-seidel")
EXTRAPOLATIONS = ("zoh", "linear")


@dataclass
class MasterSettings:
    macro_step: float
    algorithm: str = "jacobi"
    extrapolation: str = "zoh"
    substeps: dict[str, int] = field(default_factory=dict)  # instance -> n_i (default 1)
    iterative: bool = False
    tolerance: float = 1e-8  # relative change of coupled values between passes
    max_iterations: int = 20

    def problems(self, instance_names) -> list[str]:
        out = []
        if not (math.isfinite(self.macro_step) and self.macro_step > 0):
            out.append(f"macro step {self.macro_step} must be > 0")
        if self.algorithm not in ALGORITHMS:
            out.append(f"algorithm '{self.algorithm}' is not one of {', '.join(ALGORITHMS)}")
        if self.extrapolation not in EXTRAPOLATIONS:
            out.append(f"extrapolation '{self.extrapolation}' is not one of "
                       f"{', '.join(EXTRAPOLATIONS)}")
        for name, n in self.substeps.items():
            if name not in instance_names:
                out.append(f"substeps for unknown instance '{name}'")
            elif int(n) != n or n < 1:
                out.append(f"substeps of '{name}' must be a whole number >= 1, got {n}")
        return out


class _Ports:
    """One instance's connected ports as batches: one FMI call per type and direction."""

    def __init__(self, master: Master, name: str):
        inst = master.system.instances[name]
        self.slave = inst.slave
        self.out = {}  # type -> (value refs, connection indices)
        self.inp = {}
        for kind in ("Real", "Integer", "Boolean"):
            outs = [(inst.variable(c.output).valueReference, i)
                    for i, c in enumerate(master.connections)
                    if c.source == name and inst.variable(c.output).type == kind]
            ins = [(inst.variable(c.input).valueReference, i)
                   for i, c in enumerate(master.connections)
                   if c.target == name and inst.variable(c.input).type == kind]
            if outs:
                self.out[kind] = ([v for v, _ in outs], [i for _, i in outs])
            if ins:
                self.inp[kind] = ([v for v, _ in ins], [i for _, i in ins])
        slave = self.slave
        self.readers = [(inst.calls.real_getter(refs) if kind == "Real" else
                         (lambda r=refs, k=kind: getattr(slave, f"get{k}")(r)), idx)
                        for kind, (refs, idx) in self.out.items()]
        self.writers = [(inst.calls.real_setter(refs) if kind == "Real" else
                         (lambda v, r=refs, k=kind: getattr(slave, f"set{k}")(
                             r, [(int if k == "Integer" else bool)(x) for x in v])), idx)
                        for kind, (refs, idx) in self.inp.items()]

    def read(self, values) -> None:
        """Into `values` (a list or an array), at each connection's index."""
        for get, idx in self.readers:
            for i, v in zip(idx, get(), strict=True):
                values[i] = v

    def write(self, values) -> None:
        for put, idx in self.writers:
            put([values[i] for i in idx])


class Master:
    def __init__(self, system: System, settings: MasterSettings):
        problems = settings.problems(system.instances)
        if problems:
            raise ValueError("; ".join(problems))
        self.system = system
        self.settings = settings
        if settings.iterative:
            unable = [n for n, i in system.instances.items()
                      if not i.description.coSimulation.canGetAndSetFMUstate]
            if unable:
                raise ValueError("iterative coupling needs fmi2Get/SetFMUstate, which "
                                 f"{', '.join(unable)} cannot do")
        self.connections = system.connections
        self.rank = {name: i for i, name in enumerate(system.order)}
        self.discrete = np.array([system.instances[c.source].variable(c.output).variability
                                  in ("discrete", "fixed", "constant")
                                  for c in self.connections], bool)
        self.ports = {name: _Ports(self, name) for name in system.instances}
        self._incoming_index = {n: [i for i, c in enumerate(self.connections) if c.target == n]
                                for n in system.instances}
        self._outgoing_index = {n: [i for i, c in enumerate(self.connections) if c.source == n]
                                for n in system.instances}
        self._previous = np.zeros(len(self.connections))  # each source's value before last
        self._previous_when = np.zeros(len(self.connections))
        rates = {n: settings.substeps.get(n, 1) for n in system.instances}
        self._micro_count = math.lcm(*rates.values())
        self._period = {n: self._micro_count // r for n, r in rates.items()}  # in micro steps
        self._single_rate = self._micro_count == 1
        self._do_steps = [system.instances[n].calls.do_step for n in system.instances]
        self._order_ports = [self.ports[n] for n in system.order]
        # targets to set again after a propagation pass: a source visited after them
        self._backward_targets = sorted({c.target for c in self.connections
                                         if self.rank[c.source] >= self.rank[c.target]},
                                        key=self.rank.get)
        self._backward_ports = [self.ports[n] for n in self._backward_targets]
        self.iterations_total = 0
        self.unconverged_steps = 0

    # ---- values -------------------------------------------------------------------------
    def propagate(self, values: np.ndarray) -> np.ndarray:
        """Make the connected inputs consistent with the outputs now (feedthrough order);
        returns the coupled values."""
        for name in self.system.order:
            ports = self.ports[name]
            ports.write(values)
            ports.read(values)
        for name in self._backward_targets:
            self.ports[name].write(values)
        return values

    def _inputs_for(self, fraction: float, at_t, before, fresh, fresh_mask):
        """Coupled values for a sub-step whose midpoint is T + fraction H."""
        linear = self.settings.extrapolation == "linear"
        out = at_t.copy()
        continuous = ~self.discrete
        if linear:
            out[continuous] = (at_t + (at_t - before) * fraction)[continuous]
        if fresh is not None:
            use = fresh_mask & continuous
            out[use] = (at_t + (fresh - at_t) * fraction)[use] if linear else fresh[use]
        return out

    def _step_instance(self, name: str, t: float, at_t, before, fresh, fresh_mask,
                       inputs_current: bool) -> None:
        inst = self.system.instances[name]
        n = self.settings.substeps.get(name, 1)
        h = self.settings.macro_step / n
        ports = self.ports[name]
        constant = (self.settings.extrapolation == "zoh"
                    and (fresh is None or not fresh_mask.any()))
        if constant and not inputs_current:
            ports.write(at_t)
        step = inst.calls.do_step
        for j in range(n):
            if not constant and ports.inp:
                ports.write(self._inputs_for((j + 0.5) / n, at_t, before, fresh, fresh_mask))
            step(t + j * h, h)

    # ---- one macro step -----------------------------------------------------------------
    def step(self, t: float, at_t: np.ndarray, before: np.ndarray) -> np.ndarray:
        """Advance every instance from t to t + H; returns the coupled values at t + H.
        On entry the inputs hold at_t (the last propagation)."""
        if self.settings.iterative:
            return self._iterate(t, at_t, before)
        if self._single_rate and self.settings.algorithm == "jacobi":
            if self.settings.extrapolation == "zoh":
                return self._hold_step(t, at_t)
            for name in self.system.instances:
                self._step_instance(name, t, at_t, before, None, None, inputs_current=True)
            return self.propagate(at_t.copy())
        return self._micro_steps(t, at_t, before)

    def _hold_step(self, t: float, at_t) -> np.ndarray:
        """Single rate, Jacobi, inputs held: the inputs already hold at_t (the last
        propagation), so step everything, then propagate. The lean path: plain lists."""
        h = self.settings.macro_step
        for step in self._do_steps:
            step(t, h)
        values = list(at_t)
        for ports in self._order_ports:
            ports.write(values)
            ports.read(values)
        for ports in self._backward_ports:
            ports.write(values)
        return np.array(values)

    def _micro_steps(self, t: float, at_t: np.ndarray, before: np.ndarray) -> np.ndarray:
        """One macro step as micro steps at the finest rate (see the module's docstring).
        Linear extrapolation uses each source's own last two values and their times."""
        H = self.settings.macro_step
        micro = H / self._micro_count
        seidel = self.settings.algorithm == "gauss-seidel"
        linear = self.settings.extrapolation == "linear"
        current, when = at_t.copy(), np.full(len(self.connections), t)
        previous, previous_when = self._previous, self._previous_when
        for j in range(self._micro_count):
            tj = t + j * micro
            due = [n for n in self.system.order if j % self._period[n] == 0]
            for name in due if j else ():  # the due sources are now at tj
                idx = self._outgoing_index[name]
                previous[idx], previous_when[idx] = current[idx], when[idx]
                self.ports[name].read(current)
                when[idx] = tj
            fresh = current.copy()  # Gauss-Seidel: outputs after the step, of those stepped
            stepped: set[str] = set()
            for name in due:
                ports = self.ports[name]
                h = H / self.settings.substeps.get(name, 1)
                values = current.copy()
                for i in self._incoming_index[name]:
                    if self.discrete[i]:
                        continue  # held: it changes only at the ends of steps
                    if seidel and self.connections[i].source in stepped:
                        values[i] = 0.5 * (current[i] + fresh[i]) if linear else fresh[i]
                    elif linear and when[i] > previous_when[i]:
                        slope = (current[i] - previous[i]) / (when[i] - previous_when[i])
                        values[i] = current[i] + slope * (tj + 0.5 * h - when[i])
                if ports.inp:
                    ports.write(values)
                self.system.instances[name].calls.do_step(tj, h)
                stepped.add(name)
                if seidel:
                    ports.read(fresh)
        # the macro point t + H, where every source is: the last values become the previous
        previous[:], previous_when[:] = current, when
        return self.propagate(current.copy())

    def _iterate(self, t: float, at_t: np.ndarray, before: np.ndarray) -> np.ndarray:
        s = self.settings
        instances = self.system.instances
        states = {n: i.slave.getFMUstate() for n, i in instances.items()}
        guess = at_t.copy() if s.extrapolation == "zoh" else 2 * at_t - before
        every = np.ones(len(self.connections), bool)
        try:
            for k in range(s.max_iterations):
                if k:
                    for n, i in instances.items():
                        i.slave.setFMUstate(states[n])
                for name in instances:
                    self._step_instance(name, t, at_t, before, guess, every,
                                        inputs_current=False)
                new = self.propagate(at_t.copy())
                self.iterations_total += 1
                change = np.max(np.abs(new - guess) / (1.0 + np.abs(new)), initial=0.0)
                guess = new
                if change <= s.tolerance:
                    return new
            self.unconverged_steps += 1
            return guess
        finally:
            for n, i in instances.items():
                i.slave.freeFMUstate(states[n])

    # ---- a run --------------------------------------------------------------------------
    def _recorder(self, record: list[tuple[str, str]]):
        """A function returning the recorded values now, one getReal per instance."""
        groups: dict[str, tuple[list[int], list[int], list[str]]] = {}
        for k, (name, var) in enumerate(record):
            v = self.system.instances[name].variable(var)
            refs, cols, kinds = groups.setdefault(name, ([], [], []))
            refs.append(v.valueReference)
            cols.append(k)
            kinds.append(v.type)
        readers = []
        for name, (refs, cols, kinds) in groups.items():
            inst = self.system.instances[name]
            if all(kind == "Real" for kind in kinds):
                readers.append((inst.calls.real_getter(refs), cols))
            else:
                slave = inst.slave
                for ref, col, kind in zip(refs, cols, kinds, strict=True):
                    get = {"Real": slave.getReal, "Integer": slave.getInteger,
                           "Boolean": slave.getBoolean}[kind]
                    readers.append(((lambda g=get, r=ref: g([r])), [col]))
        size = len(record)

        def read() -> list[float]:
            row = [0.0] * size
            for get, cols in readers:
                for col, value in zip(cols, get(), strict=True):
                    row[col] = value
            return row
        return read

    def check_run(self, stop_time: float, record: list[tuple[str, str]],
                  output_interval: float | None = None, start_time: float = 0.0,
                  ) -> tuple[int, int]:
        """Macro steps in the run and between outputs; ValueError naming what is wrong."""
        H = self.settings.macro_step
        steps = round((stop_time - start_time) / H)
        if steps < 1 or abs(steps * H - (stop_time - start_time)) > 1e-9 * max(1, stop_time):
            raise ValueError(f"the macro step {H} s does not divide the run "
                             f"{start_time}..{stop_time} s")
        every = 1 if output_interval is None else round(output_interval / H)
        if every < 1 or abs(every * H - (output_interval or H)) > 1e-9 * every * H:
            raise ValueError(f"the output interval {output_interval} s is not a whole "
                             f"number of macro steps of {H} s")
        for name, var in record:
            if name not in self.system.instances:
                raise ValueError(f"output {name}.{var}: no instance '{name}'")
            self.system.instances[name].variable(var)
        return steps, every

    def run(self, stop_time: float, record: list[tuple[str, str]],
            output_interval: float | None = None, start_time: float = 0.0,
            progress: Callable[[float], bool] | None = None) -> tuple[dict[str, np.ndarray],
                                                                      dict]:
        """Run to stop_time; record (instance, variable) every output_interval (a whole
        number of macro steps). progress(t) returning False stops the run early (what
        was recorded is kept and the metadata says so)."""
        H = self.settings.macro_step
        steps, every = self.check_run(stop_time, record, output_interval, start_time)
        read = self._recorder(record)
        at_t = self.propagate(np.zeros(len(self.connections)))
        at_t = self.propagate(at_t)  # once more: outputs read before their inputs were set
        before = at_t.copy()
        self._previous[:], self._previous_when[:] = at_t, start_time  # no slope yet
        times, rows = [], []
        started = clock.perf_counter()
        interrupted = False
        for k in range(steps + 1):
            t = start_time + k * H
            if k % every == 0:
                times.append(t)
                rows.append(read())
            if k == steps:
                break
            if progress is not None and not progress(t):
                interrupted = True
                break
            try:
                new = self.step(t, at_t, before)
            except Exception as error:
                raise explained(error, self.system.instances.values()) from None
            before, at_t = at_t, new
        if progress is not None and not interrupted:
            progress(start_time + steps * H)
        data = np.array(rows, float).reshape(len(rows), len(record))
        columns = {"time": np.array(times)}
        columns |= {f"{n}.{v}": data[:, i] for i, (n, v) in enumerate(record)}
        metadata = {"settings": asdict(self.settings), "start_time": start_time,
                    "stop_time": stop_time, "reached_time": float(times[-1]),
                    "interrupted": interrupted,
                    "wall_time_s": round(clock.perf_counter() - started, 3),
                    "iterations": self.iterations_total,
                    "unconverged_steps": self.unconverged_steps,
                    "connections": [str(c) for c in self.connections],
                    "order": self.system.order}
        return columns, metadata
