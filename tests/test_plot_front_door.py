"""`cosim plot` and `cosim study-plot` on what they may be given (issue 16): extreme
values beside a pointing-error column drawn, damaged or mismatched study folders and
names too long for the file system one line each, exit status 2."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
from conftest import ORCHESTRATION

from cosim import results

COSIM = [sys.executable, "-m", "cosim.cli"]


def cosim(*args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([*COSIM, *map(str, args)], capture_output=True, text=True,
                          timeout=120, cwd=cwd)


def one_line(result: subprocess.CompletedProcess, says: str) -> None:
    assert result.returncode == 2, result.stderr[-2000:]
    assert "Traceback" not in result.stderr, result.stderr[-2000:]
    line, = result.stderr.strip().splitlines()
    assert says in line, line


def test_plot_draws_extreme_values_beside_a_pointing_error(tmp_path):
    extreme = np.array([1.7e308, -1.7e308, 0.0, 1.0, 2.0])
    path = results.write_csv(tmp_path / "big.csv", {
        "time": np.arange(5.0), "roll_sensor.pointing_error": extreme,
        "tether.tension": extreme, "tether.n_particles": np.array([1, 1, 2, 2, 2.0])}, {})
    result = cosim("plot", path)
    assert result.returncode == 0, result.stderr[-2000:]
    assert (tmp_path / "big_pointing_error.png").is_file()
    assert (tmp_path / "big_first_insertion.png").is_file()


def study_folder(tmp_path, plot: str = "monte-carlo"):
    """A study's results folder as `cosim study` leaves it, by hand: two ok runs."""
    folder = tmp_path / "study"
    folder.mkdir(parents=True)
    (folder / "study.json").write_text(json.dumps({"study": "s", "plot": plot}))
    (folder / "results.csv").write_text("id,index,case,status,message,x.value,y_end\n"
                                        "a,0,main,ok,,1.0,2.0\nb,1,main,ok,,2.0,3.0\n")
    return folder


def test_study_plot_of_a_damaged_study_json_is_one_line(tmp_path):
    folder = study_folder(tmp_path)
    for damage, says in ((b"{not json", "study.json"), (b"[1, 2]", "study.json"),
                         (b'{"plot": "monte-carlo"}\xff', "study.json")):
        (folder / "study.json").write_bytes(damage)
        one_line(cosim("study-plot", folder), says)


def test_study_plot_of_a_non_utf8_results_csv_is_one_line(tmp_path):
    folder = study_folder(tmp_path)
    (folder / "results.csv").write_bytes(b"id,status\n\xff\xfe,ok\n")
    one_line(cosim("study-plot", folder), "results.csv")


def test_study_plot_of_a_mismatched_plot_kind_is_one_line(tmp_path):
    for kind in ("slack-boundary", "stability-map"):
        folder = study_folder(tmp_path / kind, kind)
        one_line(cosim("study-plot", folder), kind)


def test_names_longer_than_255_bytes_are_one_line(tmp_path):
    long = "n" * 300
    one_line(cosim("study-plot", tmp_path / long), "too long")
    short = results.write_csv(tmp_path / "short.csv", {
        "time": np.arange(3.0), "a.y": np.arange(3.0)}, {})
    path = short.rename(tmp_path / ("x" * 246 + ".csv"))  # 250 bytes, its PNG's too, and
    one_line(cosim("plot", path), "too long")  # the PNG's temporary name is 265 bytes
    assert not any(p.suffix in (".png", ".part") for p in tmp_path.iterdir())
    one_line(cosim("run", tmp_path / long / "s.ssd"), "too long")
    one_line(cosim("study", tmp_path / long / "s.toml"), "too long")
    study = ORCHESTRATION / "studies" / "slack-boundary.toml"
    one_line(cosim("study", study, "--output", tmp_path / long), "too long")
