"""The scripts in examples/ run as a user runs them and say what they claim (issue 20):
they never rot. Each runs the project's scenarios from orchestration/ (../build/fmus)."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest
from conftest import ROOT, fmu_path

EXAMPLES = sorted((ROOT / "examples").glob("*.py"))


def run_example(name: str, *args) -> str:
    for fmu in ("TetherSpacecraft", "AttitudeRamp", "RfSensor", "PointingElectronics",
                "PointingMechanism", "BoomMode"):
        fmu_path(fmu)
    done = subprocess.run([sys.executable, str(ROOT / "examples" / name), *map(str, args)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


def test_there_are_examples():
    assert {p.name for p in EXAMPLES} >= {"deployment.py", "pointing_design_point.py",
                                          "sweep.py"}


def test_the_deployment_example(tmp_path):
    out = run_example("deployment.py", tmp_path)
    angle = float(re.search(r"peak in-plane angle ([0-9.]+) deg", out).group(1))
    length = float(re.search(r"deployed length after 1.5 h: ([0-9.]+) m", out).group(1))
    assert 0 < angle < 90 and 0 < length < 20_000, out
    assert {p.name for p in tmp_path.glob("*.png")} == {"deployment.png",
                                                       "deployment_fig2.png"}


def test_the_pointing_design_point_example(tmp_path):
    out = run_example("pointing_design_point.py", tmp_path)
    eq1, simulated = map(float, re.search(
        r"Eq. \(1\): ([0-9.e+-]+) deg; simulated, noise off: ([0-9.e+-]+) deg", out).groups())
    assert simulated == pytest.approx(eq1, rel=0.02), out  # the type-1 loop's velocity error
    assert (tmp_path / "pointing_pointing_error.png").is_file()


def test_the_sweep_example():
    out = run_example("sweep.py")
    rows = re.findall(r"^\s*([0-9.]+)\s+([0-9.e+-]+)\s+([0-9.e+-]+)\s+([0-9.]+)$", out, re.M)
    assert len(rows) == 3, out
    for f_a, simulated, eq1, _ in rows:
        assert float(simulated) == pytest.approx(float(eq1), rel=0.02), (f_a, out)
    errors = [float(r[1]) for r in rows]
    assert errors == sorted(errors, reverse=True)  # a faster loop follows more closely
