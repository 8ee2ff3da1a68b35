"""Wall time of the mission scenario over the whole deployment (21 600 s simulated), with
its recorded outputs, on this machine: the median of --repeats runs, each in a fresh
process (as `cosim run` is). Writes benchmarks/results/mission_wall.json.

    python benchmarks/mission_wall.py [--stop-time S] [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET_S = 120.0  # the target for the full run

ONE_RUN = """
import json, sys, time
from cosim.scenarios import runner
start = time.perf_counter()
columns, metadata = runner.run(sys.argv[1], float(sys.argv[2]))
print(json.dumps({"wall_s": time.perf_counter() - start, "master_s": metadata["wall_time_s"],
                  "executor": metadata["executor"], "rows": len(columns["time"])}))
"""


def one_run(stop_time: float, env: dict[str, str] | None = None) -> dict:
    """One run in a fresh process (`env`: its environment, e.g. COSIM_FMU_BRIDGE)."""
    started = time.perf_counter()
    run = subprocess.run([sys.executable, "-c", ONE_RUN, str(ROOT / "orchestration" /
                          "mission.ssd"), str(stop_time)], capture_output=True, text=True,
                         env=env)
    if run.returncode:
        raise RuntimeError(f"mission run failed (status {run.returncode}): {run.stderr[-2000:]}")
    result = json.loads(run.stdout.strip().splitlines()[-1])
    result["process_s"] = time.perf_counter() - started
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-time", type=float, default=21600.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    runs = []
    for k in range(args.repeats):
        runs.append(one_run(args.stop_time))
        print(f"run {k + 1}: {runs[-1]['wall_s']:.1f} s ({runs[-1]['executor']} executor)",
              flush=True)
    walls = [r["wall_s"] for r in runs]
    median = statistics.median(walls)
    out = ROOT / "benchmarks" / "results" / "mission_wall.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"simulated_s": args.stop_time, "median_wall_s": median,
                               "runs": runs}, indent=2))
    print(f"mission: {args.stop_time:.0f} s simulated, median {median:.1f} s of "
          f"{len(walls)} runs (min {min(walls):.1f}, max {max(walls):.1f}), "
          f"{args.stop_time / median:.0f}x real time, {runs[0]['rows']} output rows")
    if args.stop_time == 21600.0:
        verdict = "met" if median < TARGET_S else "NOT met"
        print(f"target: the full run under {TARGET_S:.0f} s: {verdict}")


if __name__ == "__main__":
    main()
