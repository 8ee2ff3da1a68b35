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
   a. which bound sets the adaptive step: DOPRI5 and DOP853 at rtol = atol = 1e-6, 1e-8,
      1e-11, 20 s fully deployed at each n, springs ringing: the step's omega_max h and the
      rejections (an error-bound step grows with the tolerance, a stability-bound one not);
   b. the note's 6 h case (n = 4, defaults), the core alone in 200 s calls: today's RK4,
      RK4 at larger step rules (rk4_omega_h = 0.05 ... 2), DOPRI5 and DOP853 over a sweep
      of tolerances; wall time (median of round-robin repeats), steps, rejections,
      evaluations; from one more run of each sampled every 0.5 s (as the FMU is), the
      largest relative difference of any 200 s window mean of tension and in-plane angle
      from today's RK4 and from RK4 at half its step; RK4's numerical damping (analytic);
   c. n = 10, 30, 100 "fully deployed over 6 h": the note's deployment (alpha = 0.7, 21 600
      s) with n_segments = n, so the run ends with all n particles out. The configurations
      of DEPLOYMENTS (what the loaded machine affords), one run each sampled every 0.5 s:
      wall time, steps, rejected, window means against the first of that n. Today's RK4
      over the same 6 h is estimated from item 3's 20 s fully deployed run;
   d. the cost of a simulated second against n, with the fitted exponent.

Medians of repeated measurements; ratios are taken within this one run. Writes
benchmarks/results/tether_cost.json and prints a Markdown table for docs/cost.md.

    python benchmarks/tether_cost.py [--quick] [--integrators-only] [--skip-note]
        [--deploy-n 10 30 100] [--note-only [--note-configs LABEL ...] [--repeats N]]
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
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
ISSUE_SPEED_UP, ISSUE_WINDOW = 4.0, 1e-4  # issue 18 on the note's case: 4x, 0.01 %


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


# "free": max_substep lifted, so that the rule, not the cap, sets the step everywhere (the
# default cap, 0.02 s, is today's rule on the Baumgarte poles, 0.1 / kv: with it the rule
# acts only once springs are out, and at n = 4 only up to omega_max h = 0.33).
FREE_CAP = 1.0  # s


def rk4_rule(omega_h: float, free: bool = True) -> tuple[str, dict]:
    if not free:
        return f"rk4 wh={omega_h:g} cap 0.02", {"rk4_omega_h": omega_h}
    return f"rk4 wh={omega_h:g} free", {"rk4_omega_h": omega_h, "max_substep": FREE_CAP}


def pair(name: str, tol: float) -> tuple[str, dict]:
    return f"{name} {tol:.0e}", {"integrator": name, "rtol": tol, "atol": tol}


TODAY = ("rk4", {})  # today's fixed step (omega_max h = 0.1): the reference of the targets
TIGHT = rk4_rule(0.05)  # half of today's step everywhere: the tight reference
NOTE_CONFIGS = [TODAY, TIGHT, *(rk4_rule(x) for x in (0.2, 0.5, 1.0, 2.0)),
                rk4_rule(2.0, free=False),
                *(pair("dopri5", tol) for tol in (1e-11, 3e-12, 1e-12)),
                *(pair("dop853", tol) for tol in (1e-10, 8e-11, 7e-11, 6e-11, 5e-11, 3e-11,
                                                  1e-11, 3e-12))]
# The deployments with n_segments = n: what is affordable on a loaded 2-core machine (RK4
# at today's step costs 808 s at n = 30 and 2615 s at n = 100; DOPRI5 at 1e-11 206 s and
# more than 16 min). The first of each list is the one the others are compared with.
DEPLOYMENTS = {
    10: [TODAY, rk4_rule(2.0, free=False), pair("dopri5", 1e-11), pair("dop853", 1e-11)],
    30: [rk4_rule(1.0, free=False), rk4_rule(2.0, free=False), pair("dopri5", 1e-8)],
    100: [rk4_rule(2.0, free=False)],
}
BOUND_TOLERANCES = (1e-6, 1e-8, 1e-11)
BOUND_SPAN = 20.0  # s
# initial stretch per spring: "taut" is 1.25 times what the gravity gradient's 0.13 N at
# the payload stretches a spring at that n (ks grows as n), so the springs ring but stay
# taut; 1 cm lets them ring through slack, as after an insertion
BOUND_STRETCHES = ("taut", 1e-2)  # m
GRADIENT_TENSION = 0.13  # N, at 1 km
# Where |R(i y)| of each pair leaves 1 on the imaginary axis (from the tableaux: DOPRI5
# exceeds 1 by 1e-4 at y = 1.1 and by 1e-3 at 1.34; DOP853 stays <= 1 to 5.96; RK4 2.83)
IMAGINARY_LIMIT = {"dopri5": 1.1, "dop853": 5.96, "rk4": 2 * np.sqrt(2)}
ORDER = {"dopri5": 5, "dop853": 8}


def omega_max(params: TetherParameters) -> float:
    """The bound on the chain's highest mode that the RK4 step rule uses."""
    return 2.0 * np.sqrt(params.spring_stiffness / params.segment_mass)


def rk4_damping(omega_h: float) -> tuple[float, float]:
    """RK4 on y' = i omega y at omega h: |R| per step, and the equivalent damping ratio
    -ln|R| / (omega h) that the method adds to that mode."""
    z = 1j * omega_h
    gain = abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)
    return gain, -np.log(gain) / omega_h


def advance_in_calls(params: TetherParameters, span: float) -> TetherModel:
    model = TetherModel(params)
    for t in np.arange(WINDOW, span + 1e-9, WINDOW):
        model.advance(float(t))
    return model


def counts(model: TetherModel) -> dict:
    accepted, rejected, evaluations = model.step_counts[:3]
    return {"accepted": int(accepted), "rejected": int(rejected),
            "evaluations": int(evaluations)}


def core_walls(configs: list, span: float, repeats: int, n_segments: int = 4) -> dict:
    """The core alone in 200 s calls: the median wall time of each configuration, the
    repeats taken round-robin so that the machine's load falls on all alike; and the
    median CPU time of the process (less moved by other sessions' load than the wall)."""
    walls: dict = {label: [] for label, _ in configs}
    cpus: dict = {label: [] for label, _ in configs}
    rows: dict = {}
    for _ in range(repeats):
        for label, change in configs:
            params = TetherParameters(n_segments=n_segments, **change)
            start, cpu = time.perf_counter(), time.process_time()
            model = advance_in_calls(params, span)
            walls[label].append(time.perf_counter() - start)
            cpus[label].append(time.process_time() - cpu)
            rows[label] = counts(model)
    for label in rows:
        rows[label]["wall_s"] = statistics.median(walls[label])
        rows[label]["cpu_s"] = statistics.median(cpus[label])
    return rows


def window_means(params: TetherParameters, span: float) -> dict:
    """200 s window means of tension and in-plane angle, outputs sampled every 0.5 s (as
    the FMU gives them), with the run's wall time and counts."""
    model = TetherModel(params)
    times = np.arange(SAMPLE, span + 1e-9, SAMPLE)
    tension, angle = np.empty(times.size), np.empty(times.size)
    start = time.perf_counter()
    for i, t in enumerate(times):
        model.advance(float(t))
        out = model.outputs()
        tension[i], angle[i] = out.tension, out.in_plane_angle
    wall = time.perf_counter() - start
    per = round(WINDOW / SAMPLE)
    return {"tension": tension.reshape(-1, per).mean(axis=1),
            "angle": angle.reshape(-1, per).mean(axis=1), "sampled_wall_s": wall,
            "particles_at_end": model.n, **counts(model)}


def worst(a: dict, b: dict) -> tuple[float, float, int]:
    """Largest relative difference of any window mean (tension, angle) and its window."""
    dt, da = np.abs(a["tension"] / b["tension"] - 1), np.abs(a["angle"] / b["angle"] - 1)
    return float(dt.max()), float(da.max()), int(dt.argmax())


def note_case(span: float, repeats: int, configs: list = NOTE_CONFIGS) -> dict:
    """Every configuration of `configs` (NOTE_CONFIGS): core wall (median), counts, and its
    window means against today's RK4 and against the tight reference (both always run)."""
    configs = [TODAY, TIGHT, *(c for c in configs if c not in (TODAY, TIGHT))]
    rows = core_walls(configs, span, repeats)
    means = {}
    for label, change in configs:
        print(f"  sampled: {label}", flush=True)
        means[label] = window_means(TetherParameters(**change), span)
    today, tight = means[TODAY[0]], means[TIGHT[0]]
    for label, row in rows.items():
        row["speed_up"] = rows[TODAY[0]]["wall_s"] / row["wall_s"]
        row["cpu_speed_up"] = rows[TODAY[0]]["cpu_s"] / row["cpu_s"]
        row["sampled_wall_s"] = means[label]["sampled_wall_s"]
        row["tension_vs_today"], row["angle_vs_today"], row["window_vs_today"] = worst(
            means[label], today)
        row["tension_vs_tight"], row["angle_vs_tight"], _ = worst(means[label], tight)
    return rows


def deployments(span: float, which: list[int]) -> list[dict]:
    """The note's deployment with n_segments = n, each configuration once, sampled every
    0.5 s; the window means against the first configuration of that n."""
    out = []
    for n in which:
        first = None
        for label, change in DEPLOYMENTS[n]:
            print(f"deployment, n_segments = {n}, {label} ...", flush=True)
            params = TetherParameters(n_segments=n, **change)
            run = window_means(params, span)
            row = {"n_segments": n, "config": label, "wall_s": run["sampled_wall_s"],
                   "per_simulated_s_ms": 1e3 * run["sampled_wall_s"] / span,
                   "mean_step_ms": 1e3 * span / run["accepted"],
                   "omega_max_h": omega_max(params) * span / run["accepted"],
                   **{k: run[k] for k in ("accepted", "rejected", "evaluations",
                                          "particles_at_end")}}
            if first is None:
                first = (label, run)
            else:
                row["versus"] = first[0]
                row["tension_vs"], row["angle_vs"], row["window_vs"] = worst(run, first[1])
            print(f"  {row}", flush=True)  # a long run: each row when done
            out.append(row)
    return out


def step_bound(span: float = BOUND_SPAN) -> list[dict]:
    """Which bound sets the adaptive step: fully deployed, springs ringing (taut, or through
    slack), `span` s at each n and tolerance. An error-bound step grows by 1e5^(1/order)
    from rtol 1e-11 to 1e-6; a stability-bound one stays at omega_max h near the pair's
    imaginary-axis limit, and is rejected often."""
    out = []
    for stretch in BOUND_STRETCHES:
        for n in SEGMENTS:
            for name in ADAPTIVE:
                for tol in BOUND_TOLERANCES:
                    params = TetherParameters(mode=Mode.STATIONKEEPING, n_segments=n,
                                              integrator=name, rtol=tol, atol=tol)
                    initial = (1.25 * GRADIENT_TENSION / params.spring_stiffness
                               if stretch == "taut" else stretch)
                    model = TetherModel(params, initial_stretch=initial)
                    start, least = time.perf_counter(), math.inf
                    for t in np.arange(2.0, span + 1e-9, 2.0):  # seen every 2 s: few cuts
                        model.advance(float(t))
                        least = min(least, float(model.spring_tensions().min()))
                    row = {"stretch_m": stretch, "initial_stretch_m": initial,
                           "n_segments": n, "integrator": name, "tol": tol,
                           "wall_s": time.perf_counter() - start, **counts(model),
                           "least_spring_tension_n": least}
                    row["omega_max_h"] = omega_max(params) * span / row["accepted"]
                    out.append(row)
    return out


def fitted_exponent(ns, costs) -> float:
    return float(np.polyfit(np.log(ns), np.log(costs), 1)[0])


def print_note(note: dict, span: float) -> None:
    print(f"\n**The note's case** (n = 4, {span:g} s simulated). Wall: the core alone in 200 s "
          "calls (median, round-robin); window means from a second run sampled every 0.5 s. "
          "'rk4 wh=x': the step rule rk4_omega_h = x, 'free' with max_substep = "
          f"{FREE_CAP:g} s, 'cap 0.02' with the default max_substep; "
          f"tight: {TIGHT[0]}\n")
    print("| configuration | wall [s] | speed-up vs rk4 | CPU [s] | CPU speed-up | steps | "
          "rejected | evaluations | us (CPU) per evaluation | worst tension window vs rk4 "
          "(window) | worst angle window vs rk4 | worst tension window vs tight | worst angle "
          "window vs tight |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for label, r in note.items():
        print(f"| {label} | {r['wall_s']:.2f} | {r['speed_up']:.2f} | {r['cpu_s']:.2f} | "
              f"{r['cpu_speed_up']:.2f} | {r['accepted']} | {r['rejected']} | "
              f"{r['evaluations']} | {1e6 * r['cpu_s'] / r['evaluations']:.2f} | "
              f"{r['tension_vs_today']:.2e} "
              f"({r['window_vs_today']}) | {r['angle_vs_today']:.1e} | "
              f"{r['tension_vs_tight']:.2e} | {r['angle_vs_tight']:.1e} |")
    meet = [label for label, r in note.items() if label != TODAY[0] and meets_issue(r)]
    print(f"\nIssue 18's demand, at least {ISSUE_SPEED_UP:g}x less CPU than {TODAY[0]} with "
          f"every window mean of tension and angle within {ISSUE_WINDOW:g} of its: "
          + (f"met by {', '.join(meet)}" if meet else "met by none of these"))


def meets_issue(row: dict) -> bool:
    return (row["cpu_speed_up"] >= ISSUE_SPEED_UP and row["tension_vs_today"] <= ISSUE_WINDOW
            and row["angle_vs_today"] <= ISSUE_WINDOW)


def print_rk4_damping(ratio: float) -> None:
    """`ratio`: the physical mode's omega over omega_max (n = 4: 1.36 Hz / 16.5 rad/s)."""
    print("\n**RK4's numerical damping** (y' = i omega y): per step |R|, and the damping "
          f"ratio it adds, at the top mode (omega_max h) and at {ratio:.3f} omega_max "
          "(n = 4's 1.36 Hz mode)\n")
    print("| omega_max h | top mode: 1 - abs(R) a step | top mode: zeta added | 1.36 Hz mode: "
          "zeta added |")
    print("|---:|---:|---:|---:|")
    for omega_h in (0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 2.5, 2.8):
        gain, zeta = rk4_damping(omega_h)
        print(f"| {omega_h:g} | {1 - gain:.2e} | {zeta:.2e} | "
              f"{rk4_damping(ratio * omega_h)[1]:.2e} |")


def print_deployments(rows: list[dict], rk4_rows: list[dict], span: float) -> None:
    rk4_per_second = {r["n_segments"]: r["run_closed_s"] / r["span_s"] for r in rk4_rows}
    print(f"\n**The note's deployment with n_segments = n** ({span:g} s simulated, ends fully "
          "deployed; one run each, outputs sampled every 0.5 s; RK4 at today's step "
          "estimated from the 20 s fully deployed run)\n")
    print("| n | configuration | wall [s] | steps | rejected | evaluations | mean step [ms] "
          "(omega_max h) | ms per simulated s | worst tension window vs (window) | worst "
          "angle window | today's RK4 estimate [s] |")
    print("|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for d in rows:
        versus = (f"{d['tension_vs']:.2e} vs {d['versus']} ({d['window_vs']}) | "
                  f"{d['angle_vs']:.1e}" if "versus" in d else "(reference) | (reference)")
        estimate = rk4_per_second.get(d["n_segments"], np.nan) * span
        print(f"| {d['n_segments']} | {d['config']} | {d['wall_s']:.1f} | {d['accepted']} | "
              f"{d['rejected']} | {d['evaluations']} | {d['mean_step_ms']:.2f} "
              f"({d['omega_max_h']:.2f}) | {d['per_simulated_s_ms']:.3f} | {versus} | "
              f"{estimate:.0f} |")
    for label in dict.fromkeys(d["config"] for d in rows):
        mine = [d for d in rows if d["config"] == label]
        if len(mine) > 1:
            ns = [d["n_segments"] for d in mine]
            print(f"\ncost of a simulated second grows as n^"
                  f"{fitted_exponent(ns, [d['per_simulated_s_ms'] for d in mine]):.2f} with "
                  f"{label} (n = {', '.join(map(str, ns))})")
    ns = sorted(rk4_per_second)
    print(f"\nand as n^{fitted_exponent(ns, [rk4_per_second[n] for n in ns]):.2f} with today's "
          f"RK4 (n = {', '.join(map(str, ns))}, 20 s fully deployed)")


def rejected_share(row: dict) -> float:
    return 100 * row["rejected"] / (row["accepted"] + row["rejected"])


def print_step_bound(rows: list[dict]) -> None:
    print(f"\n**Which bound sets the adaptive step** (fully deployed, {BOUND_SPAN:g} s, springs "
          "ringing from an initial stretch; the step's omega_max h at each tolerance; "
          "error-bound: the step grows by 1e5^(1/order) from 1e-11 to 1e-6)\n")
    tols = " | ".join(f"{tol:.0e}: omega_max h (rejected %)" for tol in BOUND_TOLERANCES)
    print(f"| stretch | n | pair | {tols} | step 1e-6 / 1e-11 (error-bound) | least spring "
          "tension, every 2 s [N] | imaginary-axis limit |")
    print("|---:|---:|---|" + "---:|" * (len(BOUND_TOLERANCES) + 3))
    for stretch, n, name in itertools.product(BOUND_STRETCHES, SEGMENTS, ADAPTIVE):
        mine = {r["tol"]: r for r in rows if (r["stretch_m"], r["n_segments"],
                                              r["integrator"]) == (stretch, n, name)}
        cells = " | ".join(f"{r['omega_max_h']:.3f} ({rejected_share(r):.0f})"
                           for r in (mine[tol] for tol in BOUND_TOLERANCES))
        growth = mine[BOUND_TOLERANCES[0]]["omega_max_h"] / mine[BOUND_TOLERANCES[-1]][
            "omega_max_h"]
        expected = (BOUND_TOLERANCES[0] / BOUND_TOLERANCES[-1]) ** (1 / ORDER[name])
        label = stretch if stretch == "taut" else f"{1e3 * stretch:g} mm"
        least = min(r["least_spring_tension_n"] for r in mine.values())
        print(f"| {label} | {n} | {name} | {cells} | {growth:.2f} ({expected:.1f}) | {least:.3g} | "
              f"{IMAGINARY_LIMIT[name]:.2f} |")


def note_only(args) -> None:
    """Item 4b alone: the note's case, every configuration of NOTE_CONFIGS."""
    span = 2000.0 if args.quick else NOTE_SPAN
    configs = NOTE_CONFIGS
    if args.note_configs:
        known = dict(NOTE_CONFIGS)
        unknown = [label for label in args.note_configs if label not in known]
        if unknown:
            raise SystemExit(f"--note-configs: {', '.join(unknown)} not among "
                             f"{', '.join(known)}")
        configs = [(label, known[label]) for label in args.note_configs]
    repeats = args.repeats or (1 if args.quick else 3)
    print(f"the note's case, {span:g} s, {len(configs)} configurations (with {TODAY[0]} and "
          f"{TIGHT[0]}), {repeats} repeats ...", flush=True)
    results = {"machine": platform.processor() or platform.machine(),
               "python": platform.python_version(), "load_before": os.getloadavg(),
               "note_case": note_case(span, repeats, configs)}
    results["load_after"] = os.getloadavg()
    out = args.json.resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2))
    print_note(results["note_case"], span)
    print(f"\nload average before {results['load_before'][0]:.1f}, after "
          f"{results['load_after'][0]:.1f}; results in {out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats, shorter runs")
    parser.add_argument("--integrators-only", action="store_true",
                        help="item 4 only (with item 3's closed-form runs for RK4's cost)")
    parser.add_argument("--deploy-n", nargs="*", type=int, default=sorted(DEPLOYMENTS),
                        choices=sorted(DEPLOYMENTS), help="the deployments of item 4b to run")
    parser.add_argument("--skip-note", action="store_true", help="leave item 4b out")
    parser.add_argument("--note-only", action="store_true",
                        help="item 4b alone (the note's case, n = 4), written to "
                             "tether_cost_note.json unless --json says otherwise")
    parser.add_argument("--note-configs", nargs="+", metavar="LABEL",
                        help="with --note-only: these configurations of NOTE_CONFIGS only (by "
                             "label, e.g. 'dop853 5e-11'; today's RK4 and the tight one run "
                             "always)")
    parser.add_argument("--repeats", type=int, default=0,
                        help="with --note-only: timed repeats of each configuration (3)")
    parser.add_argument("--json", type=Path, default=None, help="where the results go")
    args = parser.parse_args()
    results_dir = ROOT / "benchmarks" / "results"
    if args.json is None:
        args.json = results_dir / ("tether_cost_note.json" if args.note_only
                                   else "tether_cost.json")
    if args.note_only:
        note_only(args)
        return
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
    out = args.json.resolve()
    out.parent.mkdir(parents=True, exist_ok=True)

    def save() -> None:  # after each part: a long run keeps what it measured
        out.write_text(json.dumps(results, indent=2))

    print("which bound sets the adaptive step ...", flush=True)
    results["step_bound"] = step_bound(2.0 if args.quick else BOUND_SPAN)
    save()
    print_step_bound(results["step_bound"])
    if not args.skip_note:
        print(f"the note's case, {note_span:g} s, {len(NOTE_CONFIGS)} configurations ...",
              flush=True)
        results["note_case"] = note_case(note_span, 1 if args.quick else 3)
        save()
        print_note(results["note_case"], note_span)
        p = TetherParameters()
        print_rk4_damping(2 * np.pi * 1.3607 / omega_max(p))
    results["deployments"] = deployments(deploy_span, args.deploy_n)
    save()
    print_deployments(results["deployments"], rows, deploy_span)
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
          f"(dense solve, n >= 10); results in {out}")


if __name__ == "__main__":
    main()
