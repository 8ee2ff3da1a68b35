"""The front door (issue 8): every bad input to `cosim` gets one line naming it and exit
status 2, never a traceback or a silent change; a run that fails late keeps what it
computed (exit 3); SIGTERM keeps results as SIGINT does; result files are written whole
or not at all; `cosim validate` checks the SSP schema and agrees with `cosim run`."""

from __future__ import annotations

import contextlib
import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import FMU_DIR, ORCHESTRATION, scenario_text
from lxml import etree

from cosim import cli, plots, results
from cosim.ssp import ScenarioError, _schema, read_parameter_set, typed_value

COSIM = [sys.executable, "-m", "cosim.cli"]


def cosim(*argv: str) -> tuple[int, str, str]:
    """cli.main in this process: status, stdout, stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = cli.main([str(a) for a in argv])
    return status, out.getvalue(), err.getvalue()


def assert_refused(status: int, err: str, says: str) -> None:
    assert status == 2, err
    assert says in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith("cosim: ") and "Traceback" not in err


def mutated(tmp_path: Path, name: str, edits: dict[str, tuple[str, str]]) -> Path:
    """A copy of orchestration/NAME.ssd and its .ssv files with text replaced: file
    (relative to orchestration, e.g. "pointing.ssd") -> (old, new), old replaced once."""
    target = tmp_path / "scenario"
    (target / name).mkdir(parents=True, exist_ok=True)
    for ssv in (ORCHESTRATION / name).glob("*.ssv"):
        (target / name / ssv.name).write_text(ssv.read_text())
    ssd = scenario_text(name)
    (target / f"{name}.ssd").write_text(ssd)
    for rel, (old, new) in edits.items():
        path = target / rel
        text = path.read_text()
        assert old in text, (rel, old)
        path.write_text(text.replace(old, new, 1))
    return target / f"{name}.ssd"


SECOND_INTO_INPUT = ('<ssd:Connection startElement="ramp" startConnector="attitude" '
                     'endElement="sensor" endConnector="attitude" />')
NO_OUTPUTS: dict = {}  # marks the scenario with every cosim:Output removed


@pytest.mark.parametrize(("name", "edits", "says"), [
    ("pointing", {"pointing.ssd": ('baseStepSize="0.02"', 'baseStepSize="0"')},
     "baseStepSize 0.0 s must be > 0"),
    ("pointing", {"pointing.ssd": ('baseStepSize="0.02"', 'baseStepSize="-1"')},
     "baseStepSize -1.0 s must be > 0"),
    ("pointing", NO_OUTPUTS, "no variable to record"),
    ("pointing", {"pointing/sensor.ssv": ('<ssv:Integer value="', '<ssv:Integer value="2.5')},
     "not a valid value of the atomic type 'xs:int'"),
    ("pointing", {"pointing/sensor.ssv": ('<ssv:Integer value="1" />', "<ssv:Integer />")},
     "The attribute 'value' is required but missing"),
    ("pointing", {"pointing/sensor.ssv": ('<ssv:Integer value="1"', '<ssv:Integer '
                                           'value="4294967297"')}, "xs:int"),
    ("pointing", {"pointing.ssd": ('<ssd:ParameterBinding source="pointing/sensor.ssv" />',
                                   "<ssd:ParameterBinding />")}, "has no source"),
    ("pointing", {"pointing.ssd": (SECOND_INTO_INPUT, SECOND_INTO_INPUT + SECOND_INTO_INPUT
                                   .replace('startElement="ramp"', 'startElement="boom"')
                                   .replace('startConnector="attitude"',
                                            'startConnector="tip_rotation"'))},
     "two connections into sensor.attitude"),
    ("pointing", {"pointing.ssd": ('<ssd:Component name="ape"', '<ssd:Component name="sensor"')},
     "two components are named 'sensor'"),
    ("mission", {"mission.ssd": ('<osp:StepSizeHint value="0.1" />',
                                 '<osp:StepSizeHint value="0" />')},
     "StepSizeHint of tether is 0.0 s, must be > 0"),
    ("pointing", {"pointing.ssd": ('stopTime="30.0"', 'stopTime="1e308"')},
     "beyond 2^52"),
    ("pointing", {"pointing.ssd": (str(FMU_DIR / "RfSensor.fmu"),
                                   str(ORCHESTRATION / "pointing.ssd"))},
     "not an FMU"),
    ("deployment", {"deployment.ssd": ('<cosim:Output variable="tether.slack" />',
                                       '<cosim:Output variable="tether.slack" />'
                                       '<cosim:Output variable="tether.slack" />')},
     "output tether.slack is listed twice"),
    ("deployment", {"deployment/tether.ssv": ("<ssv:Real", "<ssv:Integer")}, "xs:int"),
    ("deployment", {"deployment/tether.ssv": ('name="alpha">\n      <ssv:Real value="0.7" />',
                                              'name="n_segments">\n      <ssv:Real '
                                              'value="8.0" />')},
     "tether.n_segments is an Integer variable, given as Real"),
    ("deployment", {"deployment.ssd": ("<ssd:Elements>", "<ssd:Elements><ssd:Connections/>")},
     "not valid SSP 1.0"),
])
def test_bad_scenarios_are_refused_in_one_line_and_validate_agrees(tmp_path, name, edits,
                                                                    says):
    path = mutated(tmp_path, name, {} if edits is NO_OUTPUTS else edits)
    if edits is NO_OUTPUTS:
        path.write_text("\n".join(line for line in path.read_text().splitlines()
                                  if "cosim:Output" not in line))
    status, out, err = cosim("run", path, "--stop-time", "0.5", "--output", tmp_path / "out")
    assert_refused(status, err, says)
    assert not (tmp_path / "out" / f"{name}.csv").exists()
    status, out, err = cosim("validate", path)
    assert status == 1 and says in out and "valid (" not in out, out + err


def test_a_start_time_reaches_the_fmus(tmp_path):
    """Found: a non-zero startTime never reached the FMUs (the pointing loop wrote t = 0
    values at t = 10). It is passed through fmi2SetupExperiment: the run starts at 10 s,
    with the ramp's attitude at 10 s."""
    path = mutated(tmp_path, "pointing", {"pointing.ssd": ('startTime="0.0"',
                                                           'startTime="10.0"')})
    status, _, err = cosim("run", path, "--stop-time", "10.5", "--output", tmp_path / "out")
    assert status == 0, err
    columns, _ = results.read_csv(tmp_path / "out" / "pointing.csv")
    assert columns["time"][0] == 10.0 and columns["time"][-1] == pytest.approx(10.5)
    rate = read_parameter_set(ORCHESTRATION / "pointing" / "ramp.ssv")[0]["rate"]
    # at the first instant the loop has not moved yet: the error is the attitude, rate t
    assert columns["sensor.pointing_error"][0] == pytest.approx(rate * 10.0, rel=1e-12)


def test_a_base_step_off_the_sample_grid_is_split_at_the_ape_s_samples(tmp_path):
    """A 0.03 s base step does not divide the APE's 0.02 s period. The APE refuses such a
    step from any host (the FMU's own check); this master lands on the sample instants the
    APE announces (next_event_time), so it steps 0.02 + 0.01 s instead, and `run` and
    `validate` agree that the scenario runs. Before announced events, `run` refused it."""
    path = mutated(tmp_path, "pointing", {"pointing.ssd": ('baseStepSize="0.02"',
                                                           'baseStepSize="0.03"')})
    path.write_text(path.read_text().replace('outputInterval="0.02"', 'outputInterval="0.03"')
                    .replace('stopTime="30.0"', 'stopTime="0.3"'))
    status, out, err = cosim("run", path, "--output", tmp_path / "out")
    assert status == 0, err
    status, out, err = cosim("validate", path)
    assert status == 0 and "valid (" in out, out + err


def test_a_boolean_is_read_as_xs_boolean_spells_it(tmp_path):
    path = tmp_path / "b.ssv"
    body = "".join(f'<ssv:Parameter name="p{i}"><ssv:Boolean value="{v}"/></ssv:Parameter>'
                   for i, v in enumerate(["1", "true", "0", "false"]))
    path.write_text('<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/'
                    f'SystemStructureParameterValues" version="1.0" name="b"><ssv:Parameters>'
                    f"{body}</ssv:Parameters></ssv:ParameterSet>")
    values, kinds = read_parameter_set(path)
    assert values == {"p0": True, "p1": True, "p2": False, "p3": False}
    assert set(kinds.values()) == {"Boolean"}
    path.write_text(path.read_text().replace('value="1"', 'value="yes"'))
    with pytest.raises(ScenarioError, match=r"not valid SSP 1\.0"):
        read_parameter_set(path)


@pytest.mark.parametrize(("kind", "value", "expected"), [
    ("Integer", "3", 3), ("Integer", "3.0", 3), ("Integer", "-2147483648", -2**31),
    ("Integer", "2147483647", 2**31 - 1), ("Integer", 2.0, 2),
    ("Boolean", "1", True), ("Boolean", "0", False), ("Boolean", "true", True),
    ("Real", "1e-300", 1e-300), ("Real", "-0", 0.0),
])
def test_typed_values_are_exact(kind, value, expected):
    got = typed_value(kind, value, "x")
    assert got == expected and type(got) is type(expected)


@pytest.mark.parametrize(("kind", "value", "says"), [
    ("Integer", "1.99", "not a whole number"), ("Integer", "1.5", "not a whole number"),
    ("Integer", str(2**32 + 1), "outside the 32-bit"), ("Integer", "1e30", "outside"),
    ("Integer", "2147483648", "outside"), ("Integer", "nan", "not finite"),
    ("Boolean", "2", "not a Boolean"), ("Boolean", "True!", "not a Boolean"),
    ("Real", "inf", "not finite"), ("Real", "abc", "not a number"),
])
def test_inexact_values_are_refused(kind, value, says):
    with pytest.raises(ScenarioError, match=says):
        typed_value(kind, value, "x")


DEPLOYMENT = ORCHESTRATION / "deployment.ssd"
POINTING = ORCHESTRATION / "pointing.ssd"


@pytest.mark.parametrize(("argv", "says"), [
    (["run", DEPLOYMENT, "--set", "tether.mode=1.99"], "tether.mode: '1.99' is not a whole"),
    (["run", POINTING, "--set", "sensor.seed=1.5"], "not a whole number"),
    (["run", POINTING, "--set", f"sensor.seed={2**32 + 1}"], "outside the 32-bit"),
    (["run", POINTING, "--set", "sensor.seed=1e30"], "outside the 32-bit"),
    (["run", POINTING, "--set", "ape.valid=2"], "not a Boolean"),
    (["run", POINTING, "--set", "sensor.bias=1", "--set", "sensor.bias=2"], "given twice"),
    (["run", POINTING, "--stop-time", "1e308"], "beyond 2^52"),
    (["run", POINTING, "--stop-time", "abc"], "invalid float value"),
    (["run", POINTING, "--algorithm", "newton"], "invalid choice"),
    (["deployment", "--set", "mode=1.99"], "mode: '1.99' is not a whole number"),
    (["deployment", "--alpha", "nan"], "alpha: 'nan' is not finite"),
    (["deployment", "--stop-time", "1e308"], "beyond 2^52"),
    (["info", ORCHESTRATION / "pointing.ssd"], "not an FMU"),
    (["validate", ORCHESTRATION / "nothing.ssd"], "not an .fmu or .ssd file"),
    ([], "the following arguments are required"),
])
def test_bad_arguments_are_refused_in_one_line(argv, says, tmp_path):
    status, _, err = cosim(*argv, *(["--output", tmp_path] if argv[:1] in (["run"],
                                                                       ["deployment"]) else []))
    assert_refused(status, err, says)


def test_deployment_reports_the_fmus_own_reason(tmp_path):
    status, _, err = cosim("deployment", "--alpha", "-1", "--stop-time", "10",
                           "--output", tmp_path)
    assert_refused(status, err, "tether: ")
    assert "alpha" in err and "status 3" not in err


def test_a_set_boolean_and_integer_reach_the_fmu_exactly(tmp_path):
    status, _, err = cosim("run", DEPLOYMENT, "--stop-time", "2", "--set", "tether.mode=1",
                           "--set", "tether.n_segments=6.0", "--output", tmp_path)
    assert status == 0, err
    columns, metadata = results.read_csv(tmp_path / "deployment.csv")
    assert metadata["overrides"] == {"tether": {"mode": "1", "n_segments": "6.0"}}
    # stationkeeping (mode 1): the length stays at the initial 1 m
    assert np.all(columns["tether.length"] == columns["tether.length"][0])
    status, _, err = cosim("run", POINTING, "--stop-time", "0.1", "--set", "ape.valid=1",
                           "--output", tmp_path)
    assert status == 0, err


@pytest.mark.parametrize("occupy", ["file", "csv_is_folder", "unwritable"])
def test_outputs_are_checked_before_the_run(tmp_path, occupy):
    output = tmp_path / "out"
    if occupy == "file":
        output.write_text("not a folder")
        says = "not a folder"
    elif occupy == "csv_is_folder":
        (output / "pointing.csv").mkdir(parents=True)
        says = "pointing.csv exists and is not a file"
    else:
        output = Path("/proc/cosim-results")
        says = "cannot create the folder"
    started = time.perf_counter()
    status, out, err = cosim("run", POINTING, "--stop-time", "3000", "--output", output)
    assert_refused(status, err, says)
    assert time.perf_counter() - started < 10  # refused, not run for 3000 s first
    assert "results:" not in out


def test_a_late_fmu_failure_keeps_the_results_up_to_it(tmp_path):
    """A torque of 2000 N m makes the tether's motion diverge after a few seconds."""
    status, out, err = cosim("deployment", "--stop-time", "300", "--set", "torque_1=2000",
                             "--output", tmp_path)
    assert status == 3, err
    csv_file = tmp_path / "deployment_alpha0.7.csv"
    assert f"results: {csv_file}" in out
    columns, metadata = results.read_csv(csv_file)
    failed = metadata["failed"]
    assert failed["instance"] == "tether" and "diverged" in failed["message"]
    assert 0 < failed["time"] < 300
    assert failed["time"] - 0.5 <= columns["time"][-1] <= failed["time"]
    assert np.all(np.isfinite(columns["tension"]))
    assert metadata["interrupted"] is False
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"cosim: run failed at "
                                                   f"t = {failed['time']:g} s: tether: ")
    assert (tmp_path / "deployment_alpha0.7_fig2.png").is_file()


# the command line with the bar shown at once: how fast a run reaches its failure does
# not decide whether the bar showed before it (a faster bridge made it fail within the
# bar's 0.5 s delay)
COSIM_BAR_AT_ONCE = [sys.executable, "-c", "import sys; from cosim import cli; "
                     "cli.Progress.DELAY = 0.0; sys.exit(cli.main(sys.argv[1:]))"]


def test_the_error_line_is_not_glued_to_the_progress_bar(tmp_path):
    """A failure after the bar has shown: the message starts a line of its own."""
    run = subprocess.run([*COSIM_BAR_AT_ONCE, "deployment", "--stop-time", "200", "--step",
                          "0.005", "--set", "torque_1=200", "--output", str(tmp_path)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 3, run.stderr
    assert "real time" in run.stderr  # the bar showed
    assert "\ncosim: run failed at t = " in run.stderr, run.stderr


def started_then_signalled(command: list[str], signum: int, env: dict) -> tuple[int, str]:
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               env=env)
    seen, deadline = b"", time.monotonic() + 60
    while b"real time" not in seen and time.monotonic() < deadline:
        seen += os.read(process.stderr.fileno(), 4096)
    time.sleep(1.0)
    process.send_signal(signum)
    out, _ = process.communicate(timeout=120)
    return process.returncode, out.decode()


def test_sigterm_keeps_the_results_as_sigint_does_and_no_fmu_is_left(tmp_path):
    temporary = tmp_path / "tmp"
    temporary.mkdir()
    env = os.environ | {"TMPDIR": str(temporary)}
    status, out = started_then_signalled(
        [*COSIM, "run", str(POINTING), "--stop-time", "3000", "--output",
         str(tmp_path)], signal.SIGTERM, env)
    assert status == 128 + signal.SIGTERM
    columns, metadata = results.read_csv(tmp_path / "pointing.csv")
    assert metadata["interrupted"] is True and metadata["signal"] == "SIGTERM"
    assert 0 < columns["time"][-1] < 3000 and "interrupted" in out
    assert list(temporary.iterdir()) == []  # the extracted FMUs are gone


def test_sigterm_before_the_run_leaves_no_extracted_fmu(tmp_path):
    temporary = tmp_path / "tmp"
    temporary.mkdir()
    process = subprocess.Popen([*COSIM, "run", str(ORCHESTRATION / "mission.ssd"),
                                "--stop-time", "1", "--output", str(tmp_path)],
                               env=os.environ | {"TMPDIR": str(temporary)},
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60  # while the FMUs are being extracted
    while not any(temporary.iterdir()) and time.monotonic() < deadline:
        time.sleep(0.01)
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=60)
    assert process.returncode in (0, 128 + signal.SIGTERM), err
    assert b"Traceback" not in err
    assert list(temporary.iterdir()) == []


def test_result_files_are_written_whole_or_not_at_all(tmp_path, monkeypatch):
    target = tmp_path / "r.csv"
    columns = {"time": np.arange(5.0), "a.x": np.arange(5.0) ** 2}
    results.write_csv(target, columns, {"run": 1})
    before = target.read_bytes()
    real_writer = results.csv.writer

    class Interrupted:  # a second Ctrl-C in the middle of the rows
        def __init__(self, f):
            self.inner = real_writer(f)

        def writerow(self, row):
            self.inner.writerow(row)

        def writerows(self, rows):
            raise KeyboardInterrupt
    monkeypatch.setattr(results.csv, "writer", Interrupted)
    with pytest.raises(KeyboardInterrupt):
        results.write_csv(target, columns, {"run": 2})
    monkeypatch.undo()
    assert target.read_bytes() == before  # the old file, whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.csv"]  # no temporary left
    assert oct(target.stat().st_mode & 0o777) != oct(0o600)  # an ordinary file's mode


def test_an_interrupted_figure_leaves_no_png(tmp_path, monkeypatch):
    import matplotlib.figure

    def half_then_interrupted(self, path, **kwargs):
        Path(path).write_bytes(b"\x89PNG\r\n\x1a\n half")
        raise KeyboardInterrupt
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", half_then_interrupted)
    columns = {"time": np.arange(3.0), "a.x": np.arange(3.0)}
    with pytest.raises(KeyboardInterrupt):
        plots.time_histories(columns, tmp_path / "r.png", "r")
    assert list(tmp_path.iterdir()) == []


def test_a_truncated_csv_is_refused_by_cosim_plot(tmp_path):
    good = tmp_path / "good.csv"
    results.write_csv(good, {"time": np.arange(3.0), "a.x": np.ones(3)}, {"k": 1})
    cut = tmp_path / "cut.csv"
    cut.write_bytes(good.read_bytes()[:-3])
    assert_refused(*cosim("plot", cut)[::2], "line")
    no_time = tmp_path / "no_time.csv"
    results.write_csv(no_time, {"a.x": np.ones(3)}, {})
    assert_refused(*cosim("plot", no_time)[::2], "no 'time' column")


def test_a_signal_while_the_csv_is_written_waits_for_its_end():
    with pytest.raises(cli.Stopped) as stopped, cli.signals_deferred():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
        finished = True  # the block ran on after the signal
    assert finished and stopped.value.signum == signal.SIGINT


def test_huge_values_are_drawn(tmp_path):
    t = np.linspace(0, 1, 20)
    path = tmp_path / "huge.csv"
    # 1e308 times, not linspace(-1e308, 1e308): its span overflows in numpy itself
    results.write_csv(path, {"time": t, "a.x": 1e308 * np.linspace(-1.0, 1.0, 20),
                             "a.y": np.where(t > 0.5, np.inf, 1.0)}, {})
    status, _, err = cosim("plot", path)
    assert status == 0, err
    assert (tmp_path / "huge.png").read_bytes()[:4] == b"\x89PNG"


def test_the_generic_plot_groups_columns_and_names_the_constant_ones():
    t = np.arange(4.0)
    columns = {"time": t, "tether.att_roll": np.zeros(4), "tether.att_pitch": t,
               "tether.att_yaw": np.zeros(4), "acs.torque_1": np.zeros(4),
               "acs.torque_2": -t, "acs.torque_3": np.zeros(4), "tether.tension": t ** 2,
               "roll_sensor.pointing_error": t, "pitch_sensor.pointing_error": 2 * t}
    groups, constant = plots.panels(columns)
    assert groups == {"tether.att_pitch": ["tether.att_pitch"],
                      "acs.torque_2": ["acs.torque_2"],
                      "tether.tension": ["tether.tension"],
                      "*_sensor.pointing_error": ["roll_sensor.pointing_error",
                                                  "pitch_sensor.pointing_error"]}
    assert constant == ["tether.att_roll", "tether.att_yaw", "acs.torque_1", "acs.torque_3"]


def test_every_committed_scenario_is_valid_ssp_1_0():
    files = sorted(ORCHESTRATION.rglob("*.ss[dv]"))
    assert len(files) >= 3 + 15
    for path in files:
        schema = _schema("SystemStructureDescription.xsd" if path.suffix == ".ssd"
                         else "SystemStructureParameterValues.xsd")
        assert schema.validate(etree.parse(str(path))), (path, schema.error_log)


def test_validate_checks_the_schema(tmp_path):
    status, out, err = cosim("validate", "--scenarios", ORCHESTRATION)
    assert status == 0, out + err
    for name in ("deployment.ssd", "mission.ssd", "pointing.ssd"):
        assert f"{name}" in out
    assert out.count("valid (SSP 1.0 schema") == 3


def test_every_option_says_what_it_does():
    parser = cli.build_parser()
    assert "co-simulation" in parser.description and "command line" not in parser.description
    sub = next(a for a in parser._actions if isinstance(a, cli.argparse._SubParsersAction))
    assert len(sub.choices) >= 6
    for name, command in sub.choices.items():
        assert command.description, name
        for action in command._actions:
            if action.dest != "help":
                assert action.help and len(action.help) > 10, (name, action.dest)
                if action.option_strings and action.default not in (None, [], False):
                    assert "default" in action.help, (name, action.dest)
    help_text = parser.format_help()
    assert "3 an FMU failed" in help_text
