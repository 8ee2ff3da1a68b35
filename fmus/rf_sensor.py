"""RfSensor FMU: the beam's pointing error and what the rf sensor measures (cosim.adcs)."""

from __future__ import annotations

from cosim.adcs.rf_sensor import RfSensor as Core
from cosim.adcs.rf_sensor import RfSensorParameters
from cosim.fmi.slave import Boolean, CosimSlave, finite, non_negative, positive

INPUTS = [("attitude", "rad", "satellite attitude about this axis, theta_s"),
          ("drive_angle", "rad", "reflector drive angle theta_a (APM)"),
          ("tip_rotation", "rad", "boom tip rotation beta (BoomMode)"),
          ("tip_displacement", "m", "boom tip displacement delta (BoomMode)")]


class RfSensor(CosimSlave):
    author = "cosim"
    description = ("rf sensor of one pointing axis: theta_p = theta_s + K_b (theta_a + beta "
                   "+ kappa delta); measured through a lag, with bias and seeded noise")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.params = p = RfSensorParameters()
        self.values = dict.fromkeys((name for name, _, _ in INPUTS), 0.0)
        self.parameter("drive_ratio", p, "drive_ratio", None,
                       "K_b, beam angle / reflector drive angle")
        self.parameter("drive_angle_factor", p, "drive_angle_factor", "rad/m",
                       "kappa, equivalent drive angle per reflector displacement")
        self.parameter("bandwidth", p, "bandwidth", "Hz", "lag bandwidth f_rf; 0: no lag",
                       non_negative)
        self.parameter("noise_std", p, "noise_std", "rad", "white noise sigma per sample",
                       non_negative)
        self.parameter("noise_period", p, "noise_period", "s",
                       "T_n: a new noise sample at every k T_n (a function of time, not "
                       "of the steps)", positive)
        self.parameter("bias", p, "bias", "rad", "measurement bias", finite)
        self.parameter("linear_range", p, "linear_range", "rad",
                       "+- range where the beacon is tracked", positive)
        self.parameter("reference", p, "reference", "rad", "theta_ref", finite)
        self.parameter("seed", p, "seed", None, "noise generator seed", non_negative,
                       integer=True)
        for name, unit, text in INPUTS:
            self.input(name, *self.item(self.values, name), unit, text)
        inputs = [name for name, _, _ in INPUTS]
        true_error, measured, valid = self.shared(self._sensor_outputs, 3)
        self.output("pointing_error", true_error, "rad", "true pointing error theta_p",
                    depends_on=inputs)
        self.output("measured_error", measured, "rad",
                    "measured pointing error (held while not valid)", depends_on=inputs)
        self.output("valid", valid, None, "beacon within the linear range", kind=Boolean,
                    depends_on=inputs)

    def _sensor_outputs(self) -> tuple[float, float, bool]:
        """The three outputs, from one true error (they all follow from it)."""
        core = self.core
        error = core.pointing_error(*self.values.values())
        return error, core.measured(error, self.time), core.valid(error)

    def build_core(self) -> Core:
        return Core(self.params)

    def advance(self, current_time: float, step_size: float) -> None:
        core = self.core
        core.step(current_time, step_size, core.pointing_error(*self.values.values()))
