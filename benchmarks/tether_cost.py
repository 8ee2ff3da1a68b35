"""What the tether model costs (issue: tether FMU).

1. The note's full run (alpha = 0.7, 21 600 s simulated, defaults) through the FMU in FMPy,
   every output recorded at 0.5 s: the wall time a user waits.
2. One derivative evaluation, fully deployed, for n_segments = 4, 10, 30, 100: the O(n)
   closed-form tension against the same equations solved with a dense (7 + 3n) mass-matrix
   system. Measured inside the compiled RK4 loop (run time / 4 evaluations per step), and
   for the numpy reference of both, called from Python.
3. A run of 20 s simulated time, fully deployed, for the same n: closed form against dense,
   with the RK4 step each n needs (the chain's highest mode sets it).
4. The integrators (issue 18), side by side in this one run:
   a. the note's 6 h case (n = 4, defaults), the core alone advanced in 200 s calls: RK4
      against DOPRI5 and DOP853 at their default tolerances, wall time (median), steps,
      rejections, evaluations; and from one run of each sampled every 0.5 s (as the FMU
      is), the largest relative difference of any 200 s window mean of tension and
      in-plane angle from RK4's;
   b. n = 10, 30, 100 "fully deployed over 6 h": the note's deployment (alpha = 0.7, 21 600
      s) with n_segments = n, so the run ends with all n particles out (the last insertion
      at l = (n - 1) Ls + delta, before 16 000 s). Adaptive only (DOPRI5 unless
      --deploy-with), one run each: wall time, steps, rejected. RK4 over the same 6 h is
      estimated from item 3's 20 s fully deployed run;
   c. the cost of a simulated second against n, with the fitted exponent.

Medians of repeated measurements; ratios are taken within this one run. Writes
benchmarks/results/tether_cost.json and prints a Markdown table for docs/cost.md.

    python benchmarks/tether_cost.py [--quick] [--integrators-only] [--deploy-with dopri5 dop853]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from cosim.tether import Mode, TetherModel, TetherParameters

ROOT = Path(__file__).resolve().parents[1]
# COSIM_FMU_DIR: FMUs built elsewhere (as the tests take them)
FMU = Path(os.environ.get("COSIM_FMU_DIR") or ROOT / "build" / "fmus") / "TetherSpacecraft.fmu"
SEGMENTS = [4, 10, 30, 100]
NOTE_SPAN = 21600.0  # s, the note's run
WINDOW = 200.0  # s
SAMPLE = 0.5  # s
ADAPTIVE = ("dopri5", "dop853")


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


def note_core(integrator: str, span: float, repeats: int) -> dict:
    """The note's case, the core alone in 200 s calls: median wall time and the counts."""
    def one() -> TetherModel:
        model = TetherModel(TetherParameters(integrator=integrator))
        for t in np.arange(WINDOW, span + 1e-9, WINDOW):
            model.advance(float(t))
        return model
    models: list[TetherModel] = []
    wall = median_time(lambda: models.append(one()), repeats)
    accepted, rejected, evaluations = models[-1].step_counts[:3]
    return {"wall_s": wall, "accepted": int(accepted), "rejected": int(rejected),
            "evaluations": int(evaluations)}


def window_means(integrator: str, span: float) -> tuple[np.ndarray, np.ndarray, float]:
    """200 s window means of tension and in-plane angle, outputs sampled every 0.5 s."""
    model = TetherModel(TetherParameters(integrator=integrator))
    times = np.arange(SAMPLE, span + 1e-9, SAMPLE)
    tension, angle = np.empty(times.size), np.empty(times.size)
    start = time.perf_counter()
    for i, t in enumerate(times):
        model.advance(float(t))
        out = model.outputs()
        tension[i], angle[i] = out.tension, out.in_plane_angle
    wall = time.perf_counter() - start
    per = round(WINDOW / SAMPLE)
    return tension.reshape(-1, per).mean(axis=1), angle.reshape(-1, per).mean(axis=1), wall


def note_case(span: float, repeats: int) -> dict:
    rows = {name: note_core(name, span, repeats) for name in ("rk4", *ADAPTIVE)}
    tension0, angle0, rows["rk4"]["sampled_wall_s"] = window_means("rk4", span)
    for name in ADAPTIVE:
        tension, angle, rows[name]["sampled_wall_s"] = window_means(name, span)
        rows[name]["tension_window_rel"] = float(np.max(np.abs(tension / tension0 - 1)))
        rows[name]["angle_window_rel"] = float(np.max(np.abs(angle / angle0 - 1)))
        rows[name]["speed_up"] = rows["rk4"]["wall_s"] / rows[name]["wall_s"]
    return rows


def deployment_run(n_segments: int, integrator: str, span: float) -> dict:
    """The note's deployment with n_segments = n over `span`, in 200 s calls."""
    model = TetherModel(TetherParameters(n_segments=n_segments, integrator=integrator))
    start = time.perf_counter()
    for t in np.arange(WINDOW, span + 1e-9, WINDOW):
        model.advance(float(t))
    wall = time.perf_counter() - start
    accepted, rejected, evaluations = model.step_counts[:3]
    return {"n_segments": n_segments, "integrator": integrator, "wall_s": wall,
            "accepted": int(accepted), "rejected": int(rejected),
            "evaluations": int(evaluations), "particles_at_end": model.n,
            "per_simulated_s_ms": 1e3 * wall / span}


def fitted_exponent(ns, costs) -> float:
    return float(np.polyfit(np.log(ns), np.log(costs), 1)[0])


def print_integrators(note: dict, deployments: list[dict], rows: list[dict], span: float,
                      deploy_span: float) -> None:
    print(f"\n**Integrators, the note's case** (n = 4, {span:g} s simulated, the core alone "
          "in 200 s calls; window means from a run sampled every 0.5 s)\n")
    print("| integrator | wall [s] (median) | speed-up vs RK4 | steps | rejected | evaluations "
          "| max rel. diff. 200 s tension mean | max rel. diff. 200 s angle mean | "
          "sampled run [s] |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, r in note.items():
        diff = ("(reference)", "(reference)") if name == "rk4" else (
            f"{r['tension_window_rel']:.2e}", f"{r['angle_window_rel']:.2e}")
        print(f"| {name} | {r['wall_s']:.2f} | {r.get('speed_up', 1.0):.2f} | "
              f"{r['accepted']} | {r['rejected']} | {r['evaluations']} | {diff[0]} | "
              f"{diff[1]} | {r['sampled_wall_s']:.2f} |")
    rk4_per_second = {r["n_segments"]: r["run_closed_s"] / r["span_s"] for r in rows}
    print(f"\n**The note's deployment with n_segments = n** ({deploy_span:g} s simulated, "
          "ends fully deployed; RK4 estimated from the 20 s fully deployed run)\n")
    print("| n | integrator | wall [s] | steps | rejected | evaluations | particles at end | "
          "ms per simulated s | RK4 estimate [s] |")
    print("|---:|---|---:|---:|---:|---:|---:|---:|---:|")
    for d in deployments:
        estimate = rk4_per_second[d["n_segments"]] * deploy_span
        print(f"| {d['n_segments']} | {d['integrator']} | {d['wall_s']:.1f} | {d['accepted']} | "
              f"{d['rejected']} | {d['evaluations']} | {d['particles_at_end']} | "
              f"{d['per_simulated_s_ms']:.3f} | {estimate:.0f} |")
    for name in sorted({d["integrator"] for d in deployments}):
        mine = [d for d in deployments if d["integrator"] == name]
        ns = [d["n_segments"] for d in mine]
        print(f"\ncost of a simulated second grows as n^"
              f"{fitted_exponent(ns, [d['per_simulated_s_ms'] for d in mine]):.2f} with "
              f"{name} (n = {', '.join(map(str, ns))}), and n^"
              f"{fitted_exponent(ns, [rk4_per_second[n] for n in ns]):.2f} with RK4 "
              "(20 s fully deployed)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats, shorter runs")
    parser.add_argument("--integrators-only", action="store_true",
                        help="item 4 only (with item 3's closed-form runs for RK4's cost)")
    parser.add_argument("--deploy-with", nargs="+", default=["dopri5"], choices=ADAPTIVE,
                        help="the adaptive integrators of item 4b (default dopri5: at large n "
                        "it steps at the stability limit; DOP853 pays for its accuracy there)")
    args = parser.parse_args()
    span = 5.0 if args.quick else 20.0
    results: dict = {"machine": platform.processor() or platform.machine(),
                     "python": platform.python_version(), "span_s": span}
    if not args.integrators_only:
        print("full alpha = 0.7 run through the FMU in FMPy ...", flush=True)
        results["fmu_full_run_s"] = fmu_full_run(1 if args.quick else 3)
    rows = []
    for n in SEGMENTS:
        print(f"n_segments = {n} ...", flush=True)
        row = {"n_segments": n, "span_s": span}
        for dense in ((False,) if args.integrators_only else (False, True)):
            key = "dense" if dense else "closed"
            row[f"run_{key}_s"], row["substep_s"], per_eval = run_cost(n, dense, span)
            row[f"eval_{key}_us"] = 1e6 * per_eval
            row[f"eval_{key}_numpy_us"] = 1e6 * evaluation_cost(n, dense, use_kernel=False)
        rows.append(row)
    results["segments"] = rows
    note_span, deploy_span = (2000.0, 2000.0) if args.quick else (NOTE_SPAN, NOTE_SPAN)
    print(f"the note's case, {note_span:g} s, rk4 / {' / '.join(ADAPTIVE)} ...", flush=True)
    results["note_case"] = note_case(note_span, 1 if args.quick else 3)
    deployments = []
    for n in SEGMENTS[1:]:
        for name in args.deploy_with:
            print(f"deployment, n_segments = {n}, {name} ...", flush=True)
            deployments.append(deployment_run(n, name, deploy_span))
            print(f"  {deployments[-1]}", flush=True)  # a long run: each row when done
    results["deployments"] = deployments
    out = ROOT / "benchmarks" / "results" / "tether_cost.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2))
    print_integrators(results["note_case"], deployments, rows, note_span, deploy_span)
    if args.integrators_only:
        return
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
