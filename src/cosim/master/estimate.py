"""The coupling error of a run, estimated while it runs, and the step-size rule.

**The indicator** (every run, fixed step included; no rollback). An input is given its
source's value held (`zoh`) or extrapolated along the line through the source's last two
values (`linear`). Each time a source produces a new value y(t), the master compares it
with what its rule predicted for t from the values before: the held value, or the line
evaluated at t. That difference is how far the input was from its source at the end of
the step over which it was held or extrapolated. It is O(H) for zoh and O(H^2) for linear
(the extrapolation's own error), per connection; kept as its largest value, its RMS over
the samples and the source's range over the run (min..max of the values it produced), so
a relative error can be stated. Inputs of discrete variability are held whatever the rule.

Where the two ends of a connection step at different rates the indicator is measured at
the source's instants, so for a target slower than its source it is the error of one
source step, not of the target's longer hold.

**The step rule** (MasterSim's): h_new = h clamp(0.9 err^(-1/q), 0.2, 2), err the weighted
RMS error (1 means on the tolerance), q the order in h of the quantity it measures:
- step doubling (`richardson`): the difference between one step and two half steps is the
  local error, O(h^(p+1)) for a coupling of global order p: zoh is first order (q = 2, the
  square root), linear second (q = 3);
- the indicator (`indicator`): O(h) for zoh (q = 1), O(h^2) for linear (q = 2).
"""

from __future__ import annotations

import math

import numpy as np

SAFETY, SHRINK, GROW = 0.9, 0.2, 2.0


def next_step(h: float, err: float, order: float) -> float:
    """MasterSim's rule: the step after one of size h whose weighted error was `err`."""
    if err <= 0.0 or not math.isfinite(err):
        return h * (GROW if err <= 0.0 else SHRINK)
    return h * min(GROW, max(SHRINK, SAFETY * err ** (-1.0 / order)))


def weighted_squares(a, b, atol: float, rtol: float, span=None, total: float = 0.0
                     ) -> float:
    """total plus the sum of ((a - b) / (atol + rtol max(|a|, |b|, span)))^2, added in
    index order: one fixed order, which executor.c's NORM follows to the bit (numpy's
    pairwise sum differs beyond 8 values). span: per value, the range its source has
    produced (error_scale "range"), so a signal passing through zero is held to rtol of
    its swing there, not to atol alone."""
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        size = abs(x)
        if abs(y) > size:
            size = abs(y)
        if span is not None and span[k] > size:
            size = span[k]
        q = (x - y) / (atol + rtol * size)
        total += q * q
    return total


def weighted_rms(a, b, atol: float, rtol: float, span=None) -> float:
    """RMS of (a - b) / (atol + rtol max(|a|, |b|, span)): 1 is on the tolerance
    (weighted_squares' sum)."""
    a, b = np.asarray(a, float).tolist(), np.asarray(b, float).tolist()
    if not a:
        return 0.0
    span = None if span is None else np.asarray(span, float).tolist()
    return math.sqrt(weighted_squares(a, b, atol, rtol, span) / len(a))


class Indicator:
    """Per connection: the largest and summed-square indicator, the samples, the source's
    range, and the largest since `window()` was last read (for the optional columns).
    numpy arrays, so the C executor updates the same memory."""

    FIELDS = ("largest", "squares", "count", "low", "high", "recent")

    def __init__(self, n: int):
        size = max(1, n)
        self.n = n
        self.largest, self.squares, self.count, self.recent = (np.zeros(size) for _ in range(4))
        self.low, self.high = np.full(size, np.inf), np.full(size, -np.inf)

    def reset(self, values) -> None:
        for array in (self.largest, self.squares, self.count, self.recent):
            array[:] = 0.0
        self.low[:] = np.inf
        self.high[:] = -np.inf
        self.seen(range(self.n), values)

    def seen(self, idx, values) -> None:
        """Values the sources produced (the range only)."""
        for i, v in zip(idx, values, strict=True):
            self.low[i] = min(self.low[i], v)
            self.high[i] = max(self.high[i], v)

    def add(self, i: int, error: float, value: float) -> None:
        """The Python loop's twin of executor.c's `observe`."""
        error = abs(error)
        if error > self.largest[i]:
            self.largest[i] = error
        if error > self.recent[i]:
            self.recent[i] = error
        self.squares[i] += error * error
        self.count[i] += 1.0
        if value < self.low[i]:
            self.low[i] = value
        if value > self.high[i]:
            self.high[i] = value

    def snapshot(self) -> list[np.ndarray]:
        return [getattr(self, f).copy() for f in self.FIELDS]

    def restore(self, saved: list[np.ndarray]) -> None:
        for f, array in zip(self.FIELDS, saved, strict=True):
            getattr(self, f)[:] = array

    def window(self) -> np.ndarray:
        """The largest indicator per connection since the last call."""
        out = self.recent[:self.n].copy()
        self.recent[:] = 0.0
        return out

    def summary(self, names: list[str]) -> list[dict]:
        """Per connection: largest and RMS error, absolute and relative to the source's
        range (None where the source never changed)."""
        out = []
        for i, name in enumerate(names):
            count = self.count[i]
            rms = math.sqrt(self.squares[i] / count) if count else 0.0
            span = float(self.high[i] - self.low[i]) if self.high[i] >= self.low[i] else 0.0
            out.append({"connection": name, "max": float(self.largest[i]), "rms": rms,
                        "range": span,
                        "max_relative": float(self.largest[i]) / span if span > 0 else None,
                        "rms_relative": rms / span if span > 0 else None,
                        "samples": int(count)})
        return out


def worst(summary: list[dict], count: int = 3) -> list[dict]:
    """The connections with the largest relative error, largest first."""
    rated = [s for s in summary if s["max_relative"] is not None]
    return sorted(rated, key=lambda s: -s["max_relative"])[:count]


def describe(entry: dict) -> str:
    """One line for `cosim run`'s summary."""
    return (f"{entry['connection']}: largest {entry['max']:.3g} "
            f"({100 * entry['max_relative']:.3g} % of its range {entry['range']:.3g}), "
            f"RMS {entry['rms']:.3g}")
