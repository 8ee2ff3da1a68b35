"""CPU per derivative evaluation in each phase of the note's 6 h case (n = 4 in 200 s calls):
the deployment inserts particles, so the chain has 1, 2, 3, then 4 of them, and an
evaluation's cost grows with them (docs/tether-model.md, "DOP853 on the note's case": why
a DOP853 instruction costs more time than an RK4 one).

Only the 200 s calls that begin and end with the same particle count are counted. Each
configuration runs `--repeats` times, round-robin; the table gives medians. With `--end T`
the run stops at T s: under callgrind (`valgrind --tool=callgrind python
benchmarks/tether_phases.py --configs dop853 --repeats 1 --end 8000`, and again with
11200 and 21600, less the same with `--end 0`) the differences give the instructions of
each phase.

    python benchmarks/tether_phases.py [--configs rk4 dop853] [--repeats N] [--end T]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import defaultdict

import numpy as np

from cosim.tether import TetherModel, TetherParameters

WINDOW = 200.0  # s, the note's calls
CONFIGS = {"rk4": {}, "dopri5": {"integrator": "dopri5", "rtol": 1e-11, "atol": 1e-11},
           "dop853": {"integrator": "dop853", "rtol": 5e-11, "atol": 5e-11}}


def phases(change: dict, end: float) -> dict:
    """CPU seconds and evaluations by particle count, over the calls inside one count."""
    model = TetherModel(TetherParameters(n_segments=4, **change))
    out: dict = defaultdict(lambda: [0.0, 0.0])
    for t in np.arange(WINDOW, end + 1e-9, WINDOW):
        n, evaluations = model.n, model.step_counts[2]
        start = time.process_time()
        model.advance(float(t))
        cpu = time.process_time() - start
        if model.n == n:
            out[n][0] += cpu
            out[n][1] += model.step_counts[2] - evaluations
    return dict(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.partition("\n\n")[0])
    parser.add_argument("--configs", nargs="+", default=["rk4", "dop853"],
                        choices=sorted(CONFIGS), help="rk4 (today's), dopri5 1e-11, "
                                                      "dop853 5e-11")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--end", type=float, default=21600.0, help="simulated s (21 600)")
    args = parser.parse_args()
    runs: dict = {name: [] for name in args.configs}
    for _ in range(args.repeats):
        for name in args.configs:
            runs[name].append(phases(CONFIGS[name], args.end))
    print(f"| particles | {' | '.join(f'{c}: evaluations, CPU, per evaluation' for c in runs)} |")
    print(f"|---:|{'---:|' * len(runs)}")
    counts = sorted({n for r in runs.values() for run in r for n in run})
    for n in counts:
        cells = []
        for r in runs.values():
            if n not in r[0]:
                cells.append("")
                continue
            evaluations = r[0][n][1]
            cpu = statistics.median(run[n][0] for run in r)
            cells.append(f"{evaluations / 1e6:.3f} M, {cpu:.3f} s, "
                         f"{1e9 * cpu / max(evaluations, 1):.1f} ns")
        print(f"| {n} | {' | '.join(cells)} |")


if __name__ == "__main__":
    main()
