"""Exact stepping of small linear systems with inputs held over the step (ZOH).

x(t + h) = Ad x(t) + Bd u, with [Ad Bd; 0 I] = expm([A B; 0 0] h). Exact for any h, so a
10 Hz mode is as right at a 0.02 s communication step as at 0.0001 s.

The step works on plain floats: these systems have two states, and numpy's per-call cost
(about a microsecond per small product) would be most of an FMU step.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import numpy as np
from scipy.linalg import expm

CACHE_SIZE = 16  # step sizes kept; a master varying its step clears it


class HeldInputSystem:
    def __init__(self, A, B):
        self.A = np.atleast_2d(np.asarray(A, float))
        self.B = np.asarray(B, float).reshape(self.A.shape[0], -1)
        self._cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._rows: dict[float, tuple[tuple[float, ...], ...]] = {}

    def matrices(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        if h not in self._cache:
            n, m = self.B.shape
            block = np.zeros((n + m, n + m))
            block[:n, :n] = self.A
            block[:n, n:] = self.B
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore")  # overflow is reported below, as an error
                phi = expm(block * h)
            if not np.all(np.isfinite(phi)):
                raise ArithmeticError(f"the exact step over {h} s overflows")
            if len(self._cache) >= CACHE_SIZE:
                self._cache.clear()
            self._cache[h] = (phi[:n, :n], phi[:n, n:])
        return self._cache[h]

    def _coefficients(self, h: float) -> tuple[tuple[float, ...], ...]:
        """Each row of [Ad Bd] as floats."""
        rows = self._rows.get(h)
        if rows is None:
            Ad, Bd = self.matrices(h)
            rows = tuple(tuple(map(float, row)) for row in np.hstack([Ad, Bd]))
            if len(self._rows) >= CACHE_SIZE:
                self._rows.clear()
            self._rows[h] = rows
        return rows

    def step(self, x: Sequence[float], u: Sequence[float], h: float) -> tuple[float, ...]:
        """The state after h; ArithmeticError if it is not finite (the caller keeps its
        state: a step either completes or changes nothing)."""
        rows = self._coefficients(h)
        if len(rows) == 2 and len(rows[0]) == 4:  # two states, two inputs: written out
            (a00, a01, b00, b01), (a10, a11, b10, b11) = rows
            x0, x1 = x
            u0, u1 = u
            out = (a00 * x0 + a01 * x1 + b00 * u0 + b01 * u1,
                   a10 * x0 + a11 * x1 + b10 * u0 + b11 * u1)
        else:
            z = (*x, *u)
            out = tuple(sum(c * v for c, v in zip(row, z, strict=True)) for row in rows)
        if not all(map(math.isfinite, out)):
            raise ArithmeticError(f"the state diverged over a step of {h} s ({out})")
        return out
