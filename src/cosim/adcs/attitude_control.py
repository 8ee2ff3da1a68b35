"""The spacecraft's attitude controller (ACS): three-axis PD on the attitude and rate
relative to LVLH, torque limited (ADCS.md; reaction wheels assumed).

Per body axis i: T_i = sat(-I_i w_c^2 theta_i - 2 zeta I_i w_c rate_i, T_max), with
w_c = 2 pi f_c. Under a constant disturbance M the attitude settles at theta = M / (I w_c^2).
Axis mapping (TetherSpacecraft's outputs): b1 carries yaw, b2 roll, b3 pitch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cosim.adcs.checks import checked, non_finite

AXIS_ANGLES = ("yaw", "roll", "pitch")  # the attitude angle about b1, b2, b3


@dataclass
class AcsParameters:
    bandwidth: float = 0.05  # Hz (assumed)
    damping: float = 0.7  # (assumed)
    torque_limit: float = 0.1  # N m per axis (reaction wheels, assumed)
    inertia_1: float = 41.0  # kg m^2, the spacecraft's (the note's)
    inertia_2: float = 542.0
    inertia_3: float = 542.0

    def problems(self) -> list[str]:
        out = non_finite(self)
        if out:
            return out
        return [f"{k} = {v} must be > 0" for k, v in vars(self).items()
                if v <= 0 and k != "damping"] + (
            [f"damping = {self.damping} must be >= 0"] if self.damping < 0 else [])

    def gains(self, axis: int) -> tuple[float, float]:
        inertia = (self.inertia_1, self.inertia_2, self.inertia_3)[axis]
        w = 2 * math.pi * self.bandwidth
        return inertia * w * w, 2 * self.damping * inertia * w

    def predicted_error(self, axis: int, disturbance: float) -> float:
        return disturbance / self.gains(axis)[0]


class AttitudeController:
    def __init__(self, params: AcsParameters | None = None):
        self.params = p = checked(params or AcsParameters())
        self._gains = [p.gains(axis) for axis in range(3)]

    def torque(self, axis: int, attitude: dict[str, float], rates: dict[str, float]) -> float:
        """About body axis `axis` (0, 1, 2), from the angle that axis controls."""
        kp, kd = self._gains[axis]
        name = AXIS_ANGLES[axis]
        limit = self.params.torque_limit
        demand = -kp * attitude[name] - kd * rates[name]
        if demand != demand:  # nan (inf - inf): saturating it would hide it as a full torque
            raise ArithmeticError(f"the {name} torque demand is not a number")
        return min(limit, max(-limit, demand))

    def torques(self, attitude: dict[str, float], rates: dict[str, float]) -> list[float]:
        return [self.torque(axis, attitude, rates) for axis in range(3)]
