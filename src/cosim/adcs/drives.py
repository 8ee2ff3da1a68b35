"""The two drive options of the fragment, with ADCS.md's defaults (*assumed* unless the
fragment gives them; docs/adcs-model.md says why)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from cosim.adcs.boom import BoomParameters
from cosim.adcs.pointing_electronics import ApeParameters
from cosim.adcs.pointing_mechanism import ApmParameters
from cosim.adcs.rf_sensor import RfSensorParameters

SERVO_PER_CONTROL = 5.0  # servo bandwidth / control frequency (assumed, ADCS.md)


@dataclass(frozen=True)
class Drive:
    name: str
    boom_frequency: float  # Hz, f_n (fragment)
    control_frequency: float  # Hz, f_a = f_n / 10 (fragment's rule)
    reflector_inertia: float  # kg m^2
    drive_ratio: float  # K_b
    sample_period: float  # s
    lever: float  # m: tip displacement per unit tip rotation (assumed)
    drive_angle_factor: float  # kappa, rad/m (assumed)
    torque_limit: float  # N m (assumed)
    # I_a phi'^2: the reflector's share of the mass-normalised boom mode's inertia, <= 1
    # (assumed: the light subreflector little of it, the main reflector most of it)
    inertia_ratio: float

    @property
    def modal_slope(self) -> float:
        return math.sqrt(self.inertia_ratio / self.reflector_inertia)

    def boom(self, **changes) -> BoomParameters:
        return replace(BoomParameters(frequency=self.boom_frequency, damping=0.005,
                                      modal_slope=self.modal_slope,
                                      modal_displacement=self.lever * self.modal_slope),
                       **changes)

    def apm(self, control_frequency: float | None = None, **changes) -> ApmParameters:
        f_a = control_frequency or self.control_frequency
        return replace(ApmParameters(reflector_inertia=self.reflector_inertia,
                                     servo_bandwidth=SERVO_PER_CONTROL * f_a, servo_damping=0.7,
                                     torque_limit=self.torque_limit), **changes)

    def ape(self, control_frequency: float | None = None, **changes) -> ApeParameters:
        return replace(ApeParameters(control_frequency=control_frequency
                                     or self.control_frequency,
                                     sample_period=self.sample_period,
                                     drive_ratio=self.drive_ratio), **changes)

    def sensor(self, **changes) -> RfSensorParameters:
        return replace(RfSensorParameters(drive_ratio=self.drive_ratio,
                                          drive_angle_factor=self.drive_angle_factor,
                                          bandwidth=20.0, noise_std=math.radians(1e-4),
                                          noise_period=self.sample_period),
                       **changes)


SUBREFLECTOR = Drive("subreflector", boom_frequency=10.0, control_frequency=1.0,
                     reflector_inertia=0.1, drive_ratio=0.3, sample_period=0.02, lever=0.5,
                     drive_angle_factor=0.5, torque_limit=0.5, inertia_ratio=0.3)
MAIN_REFLECTOR = Drive("main reflector", boom_frequency=2.0, control_frequency=0.2,
                       reflector_inertia=15.0, drive_ratio=2.0, sample_period=0.1, lever=2.0,
                       drive_angle_factor=0.25, torque_limit=5.0, inertia_ratio=0.8)
DRIVES = {"subreflector": SUBREFLECTOR, "main_reflector": MAIN_REFLECTOR}
