"""The FMI tax counted in instructions (valgrind's callgrind), which the machine's noise does
not move: the mission co-simulated on cosim's bridge against the same cores stepped
directly (benchmarks/bridge_cost.py's direct loop), each over --span seconds of simulated
time. Each is run twice, to --start and to --start + --span, in fresh processes, and the
difference is taken: loading, imports and start-up cancel out. Wall time varies up to 2x
here from run to run; these counts repeat to a few parts in a thousand, so each change to
the bridge or the faces can be judged on its own (their wall time is bridge_cost.py's).

Prints a table and writes benchmarks/results/bridge_instructions.json.

    python benchmarks/bridge_instructions.py [--start S] [--span S]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import bridge_cost

ROOT = Path(__file__).resolve().parents[1]
MISSION = """
import sys
from cosim.scenarios import runner
runner.run(sys.argv[1], float(sys.argv[2]))
"""


def instructions(code: str, args: list[str]) -> int:
    """Instructions callgrind counts for `python -c code args` (OpenBLAS on one thread:
    valgrind runs threads one at a time, and idle BLAS threads spin)."""
    with tempfile.TemporaryDirectory() as tmp:
        run = subprocess.run(["valgrind", "--tool=callgrind",
                              f"--callgrind-out-file={tmp}/out", sys.executable, "-c", code,
                              *args], capture_output=True, text=True,
                             env=os.environ | {"OPENBLAS_NUM_THREADS": "1"})
    if run.returncode:
        raise RuntimeError(run.stderr[-2000:])
    return int(re.search(r"refs:\s+([\d,]+)", run.stderr).group(1).replace(",", ""))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--start", type=float, default=60.0)
    parser.add_argument("--span", type=float, default=120.0)
    args = parser.parse_args()
    if shutil.which("valgrind") is None:
        sys.exit("valgrind is not installed (Debian: apt-get install valgrind)")
    mission = str(ROOT / "orchestration" / "mission.ssd")
    tests = str(ROOT / "tests")
    ends = (args.start, args.start + args.span)
    jobs = {("co-simulated, cosim's bridge", end): (MISSION, [mission, str(end)])
            for end in ends}
    jobs |= {("the same cores stepped directly, no FMI", end): (bridge_cost.DIRECT,
                                                                 [str(end), tests])
             for end in ends}
    with ThreadPoolExecutor(max_workers=2) as pool:  # one valgrind per core
        counts = dict(zip(jobs, pool.map(lambda job: instructions(*job), jobs.values()),
                          strict=True))
    span = {name: counts[(name, ends[1])] - counts[(name, ends[0])] for name, _ in counts}
    direct = span["the same cores stepped directly, no FMI"]
    print(f"\n| {args.span:.0f} s of the mission (from t = {args.start:.0f} s) | "
          "instructions [millions] | / direct |")
    print("|---|---:|---:|")
    for name, count in span.items():
        print(f"| {name} | {count / 1e6:.0f} | {count / direct:.2f} |")
    out = ROOT / "benchmarks" / "results" / "bridge_instructions.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"start_s": args.start, "span_s": args.span,
                               "instructions": span,
                               "tax": span["co-simulated, cosim's bridge"] / direct},
                              indent=2))


if __name__ == "__main__":
    main()
