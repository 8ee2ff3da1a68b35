"""AttitudeRamp FMU: a satellite attitude profile about one axis, theta_s = rate t +
amplitude sin(2 pi frequency t), with its rate and angular acceleration."""

from __future__ import annotations

import math

from cosim.fmi.slave import CosimSlave, finite, non_negative


class AttitudeRamp(CosimSlave):
    author = "cosim"
    description = "attitude profile: ramp plus optional sine, with rate and acceleration"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.rate, self.amplitude, self.frequency = 0.0, 0.0, 0.0
        # theta_s is a function of the communication point (self.time, kept by the base)
        self.parameter("rate", self, "rate", "rad/s", "ramp rate w_m", finite)
        self.parameter("amplitude", self, "amplitude", "rad", "sine amplitude", finite)
        self.parameter("frequency", self, "frequency", "Hz", "sine frequency", non_negative)
        w = lambda: 2 * math.pi * self.frequency  # noqa: E731
        self.output("attitude", lambda: self.rate * self.time
                    + self.amplitude * math.sin(w() * self.time), "rad", "theta_s")
        self.output("attitude_rate", lambda: self.rate + self.amplitude * w()
                    * math.cos(w() * self.time), "rad/s", "theta_s'")
        self.output("attitude_acceleration", lambda: -self.amplitude * w() ** 2
                    * math.sin(w() * self.time), "rad/s2", "theta_s''")

    def build_core(self):
        return self  # a signal, no state but the time

    def save_core(self):
        return None  # the time is in every FMU state already

    def restore_core(self, saved) -> None:
        self.core = self

    def advance(self, current_time: float, step_size: float) -> None:
        pass
