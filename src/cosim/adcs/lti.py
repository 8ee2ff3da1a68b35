"""Exact stepping of small linear systems with inputs held over the step (ZOH).

x(t + h) = Ad x(t) + Bd u, with [Ad Bd; 0 I] = expm([A B; 0 0] h). Exact for any h, so a
10 Hz mode is as right at a 0.02 s communication step as at 0.0001 s.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm


class HeldInputSystem:
    def __init__(self, A: np.ndarray, B: np.ndarray):
        self.A = np.atleast_2d(np.asarray(A, float))
        self.B = np.asarray(B, float).reshape(self.A.shape[0], -1)
        self._cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def matrices(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        if h not in self._cache:
            n, m = self.B.shape
            block = np.zeros((n + m, n + m))
            block[:n, :n] = self.A
            block[:n, n:] = self.B
            phi = expm(block * h)
            if len(self._cache) > 16:  # a master varying its step: keep the cache small
                self._cache.clear()
            self._cache[h] = (phi[:n, :n], phi[:n, n:])
        return self._cache[h]

    def step(self, x: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
        Ad, Bd = self.matrices(h)
        return Ad @ x + Bd @ np.atleast_1d(u)
