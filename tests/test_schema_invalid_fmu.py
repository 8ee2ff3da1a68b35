"""An FMI-schema-invalid model description (issue 16): one line, '(and N more lines)', for
`cosim run`, `validate` and the runner's own checks (which put FMPy's every problem, one
per line, into the message before)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from conftest import fmu_path
from test_fmu_archives import rewritten, scenario_with

from cosim.scenarios import runner
from cosim.ssp import ScenarioError, read_ssd

COSIM = [sys.executable, "-m", "cosim.cli"]


def invalid(data: bytes) -> bytes:
    """Every valueReference negative: FMPy's schema check lists each, one per line."""
    return data.replace(b'valueReference="', b'valueReference="-')


@pytest.fixture(scope="module")
def invalid_scenario(tmp_path_factory):
    folder = tmp_path_factory.mktemp("schema_invalid")
    fmu = rewritten(fmu_path("AttitudeRamp"), folder / "AttitudeRamp.fmu", edit=invalid)
    return scenario_with(fmu, folder / "scenario")


def test_the_runner_says_it_in_one_line(invalid_scenario):
    with pytest.raises(ScenarioError) as caught:
        runner.check_scenario(read_ssd(invalid_scenario), {})
    message = str(caught.value)
    assert "\n" not in message and "more lines)" in message and "component ramp" in message


@pytest.mark.parametrize("command", ["run", "validate"])
def test_cosim_says_it_in_one_line(invalid_scenario, tmp_path, command):
    argv = [command, str(invalid_scenario)] + (
        ["--stop-time", "0.1", "--output", str(tmp_path / "out")] if command == "run" else [])
    temp = tmp_path / "temp"
    temp.mkdir()
    result = subprocess.run([*COSIM, *argv], capture_output=True, text=True, timeout=120,
                            env=os.environ | {"TMPDIR": str(temp)})
    if command == "run":
        assert result.returncode == 2, result.stderr
        line, = result.stderr.strip().splitlines()
    else:
        assert result.returncode == 1, result.stderr
        line, = [x for x in result.stdout.splitlines() if x.startswith("pointing.ssd")]
    assert "Failed to validate modelDescription.xml (and" in line and "more lines)" in line
    assert "Traceback" not in result.stderr and list(temp.iterdir()) == []


def test_the_study_preflight_says_it_in_one_line(invalid_scenario, tmp_path):
    study = tmp_path / "s.toml"
    study.write_text(f'[study]\nname = "s"\nscenario = "{invalid_scenario}"\nstop_time = 0.1\n'
                     '[design.parameters]\n"ramp.rate" = {{ values = [1.0, 2.0] }}\n'
                     '[[metrics]]\nname = "y_end"\nkind = "final"\nvariable = "ramp.theta"\n'
                     'unit = "1"\n'.replace("{{", "{").replace("}}", "}"))
    result = subprocess.run([*COSIM, "study", str(study), "--output", str(tmp_path / "out"),
                             "--workers", "1", "--no-progress"], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    line, = result.stderr.strip().splitlines()
    assert "Failed to validate modelDescription.xml (and" in line and "component ramp" in line
