"""One antenna pointing axis assembled from its FMUs: rf sensor, APE, APM, boom mode,
driven by an AttitudeRamp (the satellite's attitude theta_s = rate t), run by the master.

    AttitudeRamp --> RfSensor --measured_error, valid--> APE --drive_command--> APM
    APM --drive_torque--> BoomMode --tip_angular_acceleration--> APM
    APM.drive_angle, BoomMode.tip_rotation, tip_displacement --> RfSensor
"""

from __future__ import annotations

import math
from dataclasses import asdict
from pathlib import Path

import numpy as np

from cosim.adcs.drives import Drive
from cosim.master.instance import FmuInstance
from cosim.master.master import Master, MasterSettings
from cosim.master.system import Connection, System

ROOT = Path(__file__).resolve().parents[3]
FMU_DIR = ROOT / "build" / "fmus"

CONNECTIONS = [
    Connection("sensor", "measured_error", "ape", "measured_error"),
    Connection("sensor", "valid", "ape", "valid"),
    Connection("ape", "drive_command", "apm", "drive_command"),
    Connection("apm", "drive_torque", "boom", "drive_torque"),
    Connection("boom", "tip_angular_acceleration", "apm", "tip_angular_acceleration"),
    Connection("apm", "drive_angle", "sensor", "drive_angle"),
    Connection("boom", "tip_rotation", "sensor", "tip_rotation"),
    Connection("boom", "tip_displacement", "sensor", "tip_displacement"),
]
FMUS = {"sensor": "RfSensor", "ape": "PointingElectronics", "apm": "PointingMechanism",
        "boom": "BoomMode"}
RAMP_CONNECTIONS = [Connection("ramp", "attitude", "sensor", "attitude"),
                    Connection("ramp", "attitude_acceleration", "boom",
                               "attitude_acceleration")]


def loop_parameters(drive: Drive, control_frequency: float | None = None, rigid: bool = False,
                    ideal_sensor: bool = False) -> dict[str, dict[str, float]]:
    """FMU parameters of one loop of `drive` at control frequency f_a (default the drive's)."""
    f_a = control_frequency or drive.control_frequency
    boom = asdict(drive.boom(modal_slope=0.0, modal_displacement=0.0) if rigid
                  else drive.boom())
    sensor = asdict(drive.sensor(bandwidth=0.0, noise_std=0.0) if ideal_sensor
                    else drive.sensor())
    return {"sensor": sensor, "ape": asdict(drive.ape(f_a)), "apm": asdict(drive.apm(f_a)),
            "boom": boom}


def pointing_loop(drive: Drive, control_frequency: float | None = None, rigid: bool = False,
                  ideal_sensor: bool = False, fmu_dir: Path = FMU_DIR, prefix: str = "",
                  overrides: dict[str, dict[str, float]] | None = None,
                  rate: float = 0.0) -> System:
    """The loop under an attitude ramp of `rate` (rad/s), initialised; `overrides` changes
    parameters per instance."""
    parameters = loop_parameters(drive, control_frequency, rigid, ideal_sensor)
    parameters["ramp"] = {"rate": rate}
    for name, values in (overrides or {}).items():
        parameters[name] |= values
    fmus = FMUS | {"ramp": "AttitudeRamp"}
    instances = {name: FmuInstance(Path(fmu_dir) / f"{fmu}.fmu", prefix + name)
                 for name, fmu in fmus.items()}
    system = System(instances, CONNECTIONS + RAMP_CONNECTIONS)
    system.initialize(parameters)
    return system


def run_loop(system: System, step: float, duration: float,
             record: list[tuple[str, str]]) -> dict[str, np.ndarray]:
    """Run the loop with the master (one rate, Jacobi, inputs held), then free it."""
    try:
        columns, _ = Master(system, MasterSettings(macro_step=step)).run(
            round(duration / step) * step, record)
    finally:
        system.free()
    return columns


def deg(x: float) -> float:
    return math.degrees(x)
