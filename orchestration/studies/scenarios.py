"""Writes the scenarios the studies add (beside this script): one pointing loop per drive,
coupled at T_s / 16, for the stability map.

    python orchestration/studies/scenarios.py [OUT_DIR]   (default: beside this script)

Why T_s / 16: the APM and the boom exchange torque and tip acceleration with a one-step
hold, which moves the stability boundary. At T_s / 4 it destabilises a loop the linear
analysis calls stable (docs/pointing-loop.md, the 1/10 rule). At T_s / 8 the boundary in
f_a / f_n is still off by up to 0.04 (the main reflector's loop more stable than the analysis says,
the subreflector's less: docs/studies.md); at T_s / 16 and finer the co-simulated loop
diverges where the analysis says. It reuses orchestration/scenarios.py's writer.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = Path(sys.argv[1]).resolve() if __name__ == "__main__" and len(sys.argv) > 1 else HERE
SUBSTEPS = 16  # coupling steps per APE sample

spec = importlib.util.spec_from_file_location("scenarios", HERE.parent / "scenarios.py")
writer = importlib.util.module_from_spec(spec)
spec.loader.exec_module(writer)
writer.HERE = OUT
writer.FMU = "../../build/fmus/{}.fmu"  # from orchestration/studies/

from cosim.adcs.drives import DRIVES  # noqa: E402  (the writer put src on the path)
from cosim.scenarios import pointing  # noqa: E402


def main() -> None:
    for key, drive in DRIVES.items():
        params = pointing.loop_parameters(drive)
        components = {"ramp": ("AttitudeRamp", {"rate": math.radians(0.001)}, None)} | {
            name: (fmu, params[name], None) for name, fmu in pointing.FMUS.items()}
        links = [("ramp", "attitude", "sensor", "attitude"),
                 ("ramp", "attitude_acceleration", "boom", "attitude_acceleration"),
                 *((c.source, c.output, c.target, c.input) for c in pointing.CONNECTIONS)]
        step = drive.sample_period / SUBSTEPS
        writer.scenario(f"pointing-{key.replace('_', '-')}",
                        f"One {drive.name} pointing loop under a 0.001 deg/s attitude ramp, "
                        f"coupled at T_s / {SUBSTEPS}", components, links,
                        100.0 / drive.boom_frequency, step,
                        ["sensor.pointing_error", "sensor.measured_error",
                         "ape.drive_command"], step)


if __name__ == "__main__":
    main()
