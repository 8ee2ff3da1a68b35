"""PointingElectronics FMU (APE): the sampled integrator of one pointing axis."""

from __future__ import annotations

from pythonfmu import Fmi2Variability
from pythonfmu.enums import Fmi2Initial

from cosim.adcs.pointing_electronics import ApeParameters
from cosim.adcs.pointing_electronics import PointingElectronics as Core
from cosim.fmi.slave import Boolean, CosimSlave, finite, positive


class PointingElectronics(CosimSlave):
    author = "cosim"
    description = ("antenna pointing electronics (APE): discrete integrator, crossover "
                   "2 pi f_a, output changing only at sample instants")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.params = p = ApeParameters()
        self.measured_error = 0.0
        self.valid = True
        self.parameter("control_frequency", p, "control_frequency", "Hz",
                       "antenna drive control frequency f_a", positive)
        self.parameter("sample_period", p, "sample_period", "s", "sample period T_s", positive)
        self.parameter("drive_ratio", p, "drive_ratio", None, "K_b (not 0)", finite)
        self.parameter("drive_range", p, "drive_range", "rad", "+- drive range (anti-windup)",
                       positive)
        self.parameter("proportional_gain", p, "proportional_gain", None,
                       "PI option: proportional beam-angle gain (0: pure integrator)", finite)
        self.input("measured_error", *self.attribute(self, "measured_error"), "rad",
                   "measured pointing error (RfSensor)")
        self.input("valid", *self.attribute(self, "valid"), None, "beacon valid (RfSensor)",
                   kind=Boolean)
        self.output("drive_command", self.of_core("command"), "rad",
                    "drive angle command, from the sample before",
                    variability=Fmi2Variability.discrete)
        # docs/fmi-contract.md, "Announced events": from the integer count, never a sum
        self.output("next_event_time", self._next_sample_time, "s",
                    "time of the next sample instant, start time + k T_s, strictly after now",
                    variability=Fmi2Variability.discrete, initial=Fmi2Initial.calculated)

    def _next_sample_time(self) -> float:
        return self.start_time + self.core.next_sample * self.core.params.sample_period

    def build_core(self) -> Core:
        return Core(self.params)

    def advance(self, current_time: float, step_size: float) -> None:
        # sample instants k T_s counted from the start time: the controller starts then
        self.core.step(current_time - self.start_time, step_size, self.measured_error,
                       self.valid)
