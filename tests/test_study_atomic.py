"""One atomic writer (issue 16, item 4): every file results, studies and `cosim pack` write
goes through results.write_atomic / atomic_path: a random name made with O_EXCL (a planted
symlink is never followed), mode 0644, fsync before the rename and of the folder after."""

from __future__ import annotations

import os
import stat
import zipfile
from pathlib import Path

import numpy as np
from conftest import ORCHESTRATION
from test_studies import crasher_study, table
from test_study_resume import crash_folder  # noqa: F401 - the module's fixture

from cosim import results
from cosim.scenarios import pack
from cosim.studies import store
from cosim.studies.dask_run import StudySettings, run_study
from cosim.studies.study import read_study


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_pack_does_not_follow_a_planted_symlink(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    output = tmp_path / "deployment.ssp"
    # the name pack used to write through: .NAME.ssp.PID.tmp
    (tmp_path / f".{output.name}.{os.getpid()}.tmp").symlink_to(victim)
    pack.pack(ORCHESTRATION / "deployment.ssd", output)
    assert victim.read_text() == "precious"
    assert zipfile.is_zipfile(output) and mode(output) == 0o644


def test_every_writer_writes_0644_and_fsyncs_before_and_after_the_rename(tmp_path,
                                                                         monkeypatch):
    events = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(os, "fsync", lambda fd: (events.append(
        "dir" if stat.S_ISDIR(os.fstat(fd).st_mode) else "file"), real_fsync(fd)))
    monkeypatch.setattr(os, "replace", lambda a, b: (events.append("rename"),
                                                     real_replace(a, b)))
    old = os.umask(0o077)  # mkstemp's 0600 was what the study store wrote
    try:
        results.write_atomic(tmp_path / "a.txt", "x")
        store.write_atomically(tmp_path / "b.json", "{}")
        results.write_csv(tmp_path / "c.csv", {"time": np.arange(3.0)}, {})
    finally:
        os.umask(old)
    assert events == ["file", "rename", "dir"] * 3, events
    for name in ("a.txt", "b.json", "c.csv"):
        assert mode(tmp_path / name) == 0o644, name
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_an_empty_run_file_is_rerun_and_said(crash_folder, tmp_path):  # noqa: F811
    path = crasher_study(crash_folder, [1.0, 2.0], step_delay=0.0, name="empty")
    study = read_study(path)
    settings = StudySettings(tmp_path / "empty", 1, progress=False)
    assert run_study(study, settings).ran == 2
    run_file = next((tmp_path / "empty" / "runs").glob("*.json"))
    run_file.write_text("")  # a crash between write and rename, without fsync
    again = run_study(read_study(path), settings)
    assert again.ran == 1 and "1 unreadable run files rerun" in again.resume
    assert len(table(tmp_path / "empty")) == 2
    assert mode(run_file) == 0o644


def test_an_output_folder_lost_mid_study_keeps_every_run_in_tmpdir(crash_folder, tmp_path,  # noqa: F811
                                                                   monkeypatch):
    """The output folder replaced by a file after the first run finished: the study goes
    on in a folder in $TMPDIR holding every run, and says where (the CLI exits 4)."""
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    import tempfile
    monkeypatch.setattr(tempfile, "tempdir", None)  # read TMPDIR again
    path = crasher_study(crash_folder, [1.0, 2.0, 3.0], step_delay=0.0, name="moved")
    out = tmp_path / "moved"
    real_record, calls = store.StudyFolder.record, []

    def record(self, row):
        calls.append(row["id"])
        if len(calls) == 2 and self.out == out:  # the second finished run: folder gone
            out.rename(tmp_path / "elsewhere")
            out.write_text("a file where the folder was")
        return real_record(self, row)

    monkeypatch.setattr(store.StudyFolder, "record", record)
    warnings = []
    outcome = run_study(read_study(path), StudySettings(out, 1, progress=False),
                        warn=warnings.append)
    assert outcome.moved and len(warnings) == 1 and str(outcome.folder) in warnings[0]
    assert outcome.folder.parent == tmp_path / "tmp"
    rows = table(outcome.folder)
    assert sorted(r["status"] for r in rows) == ["ok"] * 3  # none lost
    assert len(list((outcome.folder / "runs").glob("*.json"))) == 3
    assert (outcome.folder / "design.csv").is_file() and out.is_file()
    again = run_study(read_study(path), StudySettings(outcome.folder, 1, progress=False))
    assert again.ran == 0 and again.skipped == 3  # resumable where it was kept
