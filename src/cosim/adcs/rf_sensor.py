"""The rf sensor: the beam's pointing error against the beacon, as the sensor reports it.

True error (ADCS.md): theta_p = theta_s + K_b (theta_a + beta + kappa delta) - theta_ref.
Measured: a first-order lag of bandwidth f_rf on theta_p (exact with theta_p held over the
step), plus bias, plus white noise from a seeded generator (one sample per step). Outside
+-linear_range the beacon is lost: `valid` is false and the last measurement is held.
bandwidth = 0 means no lag: the measurement is the true error of the current inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cosim.adcs.checks import checked, non_finite

NOISE_BLOCK = 1024
DECAY_CACHE_SIZE = 16


@dataclass
class RfSensorParameters:
    drive_ratio: float = 0.3  # K_b, beam angle / reflector drive angle (subreflector, assumed)
    drive_angle_factor: float = 0.5  # kappa, rad per m of reflector displacement (assumed)
    bandwidth: float = 20.0  # Hz, f_rf (assumed); 0: no lag
    noise_std: float = math.radians(1e-4)  # rad, sigma_rf (assumed 1e-4 deg)
    bias: float = 0.0  # rad
    linear_range: float = math.radians(0.5)  # rad (assumed +-0.5 deg)
    reference: float = 0.0  # rad, theta_ref
    seed: int = 1

    def problems(self) -> list[str]:
        out = non_finite(self)
        if out:
            return out
        if self.bandwidth < 0:
            out.append(f"bandwidth = {self.bandwidth} must be >= 0 (0: no lag)")
        if self.noise_std < 0:
            out.append(f"noise_std = {self.noise_std} must be >= 0")
        if self.linear_range <= 0:
            out.append(f"linear_range = {self.linear_range} must be > 0")
        return out


class RfSensor:
    def __init__(self, params: RfSensorParameters | None = None):
        self.params = p = checked(params or RfSensorParameters())
        self.rng = np.random.default_rng(int(p.seed))
        # normal draws in blocks (the same sequence as one at a time, far cheaper per step)
        self._normals: list[float] = []
        self._decay: dict[float, float] = {}  # lag factor per step size
        self.lagged = 0.0
        self.noise = 0.0
        self.held = 0.0  # last valid measurement
        self._primed = False

    def pointing_error(self, attitude: float, drive_angle: float, tip_rotation: float,
                       tip_displacement: float) -> float:
        p = self.params
        return attitude + p.drive_ratio * (drive_angle + tip_rotation
                                           + p.drive_angle_factor * tip_displacement) - p.reference

    def valid(self, true_error: float) -> bool:
        return abs(true_error) <= self.params.linear_range

    def measured(self, true_error: float) -> float:
        """What the sensor reports now, given the true error of the current inputs."""
        if not self.valid(true_error):
            return self.held
        core = true_error if self.params.bandwidth == 0 else (
            self.lagged if self._primed else true_error)
        return core + self.params.bias + self.noise

    def step(self, h: float, true_error: float) -> None:
        """Advance over [t, t + h] with the true error of the inputs at t held. Atomic: a
        non-finite result changes nothing (ArithmeticError)."""
        held = self.measured(true_error)
        lagged = self.lagged
        p = self.params
        if p.bandwidth > 0:
            if not self._primed:
                lagged = true_error  # start settled, as a sensor switched on earlier
            decay = self._decay.get(h)
            if decay is None:
                if len(self._decay) >= DECAY_CACHE_SIZE:
                    self._decay.clear()
                decay = self._decay[h] = math.exp(-2 * math.pi * p.bandwidth * h)
            lagged = true_error + (lagged - true_error) * decay
        if not (math.isfinite(held) and math.isfinite(lagged)):
            raise ArithmeticError(f"the measured error is not finite (true error {true_error})")
        self.held, self.lagged, self._primed = held, lagged, True
        self.noise = p.noise_std * self._standard_normal() if p.noise_std > 0 else 0.0

    def _standard_normal(self) -> float:
        if not self._normals:
            self._normals = self.rng.standard_normal(NOISE_BLOCK).tolist()[::-1]
        return self._normals.pop()
