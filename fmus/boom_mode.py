"""BoomMode FMU: one bending mode of the antenna support boom."""

from __future__ import annotations

from cosim.adcs.boom import BoomMode as Core
from cosim.adcs.boom import BoomParameters
from cosim.fmi.slave import CosimSlave, finite, non_negative, positive


class BoomMode(CosimSlave):
    author = "cosim"
    description = ("antenna support boom, one mass-normalised bending mode: "
                   "q'' + 2 zeta w q' + w^2 q = -phi' T_ac - Gamma w_s'")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.params = p = BoomParameters()
        self.torque = 0.0
        self.attitude_acceleration = 0.0
        self.parameter("frequency", p, "frequency", "Hz", "eigenfrequency f_n", positive)
        self.parameter("damping", p, "damping", None, "damping ratio zeta_a", non_negative)
        self.parameter("modal_slope", p, "modal_slope", None,
                       "phi'_a, tip rotation per unit modal coordinate (rad/(kg^0.5 m))", finite)
        self.parameter("modal_displacement", p, "modal_displacement", None,
                       "phi_a, tip displacement per unit modal coordinate (m/(kg^0.5 m))",
                       finite)
        self.parameter("participation", p, "participation", None,
                       "Gamma, base excitation by the satellite's angular acceleration", finite)
        self.input("drive_torque", *self.attribute(self, "torque"), "N.m",
                   "drive torque T_ac reacting on the tip (APM)")
        self.input("attitude_acceleration", *self.attribute(self, "attitude_acceleration"),
                   "rad/s2", "satellite angular acceleration w_s'")
        self.output("modal_coordinate", lambda: float(self.core.x[0]), None,
                    "q, mass-normalised (kg^0.5 m)")
        self.output("tip_rotation", self.of_core("tip_rotation"), "rad", "beta = phi' q")
        self.output("tip_displacement", self.of_core("tip_displacement"), "m",
                    "delta = phi q")
        self.output("tip_angular_acceleration",
                    lambda: self.core.tip_angular_acceleration(self.torque,
                                                               self.attitude_acceleration),
                    "rad/s2", "beta'' = phi' q''",
                    depends_on=["drive_torque", "attitude_acceleration"])

    def build_core(self) -> Core:
        return Core(self.params)

    def advance(self, current_time: float, step_size: float) -> None:
        self.core.step(step_size, self.torque, self.attitude_acceleration)
