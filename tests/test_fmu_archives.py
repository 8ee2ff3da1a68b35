"""FMU archives at the front door (issue 16's remaining items): a file given as an FMU that
cannot be one (unsafe member names, a symlink member, Model Exchange only, no binaries/,
an empty or a text file) is refused in one line, exit status 2, by `cosim info`,
`validate`, `run` and `pack`, and nothing is left in the temp folder (an extracted copy,
1.1 MB, was left each time)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from conftest import FMU_DIR, ORCHESTRATION, fmu_path, scenario_text

COSIM = [sys.executable, "-m", "cosim.cli"]


def rewritten(source: Path, target: Path, keep=lambda name: True, edit=None,
              extra: list[tuple[zipfile.ZipInfo | str, bytes]] = ()) -> Path:
    with zipfile.ZipFile(source) as old, zipfile.ZipFile(target, "w") as new:
        for info in old.infolist():
            if not keep(info.filename):
                continue
            data = old.read(info)
            if edit and info.filename == "modelDescription.xml":
                data = edit(data)
            new.writestr(info, data)
        for info, data in extra:
            new.writestr(info, data)
    return target


def symlink_member(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name)
    info.create_system = 3  # unix
    info.external_attr = (0o120777 << 16)
    return info


def model_exchange_only(data: bytes) -> bytes:
    text = data.decode()
    text, count = re.subn(r"<CoSimulation ([^>]*?)/>",
                          lambda m: "<ModelExchange " + re.sub(
                              r'\s(needsExecutionTool|canHandleVariableCommunicationStepSize|'
                              r'canInterpolateInputs)="[^"]*"', "", m.group(1)) + "/>", text)
    assert count == 1
    return text.encode()


CASES = {  # name -> (how to make it from a good FMU, what the line says)
    "absolute": (lambda s, t: rewritten(s, t, extra=[("/tmp/evil.txt", b"x")]), "absolute"),
    "backslash": (lambda s, t: rewritten(s, t, extra=[("binaries\\linux64\\x.so", b"x")]),
                  "backslash"),
    "dotdot": (lambda s, t: rewritten(s, t, extra=[("resources/../../evil", b"x")]), "'..'"),
    "symlink": (lambda s, t: rewritten(s, t, extra=[(symlink_member("resources/link"),
                                                     b"/etc/passwd")]), "symlink"),
    "model_exchange": (lambda s, t: rewritten(s, t, edit=model_exchange_only),
                       "Model Exchange"),
    "no_binaries": (lambda s, t: rewritten(s, t, keep=lambda n: not n.startswith("binaries/")),
                    "no binaries/"),
    "empty": (lambda s, t: t.write_bytes(b""), "empty file"),
    "text": (lambda s, t: t.write_text("this is not an FMU\n"), "not a zip"),
}


@pytest.fixture(scope="module")
def bad_fmus(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("bad_fmus")
    good = fmu_path("AttitudeRamp")
    out = {}
    for name, (make, _) in CASES.items():
        target = folder / name / "AttitudeRamp.fmu"
        target.parent.mkdir()
        make(good, target)
        out[name] = target
    return out


def scenario_with(fmu: Path, folder: Path) -> Path:
    """orchestration/pointing.ssd with its ramp taken from `fmu`."""
    (folder / "pointing").mkdir(parents=True, exist_ok=True)
    for ssv in (ORCHESTRATION / "pointing").glob("*.ssv"):
        (folder / "pointing" / ssv.name).write_text(ssv.read_text())
    text = scenario_text("pointing").replace(str(FMU_DIR / "AttitudeRamp.fmu"), str(fmu))
    path = folder / "pointing.ssd"
    path.write_text(text)
    return path


@pytest.mark.parametrize("command", ["info", "validate", "run", "pack"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_a_bad_fmu_archive_is_one_line_and_leaves_no_files(bad_fmus, tmp_path, case,
                                                           command):
    temp = tmp_path / "temp"
    temp.mkdir()
    fmu = bad_fmus[case]
    if command in ("info", "validate"):
        argv = [command, str(fmu)]
    else:
        ssd = scenario_with(fmu, tmp_path / "scenario")
        argv = (["run", str(ssd), "--stop-time", "0.1", "--output", str(tmp_path / "out")]
                if command == "run" else ["pack", str(ssd), "--output", str(tmp_path / "p.ssp")])
    result = subprocess.run([*COSIM, *argv], capture_output=True, text=True, timeout=120,
                            env=os.environ | {"TMPDIR": str(temp)})
    assert result.returncode == 2, (result.stdout, result.stderr[-2000:])
    line, = result.stderr.strip().splitlines()
    assert line.startswith("cosim") and CASES[case][1] in line, line
    assert "Traceback" not in result.stderr
    assert list(temp.iterdir()) == [], list(temp.iterdir())
    assert not (tmp_path / "p.ssp").exists() and not (tmp_path / "out").exists()
