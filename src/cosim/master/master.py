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
- **Extrapolation** of an input: `zoh` holds the last value; `linear` extrapolates from
  its source's last two values (in Gauss-Seidel, interpolates towards the fresh value)
  and holds the line's value at the step's midpoint, which is what gives FMUs that hold
  their inputs a second-order coupling.
- **Iterative (strong) coupling**: the macro step is repeated from saved FMU states, each
  pass with inputs interpolated between T and the last pass's values at T + H, until those
  change by less than the tolerance (or `max_iterations` is reached, which is counted).
  It exchanges values at macro points only: use one rate with it.

After each macro step the connected values are made consistent at T + H along the
feedthrough order (`propagate`). An input batch whose values have not changed since it
was last written is not written again.

The plan of a macro step (who steps when, each input's rule) is made once. The steps run
in C (executor.py, executor.c), calling the FMUs' fmi2 or fmi3 functions directly; the
Python loop here is the reference, and the fallback without a C compiler, with iterative
coupling, and with an FMI 3 instance that may return early.

**Early return** (FMI 3.0, an instance instantiated with earlyReturnAllowed): a fixed step
is taken from saved FMU states; when an instance returns early at e (lastSuccessfulTime),
every instance is restored and the step is cut at e as at an announced event (at e and at
every announced event inside the step: step_control.FixedSteps' pieces), so e is a
communication point of every instance.

Every run keeps the coupling-error indicator (estimate.py): at each new source value, its
distance to what the input's rule (hold, line) predicted. How a run advances, fixed macro
steps split at announced events or a step the error controls (step doubling, or the
indicator), is step_control.py's (docs/master.md). The master knows FMI, not physics.
"""

from __future__ import annotations

import math
import time as clock
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from cosim.master.estimate import Indicator
from cosim.master.executor import EXTRAPOLATE, FRESH, FRESH_MIDPOINT, HOLD, NativeExecutor
from cosim.master.instance import EarlyReturn, RawCalls, TerminateSimulation, explained
from cosim.master.step_control import Controlled, FixedSteps, refusals
from cosim.master.system import System, feedthrough_inputs

ALGORITHMS = ("jacobi", "gauss-seidel")
EXTRAPOLATIONS = ("zoh", "linear")
STEP_CONTROLS = ("none", "richardson", "indicator")
ERROR_SCALES = ("value", "range")
ERROR_OUTPUTS = ("connected", "all")
TRAILING_INTERPOLATIONS = ("linear", "quadratic")


@dataclass
class MasterSettings:
    macro_step: float
    algorithm: str = "jacobi"
    extrapolation: str = "zoh"
    substeps: dict[str, int] = field(default_factory=dict)  # instance -> n_i (default 1)
    iterative: bool = False
    tolerance: float = 1e-8  # relative change of coupled values between passes
    max_iterations: int = 20
    native: bool = True  # run the macro steps in C (executor.c) where possible
    error_columns: bool = False  # the indicator per connection as columns (estimate.py)
    # step control (step_control.py): "none" (the fixed macro step), "richardson" (step
    # doubling, rollback) or "indicator" (no rollback). macro_step is then the first step.
    step_control: str = "none"
    atol: float = 1e-6
    rtol: float = 1e-3
    # what rtol is relative to (estimate.weighted_rms): "value" (max(|a|, |b|)) or "range"
    # (also the range the source has produced so far: a signal through zero is not held
    # to atol there)
    error_scale: str = "value"
    # which outputs of the adaptive part the error norm covers: "connected" (the coupled
    # Real outputs) or "all" (every Real output: the oscillator's unconnected velocities)
    error_outputs: str = "connected"
    # how a trailing fixed-period part reads the adaptive part's outputs inside the step
    # just taken (step_control.py): "linear" (the line through the last two points) or
    # "quadratic" (the parabola through the last three: the chord's error, h^2 f''/8 at
    # mid-step, was the mission window's coupling error)
    trailing_interpolation: str = "linear"
    hmin: float | None = None  # default macro_step / 1000
    hmax: float | None = None  # default the run's length
    # instances that keep a fixed sample period under step control (s), outside the
    # adaptive part: stepped once per sample
    sample_periods: dict[str, float] = field(default_factory=dict)

    def problems(self, instance_names) -> list[str]:
        out = []
        if not (math.isfinite(self.macro_step) and self.macro_step > 0):
            out.append(f"macro step {self.macro_step} must be > 0")
        if self.step_control not in STEP_CONTROLS:
            out.append(f"step control '{self.step_control}' is not one of "
                       f"{', '.join(STEP_CONTROLS)}")
        for name in ("atol", "rtol", "hmin", "hmax"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0):
                out.append(f"{name} {value} must be finite and >= 0")
        if self.error_scale not in ERROR_SCALES:
            out.append(f"error scale '{self.error_scale}' is not one of "
                       f"{', '.join(ERROR_SCALES)}")
        if self.error_outputs not in ERROR_OUTPUTS:
            out.append(f"error outputs '{self.error_outputs}' is not one of "
                       f"{', '.join(ERROR_OUTPUTS)}")
        if self.trailing_interpolation not in TRAILING_INTERPOLATIONS:
            out.append(f"trailing interpolation '{self.trailing_interpolation}' is not one "
                       f"of {', '.join(TRAILING_INTERPOLATIONS)}")
        elif self.trailing_interpolation == "quadratic" and self.extrapolation != "linear":
            out.append("trailing interpolation 'quadratic' needs extrapolation 'linear'")
        if self.atol == 0 and self.rtol == 0:
            out.append("atol and rtol are both 0: no error is within tolerance")
        if (self.hmin or 0) > (self.hmax if self.hmax is not None else math.inf):
            out.append(f"hmin {self.hmin} s exceeds hmax {self.hmax} s")
        for name, period in self.sample_periods.items():
            if name not in instance_names:
                out.append(f"sample period for unknown instance '{name}'")
            elif not (math.isfinite(period) and period > 0):
                out.append(f"sample period of '{name}' must be > 0, got {period}")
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


class RunFailedError(Exception):
    """An FMU failed after the first macro step. `columns` hold what was recorded before
    the failing call; `metadata["failed"]` gives the time (the start of the failing
    step, or the output instant whose values could not be read), the instance and the
    FMU's message."""

    def __init__(self, error: Exception, columns: dict[str, np.ndarray], metadata: dict):
        failed = metadata["failed"]
        super().__init__(f"failed at t = {failed['time']:g} s: {error}")
        self.error, self.columns, self.metadata = error, columns, metadata


class _Reader:
    """One batch of outputs (one FMI get call), into connections idx."""

    __slots__ = ("get", "idx", "instance", "kind", "refs")

    def __init__(self, instance: str, kind: str, refs: list[int], idx: list[int],
                 get: Callable[[], list]):
        self.instance, self.kind, self.refs, self.idx, self.get = instance, kind, refs, idx, get


class _Writer:
    """One batch of inputs (one FMI set call), from connections idx. A batch whose values
    have not changed since it was last written is not written again: an FMU's inputs keep
    their values."""

    __slots__ = ("idx", "instance", "kind", "last", "put", "refs", "through")

    def __init__(self, instance: str, kind: str, refs: list[int], idx: list[int],
                 put: Callable[[list], None], through: bool):
        self.instance, self.kind, self.refs, self.idx, self.put = instance, kind, refs, idx, put
        self.through = through  # some output depends on these inputs directly
        self.last = None

    def write(self, values: list) -> None:
        if values != self.last:
            self.put(values)
            self.last = values


class _Ports:
    """One instance's connected ports as batches: one FMI call per type and direction."""

    def __init__(self, master: Master, name: str):
        inst = master.system.instances[name]
        self.name = name
        self.readers: list[_Reader] = []
        self.writers: list[_Writer] = []
        through = feedthrough_inputs(inst)
        for kind in RawCalls.KINDS:
            outs = [(inst.variable(c.output).valueReference, i)
                    for i, c in enumerate(master.connections)
                    if c.source == name and inst.variable(c.output).type == kind]
            ins = [(inst.variable(c.input).valueReference, i)
                   for i, c in enumerate(master.connections)
                   if c.target == name and inst.variable(c.input).type == kind]
            if outs:
                refs = [v for v, _ in outs]
                self.readers.append(_Reader(name, kind, refs, [i for _, i in outs],
                                            inst.calls.getter(kind, refs)))
            if ins:
                refs = [v for v, _ in ins]
                names = {master.connections[i].input for _, i in ins}
                self.writers.append(_Writer(name, kind, refs, [i for _, i in ins],
                                            inst.calls.setter(kind, refs),
                                            bool(names & through)))
        # what propagation writes: inputs of other instances' outputs do not change now
        self.through_writers = [w for w in self.writers if w.through]

    def read(self, values) -> None:
        """Into `values` (a list or an array), at each connection's index."""
        for reader in self.readers:
            for i, v in zip(reader.idx, reader.get(), strict=True):
                values[i] = v

    def write(self, values, writers: list[_Writer] | None = None) -> None:
        for writer in self.writers if writers is None else writers:
            writer.write([values[i] for i in writer.idx])

    def forget(self) -> None:
        """The FMU's inputs may have changed behind the master's back (a state restored)."""
        for writer in self.writers:
            writer.last = None


class _Batch:
    """One input batch of one instance in one micro step, with each value's rule."""

    __slots__ = ("fractions", "idx", "rules", "uniform", "writer")

    def __init__(self, writer: _Writer, rules: list[int], fractions: list[float]):
        """fractions: for FRESH_MIDPOINT, where the target's step midpoint lies in the
        source's step just taken (0.5 when both step alike)."""
        self.writer, self.rules, self.idx = writer, rules, writer.idx
        self.fractions = fractions
        self.uniform = rules[0] if len(set(rules)) == 1 else None

    def values(self, current: list, slope: list, when: list, fresh: list | None,
               t_mid: float) -> list:
        if self.uniform == HOLD:
            return [current[i] for i in self.idx]
        if self.uniform == EXTRAPOLATE:
            return [current[i] + slope[i] * (t_mid - when[i]) for i in self.idx]
        out = []
        for rule, i, fraction in zip(self.rules, self.idx, self.fractions, strict=True):
            if rule == HOLD:
                out.append(current[i])
            elif rule == EXTRAPOLATE:
                out.append(current[i] + slope[i] * (t_mid - when[i]))
            elif rule == FRESH:
                out.append(fresh[i])
            else:
                out.append(current[i] + (fresh[i] - current[i]) * fraction)
        return out


@dataclass
class _Turn:
    """One instance stepping in one micro step."""
    name: str
    do_step: Callable[[float, float, bool], None]
    h: float  # at the settings' macro step
    substeps: int
    batches: list[_Batch]
    ports: _Ports


@dataclass
class _MicroStep:
    reads: list[_Ports]  # the sources due: their outputs are new at this micro time
    turns: list[_Turn]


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
        # the instances that may return early from fmi3DoStep (earlyReturnAllowed)
        self.early = [n for n, i in system.instances.items() if i.calls.returns_early]
        refused = refusals(self) + self._early_return_refusals()
        if refused:
            raise ValueError("; ".join(refused))
        # doStep's noSetFMUStatePriorToCurrentPoint: true only if no state from before
        # the current point is ever restored; iterative coupling restores the macro step's
        # start after each pass, step doubling its step's, an early return its piece's
        self.no_set_prior = not (settings.iterative or settings.step_control == "richardson"
                                 or self.early)
        self.early_returns: list[float] = []  # where a step ended early (FMI 3)
        self.rank = {name: i for i, name in enumerate(system.order)}
        self.discrete = np.array([system.instances[c.source].variable(c.output).variability
                                  in ("discrete", "fixed", "constant")
                                  for c in self.connections], bool)
        self.ports = {name: _Ports(self, name) for name in system.instances}
        rates = {n: settings.substeps.get(n, 1) for n in system.instances}
        self._micro_count = math.lcm(*rates.values())
        self._period = {n: self._micro_count // r for n, r in rates.items()}  # in micro steps
        self._order_ports = [self.ports[n] for n in system.order]
        # targets to set again after a propagation pass: a source visited after them
        backward = {c.target for c in self.connections
                    if self.rank[c.source] >= self.rank[c.target]}
        self._backward_ports = [self.ports[n] for n in sorted(backward, key=self.rank.get)]
        self._plan = [self._micro_step_plan(j) for j in range(self._micro_count)]
        # each connection's last value, the time it was read, and the slope to it from the
        # value before (linear extrapolation): plain lists, indexed by connection
        n = len(self.connections)
        self._current, self._when, self._slope = [0.0] * n, [0.0] * n, [0.0] * n
        # the order of each input's rule: 1 where it is extrapolated along a line (the
        # indicator compares the source's new value with that line at its time)
        self._rule_order = [0.0 if self.discrete[i] or settings.extrapolation == "zoh"
                            else 1.0 for i in range(n)]
        self.indicator = Indicator(n)
        self.executor = NativeExecutor.create(self) if settings.native else None
        self.iterations_total = 0
        self.unconverged_steps = 0
        self.calls = {n: {"doStep": 0, "getFMUstate": 0, "setFMUstate": 0}
                      for n in system.instances}

    def _early_return_refusals(self) -> list[str]:
        """An early return is taken by rolling every instance back to the piece's start
        (advance_fixed): fixed steps only, and every instance must get and set its state."""
        early = self.early
        if not early:
            return []
        if self.settings.step_control != "none":
            return [f"{', '.join(early)} may return early from fmi3DoStep, which step control "
                    f"'{self.settings.step_control}' does not take (earlyReturn auto or "
                    "never, FmuInstance's early_return None or False: the FMU then steps as "
                    "without events)"]
        unable = [n for n, i in self.system.instances.items()
                  if not i.description.coSimulation.canGetAndSetFMUstate]
        if unable:
            return [f"{', '.join(early)} may return early from fmi3DoStep, and the master "
                    f"then rolls every instance back, which {', '.join(unable)} cannot do "
                    "(canGetAndSetFMUState false)"]
        return []

    def _micro_step_plan(self, j: int) -> _MicroStep:
        s = self.settings
        seidel, linear = s.algorithm == "gauss-seidel", s.extrapolation == "linear"
        due = [n for n in self.system.order if j % self._period[n] == 0]
        turns, stepped = [], set()
        for name in due:
            ports = self.ports[name]
            batches = []
            h = s.macro_step / s.substeps.get(name, 1)
            for writer in ports.writers:
                rules, fractions = [], []
                for i in writer.idx:
                    source = self.connections[i].source
                    if self.discrete[i]:
                        rules.append(HOLD)  # it changes only at the ends of steps
                    elif seidel and source in stepped:
                        rules.append(FRESH_MIDPOINT if linear else FRESH)
                    else:
                        rules.append(EXTRAPOLATE if linear else HOLD)
                    # the source stepped from the same instant: this step's midpoint, as a
                    # fraction of the source's step (not 0.5 when the rates differ)
                    h_source = s.macro_step / s.substeps.get(source, 1)
                    fractions.append(0.5 * h / h_source)
                batches.append(_Batch(writer, rules, fractions))
            turns.append(_Turn(name, self.system.instances[name].calls.do_step, h,
                               s.substeps.get(name, 1), batches, ports))
            stepped.add(name)
        return _MicroStep([self.ports[n] for n in due] if j else [], turns)

    # ---- values -------------------------------------------------------------------------
    def propagate(self, values, names=None):
        """Make the connected outputs consistent with each other now: in feedthrough order,
        set the inputs outputs depend on directly, then read the outputs. Returns the
        coupled values (a list, or the array given). The other inputs are set when their
        instance steps next. names: only these instances (the others are not at this
        time: instances of a fixed sample period between their samples)."""
        for ports in self._order_ports:
            if names is None or ports.name in names:
                ports.write(values, ports.through_writers)
                ports.read(values)
        for ports in self._backward_ports:
            if names is None or ports.name in names:
                ports.write(values, ports.through_writers)
        return values

    # ---- counted FMI calls (the step-control runs report them) ---------------------------
    def do_step(self, name: str, step, t: float, h: float) -> None:
        self.calls[name]["doStep"] += 1
        step(t, h, self.no_set_prior)

    def count_state(self, name: str, kind: str) -> None:
        self.calls[name][f"{kind}FMUstate"] += 1

    def get_state(self, name: str):
        self.count_state(name, "get")
        return self.system.instances[name].slave.getFMUstate()

    def set_state(self, name: str, state) -> None:
        self.count_state(name, "set")
        self.system.instances[name].slave.setFMUstate(state)
        self.ports[name].forget()

    def _start_history(self, values: list, t: float) -> None:
        self._current, self._when = list(values), [t] * len(values)
        self._slope = [0.0] * len(values)
        self.indicator.reset(values)

    def _sample(self, idx: list[int], values, t: float) -> None:
        """Connections idx have new source values at t: keep them and their slopes, and
        the indicator: how far the rule's prediction for t was from the value (as
        executor.c's `observe`)."""
        current, when, slope, order = self._current, self._when, self._slope, self._rule_order
        add = self.indicator.add
        for i, v in zip(idx, values, strict=True):
            if t > when[i]:
                add(i, v - (current[i] + order[i] * slope[i] * (t - when[i])), v)
                slope[i] = (v - current[i]) / (t - when[i])
                when[i] = t
            current[i] = v

    def _inputs_for(self, fraction: float, at_t, before, fresh, fresh_mask):
        """Coupled values for a sub-step whose midpoint is T + fraction H (iteration)."""
        linear = self.settings.extrapolation == "linear"
        out = at_t.copy()
        continuous = ~self.discrete
        if linear:
            out[continuous] = (at_t + (at_t - before) * fraction)[continuous]
        if fresh is not None:
            use = fresh_mask & continuous
            out[use] = (at_t + (fresh - at_t) * fraction)[use] if linear else fresh[use]
        return out

    def _step_instance(self, name: str, t: float, H: float, at_t, before, fresh,
                       fresh_mask) -> None:
        """All of one instance's sub-steps in a macro step, inputs from the iteration."""
        n = self.settings.substeps.get(name, 1)
        h = H / n
        ports = self.ports[name]
        step = self.system.instances[name].calls.do_step
        for j in range(n):
            if ports.writers:
                ports.write(self._inputs_for((j + 0.5) / n, at_t, before, fresh, fresh_mask))
            self.do_step(name, step, t + j * h, h)

    # ---- one macro step -----------------------------------------------------------------
    def step(self, t: float, at_t, before, H: float | None = None):
        """Advance every instance from t to t + H (by default the macro step); returns the
        coupled values at t + H. On entry the inputs hold at_t (the last propagation)."""
        H = self.settings.macro_step if H is None else H
        if self.settings.iterative:
            new = self._iterate(t, np.asarray(at_t, float), np.asarray(before, float), H)
            self._sample(range(len(new)), new.tolist(), t + H)
            return new
        if self.executor is not None:
            return self.executor.macro_step(t, H)
        return self._micro_steps(t, H)

    def _micro_steps(self, t: float, H: float) -> list:
        """One macro step as micro steps at the finest rate (see the module's docstring).
        Linear extrapolation uses each source's own last two values and their times."""
        micro = H / self._micro_count
        current, when, slope = self._current, self._when, self._slope
        sample, no_set_prior = self._sample, self.no_set_prior
        for j, plan in enumerate(self._plan):
            tj = t + j * micro
            for ports in plan.reads:
                for reader in ports.readers:
                    sample(reader.idx, reader.get(), tj)
            fresh = current[:] if self.settings.algorithm == "gauss-seidel" else None
            for turn in plan.turns:
                h = H / turn.substeps
                t_mid = tj + 0.5 * h
                for batch in turn.batches:
                    batch.writer.write(batch.values(current, slope, when, fresh, t_mid))
                turn.do_step(tj, h, no_set_prior)
                if fresh is not None:
                    turn.ports.read(fresh)
        # the macro point t + H, where every source is
        values = self.propagate(current[:])
        sample(range(len(values)), values, t + H)
        return values

    def _iterate(self, t: float, at_t: np.ndarray, before: np.ndarray, H: float,
                 names=None) -> np.ndarray:
        """One iterated macro step of the instances `names` (all by default)."""
        s = self.settings
        instances = {n: self.system.instances[n] for n in (names or self.system.instances)}
        states = {n: self.get_state(n) for n in instances}
        guess = at_t.copy() if s.extrapolation == "zoh" else 2 * at_t - before
        every = np.ones(len(self.connections), bool)
        try:
            for k in range(s.max_iterations):
                if k:
                    for n in instances:
                        self.set_state(n, states[n])
                for name in instances:
                    self._step_instance(name, t, H, at_t, before, guess, every)
                new = self.propagate(at_t.copy(), names)
                self.iterations_total += 1
                change = np.max(np.abs(new - guess) / (1.0 + np.abs(new)), initial=0.0)
                guess = new
                if change <= s.tolerance:
                    return new
            self.unconverged_steps += 1
            return guess
        finally:
            self.system.free_states(states)

    # ---- a run --------------------------------------------------------------------------
    def _recorder(self, record: list[tuple[str, str]]):
        """A function returning the recorded values now: one get call per instance and
        type (all of them in one call into C with the executor)."""
        groups: dict[tuple[str, str], tuple[list[int], list[int]]] = {}
        for k, (name, var) in enumerate(record):
            v = self.system.instances[name].variable(var)
            refs, cols = groups.setdefault((name, v.type), ([], []))
            refs.append(v.valueReference)
            cols.append(k)
        size = len(record)
        if self.executor is not None:
            return self.executor.recorder([(name, kind, refs, cols) for (name, kind), (
                refs, cols) in groups.items()], size)
        readers = [(self.system.instances[name].calls.getter(kind, refs), cols)
                   for (name, kind), (refs, cols) in groups.items()]

        def read() -> list[float]:
            row = [0.0] * size
            for get, cols in readers:
                for col, value in zip(cols, get(), strict=True):
                    row[col] = value
            return row
        return read

    def check_run(self, stop_time: float, record: list[tuple[str, str]],
                  output_interval: float | None = None, start_time: float = 0.0,
                  grid: bool | None = None) -> tuple[int, int]:
        """Macro steps in the run and between outputs; ValueError naming what is wrong.
        grid: whether the run is on the macro step's grid (default: without step control,
        which needs no whole number of steps)."""
        H = self.settings.macro_step
        if grid is None:
            grid = self.settings.step_control == "none"
        steps = round((stop_time - start_time) / H)
        if not grid:
            if not (math.isfinite(stop_time) and stop_time > start_time):
                raise ValueError(f"the stop time {stop_time} s is not after the start time "
                                 f"{start_time} s")
            steps, every = 0, 0
        elif steps < 1 or abs(steps * H - (stop_time - start_time)) > 1e-9 * max(1, stop_time):
            raise ValueError(f"the macro step {H} s does not divide the run "
                             f"{start_time}..{stop_time} s")
        every = 1 if output_interval is None or not grid else round(output_interval / H)
        if grid and (every < 1 or abs(every * H - (output_interval or H))
                     > 1e-9 * every * H):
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
        number of macro steps; under step control, its instants) and at stop_time. The
        metadata's reached_time is where the FMUs were stepped to (an interrupted or
        failed run: past its last row, maybe). progress(t) returning False stops the run
        early (what was recorded is kept and the metadata says so). An FMU failing a later
        macro step raises RunFailedError with what was recorded before it; failing the
        first, the FMI error itself. The metadata's coupling_error is the indicator per
        connection (estimate.py)."""
        if self.settings.step_control == "none":
            self.check_run(stop_time, record, output_interval, start_time)
            stepper = FixedSteps(self, start_time, stop_time, output_interval)
        else:
            self.check_run(stop_time, record, None, start_time, grid=False)
            stepper = Controlled(self, start_time, stop_time, output_interval)
        self.stepper = stepper  # the last run's (its trace, its counts)
        self.early_returns = []
        for inst in self.system.instances.values():
            inst.calls.entered = 0
        read = self._recorder(record)
        for ports in self.ports.values():
            ports.forget()
        at_t = self.propagate([0.0] * len(self.connections))
        at_t = self.propagate(at_t)  # once more: outputs read before their inputs were set
        self._at_t = self._before = at_t
        self._start_history(at_t, start_time)  # no slope yet
        if self.executor is not None:
            self.executor.forget()
            self.executor.start(at_t, start_time)
        times, rows, windows = [], [], []
        started = clock.perf_counter()
        interrupted = False
        terminated: dict | bool = False
        failure: Exception | None = None
        failed: dict | bool = False
        t, row_due, first = start_time, True, True
        while True:
            reached = t  # where the FMUs are: the metadata's reached_time
            try:
                if row_due:  # and the stop time's, whatever the interval
                    row = read()  # before the time: a failed read records neither
                    times.append(t)
                    rows.append(row)
                    if self.settings.error_columns:
                        windows.append(self.indicator.window())
                if stepper.done(t):
                    break
                if progress is not None and not progress(t):
                    interrupted = True
                    break
                t, row_due = stepper.advance(t)
                first = False
            except TerminateSimulation as request:  # the FMU's wish: the run ends here
                terminated = {"time": request.time, "instance": request.instance,
                              "message": str(request)}
                break
            except Exception as error:
                error = explained(error, self.system.instances.values())
                if first:  # nothing computed yet: the FMU refused the set-up
                    raise error from None
                failure = error
                failed = {"time": reached, "instance": getattr(error, "instance", None),
                          "message": str(error)}
                break
        if progress is not None and not interrupted and failure is None and not terminated:
            progress(t)
        data = np.array(rows, float).reshape(len(rows), len(record))
        columns = {"time": np.array(times)}
        columns |= {f"{n}.{v}": data[:, i] for i, (n, v) in enumerate(record)}
        names = [str(c) for c in self.connections]
        if self.settings.error_columns:
            errors = np.array(windows, float).reshape(len(windows), len(names))
            columns |= {f"coupling_error[{name}]": errors[:, i]
                        for i, name in enumerate(names)}
        metadata = {"settings": asdict(self.settings), "start_time": start_time,
                    "stop_time": stop_time, "reached_time": float(reached),
                    "interrupted": interrupted, "failed": failed,
                    "wall_time_s": round(clock.perf_counter() - started, 3),
                    "executor": "C" if self.executor is not None else "Python",
                    "iterations": self.iterations_total,
                    "unconverged_steps": self.unconverged_steps,
                    "connections": names,
                    "order": self.system.order,
                    "coupling_error": self.indicator.summary(names)} | stepper.metadata()
        if self.early:
            metadata["early_returns"] = list(self.early_returns)
        events = self.event_mode_entries()
        if events:
            metadata["event_mode_entered"] = events
        if terminated:
            metadata["terminated"] = terminated
        if failure is not None:
            raise RunFailedError(failure, columns, metadata)
        return columns, metadata

    def event_mode_entries(self) -> dict[str, int]:
        """Per instance using Event Mode: its fmi3EnterEventMode calls in the last run."""
        return {n: i.calls.entered + (self.executor.entered(n) if self.executor else 0)
                for n, i in self.system.instances.items() if i.calls.event_mode}

    def advance_fixed(self, t: float, H: float) -> None:
        """One macro step (or part of one, cut at an event) of a fixed-step run. With an
        instance that may return early (FMI 3.0): the step from saved FMU states; if one
        returns early at e (lastSuccessfulTime), every instance is restored and the step
        is cut as FixedSteps cuts a step holding an announced event: at e and at every
        announced event inside the step (the APEs' samples, so that sub-stepped instances
        keep landing on them), each piece itself cut again should one return early."""
        if not self.early:
            self._advance(t, H)
            return
        saved = ({n: self.get_state(n) for n in self.system.instances}, self.history(),
                 self._at_t, self._before)
        try:
            self._advance(t, H)
            return
        except EarlyReturn as early:
            self._roll_back(saved)
            instant = early.time  # strictly inside the step: RawCalls checked
        finally:
            self.system.free_states(saved[0])
        end = t + H
        events = getattr(self.stepper, "events", {})
        while True:
            ahead = [instant] if FixedSteps.inside(instant, t, end) else []
            mark = min([get() for get in events.values()] + ahead, default=None)
            if not FixedSteps.inside(mark, t, end):
                break
            self.advance_fixed(t, mark - t)
            if mark == instant:
                self.early_returns.append(mark)
            t = mark
        self.advance_fixed(t, end - t)

    def _advance(self, t: float, H: float) -> None:
        new = self.step(t, self._at_t, self._before, H)
        self._before, self._at_t = self._at_t, new

    def _roll_back(self, saved) -> None:
        """Every instance and the coupled values' history as they were (advance_fixed)."""
        states, history, self._at_t, self._before = saved
        for n, state in states.items():
            self.set_state(n, state)
        self.restore_history(history)

    def history(self):
        """The coupled values' history and the indicator, to restore after a rollback."""
        return (self._current[:], self._when[:], self._slope[:], self.indicator.snapshot())

    def restore_history(self, saved) -> None:
        current, when, slope, indicator = saved
        self._current[:], self._when[:], self._slope[:] = current, when, slope
        self.indicator.restore(indicator)
