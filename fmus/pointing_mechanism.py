"""PointingMechanism FMU (APM): the reflector and its drive servo, one axis."""

from __future__ import annotations

from cosim.adcs.pointing_mechanism import ApmParameters
from cosim.adcs.pointing_mechanism import PointingMechanism as Core
from cosim.fmi.slave import CosimSlave, non_negative, positive


class PointingMechanism(CosimSlave):
    author = "cosim"
    description = ("antenna pointing mechanism (APM): reflector inertia I_a on the boom tip, "
                   "PD servo with torque limit and end stops")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.params = p = ApmParameters()
        self.command = 0.0
        self.tip_acceleration = 0.0
        self.parameter("reflector_inertia", p, "reflector_inertia", "kg.m2", "I_a", positive)
        self.parameter("servo_bandwidth", p, "servo_bandwidth", "Hz",
                       "servo bandwidth f_s (assumed 5 f_a)", positive)
        self.parameter("servo_damping", p, "servo_damping", None, "servo damping ratio",
                       non_negative)
        self.parameter("torque_limit", p, "torque_limit", "N.m", "drive torque limit",
                       positive)
        self.parameter("drive_range", p, "drive_range", "rad", "+- end stops", positive)
        self.input("drive_command", *self.attribute(self, "command"), "rad",
                   "drive angle command (APE)")
        self.input("tip_angular_acceleration", *self.attribute(self, "tip_acceleration"),
                   "rad/s2", "boom tip angular acceleration beta'' (BoomMode)")
        self.output("drive_angle", self.of_core("angle"), "rad", "drive angle theta_a")
        self.output("drive_rate", self.of_core("rate"), "rad/s", "drive rate")
        self.output("drive_torque", lambda: self.core.torque(self.command), "N.m",
                    "drive control torque T_ac", depends_on=["drive_command"])

    def build_core(self) -> Core:
        return Core(self.params)

    def advance(self, current_time: float, step_size: float) -> None:
        self.core.step(step_size, self.command, self.tip_acceleration)
