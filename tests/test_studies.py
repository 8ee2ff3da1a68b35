"""Studies on Dask: the design and its seeds, failures as data (an FMU error, a worker that
dies, and no neighbour blamed), resume after Ctrl-C, a real distributed run equal to the
LocalCluster's, and the three studies against their references."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import FMU_DIR, ORCHESTRATION, ROOT, fmu_path

from cosim.adcs.drives import DRIVES
from cosim.fmi.build import FmuSpec, build
from cosim.studies import execute, expressions, references, store, summaries
from cosim.studies.dask_run import WORKER_DIED, StudySettings, run_study
from cosim.studies.study import StudyError, read_study

STUDIES = ORCHESTRATION / "studies"
COSIM = [sys.executable, "-m", "cosim.cli"]
VARYING = ("wall_time_s", "started_unix", "worker")  # what may differ between two runs of one study

CRASHER_SSD = """<?xml version='1.0' encoding='UTF-8'?>
<ssd:SystemStructureDescription xmlns:cosim="urn:cosim:run-settings"
  xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations"
  xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
  xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" name="crash" version="1.0">
  <ssd:System name="crash"><ssd:Elements>
    <ssd:Component name="x" source="../fmus/Crasher.fmu" />
  </ssd:Elements></ssd:System>
  <ssd:DefaultExperiment startTime="0.0" stopTime="1.0"><ssd:Annotations>
    <ssc:Annotation type="com.opensimulationplatform"><osp:Algorithm>
      <osp:FixedStepAlgorithm baseStepSize="0.05" /></osp:Algorithm></ssc:Annotation>
    <ssc:Annotation type="org.cosim.run">
      <cosim:Run algorithm="jacobi" extrapolation="zoh" outputInterval="0.05">
        <cosim:Output variable="x.y" /></cosim:Run></ssc:Annotation>
  </ssd:Annotations></ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""


def crasher_study(folder: Path, values: list[float], step_delay: float = 0.05,
                  crash: float = -1.0, fail: float = -2.0, name: str = "crash") -> Path:
    path = folder / "studies" / f"{name}.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"""
[study]
name = "{name}"
scenario = "../scenarios/crash.ssd"
stop_time = 1.0
[fixed]
"x.crash_value" = {crash}
"x.fail_value" = {fail}
"x.step_delay" = {step_delay}
[design.parameters]
"x.value" = {{ values = {values} }}
[[metrics]]
name = "y_end"
kind = "final"
variable = "x.y"
unit = "1"
""")
    return path


@pytest.fixture(scope="module")
def crash_folder(tmp_path_factory) -> Path:
    """A scenario of the Crasher FMU, built for these tests, in a folder of its own."""
    folder = tmp_path_factory.mktemp("crash")
    build("Crasher", folder / "fmus", spec=FmuSpec("crasher.py", ()),
          script_dir=Path(__file__).parent / "fmus")
    (folder / "scenarios").mkdir()
    (folder / "scenarios" / "crash.ssd").write_text(CRASHER_SSD)
    return folder


def table(folder: Path) -> list[dict]:
    return store.read_table(folder / "results.csv")


def same_results(a: list[dict], b: list[dict]) -> bool:
    strip = lambda rows: [{k: v for k, v in r.items() if k not in VARYING}  # noqa: E731
                          for r in rows]
    if json.dumps(strip(a)) == json.dumps(strip(b)):  # NaN == NaN, floats by repr
        return True
    for x, y in zip(strip(a), strip(b), strict=False):  # say where, for the failure's report
        if json.dumps(x) != json.dumps(y):
            print("differs:", {k: (x.get(k), y.get(k)) for k in x.keys() | y.keys()
                               if json.dumps(x.get(k)) != json.dumps(y.get(k))})
    print("rows:", len(a), len(b))
    return False


def study_in(path: Path, out: Path, workers: int = 2):
    """The study into out/NAME, as `cosim study --output out` does."""
    study = read_study(path)
    return run_study(study, StudySettings(out / study.name, workers, progress=False))


# ---- the study file, the design, the seeds --------------------------------------------------
def test_expressions_compute_and_refuse_code():
    assert expressions.evaluate("5 * ratio * f_n", {"ratio": 0.1, "f_n": 10.0}) == 5.0
    assert expressions.evaluate("isnan(a) or a < 2", {"a": math.nan}) == 1.0
    assert expressions.evaluate("2 * pi / radians(0.001)", {}) == pytest.approx(
        2 * math.pi / math.radians(0.001))
    for bad in ("__import__('os')", "a.b", "[1, 2]", "open('x')", "lambda: 1"):
        with pytest.raises(expressions.ExpressionError):
            expressions.evaluate(bad, {"a": 1.0})


def test_design_seeds_come_from_one_seed_sequence_and_ids_are_stable():
    study = read_study(STUDIES / "mission-monte-carlo.toml")
    runs = study.design()
    assert len(runs) == 64
    children = np.random.SeedSequence(2026).spawn(64)
    for run in (runs[0], runs[17], runs[63]):
        roll, pitch = children[run.seed_index].generate_state(2)
        assert run.overrides["roll_sensor"]["seed"] == int(roll) & 0x7FFFFFFF
        assert run.overrides["pitch_sensor"]["seed"] == int(pitch) & 0x7FFFFFFF
    seeds = [r.overrides[s]["seed"] for r in runs for s in ("roll_sensor", "pitch_sensor")]
    assert min(seeds) >= 0 and max(seeds) < 2**31 and len(set(seeds)) == 128  # FMI Integer
    # the Latin hypercube fills each stratum of every dispersed parameter once
    frequencies = np.array([r.overrides["roll_boom"]["frequency"] for r in runs])
    assert np.array_equal(np.sort(np.floor((frequencies - 9.0) / 2.0 * 64)), np.arange(64))
    assert len({r.id for r in runs}) == 64
    again = read_study(STUDIES / "mission-monte-carlo.toml").design()
    assert [r.id for r in again] == [r.id for r in runs]


def test_the_studies_scenario_files_are_what_their_generator_writes(tmp_path):
    subprocess.run([sys.executable, str(STUDIES / "scenarios.py"), str(tmp_path)], check=True,
                   timeout=120)
    written = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*.ss?"))
    assert written == sorted(p.relative_to(STUDIES) for p in STUDIES.rglob("*.ss?"))
    assert len(written) == 24  # two drives, fixed and adaptive: .ssd and 5 .ssv each
    for rel in written:
        assert (tmp_path / rel).read_bytes() == (STUDIES / rel).read_bytes(), rel


def test_an_extended_study_read_by_a_relative_path_finds_its_scenario(monkeypatch):
    monkeypatch.chdir(ORCHESTRATION.parent)
    study = read_study("orchestration/studies/mission-monte-carlo-short.toml")
    assert study.cases[0].scenario == ORCHESTRATION / "mission.ssd"
    assert study.stop_time == "300.0" and study.samples == 8 and study.replicates == 1


def test_run_id_changes_with_parameters_fmu_and_scenario(crash_folder, tmp_path):
    first = read_study(crasher_study(crash_folder, [1.0, 2.0], name="ids")).design()
    other = read_study(crasher_study(crash_folder, [1.0, 2.5], name="ids")).design()
    assert first[0].id == other[0].id and first[1].id != other[1].id
    copy = tmp_path / "copy"
    shutil.copytree(crash_folder, copy)
    with open(copy / "fmus" / "Crasher.fmu", "ab") as f:  # another FMU, same name
        f.write(b"\0")
    changed = read_study(crasher_study(copy, [1.0, 2.0], name="ids")).design()
    assert {r.id for r in changed}.isdisjoint({r.id for r in first})


def test_bad_study_files_get_one_line_and_status_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[study]\nscenario = "nowhere.ssd"\nstop_time = 1\n'
                   '[design]\ntype = "random"\n')
    result = subprocess.run([*COSIM, "study", str(bad)], capture_output=True, text=True)
    assert result.returncode == 2
    line, = result.stderr.strip().splitlines()
    assert "design type 'random'" in line and "nowhere.ssd" in line and "no [[metrics]]" in line
    result = subprocess.run([*COSIM, "study", str(STUDIES / "slack-boundary.toml"),
                             "--workers", "0"], capture_output=True, text=True)
    assert result.returncode == 2 and "--workers must be >= 1" in result.stderr
    for extra, says in (('[fixed]\n"tether.nope" = 1.0\n', "unknown parameter tether.nope"),
                        ('[[metrics]]\nname = "t"\nkind = "max"\nvariable = "tether.tension2"'
                         '\nunit = "N"\n', "tether.tension2 is not recorded")):
        path = tmp_path / "wrong.toml"
        path.write_text(f'extends = "{STUDIES / "slack-boundary.toml"}"\n{extra}')
        result = subprocess.run([*COSIM, "study", str(path), "--output", str(tmp_path)],
                                capture_output=True, text=True)
        assert result.returncode == 2 and says in result.stderr, result.stderr
        assert len(result.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "slack-boundary").exists()  # refused before anything ran


# ---- failures are data ----------------------------------------------------------------------
def test_fmu_error_and_dead_worker_fail_their_run_only(crash_folder, tmp_path, monkeypatch):
    """Eight runs on two single-thread workers; run 3 segfaults its worker half-way, run 5
    fails with fmi2Error. Neighbours queued behind the crash still run."""
    log = tmp_path / "crashes.log"
    monkeypatch.setenv("COSIM_CRASHER_LOG", str(log))  # the workers inherit it
    values = [float(v) for v in range(8)]
    path = crasher_study(crash_folder, values, crash=3.0, fail=5.0)
    outcome = study_in(path, tmp_path / "out")
    rows = {r["x.value"]: r for r in table(outcome.folder)}
    assert outcome.ran == 8 and outcome.failed == 2
    assert rows[3.0]["status"] == "lost" and rows[3.0]["message"] == WORKER_DIED
    assert rows[5.0]["status"] == "model-failed"
    assert "diverged at t = 0.5 s (value 5)" in rows[5.0]["message"]
    for value in set(values) - {3.0, 5.0}:  # no neighbour blamed, each value as computed
        assert rows[value]["status"] == "ok", rows[value]
        assert rows[value]["y_end"] == pytest.approx(value * 1.0, rel=1e-12)
    assert len(log.read_text().splitlines()) == 1  # the crashing run was not retried


def test_with_dask_default_saturation_a_crash_blames_a_queued_neighbour(crash_folder, tmp_path,
                                                                     monkeypatch):
    """The control of the test above: allowed-failures 0 but Dask's default
    worker-saturation (1.1: a one-thread worker holds two tasks) fails the run queued
    behind the crash too, though it never ran. So the setting is what protects them."""
    from cosim.studies import dask_run

    monkeypatch.setitem(dask_run.SCHEDULER_CONFIG, "distributed.scheduler.worker-saturation",
                        1.1)
    path = crasher_study(crash_folder, [float(v) for v in range(8)], crash=3.0, name="blame")
    outcome = study_in(path, tmp_path / "out")
    died = [r["x.value"] for r in table(outcome.folder) if r["message"] == WORKER_DIED]
    assert 3.0 in died and len(died) >= 2, died


# ---- resume ---------------------------------------------------------------------------------
def test_interrupted_study_resumes_with_only_the_missing_runs(crash_folder, tmp_path):
    path = crasher_study(crash_folder, [float(v) for v in range(10)], step_delay=0.05,
                         name="resume")
    out = tmp_path / "interrupted"
    # Ctrl-C at a terminal reaches the whole process group: the workers too
    process = subprocess.Popen([*COSIM, "study", str(path), "--workers", "2", "--output",
                                str(out), "--no-progress"], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    runs = out / "resume" / "runs"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(runs.glob("*.json"))) < 3:
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr[-2000:]
    first = {p.name: p.stat().st_mtime_ns for p in runs.glob("*.json")}
    assert 3 <= len(first) < 10
    assert all(r["status"] == "ok" for r in table(out / "resume"))  # none blamed by Ctrl-C
    outcome = study_in(path, out)
    assert outcome.skipped == len(first) and outcome.ran == 10 - len(first)
    assert {p.name: p.stat().st_mtime_ns for p in runs.glob("*.json")
            if p.name in first} == first  # the finished ones were not run again
    whole = tmp_path / "whole"
    study_in(path, whole)
    assert same_results(table(out / "resume"), table(whole / "resume"))
    assert len(table(whole / "resume")) == 10


# ---- a real distributed run -----------------------------------------------------------------
@pytest.fixture
def dask_cluster(tmp_path):
    """`dask scheduler` and two `dask worker` processes on 127.0.0.1, each worker in a fresh
    folder with no build/; the scheduler fails a task whose worker died at once."""
    dask = str(Path(sys.executable).with_name("dask"))
    env = os.environ | {"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0",
                        "DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION": "1.0"}
    address_file = tmp_path / "scheduler.json"
    processes = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0",
                                   "--no-dashboard", "--scheduler-file", str(address_file)],
                                  env=env, cwd=tmp_path, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not address_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(address_file.read_text())["address"]
        folders = []
        for i in (1, 2):
            folder = tmp_path / f"worker{i}"
            folder.mkdir()
            folders.append(folder)
            processes.append(subprocess.Popen(
                [dask, "worker", address, "--nthreads", "1", "--nworkers", "1",
                 "--name", f"w{i}", "--local-directory", str(folder), "--no-dashboard",
                 "--host", "127.0.0.1"], env=env, cwd=folder, stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address, folders
    finally:
        for process in reversed(processes):
            process.terminate()
        for process in processes:
            process.wait(timeout=30)


def test_study_on_a_real_cluster_equals_the_local_cluster(dask_cluster, tmp_path):
    address, worker_folders = dask_cluster
    for folder in worker_folders:
        assert not (folder / "build").exists() and not (folder / "orchestration").exists()
    path = tmp_path / "small.toml"
    path.write_text(f'extends = "{STUDIES / "stability-map.toml"}"\n[study]\nname = "small"\n'
                    '[design.parameters]\nratio = { values = [0.1, 0.55] }\n'
                    '"boom.damping" = { values = [0.005] }\n')
    result = subprocess.run([*COSIM, "study", str(path), "--scheduler", address, "--output",
                             str(tmp_path / "remote"), "--no-progress"],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "allowed-failures" not in result.stderr  # the scheduler is set as it must be
    local = study_in(path, tmp_path / "local")
    remote_rows, local_rows = table(tmp_path / "remote" / "small"), table(local.folder)
    assert len(remote_rows) == 4 and all(r["status"] == "ok" for r in remote_rows)
    assert {r["worker"] for r in remote_rows} == {"w1", "w2"}
    assert same_results(remote_rows, local_rows)  # bit for bit
    for record in (tmp_path / "remote" / "small" / "runs").glob("*.json"):
        ran_from = Path(json.loads(record.read_text())["ran_from"])
        # each worker ran from its own copy of the files, in its own folder
        assert any(ran_from.is_relative_to(f) for f in worker_folders), ran_from


# ---- the three studies ----------------------------------------------------------------------
def coarse(path: Path, tmp_path: Path, **parameters: str) -> Path:
    lines = [f'extends = "{path}"', "[design.parameters]"]
    lines += [f'"{name}" = {{ values = {values} }}' for name, values in parameters.items()]
    out = tmp_path / path.name
    out.write_text("\n".join(lines) + "\n")
    return out


@pytest.mark.slow
def test_slack_boundary_matches_the_massless_tether_equation(tmp_path):
    """The negligible offset every 0.025 in alpha from 0.70 to 0.80 (the shipped study:
    0.01 from 0.60, both offsets), to 8500 s (past the exponential phase from 0.66 on);
    the note's 1 m offset at 0.80 and 0.90."""
    step = 0.025
    negligible = [0.7, 0.725, 0.75, 0.775, 0.8, 0.9]
    path = tmp_path / "slack.toml"
    path.write_text(f'extends = "{STUDIES / "slack-boundary.toml"}"\n[study]\n'
                    'stop_time = 8500.0\n[design]\ntype = "list"\n[design.parameters]\n'
                    f'"tether.alpha" = {{ values = {[*negligible, 0.8, 0.9]} }}\n'
                    f'"tether.exit_offset_1" = {{ values = {[-1e-6] * 6 + [-1.0] * 2} }}\n')
    outcome = study_in(path, tmp_path / "out")
    rows = table(outcome.folder)
    assert outcome.failed == 0 and len(rows) == 8
    from cosim.tether import TetherParameters

    params = TetherParameters()
    equation = references.massless_slack_boundary(params.orbit_rate, params.initial_length,
                                                  params.l1)
    assert 0.75 < equation < 0.775
    boundaries = summaries.slack_boundaries(rows)
    assert abs(boundaries[-1e-6] - equation) <= step  # within one grid step
    by_alpha = {r["tether.alpha"]: r for r in rows if r["tether.exit_offset_1"] == -1e-6}
    for alpha in (0.8, 0.9):  # the first slack time itself, against the equation's
        expected = references.first_slack_time(alpha, params.orbit_rate, 8000.0)
        assert by_alpha[alpha]["first_slack_time"] == pytest.approx(expected, abs=1.0)
    # the note's 1 m offset: alpha = 0.8 does not go slack (docs/tether.md, findings), 0.9 does
    note = {r["tether.alpha"]: r for r in rows if r["tether.exit_offset_1"] == -1.0}
    assert not note[0.8]["slack_in_exponential_phase"]
    assert note[0.8]["exponential_ends_before_slack"]
    assert note[0.8]["peak_in_plane_angle"] == pytest.approx(48.05, abs=0.05)
    assert note[0.9]["slack_in_exponential_phase"]


@pytest.mark.slow
def test_stability_map_matches_the_linear_analysis(tmp_path):
    """Every 0.05 in f_a / f_n from 0.15 to 0.55 (the shipped study: 0.025 from 0.025 to
    0.6), two of its dampings, coupled at T_s / 16 (at T_s / 8 the main reflector's
    boundary moves by 0.04: docs/studies.md)."""
    step = 0.05
    ratios = [round(0.15 + step * k, 3) for k in range(9)]
    outcome = study_in(coarse(STUDIES / "stability-map.toml", tmp_path, ratio=ratios,
                              **{"boom.damping": [0.005, 0.1]}), tmp_path / "out")
    rows = table(outcome.folder)
    assert outcome.failed == 0 and len(rows) == 36
    boundaries = summaries.stability_boundaries(rows)
    assert len(boundaries) == 4
    for (case, damping), boundary in boundaries.items():
        # the analysis on the same grid: the first ratio whose loop it calls unstable
        linear = references.stability_boundary(case, damping, np.array(ratios))
        assert abs(boundary - linear) <= step + 1e-9, (case, damping, boundary, linear)
    # well inside the boundary the loop settles on Eq. (1)
    settled = [r["steady_peak_over_eq1"] for r in rows if r["ratio"] <= 0.2]
    assert np.allclose(settled, 1.0, atol=0.05), settled


@pytest.mark.slow
def test_stability_map_under_step_control_matches_the_linear_analysis(tmp_path):
    """stability-map-adaptive.toml (richardson, no coupling step given, the APE at its
    sample period), both drives at damping 0.005, b the analysis's boundary on the study's
    grid: the loop settles at b - 0.05 and diverges at b + 0.025, so (the map is monotone
    in f_a / f_n: docs/studies.md) the co-simulated boundary is b - 0.025, b or b + 0.025,
    within one grid step. 4 runs. At rtol 1e-2 a boundary moves (docs/studies.md)."""
    step, damping = 0.025, 0.005
    grid = np.round(np.linspace(0.025, 0.6, 24), 3)  # the shipped study's ratios
    for case in ("main_reflector", "subreflector"):
        linear = references.stability_boundary(case, damping, grid)
        ratios = [round(linear - 2 * step, 3), round(linear + step, 3)]
        scenario = STUDIES / f"pointing-{case.replace('_', '-')}-adaptive.ssd"
        path = tmp_path / f"{case}.toml"
        path.write_text(f'extends = "{STUDIES / "stability-map-adaptive.toml"}"\n'
                        f'[study]\nname = "{case}"\n[[cases]]\nname = "{case}"\n'
                        f'scenario = "{scenario}"\n'
                        f'values = {{ f_n = {DRIVES[case].boom_frequency} }}\n'
                        f'[design.parameters]\nratio = {{ values = {ratios} }}\n'
                        f'"boom.damping" = {{ values = [{damping}] }}\n')
        outcome = study_in(path, tmp_path / "out")
        assert outcome.failed == 0
        found = {r["ratio"]: r for r in table(outcome.folder)}
        assert sorted(found) == ratios
        below, above = found[ratios[0]], found[ratios[1]]
        assert not below["diverged"], (case, below["ratio"], below["swing_growth"])
        assert above["diverged"], (case, above["ratio"], above["swing_growth"])


@pytest.mark.slow
def test_mission_monte_carlo_short_states_percentiles_and_reproduces_a_run(tmp_path):
    study = read_study(STUDIES / "mission-monte-carlo-short.toml")
    outcome = study_in(STUDIES / "mission-monte-carlo-short.toml", tmp_path)
    rows = table(outcome.folder)
    assert outcome.failed == 0 and len(rows) == 8
    assert len({(r["roll_sensor.seed"], r["pitch_sensor.seed"]) for r in rows}) == 8
    for r in rows:  # one insertion in the window, 6.5 s in
        assert math.isfinite(r["pitch_worst_after_insertion_1"])
        assert math.isnan(r["pitch_worst_after_insertion_2"])
        assert r["pitch_worst_after_insertion"] == r["pitch_worst_after_insertion_1"]
        assert 0 < r["pitch_rms_between_insertions"] < r["pitch_worst_after_insertion"]
    lines = summaries.report("monte-carlo", rows, study.settings)
    assert len(lines) == 3 and lines[0].startswith("n = 8 runs: 8 ok")
    assert not any("p99" in line or "p95" in line for line in lines)  # 8 runs support neither
    from scipy import stats

    for metric, line in zip(study.settings["metrics"], lines[1:], strict=True):
        summary = summaries.summarize(rows, metric, 0.001)
        assert summary.n == 8 and summary.exceedances == 0 and summary.maximum < 0.001
        # all 8 below the maximum: P(that | only a fraction c below it) = c^8 = 5 %
        assert stats.binom.pmf(8, 8, summary.coverage_of_maximum) == pytest.approx(0.05)
        assert "68.8 % of the population" in line and f"max {summary.maximum:.3g}" in line
    # any run alone, in this process, from its row's design: the same numbers
    run = study.design()[5]
    folder = study.bundle().extract(tmp_path / "alone")
    alone = execute.run_in(folder, run, study.metrics)["metrics"]
    row = next(r for r in rows if r["id"] == run.id)
    assert all(alone[k] == row[k] or (math.isnan(alone[k]) and math.isnan(row[k]))
               for k in alone)
    (outcome.folder / "monte-carlo.png").unlink(missing_ok=True)
    from cosim.cli import main

    assert main(["study-plot", str(outcome.folder)]) == 0
    assert (outcome.folder / "monte-carlo.png").is_file()


def test_study_plot_of_a_folder_that_is_not_a_study_is_status_2(tmp_path):
    result = subprocess.run([*COSIM, "study-plot", str(tmp_path)], capture_output=True,
                            text=True)
    assert result.returncode == 2 and "not a study's results" in result.stderr


def test_study_file_with_a_design_error_is_refused_before_any_run(tmp_path):
    path = coarse(STUDIES / "stability-map.toml", tmp_path)
    path.write_text(path.read_text() + '[derived]\n"apm.servo_bandwidth" = "5 * nope"\n')
    with pytest.raises(StudyError, match="unknown name 'nope'"):
        read_study(path)


@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_study_stopped_by_a_signal_exits_128_plus_its_number(crash_folder, tmp_path,
                                                               signum, status):
    """The exit statuses (docs/usage.md): 130 for Ctrl-C (SIGINT), 143 for SIGTERM (what timeout
    and batch schedulers send), sent to the study's process alone; finished runs kept."""
    path = crasher_study(crash_folder, [float(v) for v in range(10)], step_delay=0.05,
                         name=f"stop-{signum}")
    out = tmp_path / "out"
    process = subprocess.Popen([*COSIM, "study", str(path), "--workers", "1", "--output",
                                str(out), "--no-progress"], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    runs = out / f"stop-{signum}" / "runs"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(runs.glob("*.json"))) < 1:
        time.sleep(0.05)
    process.send_signal(signum)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == status, stderr[-2000:]
    assert "Traceback" not in stderr and "ignored" not in stderr, stderr[-2000:]
    assert "interrupted, finished runs kept" in stdout
    assert 1 <= len(list(runs.glob("*.json"))) < 10


def test_an_output_that_is_a_file_is_named_in_one_line(tmp_path):
    """--output a file (or below one): the real problem, not 'cannot reach the scheduler'."""
    (tmp_path / "afile").write_text("")
    for output in ("afile", "afile/sub"):
        result = subprocess.run([*COSIM, "study", str(STUDIES / "slack-boundary.toml"),
                                 "--output", str(tmp_path / output), "--no-progress"],
                                capture_output=True, text=True, timeout=120)
        assert result.returncode == 2, result.stderr[-2000:]
        line, = result.stderr.strip().splitlines()
        assert "scheduler" not in line and "not a folder" in line and "afile" in line, line


def test_errors_in_the_fixed_section_name_the_section(tmp_path):
    for extra, says in (('"tether.nope" = 1.0', "[fixed]: unknown parameter tether.nope"),
                        ('"nobody.alpha" = 1.0', "[fixed]: no component 'nobody'"),
                        ('"tether.n_segments" = 2.5', "[fixed] tether.n_segments")):
        path = tmp_path / "wrong.toml"
        path.write_text(f'extends = "{STUDIES / "slack-boundary.toml"}"\n[fixed]\n{extra}\n')
        result = subprocess.run([*COSIM, "study", str(path), "--output", str(tmp_path)],
                                capture_output=True, text=True, timeout=120)
        assert result.returncode == 2 and says in result.stderr, result.stderr
        assert "--set" not in result.stderr and len(result.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "slack-boundary").exists()


def test_a_bundle_keeps_the_layout_the_scenario_names_through_a_linked_build_folder(tmp_path):
    """build/fmus a symbolic link elsewhere (a build on another disk): the bundle holds the
    FMUs where the .ssd's relative names put them, so the scenario it extracts on a worker
    finds every FMU. (Resolving the link put them outside that layout: every run failed
    with "FMU not found".)"""
    from cosim.ssp import read_ssd
    from cosim.studies.bundle import Bundle

    fmu_path("RfSensor")
    project = tmp_path / "project"
    shutil.copytree(ROOT / "orchestration", project / "orchestration")
    (project / "build").mkdir()
    (project / "build" / "fmus").symlink_to(FMU_DIR.resolve(), target_is_directory=True)
    ssd = project / "orchestration" / "pointing.ssd"
    bundle = Bundle.from_scenarios([ssd])
    extracted = bundle.extract(tmp_path / "worker")
    scenario = read_ssd(extracted / bundle.relative(ssd))
    assert len(scenario.components) == 5
    for component in scenario.components.values():
        assert component.source.is_file(), component.source
        assert extracted in component.source.parents  # inside the bundle, not the link
