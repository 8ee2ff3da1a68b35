"""Step control on the mission (orchestration/mission.ssd) and the deployment
(orchestration/deployment.ssd), fixed steps against the controlled master, one run, side
by side.

**The window** (tests/test_mission.py's): 40 s from a tether of 249 m (a join at 5.88 s,
the first insertion at 6.46 s), sensor noise off. The coupling error is the largest
|pitch pointing error - the monolithic reference's| over the 0.2 s rows, relative to the
reference's peak (today's fixed-step run: 3.06 %). Under step control the eight pointing
loop instances keep their 0.02 s sample period (`sampled`): they feed nothing back into
the tether and the ACS, so they trail the adaptive part (docs/master.md), each stepped
once per sample. Per run: doSteps per FMU, wall (the run loop, the master's
`wall_time_s`), whether every law event (joins, insertions) in the window is a
communication point to 1e-12 relative, and the APEs' doSteps against their sample
instants.

Each setting runs twice, its FMU calls in C (the executor: executor.c's macro step, or
under step control NativeParts' programs, the step rule in Python) and in the master's
Python loop; the two must give the same columns to the bit (checked). `--repeat N` runs
the whole window table N times, interleaved; the walls are medians, and each ratio is the
median of that setting's wall over the fixed run's (C) in the same repetition.

**The full mission** (`--full SECONDS`, 21 600 s for all of it): the fixed run (C
executor) and the chosen controlled setting in C (`--full-python`: also in the Python
loop), over that stretch, doSteps and wall; `--full-repeat N` times, interleaved.

**Where the time goes** (`--split SECONDS`): the mission from t = 0, fixed and the chosen
setting, both in C, `--full-repeat` times: the wall split into the calls into C (the FMUs
and the executor: `NativeExecutor.macro_step`, `NativeParts._run` and `.trailing`, timed
around each call) and the rest (the master's Python: the step rule, landings, rows).

**The deployment** (`--deployment SECONDS`): the tether alone, zoh torque-free; fixed
0.5 s (today's) and finer, against step control; the error of the tension and the
in-plane angle against a converged fixed run (0.03125 s) on the 0.5 s rows.

Writes benchmarks/results/mission_step_control.json.

    OPENBLAS_NUM_THREADS=1 python benchmarks/mission_step_control.py [--repeat 3]
        [--full 21600] [--full-repeat 1] [--full-python] [--deployment 3600]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

LOOPS = [f"{axis}_{part}" for axis in ("roll", "pitch")
         for part in ("sensor", "ape", "apm", "boom")]
APES = ("roll_ape", "pitch_ape")
# rtol of each signal's range so far (error_scale "range"); atol 1e-9 (rad, rad/s, N m)
FIXED = "fixed (today's)"
QUADRATIC = {"trailing_interpolation": "quadratic"}
WINDOW_SETTINGS = {
    FIXED: {},
} | {f"{mode} rtol {rtol:g}{', quadratic' if quadratic else ''}": {
    "step_control": mode, "rtol": rtol, "error_scale": "range"} | (QUADRATIC if quadratic else {})
    for mode, quadratic, rtols in (("indicator", False, (1e-1, 3e-2, 1e-2, 3e-3)),
                                   ("indicator", True, (1e-1, 3e-2, 1e-2)),
                                   ("richardson", False, (1e-1,)),
                                   ("richardson", True, (1e-1,)))
    for rtol in rtols} | {
    "indicator rtol 0.015, all outputs": {"step_control": "indicator", "rtol": 0.015,
                                          "error_scale": "range", "error_outputs": "all"}}
# the window's cheapest within fixed's 3.06 % (docs/master.md)
CHOSEN = "indicator rtol 0.1, quadratic"
_REFERENCE: dict = {}  # the monolithic run, once per process (rows' times -> columns)


def scenario_with(path: Path, **control):
    from cosim.ssp import read_ssd

    scenario = read_ssd(path)
    if control.get("step_control"):
        scenario.step_control = control["step_control"]
        scenario.rtol, scenario.atol = control["rtol"], control.get("atol", 1e-9)
        scenario.sampled = list(control.get("sampled", LOOPS))
        scenario.error_scale = control.get("error_scale", "value")
        scenario.error_outputs = control.get("error_outputs", "connected")
        scenario.trailing_interpolation = control.get("trailing_interpolation", "linear")
        if "hmax" in control:
            scenario.hmax = control["hmax"]
    return scenario


LOOP_TIMES: dict[str, float] = {}  # the last Master.run's wall and CPU time (s), unrounded


def _timed_master_run() -> None:
    """Master.run timed by perf_counter and process_time (the metadata's wall_time_s is
    rounded to 1 ms; the CPU time is what this process spent, less exposed to the other
    sessions on a shared machine than the wall)."""
    from cosim.master.master import Master

    if getattr(Master.run, "timed", False):
        return
    original = Master.run

    def timed(self, *args, **kwargs):
        wall, cpu = time.perf_counter(), time.process_time()
        try:
            return original(self, *args, **kwargs)
        finally:
            LOOP_TIMES.update(wall=time.perf_counter() - wall, cpu=time.process_time() - cpu)
    timed.timed = True
    Master.run = timed


def run(scenario, stop: float, overrides: dict, native: bool = True) -> tuple[dict, dict]:
    """runner.run, in the C executor or the Python loop; LOOP_TIMES its loop's times."""
    from cosim.scenarios import runner

    _timed_master_run()
    return runner.run(scenario, stop, overrides, native=native)


def do_steps(scenario, meta: dict, stop: float) -> dict[str, int]:
    """Per FMU. Fixed steps (the C executor counts none): every instance takes its
    substeps in every piece of every macro step, and a step split at k events has k + 1
    pieces (step_control.FixedSteps)."""
    control = meta.get("step_control")
    if control is not None:
        return {n: c["doStep"] for n, c in control["calls"].items()}
    pieces = round(stop / scenario.macro_step) + len(meta.get("events_landed", []))
    return {n: pieces * k for n, k in scenario.substeps().items()}


def landings(meta: dict, events: list[float]) -> dict:
    """Whether every law event is a communication point to 1e-12 relative."""
    landed = (meta.get("step_control") or meta).get("events_landed", [])
    missed = [e for e in events if not any(abs(t - e) <= 1e-12 * e for t in landed)]
    return {"events": len(events), "landed": len(events) - len(missed), "missed": missed}


def same_columns(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def medians(runs: list[dict], wall, fixed) -> dict:
    """Per label of the last run: every repetition's wall (`wall(run's entry)`), the
    median, and the median ratio to the fixed run's (C) wall (`fixed(run)`) in the same
    repetition."""
    out = {}
    for label in runs[-1]:
        walls = [wall(run[label]) for run in runs]
        ratios = [wall(run[label]) / fixed(run) for run in runs]
        fastest = min(fixed(run) for run in runs)
        out[label] = {"walls_loop_s": walls, "median_wall_loop_s": float(np.median(walls)),
                      "ratios_to_fixed_c": ratios,
                      "median_ratio_to_fixed_c": float(np.median(ratios)),
                      # the best of the repetitions: the least disturbed by other work
                      "min_wall_loop_s": min(walls),
                      "ratio_of_minima_to_fixed_c": min(walls) / fastest}
    return out


def window_study(settings: dict[str, dict], repeat: int = 1, python: bool = True) -> dict:
    """Each setting in C and (python) in the Python loop, `repeat` times interleaved: the
    last repetition's numbers, and per path the walls of every repetition and their
    median; in C also the CPU times' (the medians of the ratios to the fixed run's).
    Repetition r starts at the r-th setting (interleaved, rotated)."""
    labels = list(settings)
    # each repetition in another order (rotated), so that no setting always runs first
    runs = [window_once({k: settings[k] for k in labels[r % len(labels):]
                         + labels[:r % len(labels)]}, python) for r in range(repeat)]
    out = {label: runs[-1][label] for label in labels}
    for p in ("C", "Python") if python else ("C",):
        for label, stats in medians(runs, lambda r, p=p: r[p]["wall_loop_s"],
                                    lambda run: run[FIXED]["C"]["wall_loop_s"]).items():
            out[label][p] |= stats
    for label, stats in medians(runs, lambda r: r["C"]["cpu_loop_s"],
                                lambda run: run[FIXED]["C"]["cpu_loop_s"]).items():
        out[label]["C"] |= {f"cpu_{k.replace('walls', 'times').replace('wall_', '')}": v
                            for k, v in stats.items()}
    return out


def window_once(settings: dict[str, dict], python: bool = True) -> dict:
    from test_mission import QUIET, START_LENGTH, WINDOW, law_events_until, monolithic

    from cosim.tether import TetherParameters

    path = ROOT / "orchestration" / "mission.ssd"
    overrides = {"tether": {"initial_length": START_LENGTH}, "roll_sensor": QUIET,
                 "pitch_sensor": QUIET}
    events = law_events_until(TetherParameters(alpha=0.7, initial_length=START_LENGTH),
                              WINDOW)
    samples = round(WINDOW / 0.02)
    out, reference = {}, None
    for label, control in settings.items():
        scenario = scenario_with(path, **control)
        walls = {}
        for path_name, native in (("C", True), ("Python", False))[:2 if python else 1]:
            started = time.perf_counter()
            columns, meta = run(scenario, WINDOW, overrides, native)
            walls[path_name] = {"executor": meta["executor"],
                                "wall_loop_s": LOOP_TIMES["wall"],
                                "cpu_loop_s": LOOP_TIMES["cpu"],
                                "wall_total_s": time.perf_counter() - started}
            if native:
                c_columns, c_meta = columns, meta
        assert same_columns(c_columns, columns), f"{label}: C and Python differ"
        assert c_meta.get("step_control") == meta.get("step_control"), label
        if reference is None:
            key = tuple(columns["time"])
            if key not in _REFERENCE:
                _REFERENCE[key] = monolithic(columns["time"])
            reference = (columns["time"], _REFERENCE[key])
        assert np.array_equal(columns["time"], reference[0]), label  # the same 0.2 s rows
        theirs = reference[1]["pitch"]
        error = np.max(np.abs(columns["pitch_sensor.pointing_error"] - theirs))
        calls = do_steps(scenario, meta, WINDOW)
        control_meta = meta.get("step_control") or {}
        out[label] = {
            "coupling_error_of_peak": float(error / np.max(np.abs(theirs))),
            "doStep": calls, "C": walls["C"], "Python": walls.get("Python"),
            "accepted": control_meta.get("accepted_steps"),
            "rejected": control_meta.get("rejected_steps"),
            "smallest_step": control_meta.get("smallest_step"),
            "largest_step": control_meta.get("largest_step"),
            "law_events": landings(meta, events),
            "ape_doSteps_over_samples": {a: calls[a] / samples for a in APES}}
    return out


def full_study(stop: float, repeat: int = 1, python: bool = False) -> dict:
    """The fixed run and the chosen setting (in C, and with `python` in the Python loop),
    `repeat` times interleaved: the last repetition's numbers, the walls of all, and
    each one's median ratio to the fixed run's wall in the same repetition."""
    cases = [(FIXED, True), (CHOSEN, True)] + ([(CHOSEN, False)] if python else [])
    runs = [full_once(stop, cases) for _ in range(repeat)]
    out = runs[-1]
    for label, stats in medians(runs, lambda r: r["wall_loop_s"],
                                lambda run: run[FIXED]["wall_loop_s"]).items():
        out[label] |= stats
    return out


def full_once(stop: float, cases: list[tuple[str, bool]]) -> dict:
    from test_mission import law_events_until

    from cosim.tether import TetherParameters

    path = ROOT / "orchestration" / "mission.ssd"
    events = law_events_until(TetherParameters(alpha=0.7), stop)
    out = {}
    for name, native in cases:
        label = name if native else f"{name}, Python loop"
        control = WINDOW_SETTINGS[name]
        scenario = scenario_with(path, **control)
        started = time.perf_counter()
        columns, meta = run(scenario, stop, {}, native)
        calls = do_steps(scenario, meta, stop)
        out[label] = {"doStep": calls, "executor": meta["executor"],
                      "wall_loop_s": meta["wall_time_s"],
                      "wall_total_s": time.perf_counter() - started,
                      "law_events": landings(meta, events),
                      "ape_doSteps_over_samples": {a: calls[a] / round(stop / 0.02)
                                                   for a in APES},
                      "peak_pitch_deg": math.degrees(float(np.max(np.abs(
                          columns["tether.att_pitch"]))))}
        control_meta = meta.get("step_control")
        if control_meta:
            out[label] |= {k: control_meta[k] for k in (
                "accepted_steps", "rejected_steps", "smallest_step", "largest_step")}
    return out


def split_study(stop: float, repeat: int = 1) -> dict:
    """The wall of the fixed run and the chosen setting (both in C), split into the calls
    into C and the master's Python around them."""
    from cosim.master import executor

    inside = {"s": 0.0, "calls": 0}

    def timed(function):
        def call(*args):
            started = time.perf_counter()
            try:
                return function(*args)
            finally:
                inside["s"] += time.perf_counter() - started
                inside["calls"] += 1
        return call

    wrapped = [(executor.NativeExecutor, "macro_step"), (executor.NativeParts, "_run"),
               (executor.NativeParts, "trailing")]
    originals = [getattr(owner, name) for owner, name in wrapped]
    for (owner, name), function in zip(wrapped, originals, strict=True):
        setattr(owner, name, timed(function))
    path = ROOT / "orchestration" / "mission.ssd"
    out: dict[str, list] = {FIXED: [], CHOSEN: []}
    try:
        for _ in range(repeat):
            for label in out:
                inside.update(s=0.0, calls=0)
                _, meta = run(scenario_with(path, **WINDOW_SETTINGS[label]), stop, {})
                steps = (meta.get("step_control") or {}).get("accepted_steps",
                                                              round(stop / 0.1))
                wall = meta["wall_time_s"]
                out[label].append({"wall_loop_s": wall, "in_c_s": inside["s"],
                                   "python_s": wall - inside["s"], "calls_into_c":
                                   inside["calls"], "communication_steps": steps,
                                   "python_us_per_step": 1e6 * (wall - inside["s"]) / steps})
    finally:
        for (owner, name), function in zip(wrapped, originals, strict=True):
            setattr(owner, name, function)
    return out


def deployment_study(stop: float) -> dict:
    """The tether alone: the error of tension and in-plane angle on the 0.5 s rows against
    a fixed run at 0.03125 s, relative to each one's range."""
    path = ROOT / "orchestration" / "deployment.ssd"
    cases = {"fixed 0.5 s (today's)": ("fixed", 0.5), "fixed 0.125 s": ("fixed", 0.125),
             "fixed 0.03125 s (converged)": ("fixed", 0.03125),
             "richardson rtol 1e-3": ("richardson", 1e-3),
             "indicator rtol 1e-3": ("indicator", 1e-3)}
    runs = {}
    for label, (kind, value) in cases.items():
        scenario = scenario_with(path)
        if kind == "fixed":
            scenario.base_step = value
        else:
            # the tether alone has no connection: the norm is over all its Real outputs
            scenario.step_control, scenario.rtol, scenario.atol = kind, value, 1e-9
            scenario.error_outputs, scenario.error_scale = "all", "range"
        started = time.perf_counter()
        columns, meta = run(scenario, stop, {})
        runs[label] = (columns, meta, time.perf_counter() - started,
                       do_steps(scenario, meta, stop)["tether"])
    converged = runs["fixed 0.03125 s (converged)"][0]
    out = {}
    for label, (columns, meta, wall, calls) in runs.items():
        assert np.allclose(columns["time"], converged["time"], rtol=0, atol=1e-9), label
        errors = {}
        for name in ("tether.tension", "tether.in_plane_angle"):
            ref = converged[name]
            errors[name] = float(np.max(np.abs(columns[name] - ref)) / np.ptp(ref))
        control = meta.get("step_control") or {}
        out[label] = {"doStep": calls, "wall_loop_s": meta["wall_time_s"],
                      "wall_total_s": wall, "error_of_range": errors,
                      "accepted": control.get("accepted_steps"),
                      "rejected": control.get("rejected_steps")}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", type=float, default=None,
                        help="also the mission from t = 0 over this many seconds")
    parser.add_argument("--deployment", type=float, default=None,
                        help="also the deployment over this many seconds")
    parser.add_argument("--full-repeat", type=int, default=1,
                        help="run the full-mission cases this many times, interleaved")
    parser.add_argument("--full-python", action="store_true",
                        help="the full mission's controlled run in the Python loop too")
    parser.add_argument("--repeat", type=int, default=1,
                        help="run the window table this many times, interleaved")
    parser.add_argument("--split", type=float, default=None,
                        help="the wall in C and in Python, from t = 0 over this many seconds")
    parser.add_argument("--skip-window", action="store_true")
    parser.add_argument("--c-only", action="store_true",
                        help="the window in C only (no Python loop, no bit-for-bit check)")
    parser.add_argument("--json", default="mission_step_control.json",
                        help="the record's name in benchmarks/results/")
    parser.add_argument("--only", action="append", default=[], metavar="LABEL",
                        help="the window's fixed run and this setting (repeatable)")
    args = parser.parse_args()
    record: dict = {}
    if not args.skip_window:
        unknown = [label for label in args.only if label not in WINDOW_SETTINGS]
        if unknown:
            parser.error(f"unknown setting {unknown[0]!r}: one of {', '.join(WINDOW_SETTINGS)}")
        chosen = {k: v for k, v in WINDOW_SETTINGS.items()
                  if not args.only or k == FIXED or k in args.only}
        record["window"] = window_study(chosen, args.repeat, not args.c_only)
        print("\n| window, 40 s | coupling error (of peak) | doSteps tether | acs | largest step "
              "(s) | each loop FMU | APE / samples | law events landed | wall loop, C (s) | "
              "/ fixed C | its range | best / fixed's best | CPU loop, C (s) | / fixed C | "
              "its range | wall loop, "
              f"Python (s) | / fixed C |   (medians of {args.repeat})")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
              "---:|")
        for label, r in record["window"].items():
            c, native = r["doStep"], r["C"]
            largest = "" if r["largest_step"] is None else f"{r['largest_step']:.3g}"
            python = ("| |" if args.c_only else f"| {r['Python']['median_wall_loop_s']:.3f} | "
                      f"{r['Python']['median_ratio_to_fixed_c']:.2f} |")
            print(f"| {label} | {100 * r['coupling_error_of_peak']:.2f} % | {c['tether']} | "
                  f"{c['acs']} | {largest} | {c['pitch_apm']} | {c['pitch_ape']} / 2000 | "
                  f"{r['law_events']['landed']} of {r['law_events']['events']} | "
                  f"{native['median_wall_loop_s']:.3f} | {native['median_ratio_to_fixed_c']:.2f}"
                  f" | {min(native['ratios_to_fixed_c']):.2f} to "
                  f"{max(native['ratios_to_fixed_c']):.2f} | "
                  f"{native['ratio_of_minima_to_fixed_c']:.2f} | "
                  f"{native['cpu_median_loop_s']:.3f} | "
                  f"{native['cpu_median_ratio_to_fixed_c']:.2f} | "
                  f"{min(native['cpu_ratios_to_fixed_c']):.2f} to "
                  f"{max(native['cpu_ratios_to_fixed_c']):.2f} {python}")
    if args.full:
        record["full"] = full_study(args.full, args.full_repeat, args.full_python)
        print(f"\n| mission, {args.full:g} s | executor | doSteps tether | acs | each loop FMU | "
              "APE / samples | law events landed | peak pitch (deg) | wall loop (s) | "
              f"/ fixed C |   (medians of {args.full_repeat})")
        print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        for label, r in record["full"].items():
            c = r["doStep"]
            print(f"| {label} | {r['executor']} | {c['tether']} | {c['acs']} | "
                  f"{c['pitch_apm']} | {r['ape_doSteps_over_samples']['pitch_ape']:.6f} | "
                  f"{r['law_events']['landed']} of {r['law_events']['events']} | "
                  f"{r['peak_pitch_deg']:.6f} | {r['median_wall_loop_s']:.1f} | "
                  f"{r['median_ratio_to_fixed_c']:.2f} |")
    if args.split:
        record["split"] = split_study(args.split, args.full_repeat)
        print(f"\n| mission, {args.split:g} s, C | communication steps | wall loop (s) | in C "
              "(s) | Python (s) | Python per step (us) |")
        print("|---|---:|---:|---:|---:|---:|")
        for label, runs in record["split"].items():
            for r in runs:
                print(f"| {label} | {r['communication_steps']} | {r['wall_loop_s']:.3f} | "
                      f"{r['in_c_s']:.3f} | {r['python_s']:.3f} | "
                      f"{r['python_us_per_step']:.0f} |")
    if args.deployment:
        record["deployment"] = deployment_study(args.deployment)
        print(f"\n| deployment, {args.deployment:g} s | doSteps | accepted / rejected | "
              "tension error (of range) | in-plane angle error | wall loop (s) |")
        print("|---|---:|---:|---:|---:|---:|")
        for label, r in record["deployment"].items():
            e = r["error_of_range"]
            ar = f"{r['accepted']} / {r['rejected']}" if r["accepted"] is not None else ""
            print(f"| {label} | {r['doStep']} | {ar} | {e['tether.tension']:.3g} | "
                  f"{e['tether.in_plane_angle']:.3g} | {r['wall_loop_s']:.2f} |")
    results = ROOT / "benchmarks" / "results"
    results.mkdir(parents=True, exist_ok=True)
    (results / args.json).write_text(json.dumps(record, indent=2))
    print(f"\nwrote {results / args.json}")


if __name__ == "__main__":
    main()
