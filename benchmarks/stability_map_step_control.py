"""The stability map under step control against the fixed T_s / 16 map, on the band of
grid points around the linear analysis's boundary (the full map is 192 runs; under step
control each costs tens of seconds on the shared machine).

For each drive and boom damping of orchestration/studies/stability-map.toml: the analysis's
boundary b on the study's grid (f_a / f_n every 0.025), and the runs at b + k 0.025 for
each k of `--offsets` (default -1,0: the last point the analysis calls stable and the
first it calls unstable), each twice: the adaptive scenario (stability-map-adaptive.toml:
richardson, range scale, the APE at its sample period, no coupling step given) at
`--rtol`, and the fixed T_s / 16 one. The verdict (diverged) and the steady peak over
Eq. (1) are the study's own metrics; doStep calls (per adaptive FMU), accepted and
rejected steps and the wall time come from each run's metadata.

Prints the table and the boundaries; writes benchmarks/results/stability_map_step_control.json.

    python benchmarks/stability_map_step_control.py [--rtol 1e-3] [--offsets -1,0]
        [--cases main_reflector,subreflector] [--dampings 0.002,0.005,0.02,0.1] [--workers 2]

Each run is printed as it finishes and the JSON rewritten, so a stopped run keeps them.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
STUDIES = ROOT / "orchestration" / "studies"
GRID = 0.025  # the study's step in f_a / f_n


def band(case: str, damping: float, offsets: list[int], ratios: np.ndarray) -> list[float]:
    from cosim.studies import references

    b = references.stability_boundary(case, damping, ratios)
    return [round(b + GRID * k, 3) for k in offsets]


def run_point(job: tuple[str, str, float, float, float | None]) -> dict:
    """One run of `study` (a file in orchestration/studies) at (case, ratio, damping)."""
    study_file, case, ratio, damping, rtol = job
    from cosim.scenarios import runner
    from cosim.ssp import read_ssd
    from cosim.studies.execute import measure
    from cosim.studies.study import read_study

    study = read_study(STUDIES / study_file)
    run = next(r for r in study.design() if r.case == case
               and math.isclose(r.values["ratio"], ratio) and
               r.overrides["boom"]["damping"] == damping)
    scenario = read_ssd(STUDIES / Path(run.scenario).name)
    if rtol is not None:
        scenario.rtol = rtol
    started = time.perf_counter()
    columns, meta = runner.run(scenario, run.stop_time, run.overrides)
    wall = time.perf_counter() - started
    metrics = measure(run, study.metrics, columns, "")["metrics"]
    control = meta.get("step_control") or {}
    calls = control.get("calls", {})
    steps = len(columns["time"]) - 1 if "time" in columns else math.nan
    return {"study": study_file, "case": case, "ratio": ratio, "damping": damping,
            "rtol": rtol, "wall_s": wall, "diverged": bool(metrics["diverged"]),
            "steady_peak_over_eq1": metrics["steady_peak_over_eq1"],
            "swing_growth": metrics["swing_growth"],
            "doSteps_boom": calls.get("boom", {}).get("doStep", steps),
            "accepted": control.get("accepted_steps"),
            "rejected": control.get("rejected_steps"),
            "at_hmin": control.get("accepted_at_hmin"),
            "smallest_step": control.get("smallest_step"),
            "largest_step": control.get("largest_step")}


def boundary(rows: list[dict]) -> float:
    """The lowest ratio of the band from which every higher one diverged (inf if none):
    summaries.lowest_from_which_all on the band."""
    from cosim.studies.summaries import lowest_from_which_all

    return lowest_from_which_all([r["ratio"] for r in rows], [r["diverged"] for r in rows])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rtol", type=float, default=None,
                        help="the adaptive runs' rtol (default: the scenario's)")
    parser.add_argument("--offsets", default="-1,0", help="grid steps from b, each run")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--cases", default="main_reflector,subreflector")
    parser.add_argument("--dampings", default="0.002,0.005,0.02,0.1")
    parser.add_argument("--no-fixed", action="store_true", help="adaptive runs only")
    args = parser.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # docs/master.md: expm's threads
    from cosim.studies import references

    ratios = np.round(np.linspace(0.025, 0.6, 24), 3)
    points = [(case, r, float(d)) for case in args.cases.split(",")
              for d in args.dampings.split(",")
              for r in band(case, float(d), [int(k) for k in args.offsets.split(",")],
                            ratios)]
    jobs = [] if args.no_fixed else [("stability-map.toml", c, r, d, None) for c, r, d in points]
    jobs += [("stability-map-adaptive.toml", c, r, d, args.rtol) for c, r, d in points]
    results = ROOT / "benchmarks" / "results"
    results.mkdir(parents=True, exist_ok=True)
    out = results / "stability_map_step_control.json"
    started, rows = time.perf_counter(), []
    with ProcessPoolExecutor(args.workers) as pool:
        for future in as_completed([pool.submit(run_point, job) for job in jobs]):
            rows.append(future.result())
            print(json.dumps(rows[-1]), flush=True)
            out.write_text(json.dumps({"rtol": args.rtol, "runs": rows}, indent=2))
    total = time.perf_counter() - started
    print(f"{len(rows)} runs in {total:.0f} s on {args.workers} workers (rtol {args.rtol})")
    print("| drive | damping | f_a / f_n | analysis radius | adaptive: diverged, peak / Eq. (1),"
          " doSteps, rej, wall | T_s / 16: diverged, peak, doSteps, wall |")
    summary = []
    for case in args.cases.split(","):
        for d in (float(x) for x in args.dampings.split(",")):
            group = [r for r in rows if r["case"] == case and r["damping"] == d]
            ours = sorted((r for r in group if r["study"] == "stability-map-adaptive.toml"),
                          key=lambda r: r["ratio"])
            fixed = {r["ratio"]: r for r in group if r["study"] == "stability-map.toml"}
            for r in ours:
                f = fixed.get(r["ratio"])
                radius = references_radius(case, d, r["ratio"])
                line = (f"| {case} | {d} | {r['ratio']} | {radius:.4f} | {r['diverged']:d}, "
                        f"{r['steady_peak_over_eq1']:.3g}, {r['doSteps_boom']}, "
                        f"{r['rejected']}, {r['wall_s']:.0f} s |")
                if f:
                    line += (f" {f['diverged']:d}, {f['steady_peak_over_eq1']:.3g}, "
                             f"{f['doSteps_boom']}, {f['wall_s']:.1f} s |")
                print(line)
            summary.append({"case": case, "damping": d,
                            "analysis": references.stability_boundary(case, d, ratios),
                            "adaptive": boundary(ours),
                            "fixed_T_s_16": boundary(list(fixed.values())) if fixed else None})
    for s in summary:
        print(f"{s['case']} damping {s['damping']}: analysis {s['analysis']}, adaptive "
              f"{s['adaptive']}, T_s / 16 {s['fixed_T_s_16']} (on the band)")
    out.write_text(json.dumps({"rtol": args.rtol, "offsets": args.offsets, "workers": args.workers,
                               "wall_s": total, "runs": rows, "boundaries": summary},
                              indent=2))
    print(f"wrote {out}")


def references_radius(case: str, damping: float, ratio: float) -> float:
    """The analysis's largest closed-loop pole radius at this point."""
    from cosim.adcs import analysis
    from cosim.adcs.drives import DRIVES

    drive = DRIVES[case]
    f_a = ratio * drive.boom_frequency
    return analysis.Loop(drive.boom(damping=damping), drive.apm(f_a), drive.ape(f_a),
                         drive.sensor(noise_std=0.0)).spectral_radius()


if __name__ == "__main__":
    main()
