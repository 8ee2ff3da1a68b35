"""One bending mode of the antenna support boom, mass-normalised (ADCS.md):

    q'' + 2 zeta w_n q' + w_n^2 q = -phi'_a T_ac - Gamma w_s'

Tip rotation beta = phi'_a q, tip displacement delta = phi_a q. Stepped exactly with the
inputs held (lti.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cosim.adcs.checks import checked, non_finite
from cosim.adcs.lti import HeldInputSystem


@dataclass
class BoomParameters:
    frequency: float = 10.0  # Hz, f_n (the fragment: subreflector support about 10 Hz)
    damping: float = 0.005  # zeta_a
    modal_slope: float = 1.7320508075688772  # phi'_a, rad per unit q: I_a phi'^2 = 0.3
    modal_displacement: float = 0.8660254037844386  # phi_a, m per unit q: 0.5 m lever
    participation: float = 0.0  # Gamma, base excitation by the satellite's rotation

    def problems(self) -> list[str]:
        out = non_finite(self)
        if not out and self.frequency <= 0:
            out.append(f"frequency = {self.frequency} must be > 0")
        if not out and self.damping < 0:
            out.append(f"damping = {self.damping} must be >= 0")
        return out


class BoomMode:
    def __init__(self, params: BoomParameters | None = None):
        self.params = p = checked(params or BoomParameters())
        w = 2 * math.pi * p.frequency
        self.A = np.array([[0.0, 1.0], [-w * w, -2 * p.damping * w]])
        self.B = np.array([[0.0, 0.0], [-p.modal_slope, -p.participation]])
        self.system = HeldInputSystem(self.A, self.B)
        self._stiffness, self._damping = w * w, 2 * p.damping * w
        self.x: tuple[float, float] = (0.0, 0.0)  # q, q'

    def step(self, h: float, drive_torque: float, attitude_acceleration: float) -> None:
        self.x = self.system.step(self.x, (drive_torque, attitude_acceleration), h)

    def modal_acceleration(self, drive_torque: float, attitude_acceleration: float) -> float:
        q, rate = self.x
        p = self.params
        return (-self._stiffness * q - self._damping * rate - p.modal_slope * drive_torque
                - p.participation * attitude_acceleration)

    @property
    def tip_rotation(self) -> float:
        return self.params.modal_slope * self.x[0]

    @property
    def tip_displacement(self) -> float:
        return self.params.modal_displacement * self.x[0]

    def tip_angular_acceleration(self, drive_torque: float, attitude_acceleration: float) -> float:
        return self.params.modal_slope * self.modal_acceleration(drive_torque,
                                                                 attitude_acceleration)
