"""The TetherSpacecraft FMU runs its shipped compiled kernel (issue 15, items 5 and 7).

Each run is a fresh Python process hosting the FMU through FMPy's FMU2Slave, on folders
this test extracted: a host without a C compiler runs at full speed, file times
never make the FMU rebuild its kernel, a damaged kernel is a refusal that says why, and
three extractions of one kernel map one library in the process.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from conftest import fmu_path

NAME = "TetherSpacecraft"
STEP = 20.0  # s of simulated deployment in one doStep
KERNEL_MESSAGE = "tether kernel"

HOST = r"""
import json, os, re, shutil, sys, time
from ctypes import byref

from fmpy import calloc, free, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.logging import addLoggerProxy

log = []
def logger(component, instance, status, category, message):
    log.append(f"{status}: {message.decode(errors='replace')}")
callbacks = fmi2CallbackFunctions()
callbacks.logger = fmi2CallbackLoggerTYPE(logger)
callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
addLoggerProxy(byref(callbacks))

fmu, step, delete, folders = sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4:]
description = read_model_description(fmu)
runs = []
for index, folder in enumerate(folders):
    log.clear()
    slave = FMU2Slave(guid=description.guid, unzipDirectory=folder, instanceName=f"run{index}",
                      modelIdentifier=description.coSimulation.modelIdentifier)
    run = {}
    try:
        slave.instantiate(callbacks=callbacks, loggingOn=True)
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        start = time.perf_counter()
        slave.doStep(0.0, step)
        run["step"] = time.perf_counter() - start
        slave.terminate()
    except Exception as error:
        run["error"] = f"{type(error).__name__}: {error}: " + " | ".join(log)
    run["log"] = list(log)
    runs.append(run)
    if slave.component:
        slave.freeInstance()
    if delete == "delete":  # as FMPy's simulate_fmu does
        shutil.rmtree(folder)
mapped = set()
for line in open("/proc/self/maps"):
    fields = line.split(maxsplit=5)
    if len(fields) == 6 and "_kernel" in fields[5]:
        mapped.add((fields[4], fields[5].strip()))  # inode, path
kernels = [module for name, module in sys.modules.items()
           if re.fullmatch(r"cosim_fmu_\w+\.tether\.kernel", name)]
status = [getattr(module, "status", lambda: "no status")() for module in kernels]
print(json.dumps({"runs": runs, "mapped": sorted(mapped), "status": status}), flush=True)
os._exit(0)  # FMPy's logger proxy and the FMUs hold raw pointers: no teardown
"""


def extract(fmu: Path, folder: Path) -> Path:
    """As a host does (zipfile, like FMPy): files get new times, in member order."""
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(folder)
    return folder


def kernel_folder(unzipped: Path) -> Path:
    (source,) = (unzipped / "resources").glob("cosim_fmu_*/tether/kernel.c")
    return source.parent


def snapshot(folder: Path) -> dict[str, tuple[int, int, bytes]]:
    """Every file of the kernel's folder: inode, mtime and bytes (a rebuild changes them)."""
    return {path.name: (path.stat().st_ino, path.stat().st_mtime_ns, path.read_bytes())
            for path in sorted(folder.iterdir()) if path.is_file()}


def no_compiler_env(bin_dir: Path, **extra: str) -> dict[str, str]:
    """PATH holds only `bin_dir` (no cc, no gcc), CC unset."""
    env = {k: v for k, v in os.environ.items() if k not in ("CC", "COSIM_TETHER_KERNEL")}
    bin_dir.mkdir(exist_ok=True)
    env["PATH"] = str(bin_dir)
    return env | extra


def host(folders: list[Path], env: dict[str, str], step: float = STEP,
         delete: bool = False) -> dict:
    """Run each folder's FMU once, in one new process; `delete`: each folder after its run."""
    done = subprocess.run([sys.executable, "-c", HOST, str(fmu_path(NAME)), str(step),
                           "delete" if delete else "keep", *map(str, folders)],
                          env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.splitlines()[-1])


def assert_compiled_kernel(result: dict, folder: Path) -> None:
    (run,) = result["runs"]
    assert "error" not in run, run
    assert not [m for m in run["log"] if KERNEL_MESSAGE in m or "Python version" in m], run
    assert [path for _, path in result["mapped"] if path.startswith(str(folder))], result
    assert result["status"] and all(s.startswith("compiled") for s in result["status"]), result


def test_host_without_compiler_runs_the_shipped_kernel_at_full_speed(tmp_path):
    unzipped = extract(fmu_path(NAME), tmp_path / "fmu")
    folder = kernel_folder(unzipped)
    before = snapshot(folder)
    env = no_compiler_env(tmp_path / "bin")
    fast = host([unzipped], env)
    assert_compiled_kernel(fast, folder)
    assert snapshot(folder) == before  # nothing built, nothing written
    # the numpy reference, chosen explicitly, in the same conditions: the yardstick
    slow = host([extract(fmu_path(NAME), tmp_path / "fmu2")],
                env | {"COSIM_TETHER_KERNEL": "numpy"})
    (slow_run,) = slow["runs"]
    assert "error" not in slow_run, slow_run
    assert not slow["mapped"], slow
    assert fast["runs"][0]["step"] * 20 < slow_run["step"], (fast, slow)


def test_newer_kernel_source_does_not_rebuild(tmp_path):
    """kernel.c touched after extraction, and a `cc` on PATH that records any call."""
    unzipped = extract(fmu_path(NAME), tmp_path / "fmu")
    folder = kernel_folder(unzipped)
    source = folder / "kernel.c"
    later = source.stat().st_mtime + 3600
    os.utime(source, (later, later))
    before = snapshot(folder)
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    calls = tmp_path / "cc-calls"
    fake = bin_dir / "cc"
    fake.write_text(f'#!/bin/sh\necho "$@" >> {calls}\nexit 1\n')
    fake.chmod(0o755)
    env = no_compiler_env(bin_dir, CC=str(fake))
    result = host([unzipped], env)
    assert_compiled_kernel(result, folder)
    assert not calls.exists(), calls.read_text()
    assert snapshot(folder) == before


def corrupt_library(folder: Path) -> str:
    (library,) = [p for p in folder.iterdir() if p.suffix == ".so"]
    library.write_bytes(b"not an ELF file" * 100)
    return library.name


def edit_source(folder: Path) -> str:
    with (folder / "kernel.c").open("a") as source:
        source.write("/* edited after the build */\n")
    return "kernel.c"


@pytest.mark.parametrize("damage", [corrupt_library, edit_source])
def test_damaged_kernel_is_refused_with_the_reason(tmp_path, damage):
    unzipped = extract(fmu_path(NAME), tmp_path / "fmu")
    named = damage(kernel_folder(unzipped))
    result = host([unzipped], no_compiler_env(tmp_path / "bin"))
    (run,) = result["runs"]
    assert "error" in run, run  # refused, not a slow run on the numpy reference
    assert KERNEL_MESSAGE in run["error"] and named in run["error"], run
    assert "COSIM_TETHER_KERNEL" in run["error"], run  # says what the explicit choice is
    assert not [m for m in run["log"] if "Python version" in m], run


def test_unknown_kernel_choice_is_refused(tmp_path):
    unzipped = extract(fmu_path(NAME), tmp_path / "fmu")
    result = host([unzipped], no_compiler_env(tmp_path / "bin", COSIM_TETHER_KERNEL="fast"))
    (run,) = result["runs"]
    assert "error" in run and "COSIM_TETHER_KERNEL" in run["error"], run


def test_three_extractions_map_one_kernel(tmp_path):
    """Each extraction deleted after its run, so the host imports the bundle anew from the
    next one (fmu_python.forget_foreign_modules), as with FMPy's simulate_fmu."""
    folders = [extract(fmu_path(NAME), tmp_path / f"fmu{k}") for k in range(3)]
    env = {k: v for k, v in os.environ.items() if k != "COSIM_TETHER_KERNEL"}  # cc too
    result = host(folders, env, step=1.0, delete=True)
    assert all("error" not in run for run in result["runs"]), result
    assert len({inode for inode, _ in result["mapped"]}) == 1, result["mapped"]
