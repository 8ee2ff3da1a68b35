"""The master's wall time on FMI 3 instances against their FMI 2 twins (issue 19).

The pointing scenario (5 instances, 0.02 s steps), run by runner.run for --stop seconds:
- on the FMI 2 FMUs and on their FMI 3 twins, the macro steps in C (executor.c calls
  fmi2 or fmi3 functions) and in the Python loop; the FMI 3 APE with Event Mode (the
  default: every APE step ends on its sample, and the master settles each in Event Mode)
  and without (eventMode off);
- on the FMI 3 twins with earlyReturnAllowed given to the APE (it declares
  mightReturnEarlyFromDoStep; early_return=True: by default it is not asked, since it
  announces its samples, which the master lands on), which makes the
  master take each step from saved FMU states of every instance (Master.advance_fixed) in
  its Python loop: the price of being ready for an early return (none happens: the APE's
  samples are on its step grid).
The runs alternate, each configuration's median of --repeats is reported. Every run's
columns are checked equal to the FMI 2 run's, bit for bit. Prints a table and writes
benchmarks/results/fmi3_master.json.

    python benchmarks/fmi3_master.py --fmu-dir build/fmus [--stop 10] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from cosim.master.master import Master
from cosim.scenarios import runner

ROOT = Path(__file__).resolve().parents[1]


def scenario_folder(fmus: Path, where: Path) -> dict[str, Path]:
    shutil.copytree(ROOT / "orchestration", where / "orchestration")
    (where / "build").mkdir()
    (where / "build" / "fmus").symlink_to(fmus.resolve())
    two = where / "orchestration" / "pointing.ssd"
    three = where / "orchestration" / "pointing3.ssd"
    three.write_text(two.read_text().replace('source="../build/fmus/',
                                             'source="../build/fmus/fmi3/'))
    return {"fmi2": two, "fmi3": three}


def timed(ssd: Path, stop: float, native: bool, early: bool,
          event_mode: str) -> tuple[float, dict, str]:
    scenario = replace(runner.read_ssd(ssd), event_mode=event_mode)
    scenario, system, master, stop = runner.prepare(scenario, stop, early_return=early)
    try:
        master = Master(system, replace(master.settings, native=native))
        start = time.perf_counter()
        columns, metadata = master.run(stop, scenario.outputs, scenario.output_interval)
        return time.perf_counter() - start, columns, metadata["executor"]
    finally:
        system.free()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu-dir", type=Path, default=ROOT / "build" / "fmus")
    parser.add_argument("--stop", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    where = Path(tempfile.mkdtemp())
    try:
        ssd = scenario_folder(args.fmu_dir, where)
        configurations = {
            "FMI 2, C": (ssd["fmi2"], True, False, "on"),
            "FMI 3, C": (ssd["fmi3"], True, False, "on"),
            "FMI 3, C, Event Mode off": (ssd["fmi3"], True, False, "off"),
            "FMI 2, Python": (ssd["fmi2"], False, False, "on"),
            "FMI 3, Python": (ssd["fmi3"], False, False, "on"),
            "FMI 3, Python, Event Mode off": (ssd["fmi3"], False, False, "off"),
            "FMI 3, early return allowed (early_return=True)": (ssd["fmi3"], True, True,
                                                                "on"),
        }
        times: dict[str, list[float]] = {name: [] for name in configurations}
        executors: dict[str, str] = {}
        reference = None
        for _ in range(args.repeats):
            for name, (path, native, early, event_mode) in configurations.items():
                seconds, columns, executors[name] = timed(path, args.stop, native, early,
                                                          event_mode)
                if reference is None:
                    reference = columns
                assert all(columns[k].tobytes() == reference[k].tobytes() for k in reference), \
                    f"{name}: not the FMI 2 run's numbers"
                times[name].append(seconds)
    finally:
        shutil.rmtree(where, ignore_errors=True)
    steps = round(args.stop / 0.02)
    base = statistics.median(times["FMI 2, C"])
    print(f"pointing scenario, 5 instances, {steps} macro steps, median of {args.repeats}")
    print(f"{'configuration':48} {'executor':8} {'wall s':>8} {'us/step':>8} {'vs FMI 2 C':>10}")
    rows = []
    for name, samples in times.items():
        median = statistics.median(samples)
        rows.append({"configuration": name, "executor": executors[name], "wall_s": median,
                     "us_per_macro_step": 1e6 * median / steps, "ratio": median / base,
                     "samples": samples})
        print(f"{name:48} {executors[name]:8} {median:8.3f} {1e6 * median / steps:8.0f} "
              f"{median / base:10.2f}")
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "fmi3_master.json").write_text(json.dumps(
        {"stop_time": args.stop, "macro_steps": steps, "repeats": args.repeats,
         "rows": rows, "bit_identical": True}, indent=2) + "\n")
    print(f"wrote {out / 'fmi3_master.json'}")


if __name__ == "__main__":
    main()
