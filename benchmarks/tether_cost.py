"""What the tether model costs (issue: tether FMU).

1. The note's full run (alpha = 0.7, 21 600 s simulated, defaults) through the FMU in FMPy,
   every output recorded at 0.5 s: the wall time a user waits.
2. One derivative evaluation, fully deployed, for n_segments = 4, 10, 30, 100: the O(n)
   closed-form tension against the same equations solved with a dense (7 + 3n) mass-matrix
   system. Measured inside the compiled RK4 loop (run time / 4 evaluations per step), and
   for the numpy reference of both, called from Python.
3. A run of 20 s simulated time, fully deployed, for the same n: closed form against dense,
   with the RK4 step each n needs (the chain's highest mode sets it).

Medians of repeated measurements; ratios are taken within this one run. Writes
benchmarks/results/tether_cost.json and prints a Markdown table for the README.

    python benchmarks/tether_cost.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from cosim.tether import Mode, TetherModel, TetherParameters

ROOT = Path(__file__).resolve().parents[1]
FMU = ROOT / "build" / "fmus" / "TetherSpacecraft.fmu"
SEGMENTS = [4, 10, 30, 100]


def median_time(action, repeats: int) -> float:
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        action()
        samples.append(time.perf_counter() - start)
    return statistics.median(samples)


def deployed(n_segments: int, dense: bool, use_kernel: bool = True) -> TetherModel:
    params = TetherParameters(mode=Mode.STATIONKEEPING, n_segments=n_segments)
    return TetherModel(params, initial_stretch=0.01, dense=dense, use_kernel=use_kernel)


def evaluation_cost(n_segments: int, dense: bool, use_kernel: bool) -> float:
    """One evaluation called from Python (numpy reference, or the kernel through ctypes)."""
    model = deployed(n_segments, dense, use_kernel)
    calls = 200
    if use_kernel:
        def batch():
            for _ in range(calls):
                model.kernel_derivatives(0.0)
    else:
        def batch():
            for _ in range(calls):
                model.reference_derivatives(0.0, model.y)
    return median_time(batch, 7) / calls


def run_cost(n_segments: int, dense: bool, span: float) -> tuple[float, float, float]:
    """Wall time of `span` seconds fully deployed, the RK4 step, and the cost of one
    derivative evaluation inside the kernel's loop (4 per step)."""
    models = [deployed(n_segments, dense) for _ in range(3)]
    wall = median_time(lambda: models.pop().advance(span), 3)
    substep = deployed(n_segments, dense).substep()
    evaluations = 4 * round(span / substep)
    return wall, substep, wall / evaluations


def fmu_full_run(repeats: int) -> float:
    from fmpy import simulate_fmu

    return median_time(lambda: simulate_fmu(str(FMU), stop_time=21600.0, output_interval=0.5),
                       repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats, shorter runs")
    args = parser.parse_args()
    span = 5.0 if args.quick else 20.0
    results: dict = {"machine": platform.processor() or platform.machine(),
                     "python": platform.python_version(), "span_s": span}
    print("full alpha = 0.7 run through the FMU in FMPy ...", flush=True)
    results["fmu_full_run_s"] = fmu_full_run(1 if args.quick else 3)
    rows = []
    for n in SEGMENTS:
        print(f"n_segments = {n} ...", flush=True)
        row = {"n_segments": n}
        for dense in (False, True):
            key = "dense" if dense else "closed"
            row[f"run_{key}_s"], row["substep_s"], per_eval = run_cost(n, dense, span)
            row[f"eval_{key}_us"] = 1e6 * per_eval
            row[f"eval_{key}_numpy_us"] = 1e6 * evaluation_cost(n, dense, use_kernel=False)
        rows.append(row)
    results["segments"] = rows
    out = ROOT / "benchmarks" / "results" / "tether_cost.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2))
    print(f"\nFull alpha = 0.7 run (21 600 s simulated, all outputs every 0.5 s) through the "
          f"FMU in FMPy: **{results['fmu_full_run_s']:.1f} s** (median)\n")
    print(f"| n_segments | RK4 step [ms] | eval closed form, C [µs] | eval dense solve, C [µs] | "
          f"dense / closed | numpy closed [µs] | numpy dense [µs] | {span:g} s run closed [s] "
          f"| {span:g} s run dense [s] |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['n_segments']} | {1e3 * r['substep_s']:.3f} | {r['eval_closed_us']:.2f} | "
              f"{r['eval_dense_us']:.2f} | {r['eval_dense_us'] / r['eval_closed_us']:.1f} | "
              f"{r['eval_closed_numpy_us']:.0f} | {r['eval_dense_numpy_us']:.0f} | "
              f"{r['run_closed_s']:.3f} | {r['run_dense_s']:.3f} |")
    growth = np.polyfit(np.log(SEGMENTS), np.log([r["eval_closed_us"] for r in rows]), 1)[0]
    dense_growth = np.polyfit(np.log(SEGMENTS[1:]),
                              np.log([r["eval_dense_us"] for r in rows[1:]]), 1)[0]
    print(f"\nevaluation cost grows as n^{growth:.2f} (closed form) and n^{dense_growth:.2f} "
          f"(dense solve, n >= 10); results in {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
