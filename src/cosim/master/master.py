"""The co-simulation master: N FMU instances, a connection graph, one macro step H.

Per macro step [T, T + H]:
- **Jacobi**: every instance steps with inputs from the outputs at T.
- **Gauss-Seidel**: instances step in the order their declared direct feedthrough gives,
  each using the outputs at T + H of the instances already stepped (outputs of discrete
  variability, which change at step ends, are taken at T: they held that value inside).
- **Multi-rate**: instance i takes n_i sub-steps of H / n_i (n_i a whole number).
- **Extrapolation** of an input over a sub-step: `zoh` holds the last value; `linear`
  extrapolates from the last two macro points (or, in Gauss-Seidel, interpolates towards
  the fresh value) and holds the line's value at the sub-step's midpoint, which is what
  gives FMUs that hold their inputs a second-order coupling.
- **Iterative (strong) coupling**: the macro step is repeated from saved FMU states, each
  pass with inputs interpolated between T and the last pass's values at T + H, until those
  change by less than the tolerance (or `max_iterations` is reached, which is counted).

After each macro step the connected values are made consistent at T + H along the
feedthrough order (System.propagate). The master knows FMI, not physics.
"""

from __future__ import annotations

import math
import time as clock
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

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


class Interrupted(Exception):
    """The run was stopped (Ctrl-C); what was recorded is kept."""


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
        self.discrete = [system.instances[c.source].variable(c.output).variability
                         in ("discrete", "fixed", "constant") for c in self.connections]
        self._incoming = {name: [i for i, c in enumerate(self.connections) if c.target == name]
                          for name in system.instances}
        self.iterations_total = 0
        self.unconverged_steps = 0

    # ---- one macro step -----------------------------------------------------------------
    def _values(self) -> np.ndarray:
        return np.array([self.system.instances[c.source].get([c.output])[0]
                         for c in self.connections])

    def _input_value(self, i: int, fraction: float, at_t: np.ndarray, before: np.ndarray,
                     fresh: np.ndarray | None) -> float:
        """Connection i's value for a sub-step whose midpoint is T + fraction H."""
        linear = self.settings.extrapolation == "linear"
        if fresh is not None and not self.discrete[i]:  # Gauss-Seidel or an iteration
            return fresh[i] if not linear else at_t[i] + (fresh[i] - at_t[i]) * fraction
        if linear and not self.discrete[i]:
            return at_t[i] + (at_t[i] - before[i]) * fraction
        return at_t[i]

    def _step_instance(self, name: str, t: float, at_t: np.ndarray, before: np.ndarray,
                       fresh: np.ndarray | None, fresh_sources: set[str] | None) -> None:
        inst = self.system.instances[name]
        n = self.settings.substeps.get(name, 1)
        h = self.settings.macro_step / n
        for j in range(n):
            fraction = (j + 0.5) / n
            values = {}
            for i in self._incoming[name]:
                c = self.connections[i]
                use_fresh = fresh is not None and (fresh_sources is None
                                                   or c.source in fresh_sources)
                values[c.input] = self._input_value(i, fraction, at_t, before,
                                                    fresh if use_fresh else None)
            if values:
                inst.set(values)
            inst.step(t + j * h, h)

    def step(self, t: float, at_t: np.ndarray, before: np.ndarray) -> np.ndarray:
        """Advance every instance from t to t + H; returns the coupled values at t + H."""
        s = self.settings
        if s.iterative:
            return self._iterate(t, at_t, before)
        if s.algorithm == "jacobi":
            for name in self.system.instances:
                self._step_instance(name, t, at_t, before, None, None)
        else:
            stepped: set[str] = set()
            fresh = at_t.copy()
            for name in self.system.order:
                self._step_instance(name, t, at_t, before, fresh, stepped)
                stepped.add(name)
                for i, c in enumerate(self.connections):
                    if c.source == name:
                        fresh[i] = self.system.instances[name].get([c.output])[0]
        self.system.propagate()
        return self._values()

    def _iterate(self, t: float, at_t: np.ndarray, before: np.ndarray) -> np.ndarray:
        s = self.settings
        instances = self.system.instances
        states = {n: i.slave.getFMUstate() for n, i in instances.items()}
        guess = at_t if s.extrapolation == "zoh" else 2 * at_t - before
        try:
            for k in range(s.max_iterations):
                if k:
                    for n, i in instances.items():
                        i.slave.setFMUstate(states[n])
                for name in instances:
                    self._step_instance(name, t, at_t, before, guess, None)
                self.system.propagate()
                new = self._values()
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
    def run(self, stop_time: float, record: list[tuple[str, str]],
            output_interval: float | None = None, start_time: float = 0.0,
            progress: Callable[[float], bool] | None = None) -> tuple[dict[str, np.ndarray],
                                                                      dict]:
        """Run to stop_time; record (instance, variable) every output_interval (a whole
        number of macro steps). progress(t) returning False stops the run early (what
        was recorded is kept and the metadata says so)."""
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
            self.system.instances[name].variable(var)  # unknown names fail here
        self.system.propagate()
        at_t = self._values()
        before = at_t.copy()
        times, rows = [], []
        started = clock.perf_counter()
        interrupted = False
        for k in range(steps + 1):
            t = start_time + k * H
            if k % every == 0:
                times.append(t)
                rows.append([self.system.instances[n].get([v])[0] for n, v in record])
            if k == steps:
                break
            if progress is not None and not progress(t):
                interrupted = True
                break
            new = self.step(t, at_t, before)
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
