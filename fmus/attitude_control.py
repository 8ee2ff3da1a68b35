"""AttitudeControl FMU (ACS): three-axis PD on the attitude relative to LVLH."""

from __future__ import annotations

from cosim.adcs.attitude_control import AXIS_ANGLES, AcsParameters, AttitudeController
from cosim.fmi.slave import CosimSlave, non_negative, positive

ANGLES = ("roll", "pitch", "yaw")


class AttitudeControl(CosimSlave):
    author = "cosim"
    description = ("attitude control system (ACS): PD per body axis on attitude and rate "
                   "relative to LVLH, torque limited")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.params = p = AcsParameters()
        self.attitude = dict.fromkeys(ANGLES, 0.0)
        self.rates = dict.fromkeys(ANGLES, 0.0)
        self.parameter("bandwidth", p, "bandwidth", "Hz", "closed-loop bandwidth f_c", positive)
        self.parameter("damping", p, "damping", None, "closed-loop damping ratio", non_negative)
        self.parameter("torque_limit", p, "torque_limit", "N.m", "torque limit per axis",
                       positive)
        for axis in (1, 2, 3):
            self.parameter(f"inertia_{axis}", p, f"inertia_{axis}", "kg.m2",
                           f"spacecraft inertia about b{axis} (sets the gains)", positive)
        for name in ANGLES:
            self.input(f"att_{name}", *self.item(self.attitude, name), "rad",
                       f"{name} relative to LVLH (TetherSpacecraft)")
        for name in ANGLES:
            self.input(f"rate_{name}", *self.item(self.rates, name), "rad/s",
                       f"{name} rate relative to LVLH (TetherSpacecraft)")
        for axis, angle in enumerate(AXIS_ANGLES):
            self.output(f"torque_{axis + 1}",
                        lambda a=axis: self._core().torque(a, self.attitude, self.rates),
                        "N.m", f"control torque about b{axis + 1} (acts on {angle})",
                        depends_on=[f"att_{angle}", f"rate_{angle}"])

    def build_core(self) -> AttitudeController:
        return AttitudeController(self.params)

    def advance(self, current_time: float, step_size: float) -> None:
        pass  # a PD law has no state: its torque follows its inputs
