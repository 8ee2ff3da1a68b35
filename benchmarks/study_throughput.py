"""Throughput of a study on Dask against the same runs serially in one process, in one
invocation, side by side: the mission Monte Carlo's design shortened to --runs runs of
--stop-time s simulated each (default 16 runs of 2000 s, about 10 s of wall time each on
this 2-core machine).

- serial: every run in this process, one after the other, from one extracted bundle;
- study: the same runs through `run_study` on a LocalCluster of --workers single-thread
  workers (cluster start, shipping the bundle, scheduling, result return included).

Dask's added time per run: on each worker, from the end of one run to the start of the
next (the row's return, the scheduler's answer, the next task's arguments). Beside it,
each worker's idle time per run after start-up, (study wall after start-up x workers - the
runs' own wall times) / runs, which adds the tail (the last runs, when fewer remain than
workers). Targets: throughput >= 1.8x serial on 2 workers; added time < 2 % of a 10 s
run. Writes benchmarks/results/study_throughput.json.

    python benchmarks/study_throughput.py [--runs N] [--stop-time S] [--workers W]
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
import tempfile
import time
from pathlib import Path

from cosim.studies import execute, store
from cosim.studies.dask_run import StudySettings, run_study
from cosim.studies.study import read_study

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "orchestration" / "studies" / "mission-monte-carlo.toml"
TARGET_RATIO = 1.8
TARGET_ADDED = 0.02  # of a 10 s run


def shortened(folder: Path, runs: int, stop_time: float) -> Path:
    path = folder / "throughput.toml"
    path.write_text(f'extends = "{STUDY}"\n[study]\nname = "throughput"\n'
                    f"stop_time = {stop_time}\n[design]\nsamples = {runs}\n")
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=16)
    parser.add_argument("--stop-time", type=float, default=2000.0, help="s simulated per run")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="study_throughput_") as tmp:
        tmp = Path(tmp)
        study = read_study(shortened(tmp, args.runs, args.stop_time))
        runs = study.design()
        folder = study.bundle().extract(tmp / "serial")
        started = time.perf_counter()
        serial_rows = [execute.run_in(folder, run, study.metrics) for run in runs]
        serial_s = time.perf_counter() - started
        outcome = run_study(study, StudySettings(tmp / "study", args.workers, progress=False))
        rows = store.read_table(outcome.table)
    failed = [r for r in rows + serial_rows if r["status"] != "ok"]
    if failed:
        raise SystemExit(f"{len(failed)} runs failed: {failed[0]['message']}")
    worker_run_s = sum(r["wall_time_s"] for r in rows)
    after_startup = outcome.wall_time_s - outcome.startup_s
    idle = (after_startup * args.workers - worker_run_s) / len(rows)
    gaps = []
    for worker in {r["worker"] for r in rows}:
        mine = sorted((r for r in rows if r["worker"] == worker),
                      key=lambda r: r["started_unix"])
        gaps += [b["started_unix"] - a["started_unix"] - a["wall_time_s"]
                 for a, b in itertools.pairwise(mine)]
    added = statistics.mean(gaps) if gaps else float("nan")
    mean_run = statistics.mean(r["wall_time_s"] for r in serial_rows)
    result = {
        "runs": len(rows), "stop_time_s": args.stop_time, "workers": args.workers,
        "serial_s": serial_s, "serial_mean_run_s": mean_run,
        "study_s": outcome.wall_time_s, "study_startup_s": outcome.startup_s,
        "study_mean_run_s": worker_run_s / len(rows),
        "throughput_ratio": serial_s / outcome.wall_time_s,
        "throughput_ratio_after_startup": serial_s / after_startup,
        "dask_added_per_run_s": added, "dask_added_fraction_of_10s": added / 10.0,
        "dask_added_max_s": max(gaps, default=float("nan")),
        "worker_idle_per_run_s": idle,
        "dask_added_fraction_of_run": added / mean_run}
    print(f"{'':34} {'serial, 1 process':>18} {f'study, {args.workers} workers':>18}")
    print(f"{'wall time [s]':34} {serial_s:18.1f} {outcome.wall_time_s:18.1f}")
    print(f"{'  of which cluster start-up [s]':34} {'':>18} {outcome.startup_s:18.1f}")
    print(f"{'mean run [s]':34} {mean_run:18.2f} {worker_run_s / len(rows):18.2f}")
    print(f"{'runs per minute':34} {60 * len(rows) / serial_s:18.2f} "
          f"{60 * len(rows) / outcome.wall_time_s:18.2f}")
    print(f"throughput: {result['throughput_ratio']:.2f}x serial "
          f"({result['throughput_ratio_after_startup']:.2f}x after start-up); target >= "
          f"{TARGET_RATIO}x: {'met' if result['throughput_ratio'] >= TARGET_RATIO else 'NOT met'}")
    print(f"Dask's added time per run: {added:.3f} s = {100 * added / 10.0:.2f} % of a 10 s "
          f"run ({100 * added / mean_run:.2f} % of these runs); target < 2 %: "
          f"{'met' if added / 10.0 < TARGET_ADDED else 'NOT met'} (largest "
          f"{result['dask_added_max_s']:.3f} s)")
    print(f"each worker's idle time per run after start-up, the tail included: {idle:.3f} s")
    out = ROOT / "benchmarks" / "results" / "study_throughput.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"results: {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
