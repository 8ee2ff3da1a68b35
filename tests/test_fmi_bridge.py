"""The FMUs' two bridges into Python (docs/fmi-bridge.md): cosim's (bridge.c, the default)
and pythonfmu's binary (COSIM_FMU_BRIDGE=pythonfmu). The switch picks the library; the
scenarios give bit-identical results through both; hosts that call from several threads
(two FMPy instances in two Python threads, libcosim's worker threads) get the same numbers
as one thread, with no deadlock. The FMI contract on both is tests/test_fmi_contract.py and
tests/test_fmi_properties.py."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from conftest import BRIDGES, ORCHESTRATION, ROOT, fmu_path
from fmi_contract import CASES, ERROR, OK, Instance

from cosim.adcs.rf_sensor import RfSensor as RfSensorCore
from cosim.adcs.rf_sensor import RfSensorParameters
from cosim.master import FmuInstance

INNER = {"cosim": "cosim_bridge.so", "pythonfmu": "pythonfmu_export.so"}

RUN = """
import json, sys
from cosim.scenarios import runner
inner = set()


def progress(scenario, stop_time):  # once the FMUs are loaded: which bridges are mapped
    inner.update(line.split("/")[-1].strip() for line in open("/proc/self/maps")
                 if line.rstrip().endswith(("cosim_bridge.so", "pythonfmu_export.so")))
    return lambda t: True


columns, _ = runner.run(sys.argv[1], float(sys.argv[2]), progress=progress)
print(json.dumps({"inner": sorted(inner), "columns": {k: [float(x) for x in v]
                                                      for k, v in columns.items()}}))
"""


def run_scenario(scenario: str, stop_time: float, bridge: str) -> dict:
    """The scenario run by the master in a fresh process on `bridge`: its columns, and the
    inner libraries that process had loaded."""
    run = subprocess.run([sys.executable, "-c", RUN, str(ORCHESTRATION / scenario),
                          str(stop_time)], capture_output=True, text=True, timeout=900,
                         env=os.environ | {"COSIM_FMU_BRIDGE": bridge})
    assert run.returncode == 0, run.stderr[-2000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


def test_the_switch_picks_the_inner_library(any_bridge):
    with Instance("BoomMode", "switch") as inst:
        inst.setup()
        maps = Path("/proc/self/maps").read_text()
        folder = Path(inst._unzipped) / "binaries" / "linux64"
        assert str(folder / INNER[any_bridge]) in maps
        other, = set(INNER.values()) - {INNER[any_bridge]}
        assert str(folder / other) not in maps


def test_an_unknown_bridge_is_refused_with_its_name():
    """The instance is refused, and the host's logger (not stderr) says why."""
    script = ("import sys; sys.path.insert(0, 'tests')\n"
              "from cosim.master import FmuInstance\n"
              "from cosim.master.instance import _LOGS\n"
              "try:\n"
              f"    FmuInstance({str(fmu_path('BoomMode'))!r}, 'x')\n"
              "except Exception:\n"
              "    print([m.message for m in _LOGS['x']]); sys.exit(1)\n")
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=120, cwd=ROOT, env=os.environ | {"COSIM_FMU_BRIDGE": "cpp"})
    assert run.returncode == 1, run.stderr
    assert "COSIM_FMU_BRIDGE=cpp" in run.stdout


@pytest.mark.parametrize(("scenario", "stop_time"), [
    ("mission.ssd", 300.0),  # the first insertion at 6.5 s: both loops, the ACS, the tether
    ("deployment.ssd", 21600.0),  # the note's whole run
    ("pointing.ssd", 30.0),  # the pointing loop, with the sensor's noise
])
def test_results_are_bit_identical_through_both_bridges(scenario, stop_time):
    runs = {bridge: run_scenario(scenario, stop_time, bridge) for bridge in BRIDGES}
    for bridge, result in runs.items():
        assert result["inner"] == [INNER[bridge]], result["inner"]
    ours, theirs = runs["cosim"]["columns"], runs["pythonfmu"]["columns"]
    assert ours.keys() == theirs.keys()
    assert len(ours["time"]) > 100
    for name in ours:
        a, b = np.array(ours[name]), np.array(theirs[name])
        assert a.tobytes() == b.tobytes(), f"{scenario}: {name} differs"
    assert any(np.ptp(v) > 0 for k, v in ours.items() if k != "time")  # the run moves


# ---- several threads --------------------------------------------------------------------
def drive(inst: FmuInstance, name: str, steps: int, phase: float) -> list[list[float]]:
    """Step an initialised instance with inputs that change every step; its outputs."""
    case = CASES[name]
    outputs = [v.name for v in inst.description.modelVariables
               if v.causality == "output" and v.type == "Real"]
    rows = []
    for k in range(steps):
        if case.inputs:
            inst.set({n: v * (1 + 0.1 * np.sin(0.3 * k + phase)) for n, v in case.inputs.items()})
        inst.slave.doStep(k * case.step, case.step)
        rows.append(inst.get(outputs))
    return rows


@pytest.mark.parametrize("name", ["TetherSpacecraft", "RfSensor", "BoomMode"])
def test_two_instances_in_two_python_threads(any_bridge, name):
    """Each thread steps its own instance (FMPy releases the GIL in every FMI call, so the
    bridges' C runs in both threads at once): the same numbers as one thread, no deadlock."""
    steps = 200
    instances = [Instance(name, f"thread-{k}") for k in range(4)]
    for inst in instances:
        inst.setup()
    alone = [drive(instances[k], name, steps, phase=k) for k in (0, 1)]
    results: dict[int, list] = {}

    def work(k: int) -> None:
        results[k] = drive(instances[k + 2], name, steps, phase=k)

    threads = [threading.Thread(target=work, args=(k,), daemon=True) for k in (0, 1)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=120)
    assert not any(t.is_alive() for t in threads), "deadlock: a thread did not finish"
    assert results[0] == alone[0] and results[1] == alone[1]
    assert alone[0] != alone[1]  # the phases differ: the threads did different work
    for inst in instances:
        inst.free()


LOOP_VARIABLES = ["sensor.measured_error", "ape.drive_command", "apm.drive_angle",
                  "boom.tip_rotation"]


def test_libcosim_worker_threads_on_both_bridges():
    """libcosim steps the pointing loop's five FMUs from its worker threads: both bridges
    give the same numbers, and the process exits cleanly within the time limit."""
    rows = {}
    for bridge in BRIDGES:
        run = subprocess.run([sys.executable, str(Path(__file__).with_name("lc_run.py")),
                              str(ORCHESTRATION / "pointing.ssd"), "500", *LOOP_VARIABLES],
                             capture_output=True, text=True, timeout=300, cwd=ORCHESTRATION,
                             env=os.environ | {"COSIM_FMU_BRIDGE": bridge})
        assert run.returncode == 0, run.stderr[-2000:]
        rows[bridge] = json.loads(run.stdout.strip().splitlines()[-1])
    assert rows["cosim"] == rows["pythonfmu"]
    assert np.ptp(np.array(rows["cosim"])) > 0


def test_a_refused_buffered_input_changes_nothing(fmu_bridge):
    """The step path keeps inputs in C: a set with one non-finite value goes to the slave,
    which refuses it whole, and the buffered values set before it still reach the step."""
    with Instance("BoomMode", "buffered") as subject, Instance("BoomMode", "plain") as shadow:
        for inst in (subject, shadow):
            inst.setup()
        subject.set({"drive_torque": 0.02})
        refs = subject.refs(["drive_torque", "attitude_acceleration"])
        # straight to the FMU (the master would refuse the NaN before it)
        assert subject.call("setReal", refs, [0.5, float("nan")]) == ERROR
        shadow.set({"drive_torque": 0.02})
        for k in range(3):
            assert subject.call("doStep", k * 0.02, 0.02) == OK
            assert shadow.call("doStep", k * 0.02, 0.02) == OK
        assert subject.real_outputs() == shadow.real_outputs()
        assert subject.real_outputs()[1] != [0.0] * len(subject.reals)


HOST = r"""
#include <stdio.h>
int measure(const char *, const char *, const char *, unsigned, unsigned, long, double,
            double *);
int main(int argc, char **argv) {
    double seconds[3];
    (void)argc;
    return measure(argv[1], argv[2], argv[3], 5, 8, 500, 0.02, seconds);
}
"""


def test_a_host_without_python_runs_the_fmu_on_both_bridges(tmp_path):
    """A C program (benchmarks/fmi_calls.c's calls: set, get, 500 steps) with libpython only
    preloaded, as docs/fmus.md tells non-Python hosts: the bridge initialises Python itself;
    each call succeeds and the process exits cleanly."""
    import sysconfig

    from fmpy import extract, read_model_description

    from cosim import native

    source = tmp_path / "host.c"
    source.write_text(HOST)
    host = tmp_path / "host"
    subprocess.run([native.compiler(), "-O2", str(source), str(ROOT / "benchmarks" /
                    "fmi_calls.c"), "-o", str(host), "-ldl"], check=True)
    fmu = fmu_path("BoomMode")
    md = read_model_description(str(fmu))
    refs = {v.name: v.valueReference for v in md.modelVariables}
    assert (refs["drive_torque"], refs["tip_rotation"]) == (5, 8)  # as HOST has them
    libpython = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("LDLIBRARY")
    site = [p for p in sys.path if p.endswith("site-packages")]
    for bridge in BRIDGES:
        folder = Path(extract(str(fmu), unzipdir=str(tmp_path / bridge)))
        env = {"PATH": os.environ["PATH"], "LD_PRELOAD": str(libpython),
               "PYTHONHOME": sys.base_prefix, "PYTHONPATH": ":".join(site),
               "COSIM_FMU_BRIDGE": bridge}
        run = subprocess.run([str(host), str(folder / "binaries" / "linux64" / "BoomMode.so"),
                              md.guid, (folder / "resources").as_uri()], env=env,
                             capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, f"{bridge}: status {run.returncode}: {run.stderr[-2000:]}"


def test_feedthrough_outputs_follow_inputs_set_after_an_eager_read(fmu_bridge):
    """cosim's bridge reads a feedthrough output with the step once the host reads it
    before setting inputs. An input set after that read must still reach the next read:
    here the rf sensor's pointing error, read after each step and again after a new
    attitude, against the core's formula, on both bridges."""
    core = RfSensorCore(RfSensorParameters())
    with Instance("RfSensor", "eager") as inst:
        inst.setup()
        error, valid = inst.refs(["pointing_error"])[0], inst.refs(["valid"])[0]
        attitude = 0.0
        for k in range(6):
            assert inst.call("doStep", k * 0.02, 0.02) == OK
            after_step = inst.slave.getReal([error])[0]  # no input set since the step
            assert after_step == core.pointing_error(attitude, 0.0, 0.0, 0.0)
            attitude = 1e-4 * (k + 1) * (-1) ** k
            inst.set({"attitude": attitude})
            assert inst.slave.getReal([error])[0] == core.pointing_error(attitude, 0.0, 0.0,
                                                                         0.0)
            assert inst.slave.getBoolean([valid])[0] == core.valid(attitude)


def test_instances_made_while_another_thread_imports(fmu_bridge, tmp_path):
    """A Dask worker's own threads import modules while a task instantiates an FMU. The
    bridge reads sys.modules at every instantiation (the slave's class, stale copies of
    its modules): it must read snapshots, never iterate the live dict, which raised
    "dictionary changed size during iteration" and refused the instance (a study's run
    came back model-failed under load). Here a thread adds and drops modules without
    pause, the switch interval is 10 us, and 40 instances are made and freed, each fresh
    extraction once a copy (so the slave is imported again, its old copy dropped)."""
    import types

    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    source = fmu_path("AttitudeRamp")
    description = read_model_description(source)
    stop = threading.Event()

    def churn() -> None:
        k = 0
        while not stop.is_set():
            sys.modules[f"_cosim_churn_{k % 50}"] = types.ModuleType("churn")
            sys.modules.pop(f"_cosim_churn_{(k + 25) % 50}", None)
            k += 1

    interval = sys.getswitchinterval()
    thread = threading.Thread(target=churn, daemon=True)
    refusals = []
    sys.setswitchinterval(1e-5)
    thread.start()
    try:
        for copy in range(4):
            folder = extract(source, unzipdir=tmp_path / f"copy{copy}")
            for k in range(10):
                slave = FMU2Slave(guid=description.guid, unzipDirectory=folder,
                                  modelIdentifier=description.coSimulation.modelIdentifier,
                                  instanceName=f"churn{copy}-{k}")
                try:
                    slave.instantiate()
                except Exception as error:  # FMPy raises when fmi2Instantiate gives NULL
                    refusals.append(f"{copy}-{k}: {error}")
                    continue
                slave.freeInstance()
            shutil.rmtree(folder)  # gone: the next copy's instantiation drops its modules
    finally:
        stop.set()
        thread.join(timeout=10)
        sys.setswitchinterval(interval)
        for k in range(50):
            sys.modules.pop(f"_cosim_churn_{k}", None)
    assert not refusals, refusals[:3]
