"""The front door of study files (issue 16, item 5): every bad file is one line naming the
key, exit status 2, before any run, quickly and without a traceback."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_studies import COSIM, crasher_study
from test_study_resume import crash_folder  # noqa: F401 - the module's fixture

from cosim.studies.study import StudyError, read_study

BAD = {  # (text to put in the file, what the one line says)
    "name_escapes": ('[study]\nname = "../../x"', "name"),
    "name_absolute": ('[study]\nname = "/tmp/x"', "name"),
    "stop_inf": ("[study]\nstop_time = inf", "stop_time"),
    "stop_negative": ("[study]\nstop_time = -5", "stop_time"),
    "count_fraction": ("[replicates]\ncount = 2.7", "count"),
    "plot_unknown": ('[study]\nplot = "no-such-picture"', "plot"),
    "plot_settings": ('[plot]\nrequirement = "high"', "requirement"),
    "plot_metric": ('[plot]\nmetrics = ["nope"]', "nope"),
    "samples_huge": ('[design]\ntype = "lhs"\nsamples = 1000000000000\n'
                     '[design.parameters]\n"x.value" = { low = 0, high = 1 }', "runs"),
    "replicates_huge": ("[replicates]\ncount = 1000000000000", "runs"),
    "grid_cube": ('[design.parameters]\n"x.value" = { from = 0, to = 1, count = 1000 }\n'
                  '"x.crash_value" = { from = 0, to = 1, count = 1000 }\n'
                  '"x.fail_value" = { from = 0, to = 1, count = 1000 }', "runs"),
    "stop_power": ('[study]\nstop_time = "9**9**9"', "stop_time"),
    "terms": ('[study]\nstop_time = "' + "+".join(["1"] * 2000) + '"', "stop_time"),
    "minus": ('[study]\nstop_time = "' + "-" * 100000 + '1"', "stop_time"),
    "extends_number": ("extends = 5", "extends"),
    "list_for_number": ("[study]\nstop_time = [1, 2]", "stop_time"),
    "parameters_number": ("[design]\nparameters = 5", "parameters"),
    "study_string": ('study = "x"', "study"),
    "metrics_string": ('metrics = "peak"', "metrics"),
    "count_zero": ('[design.parameters]\n"x.value" = { from = 0, to = 1, count = 0 }', "count"),
    "values_empty": ('[design.parameters]\n"x.value" = { values = [] }', "values"),
    "real_true": ('[fixed]\n"x.step_delay" = true', "x.step_delay"),
}


def bad_file(folder: Path, key: str) -> Path:
    base = crasher_study(folder, [1.0, 2.0], name="base")
    path = base.parent / f"{key}.toml"
    path.write_text(f'extends = "base.toml"\n{BAD[key][0]}\n' if not BAD[key][0].startswith(
        "extends") else BAD[key][0] + "\n")
    return path


@pytest.mark.parametrize("key", sorted(BAD))
def test_a_bad_study_file_is_one_line(crash_folder, tmp_path, key):  # noqa: F811
    path = bad_file(crash_folder, key)
    started = time.perf_counter()
    result = subprocess.run([*COSIM, "study", str(path), "--output", str(tmp_path / "out"),
                             "--workers", "1", "--no-progress"], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 2, (result.stdout, result.stderr[-1500:])
    line, = result.stderr.strip().splitlines()
    assert BAD[key][1] in line and "Traceback" not in line, line
    assert time.perf_counter() - started < 30
    assert not (tmp_path / "out" / "base").exists() or not list(
        (tmp_path / "out").rglob("runs/*.json"))  # nothing ran


def test_two_cases_of_one_name_and_non_utf8_are_refused(crash_folder, tmp_path):  # noqa: F811
    crasher_study(crash_folder, [1.0], name="base")
    two = crash_folder / "studies" / "two.toml"
    two.write_text(crasher_study(crash_folder, [1.0], name="two").read_text().replace(
        'scenario = "../scenarios/crash.ssd"\n', "") + '[[cases]]\nname = "a"\nscenario = '
        '"../scenarios/crash.ssd"\n[[cases]]\nname = "a"\nscenario = "../scenarios/crash.ssd"\n')
    with pytest.raises(StudyError, match="case name 'a'"):
        read_study(two)
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b'[study]\nname = "\xff\xfe"\n')
    with pytest.raises(StudyError, match="UTF-8"):
        read_study(binary)


def test_a_metric_factor_that_explodes_is_refused_quickly(crash_folder):  # noqa: F811
    path = crasher_study(crash_folder, [1.0], name="factor")
    path.write_text(path.read_text() + 'factor = "9**9**9"\n')
    started = time.perf_counter()
    with pytest.raises(StudyError, match="factor"):
        read_study(path)
    assert time.perf_counter() - started < 5
    assert sys.getrecursionlimit() > 0


@pytest.mark.parametrize("text", [
    '[study]\nstop_time = "min()"', '[study]\nstop_time = "max(20)"',
    '[study]\nstop_time = "(-1)**0.5"', '[study]\nstop_time = "1/0"',
    '[study]\nstop_time = "__import__(\'os\')"', '[study]\nstop_time = "x.value + 1"',
    'window = 5', '[[cases]]\nname = "c"\nscenario = "../scenarios/crash.ssd"\n'
    'parameters = { "x.value" = "1 +* 2" }',
])
def test_odd_expressions_are_a_study_error_or_a_study(crash_folder, text):  # noqa: F811
    """Read alone: either a StudyError (one line) or a study; never another exception."""
    base = crasher_study(crash_folder, [1.0], name="base")
    path = base.parent / "odd.toml"
    path.write_text(f'extends = "base.toml"\n{text}\n')
    try:
        read_study(path)
    except StudyError as error:
        assert "\n" not in str(error).strip() and str(error)
