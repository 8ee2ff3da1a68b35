"""References for the ROS34PW2 questions (docs/tether-model.md, "ROS34PW2 against a
converged reference").

Three parts, on the damped chain (c_s = 4.51 N s/m) of benchmarks/tether_implicit.py and the
note's 6 h deployment (alpha = 0.7), outputs every 0.5 s, 200 s window means of exit tension
and in-plane angle:

a. `windows`: the hybrid (integrator "ros34pw2", `kernel:1e-10`) and RK4 at omega_max h =
   2 (`rk4:2`) against references: RK4 with its step halved everywhere k times (rk4_omega_h
   = 2 / 2^k and max_substep = 0.02 / 2^k: `rk4/2`, `rk4/4` ...) and DOP853 at tight
   tolerances, each over the whole 6 h ("whole": everything from t = 0, so each method's
   own error before the windows counts too), and from rk4:2's state at `--start` (the
   hybrid is rk4:2 bit for bit until the last insertion, so the restart isolates the
   error each commits after the two part). Printed for the windows `--windows`: each
   method's signed relative tension error against the finest RK4 (the references' own
   differences show their convergence).
b. `few`: ROS34PW2 alone (without the hybrid's RK4 phase, W kept as the kernel keeps it, or
   `fresh:` a fresh W every step) over the deployment at `--n` (default 4: one particle
   out until 8 098 s) at several tolerances and at fixed steps (`ros34pw2@h`, `rk4@h`),
   with DOP853, DOPRI5 and RK4 beside it, against RK4 at omega_max h = 0.1 and 5 ms at
   most (`rk4/20:0.1`): the worst tension window by the number of particles out, and the
   largest window mean of the constraint residual e = |q1|^2 - y4^2, which carries
   ROS34PW2's error into the tension. `kernel:tol` is the shipped integrator "ros34pw2".

c. `samples`: one window (`--windows W`) from `rk4/8`'s state at its start, sampled every
   0.5 s and every 0.05 s: where an insertion's error sits (the outputs right after it).

    python benchmarks/tether_reference.py windows --n 10 --start 12000 --windows 58 66
    python benchmarks/tether_reference.py windows --n 30 --start 13600 --windows 66 73 \
        --configs rk4:2 kernel:1e-10 rk4/2 rk4/4 rk4/8 rk4/16 dop853:1e-12
    python benchmarks/tether_reference.py windows --n 100 --span 6000 --start 3200 \
        --windows 15 29 --configs rk4:2 kernel:1e-10 rk4/2 rk4/4 rk4/8 rk4/16 dop853:1e-12
    python benchmarks/tether_reference.py few --n 4
    python benchmarks/tether_reference.py samples --n 30 --windows 30
    python benchmarks/tether_reference.py few --n 1 --configs rk4/20:0.1 rk4:2 \
        dop853:1e-10 kernel:1e-10 kernel:1e-11 kernel:1e-12
Prints Markdown tables; writes benchmarks/results/tether_reference_<part>_<n>.json.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from cosim.tether import TetherModel, TetherParameters

sys.path.insert(0, str(Path(__file__).parent))
import tether_implicit as implicit

DAMPING = implicit.DAMPING
WINDOW, SAMPLE, SPAN = implicit.WINDOW, implicit.SAMPLE, implicit.SPAN
RK4_STEP = (2.0, 0.02)  # rk4:2 (rk4_omega_h, max_substep): the hybrid's RK4 phase
WINDOW_CONFIGS = ["rk4:2", "kernel:1e-10", "rk4/2", "rk4/4", "rk4/8", "rk4/16",
                  "dop853:1e-12", "dop853:1e-13"]


class PureRos34(TetherModel):
    """Integrator "ros34pw2" without the hybrid's RK4 phase: ROS34PW2 whatever n (what a
    run with n_segments <= 3, or stationkeeping, gets from the shipped model)."""

    def insertions_ahead(self) -> bool:
        return False


def make(spec: str, n: int, **extra) -> TetherModel:
    """`rk4/k`: RK4 with rk4:2's step divided by k everywhere; `ros34pw2:tol` (alone, W
    kept as the kernel keeps it), `fresh:tol` (alone, a fresh W every step), `ros34pw2@h`
    (fixed step h: tolerances 1, max_step h); otherwise tether_implicit's."""
    method, _, value = spec.partition("/")
    if method == "rk4" and value:
        k = float(value)
        return TetherModel(TetherParameters(
            n_segments=n, segment_damping=DAMPING, rk4_omega_h=RK4_STEP[0] / k,
            max_substep=RK4_STEP[1] / k, **extra))
    method, _, value = spec.partition("@")
    if value:  # error control off: err <= 1 always, so every step is max_step
        return PureRos34(TetherParameters(
            n_segments=n, segment_damping=DAMPING, integrator="ros34pw2", rtol=1.0,
            atol=1.0, max_step=float(value), **extra))
    method, _, value = spec.partition(":")
    if method == "fresh":  # ROS34PW2 alone with a fresh W every step (tether_ros2.c)
        return implicit.make(f"ros34pw2:{value}", n, DAMPING, **extra)
    if method == "ros34pw2":
        return PureRos34(TetherParameters(
            n_segments=n, segment_damping=DAMPING, integrator="ros34pw2",
            rtol=float(value), atol=float(value), **extra))
    return implicit.make(spec, n, DAMPING, **extra)


def window_means(model: TetherModel, t0: float, t1: float) -> tuple[np.ndarray, dict]:
    """Means of (in-plane angle, tension, constraint residual e, particles out) over each
    200 s window of [t0, t1] (t0, t1 on window edges), sampled every 0.5 s; and the run's
    counts."""
    per_window = round(WINDOW / SAMPLE)
    times = t0 + SAMPLE * np.arange(1, round((t1 - t0) / SAMPLE) + 1)
    rows = np.empty((len(times), 4))
    cpu = time.process_time()
    for i, t in enumerate(times):
        model.advance(float(t))
        out = model.outputs()
        rows[i] = out.in_plane_angle, out.tension, out.constraint_error, out.n_particles
    cpu = time.process_time() - cpu
    means = rows.reshape(-1, per_window, 4).mean(axis=1)
    return means, {"cpu_s": cpu, **implicit.counts(model)}


# ---- a. the hybrid's first ROS34PW2 windows -------------------------------------------
def windows_case(n: int, start: float, span: float, configs: list[str]) -> dict:
    """Every configuration over the whole run and from rk4:2's state at `start`."""
    whole, restart = {}, {}
    for spec in configs:
        means, info = window_means(make(spec, n), 0.0, span)
        whole[spec] = {"means": means.tolist(), **info}
        print(f"  n = {n} whole {spec}: {info['cpu_s']:.1f} s CPU", flush=True)
    if start:  # --start 0: the whole runs only
        first = make("rk4:2", n)
        first.advance(start)
        snap = first.snapshot()
        for spec in configs:
            model = make(spec, n)
            model.restore(snap)
            means, info = window_means(model, start, span)
            restart[spec] = {"means": means.tolist(), **info}
            print(f"  n = {n} from {start:g} s {spec}: {info['cpu_s']:.1f} s CPU", flush=True)
    return {"n": n, "c_s": DAMPING, "start_s": start, "span_s": span, "whole": whole,
            "restart": restart}


def errors(runs: dict, reference: str, first: int) -> dict:
    """Each run's relative tension error and angle error [rad] per window against
    `reference`, windows numbered from `first`."""
    ref = np.array(runs[reference]["means"])
    out = {}
    for spec, run in runs.items():
        means = np.array(run["means"])
        out[spec] = {"tension": (means[:, 1] / ref[:, 1] - 1).tolist(),
                     "angle": (means[:, 0] - ref[:, 0]).tolist(), "first": first}
    return out


def print_summary(case: dict, finest: str) -> None:
    """Over the whole run: each configuration's worst and median window against `finest`,
    before the window of the last insertion, in it, and after it."""
    runs = case["whole"]
    reference = np.array(runs[finest]["means"])
    last = int(np.argmax(reference[:, 3] > case["n"] - 1 + 1e-9))
    print(f"\n**n = {case['n']}, the whole run against {finest}:** |tension window mean / "
          f"{finest}'s - 1|, the last insertion in window {last}\n")
    print("| configuration | CPU [s] | worst before (window) | median before | "
          "last insertion's window | worst after (window) | median after | worst angle "
          "[rad] |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for spec, run in runs.items():
        means = np.array(run["means"])
        d = np.abs(means[:, 1] / reference[:, 1] - 1)
        angle = np.abs(means[:, 0] - reference[:, 0]).max()
        before, after = d[:last], d[last + 1:]
        print(f"| {spec} | {run['cpu_s']:.1f} | {before.max():.2e} ({before.argmax()}) | "
              f"{np.median(before):.1e} | {d[last]:.2e} | {after.max():.2e} "
              f"({last + 1 + after.argmax()}) | {np.median(after):.1e} | {angle:.1e} |")


def print_windows(case: dict, shown: tuple[int, int]) -> None:
    finest = [s for s in case["whole"] if s.startswith("rk4/")][-1]
    print_summary(case, finest)
    for label, runs, first in (("whole run", case["whole"], 0),
                               (f"from rk4:2's state at {case['start_s']:g} s",
                                case["restart"], round(case["start_s"] / WINDOW))):
        if not runs:
            continue
        err = errors(runs, finest, first)
        lo, hi = max(shown[0], first), shown[1]
        print(f"\n**n = {case['n']}, {label}:** window mean of the tension, relative to "
              f"{finest} (signed), windows {lo}-{hi} (window k: {WINDOW:g} k to "
              f"{WINDOW:g} (k + 1) s)\n")
        print("| configuration | CPU [s] | " + " | ".join(str(w) for w in range(lo, hi + 1))
              + " | worst angle in these [rad] |")
        print("|---|---:|" + "---:|" * (hi - lo + 2))
        for spec, e in err.items():
            cells = [f"{e['tension'][w - first]:+.2e}" for w in range(lo, hi + 1)]
            angle = max(abs(e["angle"][w - first]) for w in range(lo, hi + 1))
            print(f"| {spec} | {runs[spec]['cpu_s']:.1f} | " + " | ".join(cells)
                  + f" | {angle:.1e} |")


# ---- c. where in a window an insertion's error sits ---------------------------------------
SAMPLE_CONFIGS = ["rk4/16", "rk4:2", "rk4/2", "rk4/4", "kernel:1e-10", "dop853:1e-12"]


def samples_case(n: int, window: int, configs: list[str]) -> dict:
    """Window `window` from `rk4/8`'s state at its start, sampled every 0.5 s (as the
    other parts) and every 0.05 s: each configuration's window mean against the first's,
    and its outputs just before and after the window's first insertion."""
    start = WINDOW * window
    base = make("rk4/8", n)
    base.advance(start)
    snap = base.snapshot()
    insertion = base.next_event_time()
    rows = {}
    for spec in configs:
        row = {}
        for dt in (SAMPLE, 0.1 * SAMPLE):
            model = make(spec, n)
            model.restore(snap)
            times = start + dt * np.arange(1, round(WINDOW / dt) + 1)
            tension = []
            for t in times:
                model.advance(float(t))
                tension.append(model.outputs().tension)
            row[f"{dt:g}"] = tension
        rows[spec] = row
    return {"n": n, "window": window, "start_s": start, "insertion_s": insertion,
            "rows": rows}


def print_samples(case: dict) -> None:
    rows = case["rows"]
    reference = next(iter(rows))
    coarse = np.array(rows[reference][f"{SAMPLE:g}"])
    times = case["start_s"] + SAMPLE * np.arange(1, len(coarse) + 1)
    after = int(np.searchsorted(times, case["insertion_s"]))
    shown = range(max(0, after - 1), min(len(times), after + 4))
    print(f"\n**n = {case['n']}, window {case['window']}** (from rk4/8's state at "
          f"{case['start_s']:g} s; insertion at {case['insertion_s']:.2f} s): tension "
          f"against {reference}, relative\n")
    print("| configuration | window mean, 0.5 s outputs | window mean, 0.05 s outputs | "
          + " | ".join(f"output at {times[i]:g} s" for i in shown) + " |")
    print("|---|---:|---:|" + "---:|" * len(shown))
    for spec, row in rows.items():
        mine = np.array(row[f"{SAMPLE:g}"])
        fine = np.array(row[f"{0.1 * SAMPLE:g}"])
        ref_fine = np.array(rows[reference][f"{0.1 * SAMPLE:g}"])
        cells = [f"{mine[i] / coarse[i] - 1:+.1e}" for i in shown]
        print(f"| {spec} | {mine.mean() / coarse.mean() - 1:+.2e} | "
              f"{fine.mean() / ref_fine.mean() - 1:+.2e} | " + " | ".join(cells) + " |")


# ---- b. ROS34PW2 with few particles out -------------------------------------------------
FEW_CONFIGS = ["rk4/20:0.1", "rk4:2", "rk4/8", "dop853:1e-10", "dop853:1e-12",
               "dopri5:1e-10", "ros34pw2:1e-9", "ros34pw2:1e-10", "fresh:1e-10",
               "ros34pw2:1e-11", "ros34pw2:1e-12", "ros34pw2:1e-13", "ros34pw2@0.05",
               "ros34pw2@0.025", "ros34pw2@0.0125", "rk4@0.05", "rk4@0.025"]


def make_few(spec: str, n: int) -> TetherModel:
    if spec == "rk4/20:0.1":  # the reference: RK4 at omega_max h = 0.1, 5 ms at most
        return TetherModel(TetherParameters(n_segments=n, segment_damping=DAMPING,
                                            rk4_omega_h=0.1, max_substep=0.005))
    if spec.startswith("rk4@"):  # RK4 at a fixed step (stable below omega h = 2.8)
        return TetherModel(TetherParameters(
            n_segments=n, segment_damping=DAMPING, rk4_omega_h=2.8,
            max_substep=float(spec.partition("@")[2])))
    return make(spec, n)


def few_case(n: int, span: float, configs: list[str]) -> dict:
    rows = {}
    for spec in configs:
        means, info = window_means(make_few(spec, n), 0.0, span)
        rows[spec] = {"means": means.tolist(), **info}
        print(f"  n = {n} {spec}: {info['cpu_s']:.1f} s CPU", flush=True)
    return {"n": n, "span_s": span, "rows": rows}


def print_few(case: dict) -> None:
    """The worst window by the number of particles out (windows holding an insertion go
    with the larger number), against the first configuration."""
    rows = case["rows"]
    reference = next(iter(rows))
    ref = np.array(rows[reference]["means"])
    out = np.ceil(ref[:, 3] - 1e-9).astype(int)
    counts = sorted(set(out))
    print(f"\n**Particles out, n_segments = {case['n']}** (0-{case['span_s']:g} s): the "
          f"worst |tension window mean / {reference}'s - 1| among the windows with k "
          "particles out (window), and the largest window mean of the constraint residual "
          "e [m^2]\n")
    print("| configuration | steps | rejected | CPU [s] | "
          + " | ".join(f"k = {k}" for k in counts) + " | largest e |")
    print("|---|---:|---:|---:|" + "---:|" * (len(counts) + 1))
    for spec, row in rows.items():
        means = np.array(row["means"])
        d = np.abs(means[:, 1] / ref[:, 1] - 1)
        cells = []
        for k in counts:
            mine = np.flatnonzero(out == k)
            worst = mine[np.argmax(d[mine])]
            cells.append(f"{d[worst]:.1e} ({worst})")
        print(f"| {spec} | {row['steps']:,} | {row['rejected']:,} | {row['cpu_s']:.1f} | "
              .replace(",", " ") + " | ".join(cells)
              + f" | {means[np.argmax(np.abs(means[:, 2])), 2]:+.1e} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("part", choices=["windows", "few", "samples"])
    ap.add_argument("--n", type=int, help="n_segments (windows: 10, few: 4)")
    ap.add_argument("--start", type=float, default=12_000.0,
                    help="windows: restart from rk4:2's state here [s] (0: no restart)")
    ap.add_argument("--windows", type=int, nargs="+", default=[59, 66],
                    help="windows: the first and last shown; samples: the window")
    ap.add_argument("--span", type=float, help="simulated [s] (default 21 600)")
    ap.add_argument("--configs", nargs="+")
    args = ap.parse_args()
    print(f"{time.strftime('%H:%M:%S', time.gmtime())} UTC")
    span = args.span or SPAN
    if args.part == "windows":
        case = windows_case(args.n or 10, args.start, span, args.configs or WINDOW_CONFIGS)
        print_windows(case, tuple(args.windows[:2]))
    elif args.part == "samples":
        case = samples_case(args.n or 30, args.windows[0], args.configs or SAMPLE_CONFIGS)
        print_samples(case)
    else:
        case = few_case(args.n or 4, span, args.configs or FEW_CONFIGS)
        print_few(case)
    implicit.write(case, f"tether_reference_{args.part}_{case['n']}.json")
    print(f"{time.strftime('%H:%M:%S', time.gmtime())} UTC")


if __name__ == "__main__":
    main()
