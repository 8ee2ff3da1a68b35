"""The output folder of `cosim run` (issue 16): refused before the run when it cannot be
written; when it stops being a folder during the run (replaced by a file), the results
are kept in a file in $TMPDIR, one line says where, exit status 4 (the CSV was lost, with
a traceback, before)."""

from __future__ import annotations

import contextlib
import io

import pytest
from conftest import ORCHESTRATION

from cosim import cli, results

POINTING = ORCHESTRATION / "pointing.ssd"


def cosim(*argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = cli.main([str(a) for a in argv])
    return status, out.getvalue(), err.getvalue()


def test_an_unwritable_output_folder_is_refused_before_the_run():
    """/proc/self exists and is a folder that nobody, root included, may write in."""
    status, out, err = cosim("run", POINTING, "--stop-time", "3000", "--output", "/proc/self")
    assert status == 2, err
    line, = err.strip().splitlines()
    assert line.startswith("cosim: --output /proc/self: not writable"), line
    assert "results:" not in out


@pytest.fixture
def folder_lost_during_the_run(monkeypatch, tmp_path):
    """The output folder replaced by a file once the run is done, before the CSV is
    written (as root, chmod does not stop writes: the folder is renamed away instead)."""
    out = tmp_path / "out"
    run = cli._execute

    def execute_then_lose_the_folder(*args, **kwargs):
        outcome = run(*args, **kwargs)
        out.rename(tmp_path / "away")
        out.write_text("in the way\n")
        return outcome

    monkeypatch.setattr(cli, "_execute", execute_then_lose_the_folder)
    temporary = tmp_path / "tmp"
    temporary.mkdir()
    monkeypatch.setenv("TMPDIR", str(temporary))
    monkeypatch.setattr("tempfile.tempdir", None)  # read TMPDIR again
    return out, temporary


def test_results_are_kept_when_the_output_folder_goes_away_during_the_run(
        folder_lost_during_the_run):
    out, temporary = folder_lost_during_the_run
    status, stdout, err = cosim("run", POINTING, "--stop-time", "0.1", "--output", out)
    assert status == 4, err
    line, = err.strip().splitlines()
    assert "Traceback" not in err and line.startswith(f"cosim: cannot write {out}"), line
    kept, = temporary.glob("*.csv")
    assert str(kept) in line and f"results: {kept}" in stdout
    columns, metadata = results.read_csv(kept)
    assert columns["time"][-1] == pytest.approx(0.1)
    assert metadata["interrupted"] is False and metadata["failed"] is False
    assert out.read_text() == "in the way\n"  # nothing written over what took its place
    assert sorted(p.name for p in temporary.iterdir()) == [kept.name]  # no .part left


def test_a_folder_removed_during_the_run_is_made_again(monkeypatch, tmp_path):
    """Renamed away (not replaced): the CSV goes where it was asked, its folder made anew."""
    out = tmp_path / "out"
    run = cli._execute

    def execute_then_remove_the_folder(*args, **kwargs):
        outcome = run(*args, **kwargs)
        out.rename(tmp_path / "away")
        return outcome

    monkeypatch.setattr(cli, "_execute", execute_then_remove_the_folder)
    status, stdout, err = cosim("run", POINTING, "--stop-time", "0.1", "--output", out)
    assert status == 0, err
    assert f"results: {out / 'pointing.csv'}" in stdout
    assert results.read_csv(out / "pointing.csv")[0]["time"][-1] == pytest.approx(0.1)
