"""Failure classes (issue 16, item 2): a model failure is final, a lost run (its worker
died, the connection was lost, the task cancelled) is retried on resume, a metric failure
keeps the simulation and is recomputed on resume. Each is a status in results.csv and in
the progress bar's text."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from test_studies import crasher_study, table
from test_study_resume import crash_folder  # noqa: F401 - the module's fixture

from cosim.studies.dask_run import Progress, StudySettings, run_study
from cosim.studies.study import StudyError, read_study

INVERSE = """
[[metrics]]
name = "inverse"
kind = "expression"
expression = "1 / (y_end - 2)"
unit = "1"
"""


def run(path: Path, out: Path):
    study = read_study(path)
    return run_study(study, StudySettings(out / study.name, 1, progress=False))


def test_model_lost_and_metric_failures_are_told_apart(crash_folder, tmp_path):  # noqa: F811
    path = crasher_study(crash_folder, [1.0, 2.0, 3.0, 4.0, 5.0], step_delay=0.0, crash=3.0,
                         fail=5.0, name="classes")
    path.write_text(path.read_text() + INVERSE)
    outcome = run(path, tmp_path)
    rows = {r["x.value"]: r for r in table(tmp_path / "classes")}
    assert {v: r["status"] for v, r in rows.items()} == {
        1.0: "ok", 2.0: "metric-failed", 3.0: "lost", 4.0: "ok", 5.0: "model-failed"}
    assert (outcome.lost, outcome.model_failed, outcome.metric_failed) == (1, 1, 1)
    assert rows[3.0]["worker"] not in ("", None)  # the worker it died on
    assert rows[2.0]["y_end"] == pytest.approx(2.0)  # the simulation is kept
    assert math.isnan(rows[2.0]["inverse"]) and "inverse" in rows[2.0]["message"]
    again = run(path, tmp_path)
    # the lost run is retried (it crashes again), the metric recomputed, the model failure
    # final
    assert again.ran == 1 and again.recomputed == 1 and again.lost == 1
    assert "1 lost retried" in again.resume


def test_the_progress_bar_names_each_class():
    bar = Progress(10, 0, False, "x")
    for status in ("ok", "lost", "model-failed", "metric-failed", "metric-failed"):
        bar.advance(status)
    text = bar.bar.desc
    assert "model-failed 1" in text and "lost 1" in text and "metric-failed 2" in text
    assert "done 5" in text and "remaining 5" in text


@pytest.mark.parametrize("name", ["status", "id", "worker"])
def test_a_metric_named_like_a_results_column_is_refused(crash_folder, name):  # noqa: F811
    path = crasher_study(crash_folder, [1.0], name="collide")
    path.write_text(path.read_text().replace('name = "y_end"', f'name = "{name}"'))
    with pytest.raises(StudyError, match=f"metric name '{name}'") as error:
        read_study(path)
    assert "\n" not in str(error.value)
