"""Shared fixtures: built FMUs and a recorded default deployment."""

from __future__ import annotations

import atexit
import importlib.util
import os
import shutil
import tempfile
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
# COSIM_FMU_DIR: FMUs built elsewhere (a second work tree, a session building in parallel)
FMU_DIR = Path(os.environ.get("COSIM_FMU_DIR") or ROOT / "build" / "fmus")


def _orchestration() -> Path:
    """orchestration/ as the tests run it. Its scenarios name their FMUs
    ../build/fmus/NAME.fmu, so with COSIM_FMU_DIR elsewhere the tests run a copy of it
    beside a build/fmus that links there (removed at exit); else the folder itself."""
    if FMU_DIR.resolve() == (ROOT / "build" / "fmus").resolve():
        return ROOT / "orchestration"
    root = Path(tempfile.mkdtemp(prefix="cosim-orchestration-"))
    atexit.register(shutil.rmtree, root, ignore_errors=True)
    shutil.copytree(ROOT / "orchestration", root / "orchestration")
    (root / "build").mkdir()
    (root / "build" / "fmus").symlink_to(FMU_DIR.resolve(), target_is_directory=True)
    return root / "orchestration"


ORCHESTRATION = _orchestration()


def scenario_text(name: str) -> str:
    """orchestration/NAME.ssd's text with its FMUs named by absolute path (in FMU_DIR), for
    a copy of the scenario written elsewhere."""
    return (ORCHESTRATION / f"{name}.ssd").read_text().replace("../build/fmus", str(FMU_DIR))


# The FMUs' bridges into Python, chosen by the status shim from COSIM_FMU_BRIDGE when it
# first loads (docs/fmi-bridge.md): cosim's own (the default) and pythonfmu's. Only cosim's
# keeps the FMI contract: the slaves' refusals are exceptions, which pythonfmu's binary
# turns into fmi2Fatal (it drops the instance); it is kept to compare happy paths with.
BRIDGES = ("cosim", "pythonfmu")
CONTRACT_BRIDGES = ("cosim",)


def current_bridge() -> str:
    import os

    return os.environ.get("COSIM_FMU_BRIDGE") or "cosim"


def _use_bridge(request, monkeypatch) -> str:
    monkeypatch.setenv("COSIM_FMU_BRIDGE", request.param)
    return request.param


@pytest.fixture(params=CONTRACT_BRIDGES)
def fmu_bridge(request, monkeypatch) -> str:
    """Run the test once per bridge that keeps the FMI contract. FMUs loaded while it runs
    take that bridge; a folder an FMU was extracted to keeps the bridge its first load
    chose (see fmi_contract.unzipped)."""
    return _use_bridge(request, monkeypatch)


@pytest.fixture(params=BRIDGES)
def any_bridge(request, monkeypatch) -> str:
    """Run a happy-path test once per bridge, pythonfmu's binary included."""
    return _use_bridge(request, monkeypatch)


@pytest.fixture(scope="session")
def crasher_fmu(tmp_path_factory) -> Path:
    """tests/fmus/crasher.py as an FMU: y = value t; its doStep fails from crash_time
    (0.5 s) on when value == fail_value (-2), and segfaults when value == crash_value."""
    from cosim.fmi.build import FmuSpec, build

    return build("Crasher", tmp_path_factory.mktemp("crasher"),
                 spec=FmuSpec("crasher.py", ()), script_dir=Path(__file__).parent / "fmus")


def benchmark_module(name: str) -> ModuleType:
    """benchmarks/`name`.py, imported (benchmarks/ is not a package)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def fmu_path(name: str) -> Path:
    path = FMU_DIR / f"{name}.fmu"
    if not path.exists():
        pytest.fail(f"{path} is missing: run `make fmus` (make test does)")
    return path


def record(model, times, fields=("tension", "in_plane_angle", "length", "n_particles",
                                 "slack")) -> dict[str, np.ndarray]:
    """Advance `model` through `times`, recording output fields."""
    rows = {name: [] for name in fields}
    for t in times:
        model.advance(float(t))
        out = model.outputs()
        for name in fields:
            rows[name].append(getattr(out, name))
    return {"time": np.asarray(times, float)} | {k: np.asarray(v, float)
                                                 for k, v in rows.items()}


@pytest.fixture(scope="session")
def default_run():
    """The note's run (alpha = 0.7, defaults) through the core, sampled every 0.5 s."""
    from cosim.tether import TetherModel

    return record(TetherModel(), np.arange(0.5, 21600.01, 0.5))


def interrupt_when_running(command: list[str]) -> tuple[int, str, str]:
    """Start `command`, wait until its progress bar shows the run is under way, press
    Ctrl-C (SIGINT); returns the exit status, stdout and stderr."""
    import os
    import signal
    import subprocess
    import time

    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    seen, deadline = b"", time.monotonic() + 60
    while b"real time" not in seen and time.monotonic() < deadline:
        seen += os.read(process.stderr.fileno(), 4096)
    time.sleep(1.0)
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=120)
    return process.returncode, out.decode(), (seen + err).decode(errors="replace")


def assert_interruption_keeps_results(command: list[str], csv_file: Path,
                                      stop_time: float) -> None:
    """Ctrl-C during the run: status 130, and the CSV holds what ran, marked interrupted."""
    from cosim import results

    status, out, err = interrupt_when_running(command)
    assert status == 130, err[-1000:]
    columns, metadata = results.read_csv(csv_file)
    assert metadata["interrupted"] is True
    assert 0 < columns["time"][-1] < stop_time
    assert "interrupted" in out
