"""The command starts fast (issue 16): `cosim --help`, `cosim COMMAND --help` and argument
refusals import none of the heavy libraries (numpy, FMPy, Dask, matplotlib, ...). The
time itself is measured by benchmarks/cli_startup.py, not asserted here."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("numpy", "scipy", "matplotlib", "fmpy", "dask", "distributed", "lxml", "tqdm",
         "jsonschema", "pandas")
# cosim.cli.main in a fresh interpreter; then the heavy top-level modules it imported
PROBE = """
import json, sys
from cosim import cli
try:
    status = cli.main(sys.argv[1:])
except SystemExit as exit:
    status = exit.code
heavy = sorted({m.split('.')[0] for m in sys.modules} & set(json.loads(%r)))
print('\\nPROBE ' + json.dumps({'status': status, 'heavy': heavy}))
"""


def probe(*argv: str) -> tuple[dict, str]:
    run = subprocess.run([sys.executable, "-c", PROBE % json.dumps(HEAVY), *argv],
                         capture_output=True, text=True, timeout=120)
    line = run.stdout.strip().splitlines()[-1]
    assert line.startswith("PROBE "), (run.stdout, run.stderr)
    return json.loads(line.removeprefix("PROBE ")), run.stderr


@pytest.mark.parametrize("argv", [
    ["--help"], ["run", "--help"], ["deployment", "--help"], ["pointing-study", "--help"],
    ["plot", "--help"], ["validate", "--help"], ["info", "--help"], ["pack", "--help"],
    ["study", "--help"], ["study-plot", "--help"]])
def test_help_imports_no_heavy_library(argv):
    found, _ = probe(*argv)
    assert found["status"] == 0
    assert found["heavy"] == [], found


@pytest.mark.parametrize("argv", [
    [], ["no-such-command"], ["run"], ["run", "x.ssd", "--stop-time", "abc"],
    ["run", "x.ssd", "--algorithm", "nope"], ["deployment", "--step", "x"],
    ["study", "x.toml", "--workers", "many"], ["pack"], ["info"]])
def test_argument_refusals_import_no_heavy_library(argv):
    found, err = probe(*argv)
    assert found["status"] == 2, err
    assert err.startswith("cosim: ") and len(err.strip().splitlines()) == 1, err
    assert found["heavy"] == [], found
