"""Long-lived processes (issue 15): a Dask worker, a notebook or a test session loads the
same FMUs again and again in one Python process. benchmarks/long_lived.py runs CYCLES
load / instantiate / step / free cycles of each FMU in one fresh process (FMPy's
simulate_fmu of the .fmu, which extracts it into a new folder each time and deletes it, as
a Dask task does; and of one folder extracted once), and this asserts that a cycle leaves
nothing behind that grows:
- sys.path does not grow after the first cycle (a first cycle may add what every later one
  shares; none does today, but the target is about growth);
- the mapped shared libraries (distinct .so paths in /proc/self/maps) do not grow after
  the first cycle by more than EXTRA_LIBRARIES in all (a library some later cycle loads
  for the first time, once), nor do the '(deleted)' ones (an unloaded FMU folder's library
  still mapped) or the compiled tether kernels;
- the resident set grows by less than RSS_KB_PER_CYCLE per cycle from cycle 10 on (the
  bound and its measurement are at RSS_KB_PER_CYCLE).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import FMU_DIR, fmu_path

ROOT = Path(__file__).resolve().parents[1]
BENCHMARK = ROOT / "benchmarks" / "long_lived.py"
CYCLES = {"per-cycle": 50, "extract-once": 50}  # per FMU: about 45 s on this machine
EXTRA_LIBRARIES = 2
# Measured on this 2-core machine, 50 cycles per FMU, growth from cycle 10 to 50: per-cycle
# 6 to 74 kB per cycle for the ADCS FMUs and the ramp, 159 kB for the tether (6.2 MB in 40
# cycles: each load of a new folder keeps something, to be found with the 1000-cycle
# benchmark); extract-once 1.5 to 19 kB. 256 kB per cycle is above the worst measured
# (1.6x) and still catches a cycle that keeps an instance, an extracted module set or a
# model description (each 0.5 MB or more per cycle).
RSS_KB_PER_CYCLE = 256.0
NAMES = ["TetherSpacecraft", "RfSensor", "PointingElectronics", "PointingMechanism",
         "BoomMode", "AttitudeControl", "AttitudeRamp"]


@pytest.fixture(scope="module")
def measured(tmp_path_factory) -> dict[tuple[str, str], dict]:
    """The benchmark's results, run once per way in a fresh process on the default bridge."""
    for name in NAMES:
        fmu_path(name)  # fails naming the FMU if it is not built
    results = {}
    for way, cycles in CYCLES.items():
        out = tmp_path_factory.mktemp("long_lived") / "long_lived.json"
        run = subprocess.run([sys.executable, str(BENCHMARK), "--cycles", str(cycles),
                              "--ways", way, "--fmu-dir", str(FMU_DIR), "--out", str(out),
                              *NAMES], capture_output=True, text=True, timeout=600)
        assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-3000:]
        print(run.stdout)
        for r in json.loads(out.read_text())["results"]:
            results[(r["way"], r["name"])] = r
    return results


CASES = [(way, name) for way in CYCLES for name in NAMES]


@pytest.mark.parametrize(("way", "name"), CASES)
def test_sys_path_does_not_grow(measured, way, name):
    r = measured[(way, name)]
    assert r["sys_path_growth"] == 0, (
        f"{name} ({way}): sys.path grew by {r['sys_path_growth']} in {r['cycles'] - 1} "
        f"cycles after the first ({r['after_first']['sys_path']} -> {r['last']['sys_path']})")


@pytest.mark.parametrize(("way", "name"), CASES)
def test_mapped_libraries_do_not_grow(measured, way, name):
    r = measured[(way, name)]
    what = f"{name} ({way}), {r['cycles'] - 1} cycles after the first"
    assert r["kernels_growth"] == 0, f"{what}: {r['kernels_growth']} more tether kernels mapped"
    assert r["deleted_growth"] == 0, f"{what}: {r['deleted_growth']} more deleted libraries"
    assert r["libraries_growth"] <= EXTRA_LIBRARIES, (
        f"{what}: {r['libraries_growth']} more shared libraries mapped "
        f"({r['after_first']['libraries']} -> {r['last']['libraries']})")


@pytest.mark.parametrize(("way", "name"), CASES)
def test_resident_memory_growth_is_bounded(measured, way, name):
    r = measured[(way, name)]
    assert r["rss_growth_kb_per_cycle"] < RSS_KB_PER_CYCLE, (
        f"{name} ({way}): RSS grew {r['rss_growth_mb']:.1f} MB from cycle "
        f"10 to {r['cycles']}, {r['rss_growth_kb_per_cycle']:.0f} kB per cycle")
