"""Linear analysis of one pointing loop: the same equations as the FMU cores, with the
servo torque unsaturated, the drive inside its range and the beacon in range.

Continuous plant x = [theta_a, theta_a', q, q', m] (m: the sensor's lag state) driven by
the command u held over each sample (ZOH), discretised at T_s; the APE closes it with
u[k+1] = u[k] - g theta_m[k] (one sample of computation delay). The loop is stable when
every closed-loop pole lies inside the unit circle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from cosim.adcs.boom import BoomParameters
from cosim.adcs.pointing_electronics import ApeParameters
from cosim.adcs.pointing_mechanism import ApmParameters
from cosim.adcs.rf_sensor import RfSensorParameters


@dataclass
class Loop:
    boom: BoomParameters
    apm: ApmParameters
    ape: ApeParameters
    sensor: RfSensorParameters
    rigid: bool = False

    def continuous(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A, B (command), C (measured error) of the plant; attitude held at zero."""
        b, m, s = self.boom, self.apm, self.sensor
        w = 2 * math.pi * b.frequency
        slope = 0.0 if self.rigid else b.modal_slope
        disp = 0.0 if self.rigid else b.modal_displacement
        k, d, inertia = m.stiffness, m.damping_coefficient, m.reflector_inertia
        # torque T = k (u - theta_a) - d theta_a';  q'' = -w^2 q - 2 z w q' - slope T
        # theta_a'' = T / I_a - slope q''
        A = np.zeros((5, 5))
        B = np.zeros((5, 1))
        torque_x = np.array([-k, -d, 0, 0, 0])
        torque_u = k
        qdd_x = np.array([0, 0, -w * w, -2 * b.damping * w, 0]) - slope * torque_x
        qdd_u = -slope * torque_u
        A[0, 1] = 1.0
        A[1] = torque_x / inertia - slope * qdd_x
        B[1, 0] = torque_u / inertia - slope * qdd_u
        A[2, 3] = 1.0
        A[3] = qdd_x
        B[3, 0] = qdd_u
        # true error theta_p = K_b (theta_a + (slope + kappa disp) q)
        error_x = s.drive_ratio * np.array([1.0, 0, slope + s.drive_angle_factor * disp, 0, 0])
        if s.bandwidth > 0:
            rate = 2 * math.pi * s.bandwidth
            A[4] = rate * error_x
            A[4, 4] -= rate
            C = np.array([0, 0, 0, 0, 1.0])
        else:
            C = error_x
        return A, B, C

    def closed_loop_poles(self) -> np.ndarray:
        A, B, C = self.continuous()
        ts = self.ape.sample_period
        n = A.shape[0]
        block = np.zeros((n + 1, n + 1))
        block[:n, :n], block[:n, n:] = A, B
        phi = expm(block * ts)
        Ad, Bd = phi[:n, :n], phi[:n, n:]
        closed = np.zeros((n + 1, n + 1))
        closed[:n, :n], closed[:n, n:] = Ad, Bd
        closed[n, :n] = -self.ape.gain * C
        closed[n, n] = 1.0
        return np.linalg.eigvals(closed)

    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.closed_loop_poles())))

    def stable(self) -> bool:
        return self.spectral_radius() < 1.0


def eq1_error(attitude_rate: float, control_frequency: float) -> float:
    """The fragment's Eq. (1): e = w_m / (2 pi f_a)."""
    return attitude_rate / (2 * math.pi * control_frequency)


def stability_limit(drive, ratios: np.ndarray) -> float:
    """The smallest f_a / f_n on the grid at which the loop of `drive` is unstable."""
    for ratio in ratios:
        f_a = ratio * drive.boom_frequency
        loop = Loop(drive.boom(), drive.apm(f_a), drive.ape(f_a), drive.sensor())
        if not loop.stable():
            return float(ratio)
    return math.inf
