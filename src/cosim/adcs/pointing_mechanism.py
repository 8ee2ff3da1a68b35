"""The antenna pointing mechanism (APM): the reflector, inertia I_a, turned by theta_a
relative to the boom tip by its local servo (ADCS.md):

    I_a (theta_a'' + beta'') = T_ac,   T_ac = sat(K_m (theta_cmd - theta_a) - D_m theta_a', T_max)

with K_m = I_a w_s^2, D_m = 2 zeta_s I_a w_s for a servo of bandwidth w_s = 2 pi f_s. The
drive range is a hard stop: theta_a is held at +-theta_max with its rate zeroed (an
inelastic end stop). Inputs are held over the communication step. While the torque stays
below its limit and the drive inside its range the motion is linear and is stepped exactly
(matrix exponential); otherwise RK4 sub-steps with w_s h <= 0.1 take over.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cosim.adcs.checks import checked, non_finite
from cosim.adcs.lti import HeldInputSystem

SUBSTEP_PER_RADIAN = 0.1
MAX_SUBSTEPS = 10_000_000  # per step: beyond, refuse rather than hang the host


@dataclass
class ApmParameters:
    reflector_inertia: float = 0.1  # kg m^2, I_a (subreflector, assumed)
    servo_bandwidth: float = 5.0  # Hz, f_s (assumed 5 f_a)
    servo_damping: float = 0.7  # (assumed)
    torque_limit: float = 0.5  # N m (assumed)
    drive_range: float = math.radians(3.0)  # rad (assumed)

    def problems(self) -> list[str]:
        out = non_finite(self)
        if out:
            return out
        for name in ("reflector_inertia", "servo_bandwidth", "torque_limit", "drive_range"):
            if getattr(self, name) <= 0:
                out.append(f"{name} = {getattr(self, name)} must be > 0")
        if self.servo_damping < 0:
            out.append(f"servo_damping = {self.servo_damping} must be >= 0")
        return out

    @property
    def stiffness(self) -> float:
        return self.reflector_inertia * (2 * math.pi * self.servo_bandwidth) ** 2

    @property
    def damping_coefficient(self) -> float:
        return 2 * self.servo_damping * self.reflector_inertia * 2 * math.pi * self.servo_bandwidth


class PointingMechanism:
    def __init__(self, params: ApmParameters | None = None):
        self.params = p = checked(params or ApmParameters())
        self.angle = 0.0
        self.rate = 0.0
        self._k, self._d = p.stiffness, p.damping_coefficient
        self._h_max = SUBSTEP_PER_RADIAN / (2 * math.pi * p.servo_bandwidth)
        inertia = p.reflector_inertia
        # x = [theta_a, theta_a'], u = [theta_cmd, beta'']: unsaturated servo
        self._linear = HeldInputSystem(
            [[0.0, 1.0], [-self._k / inertia, -self._d / inertia]],
            [[0.0, 0.0], [self._k / inertia, -1.0]])

    def torque(self, command: float, angle: float | None = None,
               rate: float | None = None) -> float:
        angle = self.angle if angle is None else angle
        rate = self.rate if rate is None else rate
        limit = self.params.torque_limit
        return min(limit, max(-limit, self._k * (command - angle) - self._d * rate))

    def _acceleration(self, command, angle, rate, tip_acceleration) -> float:
        return self.torque(command, angle, rate) / self.params.reflector_inertia - (
            tip_acceleration)

    def step(self, h: float, command: float, tip_acceleration: float) -> None:
        margin = 0.5 * self.params.torque_limit
        # the torque of a damped second-order response peaks inside the step at most by its
        # end values' envelope; accept the exact step only well inside the limit
        if abs(self.torque(command)) < margin:
            angle, rate = self._linear.step((self.angle, self.rate), (command, tip_acceleration),
                                            h)
            if (abs(self.torque(command, angle, rate)) < margin
                    and abs(angle) <= self.params.drive_range):
                self.angle, self.rate = angle, rate
                return
        self._step_rk4(h, command, tip_acceleration)

    def _step_rk4(self, h: float, command: float, tip_acceleration: float) -> None:
        """RK4 sub-steps with the end stops; commits only a finite result."""
        if h / self._h_max > MAX_SUBSTEPS:
            raise ValueError(f"a step of {h:.6g} s needs {h / self._h_max:.3g} RK4 sub-steps "
                             f"(at most {MAX_SUBSTEPS:.0e}): take shorter communication steps")
        steps = max(1, math.ceil(h / self._h_max - 1e-9))
        dt = h / steps
        a, r = self.angle, self.rate
        f = self._acceleration
        limit = self.params.drive_range
        for _ in range(steps):
            k1a, k1r = r, f(command, a, r, tip_acceleration)
            k2a, k2r = r + 0.5 * dt * k1r, f(command, a + 0.5 * dt * k1a, r + 0.5 * dt * k1r,
                                             tip_acceleration)
            k3a, k3r = r + 0.5 * dt * k2r, f(command, a + 0.5 * dt * k2a, r + 0.5 * dt * k2r,
                                             tip_acceleration)
            k4a, k4r = r + dt * k3r, f(command, a + dt * k3a, r + dt * k3r, tip_acceleration)
            a += dt / 6 * (k1a + 2 * (k2a + k3a) + k4a)
            r += dt / 6 * (k1r + 2 * (k2r + k3r) + k4r)
            if abs(a) > limit:  # end stop
                a, r = math.copysign(limit, a), 0.0
        if not (math.isfinite(a) and math.isfinite(r)):
            raise ArithmeticError(f"the drive's motion diverged over a step of {h} s")
        self.angle, self.rate = a, r
