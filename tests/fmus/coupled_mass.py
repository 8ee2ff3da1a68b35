"""CoupledMass FMU, written for the master's tests: one mass of the two-mass, three-spring
oscillator split at the middle spring.

    m x'' = -k_wall x + k_coupling (x_other - x)

The other mass's position is an input held over each step; the motion is stepped exactly
(matrix exponential), so any error in a coupled run is the coupling's.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from cosim.fmi.slave import CosimSlave, finite, positive


class MassCore:
    def __init__(self, mass, k_wall, k_coupling, x0, v0):
        self.A = np.array([[0.0, 1.0], [-(k_wall + k_coupling) / mass, 0.0]])
        self.B = np.array([0.0, k_coupling / mass])
        self.x = np.array([x0, v0], float)
        self._cache = {}

    def step(self, h, x_other):
        if h not in self._cache:
            block = np.zeros((3, 3))
            block[:2, :2], block[:2, 2] = self.A, self.B
            phi = expm(block * h)
            self._cache[h] = (phi[:2, :2], phi[:2, 2])
        Ad, Bd = self._cache[h]
        self.x = Ad @ self.x + Bd * x_other


class CoupledMass(CosimSlave):
    author = "cosim tests"
    description = "one mass of a two-mass three-spring oscillator, split at the middle spring"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.mass, self.k_wall, self.k_coupling = 1.0, 1.0, 1.0
        self.x0, self.v0, self.x_other = 0.0, 0.0, 0.0
        for name, unit, check in (("mass", "kg", positive), ("k_wall", "N/m", positive),
                                  ("k_coupling", "N/m", positive), ("x0", "m", finite),
                                  ("v0", "m/s", finite)):
            self.parameter(name, self, name, unit, name, check)
        self.input("x_other", lambda: self.x_other, lambda v: setattr(self, "x_other", v),
                   "m", "position of the other mass")
        self.output("x", lambda: float(self._core().x[0]), "m", "position")
        self.output("v", lambda: float(self._core().x[1]), "m/s", "velocity")

    def build_core(self):
        return MassCore(self.mass, self.k_wall, self.k_coupling, self.x0, self.v0)

    def advance(self, current_time, step_size):
        self.core.step(step_size, self.x_other)
