"""Checks every FMU of the project must pass (TetherSpacecraft now, the ADCS FMUs next)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import host_checks as hc
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

# rtol is a ratio; atol is in each state component's own unit (m, m/s, rad/s): no one unit;
# rk4_omega_h is omega h, rad/s times s
DIMENSIONLESS_OK = {"alpha", "n_segments", "mode", "n_particles", "slack", "slack_segments",
                    "integrator", "rtol", "atol", "rk4_omega_h"}


def assert_valid(path: Path) -> None:
    problems = validate_fmu(str(path))
    assert problems == [], problems


def assert_model_structure(path: Path, feedthrough: dict[str, set[str]]) -> None:
    """Every output is listed with the inputs it depends on directly (none unless named)."""
    md = read_model_description(str(path))
    outputs = {v.name for v in md.modelVariables if v.causality == "output"}
    listed = {u.variable.name: u for u in md.outputs}
    assert set(listed) == outputs
    for name, unknown in listed.items():
        assert unknown.dependencies is not None, f"{name} has no dependencies attribute"
        deps = {d.name for d in unknown.dependencies}
        assert deps == feedthrough.get(name, set()), name
    initial = {u.variable.name for u in md.initialUnknowns}
    assert initial == outputs


def assert_units(path: Path, dimensionless: set[str]) -> None:
    md = read_model_description(str(path))
    defined = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        if v.type == "Real" and v.name not in dimensionless:
            assert v.unit in defined, f"{v.name} has no declared unit"
        if v.type in ("Integer", "Boolean"):
            assert v.variability != "continuous", v.name


EXIT_SCRIPT = textwrap.dedent("""
    # What a host does in a session: simulate, then several instances, one refused value.
    # (Copies of pythonfmu's library left loaded once crashed exit here in 8 of 12 runs.)
    import math, sys
    from fmpy import simulate_fmu
    from fmpy.fmi1 import FMICallException
    from cosim.master import FmuInstance
    path, stop, step = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
    assert len(simulate_fmu(path, stop_time=stop, output_interval=step)) > 1
    for k in range(6):
        with FmuInstance(path, f"i{k}") as fmu:
            parameter = next(v.name for v in fmu.description.modelVariables
                             if v.causality == "parameter" and v.type == "Real")
            try:
                fmu.set({parameter: math.nan})
            except FMICallException:
                pass
            fmu.initialize()
            fmu.step(0.0, step)
""")


def assert_clean_exits(path: Path, stop_time: float, step: float, runs: int = 20) -> None:
    """Load, run and leave the FMU in `runs` fresh processes: every exit status must be 0
    (an FMU whose step used numba crashed at interpreter exit in 3 of 8 runs)."""
    def one(_):
        return subprocess.run([sys.executable, "-c", EXIT_SCRIPT, str(path), str(stop_time),
                               str(step)], capture_output=True, text=True, timeout=300)
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(one, range(runs)))
    codes = [r.returncode for r in results]
    assert codes == [0] * runs, [r.stderr[-500:] for r in results if r.returncode]


def invalid_accesses_in_fmu_code(path: Path, stop_time: float, step: float) -> list[str]:
    """Valgrind's reports of errors in the FMU's code over a run and the process exit: every
    report with a frame, anywhere in any of its whole stacks, in the FMU's binaries or its
    tether kernel (host_checks.errors_in_fmu_code, with host_checks.valgrind_options: all
    callers recorded, the suppressions listed there). The host's Python runs with
    PYTHONMALLOC=malloc: no pymalloc, so nothing of Python's allocator to suppress, and a
    use of a freed object is seen. Found so: pythonfmu 0.7's exit-time write into freed
    memory, the cause of the intermittent "corrupted double-linked list" aborts."""
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        if os.environ.get("CI") == "true":  # CI installs it (.ci/run): missing is a failure
            pytest.fail("valgrind is not installed, and CI must run this check")
        pytest.skip("valgrind is not installed")
    result = subprocess.run([valgrind, *hc.valgrind_options(), sys.executable, "-c",
                             EXIT_SCRIPT, str(path), str(stop_time), str(step)],
                            capture_output=True, text=True, timeout=900,
                            env=os.environ | {"PYTHONMALLOC": "malloc"})
    assert result.returncode == 0, result.stderr[-2000:]
    return hc.errors_in_fmu_code(result.stderr)


ISOLATED_SCRIPT = textwrap.dedent("""
    # Load the FMU where the package `cosim` cannot be imported at all: the FMU runs on its
    # own bundled copy (renamed cosim_fmu_<digest> at build), from its own resources.
    import sys
    class NoCosim:
        def find_spec(self, name, path=None, target=None):
            if name == "cosim" or name.startswith("cosim."):
                raise ImportError("the cosim package is not installed here")
    sys.meta_path.insert(0, NoCosim())
    from fmpy import extract, simulate_fmu
    unzipped = str(extract(sys.argv[1]))
    result = simulate_fmu(unzipped, stop_time=float(sys.argv[2]),
                          output_interval=float(sys.argv[3]))
    bundles = [m for name, m in sys.modules.items() if name.startswith("cosim_fmu_")]
    assert bundles and all(m.__file__.startswith(unzipped) for m in bundles), bundles
    assert "cosim" not in sys.modules
    print("ok", len(result))
""")


def assert_runs_without_package(path: Path, stop_time: float, step: float) -> None:
    result = subprocess.run([sys.executable, "-c", ISOLATED_SCRIPT, str(path), str(stop_time),
                             str(step)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.startswith("ok")
