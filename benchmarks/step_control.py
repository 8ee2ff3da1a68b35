"""Step control on the split two-mass oscillator (tests/test_master.py's system, 4 s):
the true global error against the number of doStep calls, fixed steps against step
doubling (`richardson`) at tolerances 1e-3 .. 1e-8 with the error norm over the connected
outputs (the positions), at 1e-3 .. 1e-5 with it over all Real outputs (`error_outputs
"all"`: the velocities too), and the indicator (`indicator`) at 1e-1 .. 1e-3; and the
indicator's own cost on benchmarks/master_overhead.py's setup.

- Global error: the largest |x1 - exact| over every communication point (no output
  interval: a row per step), exact from the monolithic matrix exponential.
- Cost: doStep calls of both FMUs (step doubling: three per accepted or rejected step).
- Tolerances: rtol = tol, atol = 0.1 m x tol (the amplitude is 0.1 m). Jacobi, zoh.
- Slopes: log error against log doStep calls, fitted per method, and between each pair of
  neighbouring tolerances (the local slope: does it tend to -1?).
- Matched error: the doStep calls fixed steps would need for each adaptive run's error,
  from the fixed runs' error x calls (constant to 1 %: first order), and the ratio.
- Indicator overhead: master_overhead's `ours` (the C executor, trivial FMU, 1 and 10
  instances) in this tree against the same in `--baseline-src` (a tree without the
  indicator), alternating subprocesses, medians.

Prints the tables; writes benchmarks/results/step_control.json and step_control.png.

    python benchmarks/step_control.py [--baseline-src /work/main/src] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

FIXED_STEPS = [0.04, 0.02, 0.01, 0.005, 0.0025, 0.00125]
METHODS = ("fixed", "richardson", "richardson, all outputs", "indicator")
TOLERANCES = {"richardson": [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8],
              # the velocities in the norm: their local error is O(h^2), so h ~ tol^(1/2)
              "richardson, all outputs": [1e-3, 1e-4, 1e-5],
              # its err is O(h) for zoh: h grows as tol, 1e-4 already takes ~45 000 steps
              "indicator": [1e-1, 3e-2, 1e-2, 3e-3, 1e-3]}


def oscillator_point(fmu: Path, **settings) -> dict:
    from test_master import monolithic, oscillator_run

    columns, meta = oscillator_run(fmu, **settings)
    error = float(np.max(np.abs(columns["m1.x"] - monolithic(columns["time"]))))
    control = meta.get("step_control")
    if control is None:
        steps = len(columns["time"]) - 1
        calls, accepted, rejected = 2 * steps, steps, 0
    else:
        calls = sum(c["doStep"] for c in control["calls"].values())
        accepted, rejected = control["accepted_steps"], control["rejected_steps"]
    indicator = max(e["max"] for e in meta["coupling_error"])
    return {"error": error, "doStep": calls, "accepted": accepted, "rejected": rejected,
            "indicator_max": indicator, "wall_s": meta["wall_time_s"]}


def oscillator_study() -> dict:
    from cosim.fmi.build import FmuSpec, build

    with tempfile.TemporaryDirectory() as tmp:
        fmu = build("CoupledMass", Path(tmp), spec=FmuSpec("coupled_mass.py", (), (
            "numpy", "scipy")), script_dir=ROOT / "tests" / "fmus")
        out = {"fixed": [{"H": h} | oscillator_point(fmu, macro_step=h) for h in FIXED_STEPS]}
        for key in METHODS[1:]:
            control, _, norm = key.partition(", ")
            outputs = "all" if norm else "connected"
            out[key] = [{"tol": tol} | oscillator_point(
                fmu, macro_step=0.01, step_control=control, rtol=tol, atol=0.1 * tol,
                error_outputs=outputs) for tol in TOLERANCES[key]]
    fixed_cost = float(np.median([r["error"] * r["doStep"] for r in out["fixed"]]))
    for key in METHODS[1:]:
        for r in out[key]:
            r["fixed_doStep_at_this_error"] = fixed_cost / r["error"]
            r["cost_ratio"] = r["doStep"] / r["fixed_doStep_at_this_error"]
    return out


OURS = """
import sys, json
sys.path.insert(0, sys.argv[1])
from pathlib import Path
from master_overhead import ours
fmu, steps, count = Path(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
print(json.dumps(ours(fmu, steps, count)))
"""


def indicator_overhead(baseline: Path, repeats: int, steps: int = 5000) -> dict:
    from pythonfmu import FmuBuilder

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        fmu = Path(FmuBuilder.build_FMU(ROOT / "benchmarks" / "fmus" / "trivial.py", dest=tmp))
        for count in (1, 10):
            samples: dict[str, list[float]] = {"this tree": [], "baseline": []}
            for _ in range(repeats):
                for label, src in (("this tree", ROOT / "src"), ("baseline", baseline)):
                    env = os.environ | {"PYTHONPATH": str(src)}
                    run = subprocess.run([sys.executable, "-c", OURS, str(ROOT / "benchmarks"),
                                          str(fmu), str(steps), str(count)], env=env,
                                         capture_output=True, text=True, timeout=600)
                    if run.returncode:
                        raise RuntimeError(run.stderr[-2000:])
                    samples[label].append(json.loads(run.stdout.strip().splitlines()[-1]))
            mine, base = (statistics.median(samples[k]) for k in ("this tree", "baseline"))
            out[f"{count} instance(s)"] = {"this tree us": mine * 1e6,
                                           "baseline us": base * 1e6, "ratio": mine / base}
    return out


POINTING = {"ratio": 0.45, "f_n": 10.0, "damping": 0.02, "T_s": 0.02}


def pointing_run(step: float, stop: float | None = None, **settings) -> dict:
    """The subreflector loop near its limit (f_a / f_n = 0.45, noise-free): the steady
    peak pointing error (last tenth of the run, 100 boom periods unless `stop`) over
    Eq. (1)'s."""
    from cosim.master import Master, MasterSettings
    from cosim.scenarios import runner
    from cosim.ssp import read_ssd

    p = POINTING
    scenario = read_ssd(ROOT / "orchestration" / "studies" / "pointing-subreflector.ssd")
    f_a = p["ratio"] * p["f_n"]
    overrides = {"ape": {"control_frequency": f_a}, "apm": {"servo_bandwidth": 5 * f_a},
                 "sensor": {"noise_std": 0.0}, "boom": {"damping": p["damping"]}}
    stop = 100 / p["f_n"] if stop is None else stop
    start_values = runner.check_scenario(scenario, overrides)
    system = runner.build_system(scenario, overrides)
    try:
        system.initialize(start_values, 0.0, stop)
        master = Master(system, MasterSettings(step, **settings))
        columns, meta = master.run(stop, [("sensor", "pointing_error")], p["T_s"])
    finally:
        system.free()
    late = columns["time"] >= 0.9 * stop
    eq1 = np.radians(0.001) / (2 * np.pi * f_a)
    peak = float(np.max(np.abs(columns["sensor.pointing_error"][late])) / eq1)
    control = meta.get("step_control")
    # fixed steps: every instance, the APE included, steps every macro step
    calls = (sum(c["doStep"] for c in control["calls"].values()) if control else
             round(stop / step) * len(system.instances))
    return {"steady_peak_over_eq1": peak, "doStep": calls, "wall_s": meta["wall_time_s"],
            "step_control": control and {k: v for k, v in control.items()
                                         if k not in ("calls", "events_landed")}}


def pointing_study() -> dict:
    T_s = POINTING["T_s"]
    out = {f"fixed T_s/{n}": pointing_run(T_s / n) for n in (4, 16, 64)}
    # no step given: the first step is T_s, hmax = T_s; the APE keeps its sample period
    for mode in ("richardson", "indicator"):
        for scale in ("value", "range"):
            out[f"{mode}, rtol 1e-2, atol 1e-8, scale {scale}"] = pointing_run(
                T_s, step_control=mode, rtol=1e-2, atol=1e-8, hmax=T_s,
                sample_periods={"ape": T_s}, error_scale=scale)
    return out


def slope(rows: list[dict]) -> float:
    return float(np.polyfit(np.log([r["doStep"] for r in rows]),
                            np.log([r["error"] for r in rows]), 1)[0])


def local_slopes(rows: list[dict]) -> list[float]:
    return [slope(rows[i:i + 2]) for i in range(len(rows) - 1)]


def plot(study: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for key, label, marker in (
            ("fixed", "fixed step H = 0.04 .. 0.00125 s", "o"),
            ("richardson", "step doubling, connected outputs, tol 1e-3 .. 1e-8", "s"),
            ("richardson, all outputs", "step doubling, all outputs, tol 1e-3 .. 1e-5", "D"),
            ("indicator", "indicator, tol 1e-1 .. 1e-3", "^")):
        rows = study[key]
        ax.loglog([r["doStep"] for r in rows], [r["error"] for r in rows], marker=marker,
                  label=f"{label} (slope {slope(rows):.2f})")
    ax.set_xlabel("doStep calls (both FMUs)")
    ax.set_ylabel("largest |x1 - exact| (m)")
    ax.set_title("Two-mass oscillator, Jacobi zoh, 4 s")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline-src", type=Path, default=None,
                        help="a source tree without the indicator, to time against")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--pointing", action="store_true",
                        help="also the subreflector loop near its limit (minutes)")
    parser.add_argument("--skip-oscillator", action="store_true")
    args = parser.parse_args()
    record = {}
    if args.pointing:
        record["pointing"] = pointing_study()
        print("\n| subreflector, f_a / f_n = 0.45, damping 0.02 | steady peak / Eq. (1) |"
              " doStep calls | wall s |")
        print("|---|---:|---:|---:|")
        for name, row in record["pointing"].items():
            print(f"| {name} | {row['steady_peak_over_eq1']:.3g} | {row['doStep']} | "
                  f"{row['wall_s']:.1f} |")
            if row["step_control"]:
                print(f"|   {row['step_control']} | | | |")
    if args.skip_oscillator:
        print(json.dumps(record, indent=2))
        return
    study = oscillator_study()
    results = ROOT / "benchmarks" / "results"
    results.mkdir(parents=True, exist_ok=True)
    plot(study, results / "step_control.png")
    print("\n| method | setting | doStep calls | accepted | rejected | global error (m) |"
          " largest indicator (m) | calls / fixed's at that error |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for key in METHODS:
        for r in study[key]:
            setting = f"H = {r['H']:g} s" if key == "fixed" else f"tol {r['tol']:g}"
            ratio = f"{r['cost_ratio']:.2f}" if "cost_ratio" in r else ""
            print(f"| {key} | {setting} | {r['doStep']} | {r['accepted']} | {r['rejected']} |"
                  f" {r['error']:.3g} | {r['indicator_max']:.3g} | {ratio} |")
    slopes = {key: slope(study[key]) for key in METHODS}
    local = {key: local_slopes(study[key]) for key in METHODS}
    print("\nslopes of log error / log doStep calls: "
          + ", ".join(f"{k} {v:.2f}" for k, v in slopes.items()))
    for key, values in local.items():
        print(f"  local, {key}: " + ", ".join(f"{v:.2f}" for v in values))
    record |= {"oscillator": study, "slopes": slopes, "local_slopes": local}
    if args.baseline_src is not None:
        overhead = indicator_overhead(args.baseline_src, args.repeats)
        record["indicator_overhead"] = overhead
        print("\n| master_overhead setup, C executor | this tree (µs/FMU step) | baseline |"
              " ratio |")
        print("|---|---:|---:|---:|")
        for name, row in overhead.items():
            print(f"| {name} | {row['this tree us']:.2f} | {row['baseline us']:.2f} | "
                  f"{row['ratio']:.3f} |")
    (results / "step_control.json").write_text(json.dumps(record, indent=2))
    print(f"\nwrote {results / 'step_control.json'} and step_control.png")


if __name__ == "__main__":
    main()
