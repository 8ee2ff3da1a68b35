"""The rf sensor: the beam's pointing error against the beacon, as the sensor reports it.

True error (ADCS.md): theta_p = theta_s + K_b (theta_a + beta + kappa delta) - theta_ref.
Measured: a first-order lag of bandwidth f_rf on theta_p (exact with theta_p held over the
step), plus bias, plus white noise. Outside +-linear_range the beacon is lost: `valid`
is false and the last measurement is held. bandwidth = 0 means no lag: the measurement is
the true error of the current inputs.

The noise is a function of time, not of the steps taken: sample k covers
[k T_n, (k + 1) T_n) (T_n = noise_period, default the APE's 0.02 s) and is sigma_rf z_k,
z_k the standard normal that (seed, k) names: block k // 1024 of 1024 draws from a
generator seeded by SeedSequence([seed, k // 1024]). So a run's noise is the same whatever
the master's step pattern (fixed, split at events, step control, ecos, rollback), and a
noisy run converges under step refinement. (It was one draw per step: any change of the
steps changed the realisation.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cosim.adcs.checks import checked, non_finite

NOISE_BLOCK = 1024
DECAY_CACHE_SIZE = 16
# a time within this fraction of a period before k T_n is k T_n (k T_n computed otherwise
# than by this division may come out a rounding below it)
SAMPLE_TOLERANCE = 1e-9


@dataclass
class RfSensorParameters:
    drive_ratio: float = 0.3  # K_b, beam angle / reflector drive angle (subreflector, assumed)
    drive_angle_factor: float = 0.5  # kappa, rad per m of reflector displacement (assumed)
    bandwidth: float = 20.0  # Hz, f_rf (assumed); 0: no lag
    noise_std: float = math.radians(1e-4)  # rad, sigma_rf per noise sample (assumed 1e-4 deg)
    noise_period: float = 0.02  # s, T_n: a new noise sample every T_n (the APE's T_s)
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
        if self.noise_period <= 0:
            out.append(f"noise_period = {self.noise_period} must be > 0")
        if self.seed < 0:
            out.append(f"seed = {self.seed} must be >= 0")
        if self.linear_range <= 0:
            out.append(f"linear_range = {self.linear_range} must be > 0")
        return out


class RfSensor:
    def __init__(self, params: RfSensorParameters | None = None):
        self.params = checked(params or RfSensorParameters())
        self._block_index: int | None = None  # which block of noise samples is at hand
        self._block = np.zeros(0)
        self._decay: dict[float, float] = {}  # lag factor per step size
        self.lagged = 0.0
        self.held = 0.0  # last valid measurement
        self._primed = False

    def pointing_error(self, attitude: float, drive_angle: float, tip_rotation: float,
                       tip_displacement: float) -> float:
        p = self.params
        return attitude + p.drive_ratio * (drive_angle + tip_rotation
                                           + p.drive_angle_factor * tip_displacement) - p.reference

    def valid(self, true_error: float) -> bool:
        return abs(true_error) <= self.params.linear_range

    def noise(self, t: float) -> float:
        """The noise at time t: sample floor(t / T_n) (module docstring)."""
        p = self.params
        if p.noise_std == 0:
            return 0.0
        k = math.floor(t / p.noise_period + SAMPLE_TOLERANCE)
        block, i = divmod(k, NOISE_BLOCK)
        if block != self._block_index:
            entropy = [int(p.seed), block % (1 << 64)]  # SeedSequence takes no negatives
            self._block = np.random.default_rng(entropy).standard_normal(NOISE_BLOCK)
            self._block_index = block
        return p.noise_std * float(self._block[i])

    def measured(self, true_error: float, t: float) -> float:
        """What the sensor reports at time t, given the true error of the current inputs."""
        if not self.valid(true_error):
            return self.held
        core = true_error if self.params.bandwidth == 0 else (
            self.lagged if self._primed else true_error)
        return core + self.params.bias + self.noise(t)

    def step(self, t: float, h: float, true_error: float) -> None:
        """Advance over [t, t + h] with the true error of the inputs at t held. Atomic: a
        non-finite result changes nothing (ArithmeticError)."""
        held = self.measured(true_error, t)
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
