"""Long-lived processes (issue 15): many load / instantiate / step / free cycles of each FMU
in ONE Python process, as a Dask worker or a notebook runs them, and what each cycle leaves
behind.

A cycle is FMPy's `simulate_fmu` of a few steps (STEPS communication steps: it reads the
model description, loads the FMU's binary, instantiates, initialises, steps, terminates,
frees the instance and unloads the binary). Two ways:
- per-cycle: `simulate_fmu(<the .fmu>)`, which extracts the FMU into a new temporary folder
  and deletes it at the end (what a Dask worker's task does);
- extract-once: the FMU extracted once, `simulate_fmu(<that folder>)` every cycle.

Measured after every cycle, in this process: len(sys.path); the shared libraries mapped
(distinct paths of /proc/self/maps whose file name has ".so"), how many of them are
'(deleted)' (their file is gone: a library of an FMU folder that was removed, still
mapped), and how many are a compiled tether kernel (`_kernel*.so`); the resident set size.
Growth is counted after the first cycle (which may load what any later cycle shares:
numpy, scipy, the interpreter's first import of pythonfmu); RSS growth from cycle 10 (the
allocator's pools and caches settle in the first ones) to the last.

Prints a table per way and FMU, and writes benchmarks/results/long_lived.json (or --out).
tests/test_long_lived.py runs this with fewer cycles and asserts bounded growth.

    python benchmarks/long_lived.py [--cycles N] [--ways per-cycle,extract-once]
                                    [--fmu-dir DIR] [--out FILE] [NAME ...]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NAMES = ["TetherSpacecraft", "RfSensor", "PointingElectronics", "PointingMechanism",
         "BoomMode", "AttitudeControl", "AttitudeRamp"]  # cosim.fmi.build.FMUS
STEP = {"TetherSpacecraft": 0.5, "AttitudeControl": 0.1}  # the others: DEFAULT_STEP
DEFAULT_STEP = 0.02
STEPS = 5
WAYS = ("per-cycle", "extract-once")
SETTLED = 10  # RSS growth is counted from this cycle on
PAGE = resource.getpagesize()


def fmu_dir() -> Path:
    return Path(os.environ.get("COSIM_FMU_DIR") or ROOT / "build" / "fmus")


def mapped_libraries() -> tuple[set[str], set[str]]:
    """The shared libraries mapped in this process: (all paths, the deleted ones)."""
    paths, deleted = set(), set()
    with open("/proc/self/maps") as maps:
        for line in maps:
            fields = line.split(maxsplit=5)
            if len(fields) < 6:
                continue
            path = fields[5].rstrip("\n")
            gone = path.endswith(" (deleted)")
            path = path.removesuffix(" (deleted)")
            if ".so" not in os.path.basename(path):
                continue
            paths.add(path)
            if gone:
                deleted.add(path)
    return paths, deleted


def rss_mb() -> float:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * PAGE / 2**20


def snapshot() -> dict:
    paths, deleted = mapped_libraries()
    return {"sys_path": len(sys.path), "libraries": len(paths), "deleted": len(deleted),
            "kernels": sum(os.path.basename(p).startswith("_kernel") for p in paths),
            "rss_mb": rss_mb()}


def cycles(name: str, n: int, way: str, folder: Path) -> dict:
    """n cycles of FMU `name` in this process, one of the WAYS; the snapshots and times."""
    from fmpy import extract, simulate_fmu

    path = folder / f"{name}.fmu"
    step = STEP.get(name, DEFAULT_STEP)
    with tempfile.TemporaryDirectory(prefix=f"long_lived_{name}_") as tmp:
        target = str(path) if way == "per-cycle" else extract(str(path), unzipdir=tmp)
        gc.collect()
        before = snapshot()
        rows, walls = [], []
        for k in range(1, n + 1):
            started = time.perf_counter()
            result = simulate_fmu(target, stop_time=STEPS * step, output_interval=step)
            walls.append(time.perf_counter() - started)
            assert len(result) == STEPS + 1, (name, len(result))
            if k in (1, min(SETTLED, n), n):
                gc.collect()  # the same state of the collector at the points compared
            rows.append(snapshot())
    first, settled, last = rows[0], rows[min(SETTLED, n) - 1], rows[-1]
    counted = max(n - min(SETTLED, n), 1)
    return {
        "name": name, "way": way, "cycles": n, "step": step, "steps": STEPS,
        "before": before, "after_first": first, "at_settled": settled, "last": last,
        "sys_path_first": first["sys_path"] - before["sys_path"],
        "sys_path_growth": last["sys_path"] - first["sys_path"],
        "libraries_growth": last["libraries"] - first["libraries"],
        "deleted_growth": last["deleted"] - first["deleted"],
        "kernels_growth": last["kernels"] - first["kernels"],
        "rss_growth_mb": last["rss_mb"] - settled["rss_mb"],
        "rss_growth_kb_per_cycle": (last["rss_mb"] - settled["rss_mb"]) * 1024 / counted,
        "wall_median_ms": statistics.median(walls) * 1e3,
        "wall_first_ms": walls[0] * 1e3,
        "rss_mb": [row["rss_mb"] for row in rows],
    }


def table(results: list[dict]) -> str:
    head = (f"{'way':<13}{'FMU':<21}{'cycles':>7}{'sys.path+':>10}{'.so+':>6}"
            f"{'deleted+':>9}{'kernels+':>9}{'RSS+ MB':>9}{'kB/cycle':>9}{'ms/cycle':>9}")
    lines = [head, "-" * len(head)]
    for r in results:
        lines.append(f"{r['way']:<13}{r['name']:<21}{r['cycles']:>7}{r['sys_path_growth']:>10}"
                     f"{r['libraries_growth']:>6}{r['deleted_growth']:>9}"
                     f"{r['kernels_growth']:>9}{r['rss_growth_mb']:>9.2f}"
                     f"{r['rss_growth_kb_per_cycle']:>9.1f}{r['wall_median_ms']:>9.1f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", default=NAMES)
    parser.add_argument("--cycles", type=int, default=1000, help="per FMU and way")
    parser.add_argument("--ways", default=",".join(WAYS))
    parser.add_argument("--fmu-dir", type=Path, default=None,
                        help="the built FMUs (default: $COSIM_FMU_DIR or build/fmus)")
    parser.add_argument("--out", type=Path,
                        default=ROOT / "benchmarks" / "results" / "long_lived.json")
    args = parser.parse_args(argv)
    folder = args.fmu_dir or fmu_dir()
    ways = args.ways.split(",")
    assert set(ways) <= set(WAYS), ways
    started = time.perf_counter()
    results = []
    for way in ways:
        for name in args.names:
            results.append(cycles(name, args.cycles, way, folder))
            r = results[-1]
            print(f"{way} {name}: {r['cycles']} cycles, {r['wall_median_ms']:.1f} ms each",
                  file=sys.stderr, flush=True)
    print(f"{len(results)} runs of {args.cycles} cycles in one process, "
          f"{time.perf_counter() - started:.0f} s; growth after the first cycle "
          f"(RSS: from cycle {SETTLED}):\n")
    print(table(results))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"cycles": args.cycles, "steps": STEPS, "settled": SETTLED,
                                    "fmu_dir": str(folder), "python": sys.version,
                                    "results": results}, indent=2))
    print(f"\nwritten: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
