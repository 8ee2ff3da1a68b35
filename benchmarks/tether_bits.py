"""Whether this tree's tether kernel gives the same bits as another commit's (issue 18: the
step loop made cheaper must not move the last place, docs/tether-model.md, "DOP853 on the
note's case").

The reference kernel.c is taken from git (`--against`, default `main`) and compiled beside
this tree's at run time; both run the same cases through TetherModel (the model's library
swapped), and the final state, time and step counts must be equal bit for bit. This tree's
kernel is also built with `-U__linux__`, which drops the AVX2 clones (SSE2 only), so both
paths the library can take are checked (each against the reference's own default build; the
CPU columns compare builds with the same flags). Cases: the note's 6 h run at n = 4 in 200 s calls
with DOP853 at 5e-11, DOPRI5 at 1e-11 and today's RK4; and undamped stationkeeping whose
springs go slack once a cycle (test_tether_integrator.py's drift case, 1000 s) with DOP853
and DOPRI5 at 1e-8, where the steps that cross a slack kink are retried to end on it.

    python benchmarks/tether_bits.py [--against REF] [--span S] [--repeats N] [--json PATH]

Prints one row per case and build, writes benchmarks/results/tether_bits.json, and exits
with status 1 when any case differs. With --repeats N each case runs N times, the reference
and the builds round-robin (the machine's load falls on all alike), every run checked, and
the CPU columns are medians: the two kernels' cost side by side in one process.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cosim.tether import Mode, TetherModel, TetherParameters, kernel

ROOT = Path(__file__).resolve().parents[1]
KERNEL = "src/cosim/tether/kernel.c"
WINDOW = 200.0  # s, the note's calls
NOTE = {"n_segments": 4}  # the note's deployment
SLACK = {"mode": Mode.STATIONKEEPING}  # with initial_stretch 0.2 m: slack once a cycle
CASES = [  # label, parameters, the model's initial stretch (None: its default), span
    ("dop853 5e-11", {**NOTE, "integrator": "dop853", "rtol": 5e-11, "atol": 5e-11}, None,
     None),
    ("dopri5 1e-11", {**NOTE, "integrator": "dopri5", "rtol": 1e-11, "atol": 1e-11}, None,
     None),
    ("rk4", NOTE, None, None),
    ("slack, dop853 1e-8", {**SLACK, "integrator": "dop853", "rtol": 1e-8, "atol": 1e-8},
     0.2, 1000.0),
    ("slack, dopri5 1e-8", {**SLACK, "integrator": "dopri5", "rtol": 1e-8, "atol": 1e-8},
     0.2, 1000.0),
]
# builds of this tree's kernel: the default (AVX2 clone where the CPU has it) and SSE2 only
BUILDS = [("default", ()), ("no clones", ("-U__linux__",))]


def reference_source(ref: str, folder: Path) -> tuple[Path, str]:
    """kernel.c at `ref`, written into `folder`; with the commit it resolved to."""
    commit = subprocess.run(["git", "rev-parse", "--short", ref], cwd=ROOT, check=True,
                            capture_output=True, text=True).stdout.strip()
    text = subprocess.run(["git", "show", f"{commit}:{KERNEL}"], cwd=ROOT, check=True,
                          capture_output=True, text=True).stdout
    path = folder / f"kernel_{commit}.c"
    path.write_text(text)
    return path, commit


def word(equal: bool) -> str:
    return "equal" if equal else "DIFFERENT"


def run(lib, change: dict, stretch: float | None, span: float) -> dict:
    """One case on `lib`, in 200 s calls: final state, time, counts."""
    extra = {} if stretch is None else {"initial_stretch": stretch}
    model = TetherModel(TetherParameters(**change), **extra)
    model._lib = lib  # the library under test in place of the loaded one
    start = time.process_time()
    for t in np.arange(WINDOW, span + 1e-9, WINDOW):
        model.advance(float(t))
    return {"y": model.y.copy(), "time": model.time, "counts": model.step_counts[:3].copy(),
            "cpu_s": time.process_time() - start}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.partition("\n\n")[0])
    parser.add_argument("--against", default="main",
                        help="the git commit whose kernel.c is the reference (main)")
    parser.add_argument("--span", type=float, default=21600.0,
                        help="simulated seconds of the note's cases (21 600, the note's run)")
    parser.add_argument("--repeats", type=int, default=1,
                        help="runs of each case, round-robin; CPU medians (1)")
    parser.add_argument("--json", type=Path, default=ROOT / "benchmarks/results/tether_bits.json")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        ref_path, commit = reference_source(args.against, folder)
        # each build of both kernels: the new one's bits are held to the reference's default
        # build, its CPU to the reference's build with the same flags
        refs = [kernel.open_prototype(ref_path, folder, flags) for _, flags in BUILDS]
        news = [kernel.open_prototype(kernel.SOURCE, folder, flags) for _, flags in BUILDS]
        print(f"this tree's kernel.c against {args.against} ({commit})'s, "
              f"{args.span:g} s cases")
        print("| case | build | evaluations | final state | time | counts | "
              "CPU ref / new (ratio) |")
        print("|---|---|---:|---|---|---|---:|")
        rows, same = [], True
        for label, change, stretch, span in CASES:
            span = span or args.span
            libs = [*refs, *news]
            runs = [[run(lib, change, stretch, span) for lib in libs]
                    for _ in range(args.repeats)]
            for b, (name, _) in enumerate(BUILDS):
                # (the reference's default build, its build alike, this build), each run
                trios = [(r[0], r[b], r[len(refs) + b]) for r in runs]
                row = {"case": label, "build": name, "span_s": span,
                       "evaluations": int(runs[0][0]["counts"][2]),
                       "state_equal": all(np.array_equal(a["y"], c["y"]) for a, _, c in trios),
                       "time_equal": all(a["time"] == c["time"] for a, _, c in trios),
                       "counts_equal": all(np.array_equal(a["counts"], c["counts"])
                                           for a, _, c in trios),
                       "max_state_difference": max(float(np.max(np.abs(a["y"] - c["y"])))
                                                   for a, _, c in trios),
                       "repeats": args.repeats,
                       "cpu_ref_s": statistics.median(r["cpu_s"] for _, r, _ in trios),
                       "cpu_new_s": statistics.median(c["cpu_s"] for _, _, c in trios)}
                ok = row["state_equal"] and row["time_equal"] and row["counts_equal"]
                same = same and ok
                print(f"| {label} | {name} | {row['evaluations']:,} | "
                      f"{word(row['state_equal'])} ({row['max_state_difference']:.1e}) | "
                      f"{word(row['time_equal'])} | {word(row['counts_equal'])} | "
                      f"{row['cpu_ref_s']:.3f} / {row['cpu_new_s']:.3f} s "
                      f"({row['cpu_ref_s'] / row['cpu_new_s']:.3f}) |", flush=True)
                rows.append(row)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"against": args.against, "commit": commit,
                                     "bit_identical": same, "rows": rows}, indent=1))
    print("bit for bit the same" if same else "NOT the same bits")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
