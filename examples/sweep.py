"""A small sweep: the pointing error against the control frequency f_a, against Eq. (1).

    python examples/sweep.py

A loop over cosim.run (a study file and cosim.run_study do the same on Dask, with
resume: docs/studies.md). The sensor's noise is off, so the settled error is the loop's
velocity error, Eq. (1): e = w_m / (2 pi f_a); the boom's mode (f_n = 10 Hz) is far above
these f_a, so the loop should follow it.
"""

import math
from pathlib import Path

import cosim

ROOT = Path(__file__).resolve().parents[1]
RATE = math.radians(0.001)  # rad/s, the scenario's attitude ramp

print(f"{'f_a Hz':>7} {'simulated deg':>14} {'Eq. (1) deg':>12} {'ratio':>6}")
for f_a in (0.5, 1.0, 2.0):
    result = cosim.run(ROOT / "orchestration" / "pointing.ssd", stop_time=12.0,
                       parameters={"ape.control_frequency": f_a, "sensor.noise_std": 0.0})
    error, unit = result.display("sensor.pointing_error")
    settled = error[result["time"] > 8.0].mean()
    eq1 = math.degrees(RATE / (2 * math.pi * f_a))
    print(f"{f_a:7.2f} {settled:14.3e} {eq1:12.3e} {settled / eq1:6.3f}")
