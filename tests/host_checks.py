"""Helpers for running the FMUs in hosts that are not this package: the C test host
(tests/hosts/fmi_host.c), FMPy as the reference, and ecos (PyPI's ecospy)."""

from __future__ import annotations

import csv
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave

from cosim import native

HOSTS = Path(__file__).with_name("hosts")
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


def invalid_accesses(valgrind_output: str) -> list[str]:
    """Valgrind's invalid-access reports that happen in the FMU's binaries: the access
    is in them, or in a C library call (free, memcpy) they made. Python's own allocator
    reads past its blocks on purpose (address_in_range); those are not ours."""
    found = []
    for report in re.split(r"==\d+== \n", valgrind_output):
        if "Invalid" not in report:
            continue
        frames = re.findall(r"(?:at|by) 0x[0-9A-F]+: .*", report)
        top = frames[:2] if frames and "vg_replace" in frames[0] else frames[:1]
        if any("binaries/linux64" in frame for frame in top):
            found.append(report)
    return found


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


def ecos_algorithm(ssd: Path, steps: int, variables: list[str]) -> dict[str, np.ndarray]:
    """What ecos computes for a scenario, by its algorithm (ecos' simulation.cpp and
    fixed_step_algorithm.cpp), with the FMUs in FMPy: after initialisation and after each
    step of every instance, the outputs are read, transferred along the connections,
    the inputs set, and the outputs read again (one level of direct feedthrough is
    resolved; this master resolves the whole chain). `variables`: "instance::name"."""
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

        exchange()
        record()
        step = scenario.base_step
        for k in range(steps):
            for instance in instances.values():
                instance.step(k * step, step)
            exchange()
            record()
    finally:
        for instance in instances.values():
            instance.free()
    table = np.array(rows)
    return {v: table[:, k] for k, v in enumerate(variables)}
