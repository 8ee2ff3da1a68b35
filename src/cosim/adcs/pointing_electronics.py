"""The antenna pointing electronics (APE): a discrete integrator sized for crossover
2 pi f_a (ADCS.md), with anti-windup at the drive range.

    theta_cmd[k] = sat(theta_cmd[k-1] - (2 pi f_a T_s / K_b) theta_m[k], +-drive_range)

Timing: theta_m is sampled at t_k = k T_s, and theta_cmd[k] is output from t_(k+1) on (one
sample of computation delay, as a digital controller has). The output therefore changes
only at sample instants, has no direct feedthrough, and is the same for any communication
step that lands on every sample instant (one that divides T_s, or steps cut short at other
events). A step that steps over a sample instant, or is longer than T_s, is refused. When
`valid` is false the integrator holds.

Steady state under an attitude ramp w_m t: the command must ramp at -w_m / K_b, so the
sampled error settles at exactly w_m T_s / (K_b gain) = w_m / (2 pi f_a): the fragment's
Eq. (1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cosim.adcs.checks import checked, non_finite

TIME_TOLERANCE = 1e-9  # relative, for "is this instant a sample instant"


@dataclass
class ApeParameters:
    control_frequency: float = 1.0  # Hz, f_a (subreflector: f_n / 10)
    sample_period: float = 0.02  # s, T_s
    drive_ratio: float = 0.3  # K_b
    drive_range: float = math.radians(3.0)  # rad (assumed)
    proportional_gain: float = 0.0  # optional PI: adds kp_pi * theta_m (rad/rad)

    def problems(self) -> list[str]:
        out = non_finite(self)
        if out:
            return out
        for name in ("control_frequency", "sample_period", "drive_range"):
            if getattr(self, name) <= 0:
                out.append(f"{name} = {getattr(self, name)} must be > 0")
        if self.drive_ratio == 0:
            out.append("drive_ratio must not be 0")
        return out

    @property
    def gain(self) -> float:
        """Integrator gain per sample, rad of drive per rad of measured error."""
        return 2 * math.pi * self.control_frequency * self.sample_period / self.drive_ratio


class PointingElectronics:
    def __init__(self, params: ApeParameters | None = None, initial_command: float = 0.0):
        self.params = checked(params or ApeParameters())
        self.integrator = initial_command
        self.pending = initial_command  # computed at the last sample, output at the next
        self.command = initial_command  # the output now
        self.samples: list[tuple[float, float]] = []  # (t_k, theta_m) kept for inspection
        self.keep_samples = False
        self.next_sample = 1  # k of the next sample instant k T_s after now (t = 0 is k = 0)

    def _sample_index(self, t: float) -> int | None:
        k = round(t / self.params.sample_period)
        tol = TIME_TOLERANCE * max(1.0, abs(t))
        return k if abs(t - k * self.params.sample_period) <= tol else None

    def next_sample_index(self, t: float) -> int:
        """k of the first sample instant k T_s strictly after t; an instant within the
        tolerance of t is t's own, as `step` takes it."""
        k = self._sample_index(t)
        return k + 1 if k is not None else math.floor(t / self.params.sample_period) + 1

    def check_step(self, t: float, h: float) -> None:
        """A step may end at or before the next sample instant, never beyond it: each
        instant k T_s must be a communication point (the APE samples only there). Steps
        that divide T_s do this; so do a host's steps cut at other FMUs' events, as long
        as they land on the samples this model announces (next_event_time)."""
        ts = self.params.sample_period
        if h > ts * (1 + TIME_TOLERANCE):
            raise ValueError(f"communication step {h} s is longer than the sample period "
                             f"{ts} s (each sample instant k T_s must be a communication "
                             "point)")
        k = self.next_sample_index(t)
        end, instant = t + h, k * ts
        if end > instant + TIME_TOLERANCE * max(1.0, abs(instant)):
            raise ValueError(f"communication step {h} s from t = {t:.9g} s steps over the "
                             f"sample instant {instant:.9g} s (the sample period is {ts} s: "
                             "each instant k T_s must be a communication point)")

    def step(self, t: float, h: float, measured_error: float, valid: bool) -> None:
        """Advance over [t, t + h]; measured_error and valid are the inputs at t."""
        self.check_step(t, h)
        p = self.params
        if self._sample_index(t) is not None:
            if self.keep_samples:
                self.samples.append((t, measured_error))
            if valid:
                limit = p.drive_range
                self.integrator = min(limit, max(-limit,
                                                 self.integrator - p.gain * measured_error))
            self.pending = min(p.drive_range, max(-p.drive_range, self.integrator
                               - p.proportional_gain * measured_error / p.drive_ratio))
        if self._sample_index(t + h) is not None:
            self.command = self.pending
        self.next_sample = self.next_sample_index(t + h)
