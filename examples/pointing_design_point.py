"""The antenna pointing loop at its design point, against the fragment's Eq. (1).

    python examples/pointing_design_point.py [OUTPUT_FOLDER]

orchestration/pointing.ssd: one pointing axis (attitude ramp, rf sensor, pointing
electronics at f_a = 1 Hz, drive, flexible boom) under a 0.001 deg/s attitude ramp. Eq. (1)
gives the loop's velocity error e = w_m / (2 pi f_a). The sensor's noise is switched off
for the comparison, then left on to show what it adds; the coupling-error indicator says
how far the master's zero-order hold is from each source.
"""

import math
import sys
from pathlib import Path

import numpy as np

import cosim

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "orchestration" / "pointing.ssd"
out = Path(sys.argv[1] if len(sys.argv) > 1 else "results/examples")

RATE = math.radians(0.001)  # rad/s, the ramp of orchestration/pointing/ramp.ssv
F_A = 1.0  # Hz, the control frequency of orchestration/pointing/ape.ssv
eq1 = math.degrees(RATE / (2 * math.pi * F_A))

quiet = cosim.run(SCENARIO, stop_time=8.0, parameters={"sensor.noise_std": 0.0})
error, unit = quiet.display("sensor.pointing_error")
settled = error[quiet["time"] > 4.0].mean()  # after the loop's transient
print(f"Eq. (1): {eq1:.3e} deg; simulated, noise off: {settled:.3e} {unit} "
      f"({100 * (settled / eq1 - 1):+.1f} %)")

noisy = cosim.run(SCENARIO, stop_time=8.0)
error, unit = noisy.display("sensor.pointing_error")
print(f"with the sensor's noise: RMS {np.sqrt(np.mean(error ** 2)):.3e} {unit}")
# relative to each source's range over the run; the noise makes the sensor's large
print("coupling error with noise, largest relative to the source's range:")
for entry in noisy.worst_connections():
    print(f"  {entry['connection']}: {100 * entry['max_relative']:.3g} %")
for figure in noisy.plot(out):
    print(f"figure: {figure}")
