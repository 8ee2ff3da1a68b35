"""The note's tethered-payload deployment (alpha = 0.7), its first 90 minutes.

    python examples/deployment.py [OUTPUT_FOLDER]

Runs orchestration/deployment.ssd (the TetherSpacecraft FMU alone) through the Python
API, reads columns with their units, and draws the note's Fig. 2 and the run's time
histories into OUTPUT_FOLDER (default results/examples).
"""

import sys
from pathlib import Path

import numpy as np

import cosim
from cosim import plots

ROOT = Path(__file__).resolve().parents[1]
out = Path(sys.argv[1] if len(sys.argv) > 1 else "results/examples")

result = cosim.run(ROOT / "orchestration" / "deployment.ssd", stop_time=5400.0,
                   parameters={"tether.alpha": 0.7})

angle, angle_unit = result.display("tether.in_plane_angle")  # rad in the FMU, deg shown
length = result["tether.length"]
print(f"{len(result.values)} rows; columns: {', '.join(result.names)}")
print(f"peak in-plane angle {np.nanmax(angle):.1f} {angle_unit}")
print(f"deployed length after {result['time'][-1] / 3600:g} h: {length[-1]:.1f} "
      f"{result.unit('tether.length')}")
print(f"particles: {int(result['tether.n_particles'][-1])}")

figures = result.plot(out)  # what `cosim run` draws
columns = {name.removeprefix("tether."): values for name, values in result.columns().items()}
figures.append(plots.deployment_figure(columns, out / "deployment_fig2.png",
                                       "Tethered payload deployment, alpha = 0.7, 1.5 h"))
for figure in figures:
    print(f"figure: {figure}")
