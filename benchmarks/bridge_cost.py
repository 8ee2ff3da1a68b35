"""What the bridge into Python costs (issue 10), pythonfmu's binary against cosim's
(src/cosim/fmi/bridge.c), side by side in one run:

1. µs per FMI call made from C (benchmarks/fmi_calls.c, loaded with ctypes: the GIL is
   released, as in any C host) on a trivial FMU, y = u + current time, built with the
   status shim and both bridges: `Trivial`, a plain pythonfmu slave (on pythonfmu's binary
   only: cosim's bridge refuses a slave that does not speak its protocol), and
   `TrivialCosim`, the same on the project's slave base (the step path: set and get
   buffered in C). Per call: setReal, getReal, and the cycle setReal +
   doStep + getReal (the output fed back), the median of --repeats runs of --calls calls.
2. The mission's wall time (benchmarks/mission_wall.py's run, a fresh process each) with
   each bridge, interleaved, and the same cores stepped directly from Python in the
   mission's schedule with no FMI at all: the tether and the ACS every 0.1 s, the two
   pointing loops every 0.02 s (tests/test_mission.py's Loop, with the mission's sensor
   noise and seeds; the attitude held over the macro step), nothing recorded. The
   mission's time is the master's run (the FMUs loaded and initialised already: what grows
   with the simulated time); the whole scenario run, with loading, is shown beside it. The
   run's ratio to the direct stepping is the FMI tax.

Prints the tables and writes benchmarks/results/bridge_cost.json.

    python benchmarks/bridge_cost.py [--calls N] [--stop-time S] [--repeats R]
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from fmpy import extract, read_model_description

from cosim import native
from cosim.fmi import build

sys.path.insert(0, str(Path(__file__).parent))
import mission_wall

ROOT = Path(__file__).resolve().parents[1]
BRIDGES = ("pythonfmu", "cosim")
TRIVIAL = {"Trivial": "trivial.py", "TrivialCosim": "trivial_cosim.py"}
# cosim's bridge runs only slaves that speak its protocol (cosim.fmi.slave.CosimSlave): the
# plain pythonfmu slave is measured on pythonfmu's binary alone
RUNS_ON = {"Trivial": ("pythonfmu",), "TrivialCosim": BRIDGES}
H = 0.01

DIRECT = """
import sys, time
sys.path.insert(0, sys.argv[2])
from test_mission import SUBREFLECTOR, Loop
from cosim.adcs.attitude_control import AcsParameters, AttitudeController
from cosim.adcs.rf_sensor import RfSensor
from cosim.tether import TetherModel, TetherParameters

stop_time, macro, loop_steps = float(sys.argv[1]), 0.1, 5
start = time.perf_counter()
tether = TetherModel(TetherParameters(alpha=0.7))
acs = AttitudeController(AcsParameters())
loops = {"roll": Loop(), "pitch": Loop()}
for seed, loop in zip((2, 1), loops.values()):  # the mission's sensors: with their noise
    loop.sensor = RfSensor(SUBREFLECTOR.sensor(seed=seed))
for k in range(round(stop_time / macro)):
    t = k * macro
    att = tether.outputs().attitude
    angles = {"roll": att.roll, "pitch": att.pitch, "yaw": att.yaw}
    rates = {"roll": att.rate_roll, "pitch": att.rate_pitch, "yaw": att.rate_yaw}
    tether.set_torque(acs.torques(angles, rates))
    for j in range(loop_steps):
        for axis, loop in loops.items():
            loop.step(t + j * macro / loop_steps, macro / loop_steps, angles[axis])
    tether.advance(t + macro)
print(time.perf_counter() - start)
"""


def harness(where: Path) -> ctypes.CDLL:
    library = native.compile_library(Path(__file__).with_name("fmi_calls.c"),
                                     where / "fmi_calls.so", libraries=("-ldl",))
    harness = ctypes.CDLL(str(library))
    harness.measure.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p,
                                ctypes.c_uint, ctypes.c_uint, ctypes.c_long, ctypes.c_double,
                                ctypes.POINTER(ctypes.c_double)]
    return harness


def call_costs(measure: ctypes.CDLL, fmu: Path, bridge: str, calls: int) -> list[float]:
    """Seconds per setReal, per getReal, per call of the set+doStep+get cycle: one run in a
    fresh extraction (the shim there loads the bridge COSIM_FMU_BRIDGE names)."""
    md = read_model_description(str(fmu))
    refs = {v.name: v.valueReference for v in md.modelVariables}
    folder = Path(extract(str(fmu)))
    os.environ["COSIM_FMU_BRIDGE"] = bridge
    out = (ctypes.c_double * 3)()
    binary = folder / "binaries" / build.PLATFORM / f"{md.coSimulation.modelIdentifier}.so"
    failed = measure.measure(str(binary).encode(), md.guid.encode(),
                             (folder / "resources").as_uri().encode(), refs["u"], refs["y"],
                             calls, H, out)
    if failed:
        raise RuntimeError(f"{fmu.name} on {bridge}: FMI call failed (phase {failed})")
    return [out[0], out[1], out[2] / 3]


def direct_run(stop_time: float) -> float:
    run = subprocess.run([sys.executable, "-c", DIRECT, str(stop_time), str(ROOT / "tests")],
                         capture_output=True, text=True)
    if run.returncode:
        raise RuntimeError(run.stderr[-2000:])
    return float(run.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=100_000)
    parser.add_argument("--stop-time", type=float, default=2400.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    bridge_before = os.environ.get("COSIM_FMU_BRIDGE")
    results: dict = {"calls": args.calls, "stop_time_s": args.stop_time, "us_per_call": {}}
    with tempfile.TemporaryDirectory() as tmp:
        measure = harness(Path(tmp))
        for name, script in TRIVIAL.items():
            fmu = build.build(name, Path(tmp), build.FmuSpec(script, ()),
                              script_dir=ROOT / "benchmarks" / "fmus")
            samples = {b: [] for b in RUNS_ON[name]}
            for _ in range(args.repeats):  # interleaved: the machine's noise hits both
                for bridge in RUNS_ON[name]:
                    samples[bridge].append(call_costs(measure, fmu, bridge, args.calls))
            results["us_per_call"][name] = {
                b: [1e6 * statistics.median(s[i] for s in samples[b]) for i in range(3)]
                for b in RUNS_ON[name]}
    if bridge_before is None:
        os.environ.pop("COSIM_FMU_BRIDGE", None)
    else:
        os.environ["COSIM_FMU_BRIDGE"] = bridge_before

    walls: dict[str, list[float]] = {b: [] for b in BRIDGES} | {"direct": []}
    scenario_walls: dict[str, list[float]] = {b: [] for b in BRIDGES}
    for k in range(args.repeats):
        for bridge in BRIDGES:
            run = mission_wall.one_run(args.stop_time, os.environ | {"COSIM_FMU_BRIDGE": bridge})
            walls[bridge].append(run["master_s"])
            scenario_walls[bridge].append(run["wall_s"])
        walls["direct"].append(direct_run(args.stop_time))
        print(f"mission runs {k + 1}: " + ", ".join(f"{n} {w[-1]:.1f} s"
                                                   for n, w in walls.items()), flush=True)
    results["mission_run_s"] = walls
    results["mission_scenario_s"] = scenario_walls
    wall = {n: statistics.median(w) for n, w in walls.items()}
    scenario = {n: statistics.median(w) for n, w in scenario_walls.items()}

    print(f"\n| trivial FMU, µs per call from C ({args.calls} calls, median of "
          f"{args.repeats}) | setReal | getReal | set+doStep+get, per call | ours / "
          "pythonfmu's |")
    print("|---|---:|---:|---:|---:|")
    for name, by_bridge in results["us_per_call"].items():
        for bridge in by_bridge:
            set_us, get_us, cycle_us = by_bridge[bridge]
            ratio = cycle_us / by_bridge["pythonfmu"][2]
            print(f"| {name}, {bridge}'s bridge | {set_us:.3f} | {get_us:.3f} | "
                  f"{cycle_us:.3f} | {ratio:.2f} |")
    print(f"\n| the mission, {args.stop_time:.0f} s simulated, median of {args.repeats} "
          "| run [s] | / cosim's bridge | whole scenario, loading included [s] |")
    print("|---|---:|---:|---:|")
    labels = {"pythonfmu": "co-simulated, pythonfmu's bridge",
              "cosim": "co-simulated, cosim's bridge",
              "direct": "the same cores stepped directly, no FMI"}
    for n, label in labels.items():
        whole = f"{scenario[n]:.2f}" if n in scenario else "-"
        print(f"| {label} | {wall[n]:.2f} | {wall[n] / wall['cosim']:.2f} | {whole} |")
    print(f"\ncosim's bridge / pythonfmu's: per call {results['us_per_call']['TrivialCosim']['cosim'][2] / results['us_per_call']['TrivialCosim']['pythonfmu'][2]:.2f} "  # noqa: E501
          f"(target 0.3), mission {wall['cosim'] / wall['pythonfmu']:.2f} (target 0.7); "
          f"FMI tax (mission's run / direct): {wall['cosim'] / wall['direct']:.2f} with cosim's, "
          f"{wall['pythonfmu'] / wall['direct']:.2f} with pythonfmu's (target 1.5)")
    pairs = [c / d for c, d in zip(walls["cosim"], walls["direct"], strict=True)]
    results["tax_per_pair"] = pairs
    print(f"FMI tax per interleaved pair: median {statistics.median(pairs):.2f}, "
          f"{min(pairs):.2f} to {max(pairs):.2f}")
    out = ROOT / "benchmarks" / "results" / "bridge_cost.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
