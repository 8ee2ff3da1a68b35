"""The `cosim` command: runs, writes CSV and Fig. 2, keeps results on Ctrl-C, and meets bad
input with one line and exit status 2."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from conftest import assert_interruption_keeps_results, fmu_path

from cosim import results

COSIM = [sys.executable, "-m", "cosim.cli"]


def cosim(*args, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([*COSIM, *args], capture_output=True, text=True, timeout=300,
                          **kwargs)


def test_deployment_writes_csv_and_figure(tmp_path):
    fmu_path("TetherSpacecraft")
    run = cosim("deployment", "--stop-time", "300", "--output", str(tmp_path))
    assert run.returncode == 0, run.stderr
    csv_file = tmp_path / "deployment_alpha0.7.csv"
    png_file = tmp_path / "deployment_alpha0.7_fig2.png"
    assert str(csv_file) in run.stdout and str(png_file) in run.stdout
    columns, metadata = results.read_csv(csv_file)
    assert metadata["parameters"] == {"alpha": 0.7}
    assert columns["time"][-1] == pytest.approx(300.0)
    assert np.all(np.isfinite(columns["tension"]))
    assert png_file.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_interrupt_keeps_the_results_so_far(tmp_path):
    fmu_path("TetherSpacecraft")
    assert_interruption_keeps_results([*COSIM, "deployment", "--output", str(tmp_path)],
                                      tmp_path / "deployment_alpha0.7.csv", 21600.0)


@pytest.mark.parametrize(("args", "says"), [
    (["deployment", "--set", "no_such_parameter=1"], "unknown parameter"),
    (["deployment", "--set", "alpha"], "expects name=value"),
    (["deployment", "--stop-time", "-5"], "--stop-time must be > 0"),
    (["deployment", "--step", "0"], "--step must be"),
    (["deployment", "--fmu-dir", "/nonexistent"], "FMU not found"),
    (["info", "missing.fmu"], "FMU not found"),
    (["run", "orchestration/pointing.ssd", "--early-return", "sometimes"],
     "argument --early-return: invalid choice: 'sometimes' (choose from 'auto', 'always', "
     "'never')"),
    (["run", "orchestration/pointing.ssd", "--event-mode", "maybe"],
     "argument --event-mode: invalid choice: 'maybe'"),
])
def test_bad_input_is_one_line_and_status_2(args, says):
    run = cosim(*args)
    assert run.returncode == 2
    assert says in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1


def test_info_lists_variables():
    run = cosim("info", str(fmu_path("TetherSpacecraft")))
    assert run.returncode == 0
    assert "tension" in run.stdout and "N" in run.stdout and "torque_1" in run.stdout


def test_info_lists_fmi3_arrays_with_their_dimensions():
    """An FMI 3 twin's arrays (docs/fmi3.md, "Arrays") show their dimensions in the type
    column; their scalars, and every variable of the FMI 2 twin, have none."""
    from conftest import FMU_DIR

    from cosim.fmi.build import FMI3_FOLDER

    fmu_path("TetherSpacecraft")
    run = cosim("info", str(FMU_DIR / FMI3_FOLDER / "TetherSpacecraft.fmu"))
    assert run.returncode == 0, run.stderr
    rows = {line.split()[0]: line.split() for line in run.stdout.splitlines()[3:]}
    arrays = {name: row[1:3] for name, row in rows.items() if "[" in row[2]}
    assert arrays == {"omega": ["output", "Float64[3]"],
                      "payload_lvlh": ["output", "Float64[3]"],
                      "inertia": ["parameter", "Float64[3]"],
                      "exit_offset": ["parameter", "Float64[3]"],
                      "torque": ["input", "Float64[3]"]}
    assert rows["torque_1"][1:4] == ["input", "Float64", "N.m"]
    assert rows["torque"][3:7] == ["N.m", "0", "0", "0"]  # its start: one value per element
    two = cosim("info", str(fmu_path("TetherSpacecraft")))
    assert two.returncode == 0 and "[" not in "".join(
        line.split()[2] for line in two.stdout.splitlines()[3:])
