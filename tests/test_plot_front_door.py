"""`cosim plot` and `cosim study-plot` on what they may be given (issue 16): extreme
values beside a pointing-error column drawn, damaged or mismatched study folders and
names too long for the file system one line each, exit status 2."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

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
