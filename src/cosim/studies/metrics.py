"""Metrics: reductions of one run's recorded variables to numbers, each with its unit.

Kinds (`window = [from, to]` in s limits the samples; `factor` multiplies the result, an
expression of the run's values, e.g. "degrees(1)" to report radians in degrees):
- `max_abs`, `max`, `min`, `rms`, `mean`, `swing` (max - min): over the window;
- `final`: the last recorded value;
- `first_time`: the first time `variable condition` holds (condition "> 0", "<= 1e-3"...);
  NaN if it never does;
- `after_insertions`: the peak |x| within `after` s of each particle insertion (each time
  `counter` rises): columns NAME_1 .. NAME_count (NaN past the last one) and NAME, the worst;
- `rms_between_insertions`: the RMS of x with `after` s after each insertion left out;
- `expression`: a value computed from the metrics before it and the run's values
  (comparisons give 1 or 0: "peak_over_eq1 > 2").
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass

import numpy as np

from cosim.studies import expressions

KINDS = ("max_abs", "max", "min", "rms", "mean", "swing", "final", "first_time", "after_insertions",
         "rms_between_insertions", "expression")
CONDITIONS = {">": operator.gt, ">=": operator.ge, "<": operator.lt, "<=": operator.le,
              "==": operator.eq, "!=": operator.ne}


@dataclass(frozen=True)
class Metric:
    name: str
    kind: str
    unit: str
    variable: str = ""
    window: tuple[str, str] | None = None
    factor: str = "1"
    condition: str = ""
    counter: str = ""
    after: float = 0.0
    count: int = 0
    expression: str = ""

    def columns(self) -> list[str]:
        if self.kind == "after_insertions":
            return [self.name] + [f"{self.name}_{i + 1}" for i in range(self.count)]
        return [self.name]

    def evaluate(self, columns: dict[str, np.ndarray], values: dict[str, float]
                 ) -> dict[str, float]:
        if self.kind == "expression":
            return {self.name: expressions.evaluate(self.expression, values)}
        for needed in filter(None, (self.variable, self.counter)):
            if needed not in columns:
                raise KeyError(f"metric {self.name}: '{needed}' is not recorded by the "
                               "scenario")
        t = columns["time"]
        x = np.asarray(columns[self.variable], float)
        mask = np.ones_like(t, bool)
        if self.window is not None:
            start, stop = (expressions.evaluate(w, values) for w in self.window)
            mask = (t >= start) & (t <= stop)
        factor = expressions.evaluate(self.factor, values)
        if self.kind in ("after_insertions", "rms_between_insertions"):
            insertions = t[1:][np.diff(np.asarray(columns[self.counter], float)) > 0]
            near = [(t >= ti) & (t <= ti + self.after) for ti in insertions]
            if self.kind == "after_insertions":
                peaks = [float(np.max(np.abs(x[m & mask]))) * factor if (m & mask).any()
                         else math.nan for m in near][:self.count]
                peaks += [math.nan] * (self.count - len(peaks))
                worst = max((p for p in peaks if not math.isnan(p)), default=math.nan)
                return {self.name: worst} | {f"{self.name}_{i + 1}": p
                                             for i, p in enumerate(peaks)}
            for m in near:
                mask &= ~m
            return {self.name: rms(x[mask]) * factor}
        x, t = x[mask], t[mask]
        if self.kind == "first_time":
            symbol, _, threshold = self.condition.partition(" ")
            hits = CONDITIONS[symbol](x, float(threshold))
            return {self.name: float(t[np.argmax(hits)]) * factor if hits.any() else math.nan}
        if x.size == 0:
            return {self.name: math.nan}
        reduce = {"max_abs": lambda v: np.max(np.abs(v)), "max": np.max, "min": np.min,
                  "rms": rms, "mean": np.mean, "swing": np.ptp, "final": lambda v: v[-1]}[self.kind]
        return {self.name: float(reduce(x)) * factor}


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def metric_from_table(spec: dict) -> Metric:
    """A [[metrics]] table as a Metric; ValueError saying what is wrong."""
    name, kind = spec.get("name"), spec.get("kind")
    if not name or "." in name:
        raise ValueError("needs a name without a dot")
    if kind not in KINDS:
        raise ValueError(f"kind '{kind}' (one of {', '.join(KINDS)})")
    if "unit" not in spec:
        raise ValueError("needs a unit ('1' for a pure number)")
    if kind == "expression":
        expressions.parse(str(spec.get("expression", "")))
    elif not spec.get("variable"):
        raise ValueError("needs the variable it reduces (instance.variable)")
    if kind == "first_time":
        symbol, _, threshold = str(spec.get("condition", "")).partition(" ")
        try:
            float(threshold)
        except ValueError:
            symbol = ""
        if symbol not in CONDITIONS:
            raise ValueError("condition must be like '> 0' (an operator, a space, a number)")
    if kind in ("after_insertions", "rms_between_insertions") and (
            not spec.get("counter") or not float(spec.get("after", 0)) > 0):
            raise ValueError("needs counter (e.g. tether.n_particles) and after > 0 s")
    if kind == "after_insertions" and not int(spec.get("count", 0)) > 0:
        raise ValueError("needs count > 0: how many insertions to report")
    window = spec.get("window")
    if window is not None:
        if len(window) != 2:
            raise ValueError("window = [from, to]")
        window = (str(window[0]), str(window[1]))
        for w in window:
            expressions.parse(w)
    factor = str(spec.get("factor", "1"))
    expressions.parse(factor)
    return Metric(name=name, kind=kind, unit=str(spec["unit"]),
                  variable=spec.get("variable", ""), window=window, factor=factor,
                  condition=str(spec.get("condition", "")), counter=spec.get("counter", ""),
                  after=float(spec.get("after", 0.0)), count=int(spec.get("count", 0)),
                  expression=str(spec.get("expression", "")))


def evaluate_all(metrics: list[Metric], columns: dict[str, np.ndarray],
                 values: dict[str, float]) -> dict[str, float]:
    out, failures = evaluate_each(metrics, columns, values)
    if failures:
        raise ValueError("; ".join(f"metric {k}: {v}" for k, v in failures.items()))
    return out


def evaluate_each(metrics: list[Metric], columns: dict[str, np.ndarray],
                  values: dict[str, float]) -> tuple[dict[str, float], dict[str, str]]:
    """Every metric that can be computed, and why the others could not: a metric that
    fails is NaN (its columns) and does not stop the others."""
    out: dict[str, float] = {}
    failures: dict[str, str] = {}
    for metric in metrics:
        try:
            out |= metric.evaluate(columns, values | out)
        except Exception as error:
            failures[metric.name] = f"{type(error).__name__}: {error}"
            out |= dict.fromkeys(metric.columns(), math.nan)
    return out, failures
