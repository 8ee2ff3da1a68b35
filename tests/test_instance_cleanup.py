"""An FmuInstance that fails after extracting its FMU removes what it extracted (issue 16):
instantiation refused, the library not loadable, the extraction itself cut short."""

from __future__ import annotations

import os
import subprocess
import sys

from conftest import ORCHESTRATION, fmu_path

SCRIPT = """
import sys
from cosim.master.instance import FmuInstance
try:
    FmuInstance(sys.argv[1], "x")
except Exception as error:
    print("failed:", type(error).__name__, error)
else:
    print("instantiated")
"""


def run_in(tmp_path, fmu, **env) -> str:
    temp = tmp_path / "temp"
    temp.mkdir()
    result = subprocess.run([sys.executable, "-c", SCRIPT, str(fmu)], capture_output=True,
                            text=True, timeout=120,
                            env=os.environ | {"TMPDIR": str(temp)} | env)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.startswith("failed:"), result.stdout
    assert list(temp.iterdir()) == [], list(temp.iterdir())
    return result.stdout


def test_a_refused_instantiation_leaves_no_extracted_fmu(tmp_path):
    # the FMU's entry library refuses an unknown bridge at fmi2Instantiate
    said = run_in(tmp_path, fmu_path("AttitudeRamp"), COSIM_FMU_BRIDGE="nonsense")
    assert "instantiate" in said


def test_an_unloadable_binary_leaves_no_extracted_fmu(tmp_path):
    import zipfile

    broken = tmp_path / "Broken.fmu"
    with zipfile.ZipFile(fmu_path("AttitudeRamp")) as source, \
            zipfile.ZipFile(broken, "w") as target:
        for item in source.infolist():
            data = source.read(item)
            if item.filename.startswith("binaries/") and item.filename.endswith(".so"):
                data = b"not a shared library"
            target.writestr(item, data)
    run_in(tmp_path, broken)


def test_an_fmu_that_refuses_to_instantiate_is_one_line_with_its_reason(tmp_path):
    """`cosim run` with an FMU that refuses fmi2Instantiate: one line naming the reason the
    FMU logged, exit 2 (it was FMPy's 'Failed to instantiate model' traceback)."""
    import os

    from conftest import ROOT

    run = subprocess.run([str(ROOT / ".venv" / "bin" / "cosim"), "run",
                          str(ORCHESTRATION / "pointing.ssd"), "--stop-time", "0.1",
                          "--output", str(tmp_path / "out")], capture_output=True, text=True,
                         timeout=300, env=os.environ | {"COSIM_FMU_BRIDGE": "cpp"})
    assert run.returncode == 2, run.stderr[-2000:]
    line, = run.stderr.strip().splitlines()
    assert "refused to instantiate" in line and "COSIM_FMU_BRIDGE=cpp" in line, line
