"""Exact stepping of small linear systems with inputs held over the step (ZOH).

x(t + h) = Ad x(t) + Bd u, with [Ad Bd; 0 I] = expm([A B; 0 0] h). Exact for any h, so a
10 Hz mode is as right at a 0.02 s communication step as at 0.0001 s.

The step works on plain floats: these systems have two states, and numpy's per-call cost
(about a microsecond per small product) would be most of an FMU step.

The exponential is `expm` below (Higham's scaling and squaring, Pade 13) on numpy, not
scipy.linalg.expm: on the shared two-core machine scipy's OpenBLAS took 7.8 ms for this
4 x 4 block (its threads waking), 25 us with one thread, and this one takes tens of us.
A fixed step pays it once (cached); a master varying its step pays it at every new h.
The object is immutable after construction (A, B and a cache that is a function of h),
so a copy of the core, as an FMU state, shares it rather than copying it.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import numpy as np

CACHE_SIZE = 16  # step sizes kept; a master varying its step clears it


# Higham (2005), "The scaling and squaring method for the matrix exponential revisited"
_PADE13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
           1187353796428800.0, 129060195264000.0, 10559470521600.0, 670442572800.0,
           33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0)
_THETA13 = 5.371920351148152


def expm(a: np.ndarray) -> np.ndarray:
    """The matrix exponential of a small square matrix: scaling and squaring with the
    [13/13] Pade approximant (Higham 2005), the scaling from max(||a^4||^(1/4),
    ||a^5||^(1/5)) rather than ||a|| (Al-Mohy and Higham 2009, Thm 4.2): an input block
    makes ||a|| far larger than a's powers grow, and each needless squaring loses digits."""
    a = np.asarray(a, float)
    if not np.all(np.isfinite(a)):
        return np.full_like(a, np.nan)
    a4 = np.linalg.matrix_power(a, 4)
    d4 = float(np.max(np.sum(np.abs(a4), axis=0))) ** 0.25
    d5 = float(np.max(np.sum(np.abs(a4 @ a), axis=0))) ** 0.2
    alpha = max(d4, d5)
    s = max(0, math.ceil(math.log2(alpha / _THETA13))) if alpha > _THETA13 else 0
    a = a / 2.0 ** s
    b, eye = _PADE13, np.eye(a.shape[0])
    a2 = a @ a
    a4 = a2 @ a2
    a6 = a4 @ a2
    u = a @ (a6 @ (b[13] * a6 + b[11] * a4 + b[9] * a2)
             + b[7] * a6 + b[5] * a4 + b[3] * a2 + b[1] * eye)
    v = (a6 @ (b[12] * a6 + b[10] * a4 + b[8] * a2)
         + b[6] * a6 + b[4] * a4 + b[2] * a2 + b[0] * eye)
    r = np.linalg.solve(v - u, v + u)
    for _ in range(s):
        r = r @ r
    return r


class HeldInputSystem:
    def __deepcopy__(self, memo) -> HeldInputSystem:
        return self  # immutable after construction (module docstring)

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
