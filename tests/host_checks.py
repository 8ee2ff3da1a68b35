"""Helpers for running the FMUs in hosts that are not this package: the C test host
(tests/hosts/fmi_host.c), FMPy as the reference, and ecos (PyPI's ecospy)."""

from __future__ import annotations

import csv
import functools
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave

from cosim import native

HOSTS = Path(__file__).with_name("hosts")
ROOT = HOSTS.parents[1]
CLEARED = {"PATH": "/usr/bin:/bin"}  # what a C tool started from a clean shell has
# ecos's own need (its wheel's binary links libtbb.so.12, which the tbb wheel puts in the
# venv's lib/): nothing about Python
ECOS_LIBRARIES = Path(sys.prefix) / "lib"


def required_tool(name: str) -> str:
    """A tool the suite needs: skipped where it is missing, except under CI, where a
    missing tool fails (a check nobody runs is no check)."""
    found = shutil.which(name)
    if found is None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"{name} is required under CI and is not installed")
        pytest.skip(f"{name} is not installed")
    return found


def compile_host(where: Path) -> Path:
    host = where / "fmi_host"
    subprocess.run([native.compiler(), "-O2", "-std=c99", "-Wall", "-Werror",
                    str(HOSTS / "fmi_host.c"), "-o", str(host), "-ldl"], check=True,
                   capture_output=True, text=True)
    return host


def extract(fmu: Path, where: Path) -> Path:
    where.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(where)
    return where


@dataclass
class Plan:
    """One FMU in a host run: its folder, how it is stepped, what is set and read."""
    folder: Path
    step: float
    steps: int
    instances: int = 1
    sets: dict[int, float] = field(default_factory=dict)
    outputs: list[int] = field(default_factory=list)

    @property
    def description(self):
        return read_model_description(str(self.folder / "modelDescription.xml"))

    def arguments(self) -> list[str]:
        md = self.description
        return [str(self.folder), md.coSimulation.modelIdentifier, md.guid,
                str(self.instances), repr(self.step), str(self.steps),
                ",".join(map(str, self.outputs)) or "-",
                ",".join(f"{ref}={value!r}" for ref, value in self.sets.items()) or "-"]


PARAMETERS = {"AttitudeRamp": {"rate": 1.7453292519943296e-05}}  # its default is at rest


def default_plan(folder: Path) -> Plan:
    """Every Real output read; every Real input set to a small non-zero value, so the
    outputs move. The ADCS FMUs step at 0.01 s (it divides the APE's sample period), the
    tether at 0.5 s."""
    md = read_model_description(str(folder / "modelDescription.xml"))
    model = md.coSimulation.modelIdentifier
    reals = [v for v in md.modelVariables if v.type == "Real"]
    sets = {v.valueReference: 1e-4 * (k + 1)
            for k, v in enumerate(v for v in reals if v.causality == "input")}
    sets |= {v.valueReference: PARAMETERS[model][v.name] for v in reals
             if v.name in PARAMETERS.get(model, {})}
    tether = model == "TetherSpacecraft"
    return Plan(folder, step=0.5 if tether else 0.01, steps=20 if tether else 40, sets=sets,
                outputs=[v.valueReference for v in reals if v.causality == "output"])


@dataclass
class HostRun:
    returncode: int
    stdout: str
    stderr: str

    def values(self, fmu: int = 0, instance: int = 0) -> np.ndarray:
        """Rows of (time, outputs...) the host printed for one instance."""
        rows = []
        for line in self.stdout.splitlines():
            parts = line.split()
            if parts[:1] == ["OUT"] and int(parts[1]) == fmu and int(parts[2]) == instance:
                rows.append([float.fromhex(x) for x in parts[4:]])
        return np.array(rows)

    @property
    def log(self) -> list[str]:
        return [line for line in self.stdout.splitlines() if line.startswith("LOG ")]


def run_host(host: Path, plans: list[Plan], env: dict[str, str] | None = None,
             options: tuple[str, ...] = (), wrapper: tuple[str, ...] = (),
             timeout: float = 300) -> HostRun:
    arguments = [a for plan in plans for a in plan.arguments()]
    wrapper = valgrind_wrapper(wrapper)
    result = subprocess.run([*wrapper, str(host), *options, *arguments], capture_output=True,
                            text=True, env=CLEARED if env is None else env, timeout=timeout)
    return HostRun(result.returncode, result.stdout, result.stderr)


def fmpy_reference(plan: Plan) -> np.ndarray:
    """The host's call sequence, made by FMPy in this process: the numbers to match."""
    md = plan.description
    slave = FMU2Slave(guid=md.guid, unzipDirectory=str(plan.folder),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="ref")
    slave.instantiate()
    try:
        slave.setupExperiment(startTime=0.0)
        if plan.sets:
            slave.setReal(list(plan.sets), list(plan.sets.values()))
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        rows = []
        for k in range(plan.steps):
            slave.doStep(currentCommunicationPoint=k * plan.step,
                         communicationStepSize=plan.step)
            rows.append([k * plan.step + plan.step, *slave.getReal(plan.outputs)])
        slave.terminate()
    finally:
        slave.freeInstance()
    return np.array(rows)


# ---- valgrind ----------------------------------------------------------------------------
# An error counts as ours when ANY frame of ANY of its stacks (the access, and where the
# block was allocated or freed) is in code the FMU ships: its binaries/linux64/ (the status
# shim, cosim's bridge, pythonfmu's binary) or the compiled tether kernel (_kernel-*.so in
# its resources). Not only the top frames: a bad pointer our code hands to Python, numpy or
# libc shows up in their frames, with ours further down. So every stack is recorded whole:
# --num-callers=500 (valgrind's most; a dlopen by an import under the bridge, in the C
# host, measured 270 frames from the loader's strncmp down to main).
#
# Then the host's own known noise must be suppressed explicitly, or the whole-stack rule
# would count it (the bridge is below every Python frame). In the C host the shim starts
# Python with an isolated configuration, so PYTHONMALLOC is not read and pymalloc is the
# allocator: pymalloc's address_in_range() reads the arena header in front of a block it
# may not own, on purpose, to tell its blocks from malloc's (Python's
# Misc/valgrind-python.supp). This Python is not built with Py_USING_MEMORY_DEBUGGER, and
# address_in_range is inlined, so the suppressions are those the file gives for that case:
# on _PyObject_Free and _PyObject_Realloc, and only those kinds (a read of 4 or 8 bytes, a
# value or jump from the uninitialised header). Python hosts (fmu_checks) set
# PYTHONMALLOC=malloc instead: no pymalloc at all.
# And the dynamic loader's: glibc's ld.so compares the $ORIGIN tokens of an RPATH (numpy's
# and scipy's extension modules have one) with its own strncmp, which reads 8 bytes at a
# time past the end of the string (aligned: never past a page); valgrind cannot replace
# ld.so's internal strncmp, so it reports the reads. That one, in is_dst, only.
# And the interpreter's own uses of uninitialised values: `python -c "import numpy, scipy,
# fmpy"` under valgrind, no FMU loaded, gives some 60 (Py_INCREF, Py_TYPE, Py_DECREF in
# the evaluation loop; maybe_small_long), the same as a run with FMUs. Those are suppressed
# when the use is in libpython itself (its top frame); a use in our code, numpy or libc is
# still counted, and invalid reads, writes and frees are never suppressed in libpython.
# Nothing else is suppressed.
HOST_SUPPRESSIONS = """
# CPython 3.11's own uses of uninitialised values, seen with no FMU loaded
{
   libpython: a use of an uninitialised value, in the interpreter itself
   Memcheck:Value8
   obj:*/libpython3.*.so*
}
{
   libpython: a jump on an uninitialised value, in the interpreter itself
   Memcheck:Cond
   obj:*/libpython3.*.so*
}
# glibc ld.so: strncmp's word-at-a-time reads while expanding an RPATH's $ORIGIN
{
   ld.so strncmp in is_dst: aligned 8-byte reads past the string's end
   Memcheck:Addr8
   fun:strncmp
   fun:is_dst
}
# pymalloc's address_in_range, inlined into _PyObject_Free and _PyObject_Realloc
# (CPython Misc/valgrind-python.supp, "if you do not want to recompile Python")
{
   pymalloc address_in_range in free: read of the arena header
   Memcheck:Addr4
   fun:_PyObject_Free
}
{
   pymalloc address_in_range in free: read of the arena header
   Memcheck:Addr8
   fun:_PyObject_Free
}
{
   pymalloc address_in_range in free: use of the uninitialised header
   Memcheck:Value8
   fun:_PyObject_Free
}
{
   pymalloc address_in_range in free: jump on the uninitialised header
   Memcheck:Cond
   fun:_PyObject_Free
}
{
   pymalloc address_in_range in realloc: read of the arena header
   Memcheck:Addr4
   fun:_PyObject_Realloc
}
{
   pymalloc address_in_range in realloc: read of the arena header
   Memcheck:Addr8
   fun:_PyObject_Realloc
}
{
   pymalloc address_in_range in realloc: use of the uninitialised header
   Memcheck:Value8
   fun:_PyObject_Realloc
}
{
   pymalloc address_in_range in realloc: jump on the uninitialised header
   Memcheck:Cond
   fun:_PyObject_Realloc
}
"""
NUM_CALLERS = 500
# our code in a frame: "(in <path>)" for a library without debug information (the build's:
# -O2, no -g), "(<source>:<line>)" if it has some
OURS = re.compile(r"/binaries/linux64/[^ )]*\.so|/_kernel[^/ )]*\.so"
                  r"|\((?:status_shim|bridge|kernel)\.c:\d+\)")
FRAME = re.compile(r"^\s+(?:at|by) 0x[0-9A-Fa-f]+: .*$", re.MULTILINE)


@functools.cache
def suppressions_file() -> Path:
    folder = Path(tempfile.mkdtemp(prefix="cosim_valgrind_"))
    path = folder / "python.supp"
    path.write_text(HOST_SUPPRESSIONS)
    return path


def valgrind_options() -> tuple[str, ...]:
    """What every valgrind run of the suite adds: whole stacks, every error reported (not
    only the first 1000), the suppressions above."""
    return (f"--num-callers={NUM_CALLERS}", "--error-limit=no",
            f"--suppressions={suppressions_file()}")


def valgrind_wrapper(wrapper: tuple[str, ...]) -> tuple[str, ...]:
    """A wrapper command with valgrind_options() after valgrind (any other wrapper as is)."""
    if wrapper and Path(wrapper[0]).name == "valgrind":
        return (wrapper[0], *valgrind_options(), *wrapper[1:])
    return wrapper


def valgrind_errors(valgrind_output: str) -> list[str]:
    """Valgrind's error reports (any kind: invalid read, write or free, uninitialised value,
    syscall parameter, overlap, mismatched free), each with all its stacks, from memcheck's
    text output. The summaries at the end (heap, leaks, error counts) have no stack."""
    assert "ERROR SUMMARY" in valgrind_output, "not valgrind's output, or it did not finish"
    lines = [re.sub(r"^==\d+== ?", "", line) for line in valgrind_output.splitlines()
             if re.match(r"==\d+==", line)]
    reports, current = [], []
    for line in [*lines, ""]:
        if line.strip():
            current.append(line)
        elif current:
            reports.append("\n".join(current))
            current = []
    return [r for r in reports if FRAME.search(r) and not r.startswith(
        ("HEAP SUMMARY", "LEAK SUMMARY", "ERROR SUMMARY", "Memcheck,", "Command:"))]


def errors_in_fmu_code(valgrind_output: str) -> list[str]:
    """The error reports with a frame, in any of their stacks, in the FMU's own code."""
    return [r for r in valgrind_errors(valgrind_output)
            if any(OURS.search(frame) for frame in FRAME.findall(r))]


def invalid_accesses(valgrind_output: str) -> list[str]:
    """The reports of errors in the FMU's code (errors_in_fmu_code): what the valgrind
    tests require to be empty."""
    return errors_in_fmu_code(valgrind_output)


def ecos_binary(where: Path) -> Path:
    """ecos from the ecospy wheel (shipped without its executable bit). Not imported:
    its module loads libecosc.so, which needs libtbb on the loader's path."""
    spec = importlib.util.find_spec("ecospy")
    if spec is None or spec.origin is None:
        if os.environ.get("CI") == "true":
            pytest.fail("ecospy is a dev dependency and is required under CI")
        pytest.skip("ecospy is not installed")
    source = Path(spec.origin).with_name("binaries") / "ecos"
    target = where / "ecos"
    shutil.copy2(source, target)
    target.chmod(0o755)
    return target


def run_ecos(ecos: Path, path: Path, step: float, stop: float, cwd: Path,
             *options: str) -> subprocess.CompletedProcess:
    env = CLEARED | {"LD_LIBRARY_PATH": str(ECOS_LIBRARIES)}
    return subprocess.run([str(ecos), "simulate", "--path", str(path), "--stepSize", repr(step),
                           "--stopTime", repr(stop), *options], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=600)


def read_ecos_csv(path: Path) -> dict[str, np.ndarray]:
    """ecos's CSV: "instance::variable[REAL]" columns, values printed with %f."""
    with open(path) as file:
        rows = list(csv.reader(file, skipinitialspace=True))
    columns = {}
    for k, name in enumerate(rows[0]):
        if name == "time" or name.endswith("[REAL]"):
            columns[name.removesuffix("[REAL]")] = np.array([float(r[k]) for r in rows[1:]])
    return columns


def printed_precision(value: np.ndarray) -> np.ndarray:
    """Half the last digit ecos writes (std::to_string: 6 decimals), plus the double's own
    rounding at that magnitude."""
    return 5e-7 + 1e-15 * np.abs(value) + 1e-13


def ecos_algorithm(ssd: Path, steps: int, variables: list[str], levels: int = 1,
                   step: float | None = None) -> dict[str, np.ndarray]:
    """What ecos computes for a scenario, by its algorithm (ecos' simulation.cpp and
    fixed_step_algorithm.cpp), with the FMUs in FMPy: after initialisation and after each
    step of every instance, the outputs are read, transferred along the connections,
    the inputs set, and the outputs read again (one level of direct feedthrough is
    resolved; this master resolves the whole chain). `variables`: "instance::name".
    `levels`: exchanges after each step (1 is ecos; the depth of the feedthrough chain
    resolves it whole). `step`: the communication step (default the scenario's)."""
    from cosim.master import FmuInstance
    from cosim.ssp import read_ssd

    scenario = read_ssd(ssd)
    instances = {name: FmuInstance(c.source, name) for name, c in scenario.components.items()}
    try:
        for name, component in scenario.components.items():
            instances[name].initialize(component.parameters)
        sources: dict[str, list[str]] = {}
        for start, output, _, _ in scenario.connections:
            sources.setdefault(start, []).append(output)

        def exchange() -> None:
            values = {(n, o): v for n, outputs in sources.items()
                      for o, v in zip(outputs, instances[n].get(outputs), strict=True)}
            inputs: dict[str, dict[str, float]] = {}
            for start, output, end, connector in scenario.connections:
                inputs.setdefault(end, {})[connector] = values[(start, output)]
            for end, assigned in inputs.items():
                instances[end].set(assigned)

        wanted = [tuple(v.split("::")) for v in variables]
        rows = []

        def record() -> None:
            rows.append([instances[n].get([name])[0] for n, name in wanted])

        def exchanged() -> None:
            for _ in range(levels):
                exchange()
            record()

        exchanged()
        h = scenario.base_step if step is None else step
        for k in range(steps):
            for instance in instances.values():
                instance.step(k * h, h)
            exchanged()
    finally:
        for instance in instances.values():
            instance.free()
    table = np.array(rows)
    return {v: table[:, k] for k, v in enumerate(variables)}


ECOS_SCRIPT = """
import json, sys
from ecospy import EcosSimulation
ssp, step, steps, names = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), sys.argv[4:]
sim = EcosSimulation(step_size=step, ssp_path=ssp)
if not sim.init(0.0, "pointing"):
    sys.exit("ecos could not initialise the scenario")
rows = [[sim.get_time(), *(sim.get_real(n) for n in names)]]
for _ in range(steps):
    sim.step(1)
    rows.append([sim.get_time(), *(sim.get_real(n) for n in names)])
sim.terminate()
sim.free()
print(json.dumps(rows))
"""


def ecos_values(ssp: Path, step: float, steps: int, names: list[str]) -> np.ndarray:
    """ecos (ecospy's API) on an .ssp with its "pointing" parameter set: rows of (ecos's
    time, the values of `names`, "instance::variable") after initialisation and after each
    step, as doubles (its CSV writes 6 decimals). In a process of its own: ecospy's library
    needs libtbb on the loader's path, which is read when a process starts."""
    env = os.environ | {"LD_LIBRARY_PATH": str(ECOS_LIBRARIES)}
    done = subprocess.run([sys.executable, "-c", ECOS_SCRIPT, str(ssp), repr(step),
                           str(steps), *names], capture_output=True, text=True, env=env,
                          timeout=3600)
    if done.returncode != 0:
        raise RuntimeError(f"ecos at {step} s: {done.stderr.strip()[-500:]}")
    return np.array(json.loads(done.stdout.splitlines()[-1]))



def pointing_scenario(folder: Path, noise: bool = True) -> tuple[Path, Path]:
    """orchestration/pointing.ssd copied into `folder`, its ../build/fmus pointing at the
    FMUs in use (COSIM_FMU_DIR or build/fmus), with the sensor's noise as it is or off
    (noise_std = 0); and its .ssp, packed by `cosim pack`."""
    from cosim.ssp import read_ssd

    fmus = Path(os.environ.get("COSIM_FMU_DIR") or ROOT / "build" / "fmus")
    where = folder / "orchestration"
    where.mkdir(parents=True)
    shutil.copy(ROOT / "orchestration" / "pointing.ssd", where)
    shutil.copytree(ROOT / "orchestration" / "pointing", where / "pointing")
    (folder / "build").mkdir()
    (folder / "build" / "fmus").symlink_to(fmus.resolve())
    if not noise:
        sensor = where / "pointing" / "sensor.ssv"
        text = sensor.read_text()
        start = text.index('name="noise_std"')
        end = text.index("</ssv:Parameter>", start)
        block = text[start:end]
        sensor.write_text(text[:start] + block[:block.index('value="')] + 'value="0.0" />\n    '
                          + text[end:])
        parameters = read_ssd(where / "pointing.ssd").components["sensor"].parameters
        assert parameters["noise_std"] == 0.0, parameters
    ssp = folder / "pointing.ssp"
    subprocess.run([sys.executable, "-m", "cosim.cli", "pack", str(where / "pointing.ssd"),
                    "--output", str(ssp)], check=True, capture_output=True, timeout=120)
    return where / "pointing.ssd", ssp
