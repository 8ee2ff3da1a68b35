"""Resume that is never stale (issue 16, item 1): each stored run carries the hash of what
made its row (simulation inputs, FMUs by path and content, metric definitions, package
version); on a mismatch its metrics are recomputed from the stored raw results, or the run
reruns. Every replicate has its own run ID."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest
from test_studies import (
    COSIM,
    CRASHER_SSD,
    crash_folder,  # noqa: F401 - the fixture (other study tests import it here)
    crasher_study,
    table,
)

import cosim
from cosim.studies.dask_run import StudySettings, run_study
from cosim.studies.study import StudyError, read_study

METRIC = """
[[metrics]]
name = "y_end"
kind = "final"
variable = "x.y"
unit = "1"
"""


def run(path: Path, out: Path):
    study = read_study(path)
    return run_study(study, StudySettings(out / study.name, 1, progress=False))


def test_fmus_are_told_apart_by_their_path_not_their_name(crash_folder, tmp_path):  # noqa: F811
    """Two components from a/Crasher.fmu and b/Crasher.fmu: a change to either changes
    the IDs, and study.json lists both."""
    root = tmp_path / "two"
    for sub in ("a", "b"):
        (root / sub).mkdir(parents=True)
        shutil.copy(crash_folder / "fmus" / "Crasher.fmu", root / sub / "Crasher.fmu")
    (root / "scenarios").mkdir()
    ssd = CRASHER_SSD.replace(
        '<ssd:Component name="x" source="../fmus/Crasher.fmu" />',
        '<ssd:Component name="x" source="../a/Crasher.fmu" />'
        '<ssd:Component name="z" source="../b/Crasher.fmu" />')
    (root / "scenarios" / "crash.ssd").write_text(ssd)
    path = crasher_study(root, [1.0], name="two")
    before = read_study(path).design()[0].id
    for sub in ("a", "b"):
        with open(root / sub / "Crasher.fmu", "ab") as f:
            f.write(sub.encode())
        after = read_study(path).design()[0].id
        assert after != before, f"{sub}/Crasher.fmu changed, the ID did not"
        before = after
    study = read_study(path)
    from cosim.studies.store import StudyFolder

    folder = StudyFolder(tmp_path / "out", study, study.bundle(), study.design())
    folder.prepare()
    fmus = json.loads((tmp_path / "out" / "study.json").read_text())["fmus_sha256"]
    assert len(fmus) == 2 and len(set(fmus.values())) == 2, fmus


def test_a_changed_or_added_metric_is_recomputed_from_the_raw_results(crash_folder,  # noqa: F811
                                                                      tmp_path):
    path = crasher_study(crash_folder, [1.0, 2.0, 3.0], step_delay=0.0, name="metric")
    first = run(path, tmp_path)
    assert first.ran == 3
    # y_end becomes the maximum of 2 y (another definition, the same name), plus a new one
    path.write_text(path.read_text().replace('kind = "final"', 'kind = "max"\nfactor = "2"')
                    + METRIC.replace("y_end", "y_min").replace('"final"', '"min"'))
    result = subprocess.run([*COSIM, "study", str(path), "--output", str(tmp_path),
                             "--workers", "1", "--no-progress"], capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "0 ran now" in result.stdout
    resume = [line for line in result.stdout.splitlines() if line.startswith("resume:")]
    assert len(resume) == 1 and "3 recomputed from stored raw results" in resume[0], \
        result.stdout
    rows = {r["x.value"]: r for r in table(tmp_path / "metric")}
    for value in (1.0, 2.0, 3.0):
        assert rows[value]["y_end"] == pytest.approx(2 * value, rel=1e-12)
        assert rows[value]["y_min"] == 0.0


def test_without_raw_results_a_changed_metric_reruns(crash_folder, tmp_path):  # noqa: F811
    path = crasher_study(crash_folder, [1.0, 2.0], step_delay=0.0, name="noraw")
    path.write_text(path.read_text().replace("stop_time = 1.0", "stop_time = 1.0\n"
                                             "keep_raw = false"))
    assert run(path, tmp_path).ran == 2
    assert not list((tmp_path / "noraw" / "runs").glob("*.npz"))
    path.write_text(path.read_text() + METRIC.replace("y_end", "y_peak")
                    .replace('"final"', '"max"'))
    again = run(path, tmp_path)
    assert again.ran == 2 and again.recomputed == 0 and again.stale == 2
    assert all(r["y_peak"] == r["x.value"] for r in table(tmp_path / "noraw"))


def test_another_package_version_reruns(crash_folder, tmp_path, monkeypatch):  # noqa: F811
    path = crasher_study(crash_folder, [1.0, 2.0], step_delay=0.0, name="version")
    assert run(path, tmp_path).ran == 2
    assert run(path, tmp_path).ran == 0
    monkeypatch.setattr(cosim, "__version__", "99.0")
    again = run(path, tmp_path)
    assert again.ran == 2 and again.stale == 2


def test_every_replicate_has_its_own_id_and_duplicates_are_refused(crash_folder, tmp_path):  # noqa: F811
    path = crasher_study(crash_folder, [1.0, 2.0], name="replicas")
    path.write_text(path.read_text() + "[replicates]\ncount = 3\n")
    runs = read_study(path).design()
    assert len(runs) == 6 and len({r.id for r in runs}) == 6
    twice = crasher_study(crash_folder, [1.0, 1.0], name="twice")
    with pytest.raises(StudyError, match="same run"):
        read_study(twice)
