"""The master's own cost per FMU step, on a trivial pythonfmu FMU (y = u + current time).

The instances form a ring: each u is fed by the previous instance's y, the first by the
last one's (1 instance: its own y). Every coupled value, the first instance's input
included, changes at every step, so the master sets every input the bare loop sets.

In one run, each measured as the median of repeated batches:
- bare FMU2Slave calls (per instance and step: setReal, doStep, getReal), as FMPy's
  methods make them, on 1 instance and on a ring of 10;
- this master on the same 1 and 10, Jacobi: its macro steps in C (the default), and its
  Python loop (the reference and fallback);
- fmpy.simulate_fmu on 1 instance (its input held: it has no connections);
- libcosimpy on the same 1 and 10 instances, in the same ring.
Prints a table and writes benchmarks/results/master_overhead.json.

    python benchmarks/master_overhead.py [--steps N]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

from pythonfmu import FmuBuilder

from cosim.master import Connection, FmuInstance, Master, MasterSettings, System

ROOT = Path(__file__).resolve().parents[1]
H = 0.01


def median_of(fn, repeats: int = 5) -> float:
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - start)
    return statistics.median(samples)


def bare(fmu: Path, steps: int, count: int) -> float:
    instances = [FmuInstance(fmu, f"b{i}") for i in range(count)]
    for inst in instances:
        inst.initialize()
    u, y = instances[0].refs(["u"])[0], instances[0].refs(["y"])[0]

    def run():
        value = 0.0  # the last instance's y, into the first instance at the next step
        for k in range(steps):
            for inst in instances:
                inst.slave.setReal([u], [value])
                inst.slave.doStep(k * H, H)
                value = inst.slave.getReal([y])[0]
    wall = median_of(run)
    for inst in instances:
        inst.free()
    return wall / (steps * count)


def ours(fmu: Path, steps: int, count: int, native: bool = True) -> float:
    def run():
        instances = {f"m{i}": FmuInstance(fmu, f"m{i}") for i in range(count)}
        connections = [Connection(f"m{i}", "y", f"m{(i + 1) % count}", "u")
                       for i in range(count)]
        system = System(instances, connections)
        system.initialize()
        master = Master(system, MasterSettings(macro_step=H, native=native))
        assert (master.executor is not None) == native, "the C executor is unavailable"
        start = time.perf_counter()
        master.run(steps * H, [(f"m{count - 1}", "y")])
        wall = time.perf_counter() - start
        system.free()
        return wall
    return statistics.median(run() for _ in range(5)) / (steps * count)


def simulate(fmu: Path, steps: int) -> float:
    from fmpy import simulate_fmu

    return median_of(lambda: simulate_fmu(str(fmu), stop_time=steps * H, step_size=H,
                                          output_interval=H)) / steps


LIBCOSIM = textwrap.dedent("""
    import statistics, sys, time
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave
    fmu, steps, count, h = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
    walls = []
    for _ in range(3):
        ex = CosimExecution.from_step_size(step_size=int(h * 1e9))
        idx = [ex.add_local_slave(CosimLocalSlave(fmu_path=fmu, instance_name=f"s{i}"))
               for i in range(count)]
        for a, b in zip(idx, idx[1:] + idx[:1]):
            ex.connect_real_variables(a, 1, b, 0)
        start = time.perf_counter()
        ex.step(steps)
        walls.append(time.perf_counter() - start)
        del ex
    print(statistics.median(walls))
""")


def libcosim(fmu: Path, steps: int, count: int) -> float:
    run = subprocess.run([sys.executable, "-c", LIBCOSIM, str(fmu), str(steps), str(count),
                          str(H)], capture_output=True, text=True, timeout=600)
    if run.returncode:
        raise RuntimeError(run.stderr[-1000:])
    return float(run.stdout.strip().splitlines()[-1]) / (steps * count)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        fmu = Path(FmuBuilder.build_FMU(ROOT / "benchmarks" / "fmus" / "trivial.py", dest=tmp))
        n = args.steps
        rows = {
            "bare FMU2Slave calls, 1 instance": bare(fmu, n, 1),
            "bare FMU2Slave calls, 10-ring": bare(fmu, n, 10),
            "this master, 1 instance": ours(fmu, n, 1),
            "this master, 10-ring": ours(fmu, n, 10),
            "this master's Python loop, 1 instance": ours(fmu, n, 1, native=False),
            "this master's Python loop, 10-ring": ours(fmu, n, 10, native=False),
            "fmpy.simulate_fmu, 1 instance": simulate(fmu, n),
            "libcosimpy, 1 instance": libcosim(fmu, n, 1),
            "libcosimpy, 10-ring": libcosim(fmu, n, 10),
        }
    out = ROOT / "benchmarks" / "results" / "master_overhead.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({k: v * 1e6 for k, v in rows.items()} | {"steps": args.steps},
                              indent=2))
    print(f"\n| master, trivial pythonfmu FMU, {args.steps} steps | µs per FMU step |")
    print("|---|---:|")
    for name, value in rows.items():
        print(f"| {name} | {value * 1e6:.1f} |")
    b1, b10 = rows["bare FMU2Slave calls, 1 instance"], rows["bare FMU2Slave calls, 10-ring"]
    m1, m10 = rows["this master, 1 instance"], rows["this master, 10-ring"]
    print(f"\nthis master / bare calls: {m1 / b1:.2f} (1), {m10 / b10:.2f} (10); "
          f"simulate_fmu / this master (1): {rows['fmpy.simulate_fmu, 1 instance'] / m1:.2f}; "
          f"libcosimpy / this master (10): {rows['libcosimpy, 10-ring'] / m10:.1f}")


if __name__ == "__main__":
    main()
