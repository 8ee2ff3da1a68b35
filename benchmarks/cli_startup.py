"""How long the `cosim` command takes to answer when it runs nothing: `--help`, a
command's `--help`, an argument refusal. Each is a fresh process (`python -m cosim.cli`),
timed from start to exit, --repeat times; the table gives the median and the slowest,
against a bare `python -c pass` and a plain `import cosim.cli`. Target: under 0.3 s.

    python benchmarks/cli_startup.py [--repeat N]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

TARGET_S = 0.3
CASES = [
    ("python -c pass (the interpreter alone)", ["-c", "pass"], None),
    ("import cosim.cli", ["-c", "import cosim.cli"], None),
    ("cosim --help", ["-m", "cosim.cli", "--help"], 0),
    ("cosim run --help", ["-m", "cosim.cli", "run", "--help"], 0),
    ("cosim study --help", ["-m", "cosim.cli", "study", "--help"], 0),
    ("cosim pack --help", ["-m", "cosim.cli", "pack", "--help"], 0),
    ("cosim run (no scenario: refused)", ["-m", "cosim.cli", "run"], 2),
    ("cosim run x.ssd --stop-time abc (refused)",
     ["-m", "cosim.cli", "run", "x.ssd", "--stop-time", "abc"], 2),
    ("cosim study x.toml --workers many (refused)",
     ["-m", "cosim.cli", "study", "x.toml", "--workers", "many"], 2),
]


def wall(args: list[str], status: int | None) -> float:
    start = time.perf_counter()
    run = subprocess.run([sys.executable, *args], capture_output=True, text=True)
    elapsed = time.perf_counter() - start
    if status is not None and run.returncode != status:
        raise SystemExit(f"{args}: exit {run.returncode}, expected {status}: {run.stderr}")
    return elapsed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=10, help="processes per case")
    args = parser.parse_args(argv)
    for _, case, status in CASES:  # warm the page cache and the bytecode
        wall(case, status)
    print(f"{'case':46} {'median s':>9} {'max s':>7}  under {TARGET_S} s")
    slow = 0
    for label, case, status in CASES:
        times = [wall(case, status) for _ in range(args.repeat)]
        median = statistics.median(times)
        verdict = "" if status is None else ("yes" if median < TARGET_S else "NO")
        slow += verdict == "NO"
        print(f"{label:46} {median:9.3f} {max(times):7.3f}  {verdict}")
    return 1 if slow else 0


if __name__ == "__main__":
    sys.exit(main())
