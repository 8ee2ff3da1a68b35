"""Writes the scenarios the studies add (beside this script): one pointing loop per drive,
coupled at T_s / 16, for the stability map; and the same loop under step control, with no
coupling step given (pointing-*-adaptive.ssd, for stability-map-adaptive.toml).

    python orchestration/studies/scenarios.py [OUT_DIR]   (default: beside this script)

Why T_s / 16: the APM and the boom exchange torque and tip acceleration with a one-step
hold, which moves the stability boundary. At T_s / 4 it destabilises a loop the linear
analysis calls stable (docs/pointing-loop.md, the 1/10 rule). At T_s / 8 the boundary in
f_a / f_n is still off by up to 0.04 (the main reflector's loop more stable than the analysis says,
the subreflector's less: docs/studies.md); at T_s / 16 and finer the co-simulated loop
diverges where the analysis says. It reuses orchestration/scenarios.py's writer.

Under step control (docs/master.md) the APE keeps its sample period T_s (sampled, its
StepSizeHint) and step doubling sets every other step: richardson, errorScale range (the
loop's signals pass through zero, where a value scale leaves only atol), rtol 1e-3 (at
1e-2, the tolerance docs/master.md measures this loop at, the subreflector's loop at
f_a / f_n = 0.5, damping 0.02, settles where the analysis and T_s / 16 have it diverge:
docs/studies.md), atol 1e-8 (it only matters in the first steps from rest, before a
signal has a range). The first step is T_s, and no step can be longer: every sample
instant is a communication point (hmax = T_s says so). No output interval: a row at
every communication point, since an interval below T_s would bound the step by hand.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = Path(sys.argv[1]).resolve() if __name__ == "__main__" and len(sys.argv) > 1 else HERE
SUBSTEPS = 16  # coupling steps per APE sample
RTOL, ATOL = 1e-3, 1e-8  # the step control's (above)

spec = importlib.util.spec_from_file_location("scenarios", HERE.parent / "scenarios.py")
writer = importlib.util.module_from_spec(spec)
spec.loader.exec_module(writer)
writer.HERE = OUT
writer.FMU = "../../build/fmus/{}.fmu"  # from orchestration/studies/

from cosim.adcs.drives import DRIVES  # noqa: E402  (the writer put src on the path)
from cosim.scenarios import pointing  # noqa: E402

OUTPUTS = ["sensor.pointing_error", "sensor.measured_error", "ape.drive_command"]


def main() -> None:
    for key, drive in DRIVES.items():
        params = pointing.loop_parameters(drive)
        components = {"ramp": ("AttitudeRamp", {"rate": math.radians(0.001)}, None)} | {
            name: (fmu, params[name], None) for name, fmu in pointing.FMUS.items()}
        links = [("ramp", "attitude", "sensor", "attitude"),
                 ("ramp", "attitude_acceleration", "boom", "attitude_acceleration"),
                 *((c.source, c.output, c.target, c.input) for c in pointing.CONNECTIONS)]
        name, stop = f"pointing-{key.replace('_', '-')}", 100.0 / drive.boom_frequency
        what = f"One {drive.name} pointing loop under a 0.001 deg/s attitude ramp"
        step = drive.sample_period / SUBSTEPS
        writer.scenario(name, f"{what}, coupled at T_s / {SUBSTEPS}", components, links,
                        stop, step, OUTPUTS, step)
        t_s = drive.sample_period
        components["ape"] = (*components["ape"][:2], t_s)  # its sample period, kept
        writer.scenario(f"{name}-adaptive", f"{what}, under step control (richardson)",
                        components, links, stop, t_s, OUTPUTS, None, run_settings={
                            "stepControl": "richardson", "errorScale": "range",
                            "rtol": repr(RTOL), "atol": repr(ATOL), "hmax": repr(t_s),
                            "sampled": "ape"})


if __name__ == "__main__":
    main()
