"""SSP scenarios: the files, the same .ssd in libcosim, and `cosim run` / `validate` /
`plot` with their errors."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import FMU_DIR, ORCHESTRATION, assert_interruption_keeps_results, scenario_text

from cosim import results
from cosim.scenarios import runner
from cosim.ssp import ScenarioError, read_ssd

COSIM = [sys.executable, "-m", "cosim.cli"]


def cosim(*args) -> subprocess.CompletedProcess:
    return subprocess.run([*COSIM, *args], capture_output=True, text=True, timeout=600)


def test_scenario_files_are_what_the_generator_writes(tmp_path):
    subprocess.run([sys.executable, str(ORCHESTRATION / "scenarios.py"), str(tmp_path)],
                   check=True, timeout=120)
    written = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*.ss?"))
    committed = sorted(p.relative_to(ORCHESTRATION) for p in ORCHESTRATION.rglob("*.ss?")
                       if "studies" not in p.relative_to(ORCHESTRATION).parts)  # their own
    assert written == committed
    for rel in written:
        assert (tmp_path / rel).read_bytes() == (ORCHESTRATION / rel).read_bytes(), rel


def test_scenarios_read_as_written():
    mission = read_ssd(ORCHESTRATION / "mission.ssd")
    assert len(mission.components) == 10 and len(mission.connections) == 27
    assert mission.macro_step == pytest.approx(0.1)
    assert mission.substeps()["roll_ape"] == 5 and mission.substeps()["tether"] == 1
    assert mission.components["tether"].parameters == {"alpha": 0.7}
    assert ("roll_sensor", "pointing_error") in mission.outputs


def test_validate_passes_for_every_fmu_and_scenario():
    run = cosim("validate", "--fmu-dir", str(FMU_DIR), "--scenarios", str(ORCHESTRATION))
    assert run.returncode == 0, run.stdout + run.stderr
    for name in ("TetherSpacecraft.fmu", "RfSensor.fmu", "mission.ssd", "pointing.ssd"):
        assert name in run.stdout


def libcosim(scenario: str, steps: int, variables: list[str], *sets: str) -> np.ndarray:
    run = subprocess.run([sys.executable, str(Path(__file__).with_name("lc_run.py")),
                          str(ORCHESTRATION / scenario), str(steps), *variables,
                          *(f"--set={s}" for s in sets)],
                         capture_output=True, text=True, timeout=600, cwd=ORCHESTRATION)
    assert run.returncode == 0, run.stderr[-2000:]  # and it exited cleanly
    return np.array(json.loads(run.stdout.strip().splitlines()[-1]))


def test_deployment_ssd_runs_the_same_in_libcosim():
    variables = ["tether.tension", "tether.length", "tether.in_plane_angle"]
    steps = 2000  # 1000 s at 0.5 s
    theirs = libcosim("deployment.ssd", steps, variables)
    columns, _ = runner.run(ORCHESTRATION / "deployment.ssd", stop_time=steps * 0.5)
    ours = np.column_stack([columns[v] for v in variables])[1:]
    assert np.allclose(ours, theirs, rtol=1e-12, atol=1e-15)


def test_pointing_ssd_runs_alike_in_libcosim():
    """Five FMUs in a loop. libcosim transfers values after stepping without resolving
    direct feedthrough, so the sensor's output reaches the APE one step later than here;
    both settle on Eq. (1), and their transients differ at the first order in the step."""
    variables = ["sensor.pointing_error", "sensor.measured_error"]
    steps = 1500  # 30 s at 0.02 s
    theirs = libcosim("pointing.ssd", steps, variables, "sensor.noise_std=0")
    columns, _ = runner.run(ORCHESTRATION / "pointing.ssd", stop_time=30.0,
                            overrides={"sensor": {"noise_std": 0.0}})
    ours = columns["sensor.measured_error"][1:]
    eq1 = np.radians(0.001) / (2 * np.pi * 1.0)
    tail = slice(-250, None)  # the last 5 s
    assert np.mean(ours[tail]) == pytest.approx(eq1, rel=0.01)
    assert np.mean(theirs[tail, 1]) == pytest.approx(eq1, rel=0.01)
    scale = np.max(np.abs(ours))
    assert np.max(np.abs(ours - theirs[:, 1])) < 0.05 * scale


def test_run_writes_csv_and_plots(tmp_path):
    run = cosim("run", str(ORCHESTRATION / "pointing.ssd"), "--stop-time", "5",
                "--algorithm", "gauss-seidel", "--output", str(tmp_path))
    assert run.returncode == 0, run.stderr
    columns, metadata = results.read_csv(tmp_path / "pointing.csv")
    assert metadata["settings"]["algorithm"] == "gauss-seidel"
    assert columns["time"][-1] == pytest.approx(5.0)
    assert "sensor.pointing_error" in columns
    assert (tmp_path / "pointing_pointing_error.png").is_file()
    replot = cosim("plot", str(tmp_path / "pointing.csv"))
    assert replot.returncode == 0 and "pointing.png" in replot.stdout


def broken_copy(tmp_path: Path, old: str, new: str) -> Path:
    """pointing.ssd with pieces of text replaced ('|' separates several), beside a copy of
    its parameters."""
    shutil.copytree(ORCHESTRATION / "pointing", tmp_path / "pointing")
    text = scenario_text("pointing")
    for before, after in zip(old.split("|"), new.split("|"), strict=True):
        assert before in text
        text = text.replace(before, after, 1)
    path = tmp_path / "pointing.ssd"
    path.write_text(text)
    return path


@pytest.mark.parametrize(("old", "new", "says"), [
    ("RfSensor.fmu", "NoSuchThing.fmu", "FMU not found"),
    ('startConnector="attitude"', 'startConnector="altitude"', "no variable 'altitude'"),
    ('endConnector="drive_command"', 'endConnector="drive_angle"', "is not an input"),
    ('startConnector="valid"', 'startConnector="pointing_error"', "type mismatch"),
    ('baseStepSize="0.02"', 'baseStepSize="0.03"', "is not a whole number of macro steps"),
])
def test_bad_scenarios_get_one_line_and_status_2(tmp_path, old, new, says):
    path = broken_copy(tmp_path, old, new)
    run = cosim("run", str(path), "--stop-time", "0.6", "--output", str(tmp_path / "out"))
    assert run.returncode == 2, run.stdout + run.stderr
    assert says in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1, run.stderr


@pytest.mark.parametrize(("args", "says"), [
    (["--set", "sensor.no_such_parameter=1"], "unknown parameter sensor.no_such_parameter"),
    (["--set", "nobody.bias=1"], "no component 'nobody'"),
    (["--set", "sensor.bandwidth=-1"], "bandwidth = -1.0 must be >= 0"),
    (["--stop-time", "-1"], "--stop-time must be after the start time"),
])
def test_bad_arguments_get_one_line_and_status_2(tmp_path, args, says):
    run = cosim("run", str(ORCHESTRATION / "pointing.ssd"), *args, "--output", str(tmp_path))
    assert run.returncode == 2, run.stdout + run.stderr
    assert says in run.stderr, run.stderr
    assert len(run.stderr.strip().splitlines()) == 1


def test_missing_scenario_is_a_usage_error():
    with pytest.raises(ScenarioError, match="scenario not found"):
        read_ssd(ORCHESTRATION / "nothing.ssd")
    run = cosim("run", "orchestration/nothing.ssd")
    assert run.returncode == 2 and "scenario not found" in run.stderr


def test_run_interrupted_keeps_the_results_so_far(tmp_path):
    assert_interruption_keeps_results([*COSIM, "run", str(ORCHESTRATION / "pointing.ssd"),
                                       "--stop-time", "3000", "--output", str(tmp_path)],
                                      tmp_path / "pointing.csv", 3000)


def test_the_mission_runs_under_step_control_from_the_command_line(tmp_path):
    """mission.ssd carries the step-control setting docs/master.md measures, inert at fixed
    steps: `cosim run --step-control indicator` gives the loops their 0.02 s period,
    trailing, reading the attitude along the parabola, and lands on the join and the
    first insertion (12 s from a tether of 249 m)."""
    loops = [f"{axis}_{part}" for axis in ("roll", "pitch")
             for part in ("sensor", "ape", "apm", "boom")]
    mission = read_ssd(ORCHESTRATION / "mission.ssd")
    assert mission.step_control == "none"  # fixed steps stay the default
    assert (mission.rtol, mission.error_scale, mission.trailing_interpolation) == (
        0.1, "range", "quadratic")
    assert mission.sampled == loops
    done = cosim("run", str(ORCHESTRATION / "mission.ssd"), "--step-control", "indicator",
                 "--stop-time", "12", "--set", "tether.initial_length=249",
                 "--output", str(tmp_path))
    assert done.returncode == 0, done.stderr
    assert "step control:" in done.stdout
    _, meta = results.read_csv(tmp_path / "mission.csv")
    control = meta["step_control"]
    assert meta["settings"]["trailing_interpolation"] == "quadratic"
    assert set(meta["settings"]["sample_periods"]) == set(loops)
    assert control["calls"]["pitch_ape"]["doStep"] == 600  # once per 0.02 s sample
    assert control["accepted_steps"] < 120  # fewer than the fixed 0.1 s steps
    law = [5.87798080083537, 6.464602499456482]  # l1's join, the first insertion
    assert all(any(abs(t - e) <= 1e-12 * e for t in control["events_landed"]) for e in law)
