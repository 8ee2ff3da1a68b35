"""The FMUs in any FMI host (issue 9) and the shim's state handling (issue 8).

- A pure C host (tests/hosts/fmi_host.c), run with the environment cleared to
  PATH=/usr/bin:/bin: each FMU gives FMPy's numbers to the bit; seven FMUs, three
  instances of two of them, and two builds of one live in one process; fresh processes
  exit 0; valgrind finds no invalid access in the FMUs' binaries from load to exit.
- ecos (PyPI's ecospy, a host nobody here wrote) runs each FMU, and the pointing scenario
  packed by `cosim pack`.
- Refusals: no Python, a Python without numpy, unusable resource locations: NULL and one
  message, whatever the logging flag.
- Isolation in one Python process: every FMU in turn through fmpy.simulate_fmu, then two
  builds side by side, with the `cosim` package importable and not.
- FMU states: a registry in the shim; a state of another instance, FMU type, a freed or
  garbage pointer is refused with fmi2Error, never passed to Python.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import host_checks as hc
import numpy as np
import pytest
from conftest import FMU_DIR, ORCHESTRATION, fmu_path, scenario_text
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2FMUstate

from cosim.fmi import build

ROOT = Path(__file__).resolve().parents[1]
NAMES = list(build.FMUS)
FRESH_RUNS = int(os.environ.get("COSIM_HOST_RUNS", "20"))
QUIET = {"PointingElectronics", "PointingMechanism", "BoomMode", "AttitudeControl",
         "AttitudeRamp"}  # at rest with their start values (the .ssp test moves them)
WEIRD = "dir with spaces + 100% #hash José"  # every character pythonfmu 0.7 crashed on
OK, ERROR = 0, 3  # fmi2OK, fmi2Error


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    return hc.compile_host(tmp_path_factory.mktemp("host"))


@pytest.fixture(scope="module")
def extracted(tmp_path_factory) -> dict[str, Path]:
    where = tmp_path_factory.mktemp("fmus")
    return {name: hc.extract(FMU_DIR / f"{name}.fmu", where / name) for name in NAMES}


# ---- the C host -------------------------------------------------------------------------
def test_the_binary_has_no_link_to_python(extracted):
    """The FMU's entry library loads in a process without Python: it needs no libpython
    and leaves no Python symbol unresolved (it calls Python through dlsym)."""
    nm = hc.required_tool("nm")
    for name, folder in extracted.items():
        binary = folder / "binaries" / "linux64" / f"{name}.so"
        undefined = subprocess.run([nm, "-D", "--undefined-only", str(binary)],
                                   capture_output=True, text=True, check=True).stdout
        assert " Py" not in undefined and " _Py" not in undefined, (name, undefined)
        needed = subprocess.run(["readelf", "-d", str(binary)], capture_output=True,
                                text=True).stdout
        assert "libpython" not in needed, name


@pytest.mark.parametrize("name", NAMES)
def test_c_host_gives_fmpys_numbers_to_the_bit(name, host, extracted):
    plan = hc.default_plan(extracted[name])
    run = hc.run_host(host, [plan])
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert run.stderr == ""  # nothing of the FMU's on the host's stderr
    ours = run.values()
    reference = hc.fmpy_reference(plan)
    assert ours.shape == reference.shape == (plan.steps, 1 + len(plan.outputs))
    assert np.array_equal(ours, reference), np.max(np.abs(ours - reference))
    assert np.any(ours[:, 1:] != 0), "the outputs never moved: a weak comparison"


def test_c_host_runs_seven_fmus_and_three_instances_in_one_process(host, extracted):
    plans = [hc.default_plan(folder) for folder in extracted.values()]
    for plan in plans:
        if plan.folder.name in ("BoomMode", "TetherSpacecraft"):
            plan.instances = 3
    run = hc.run_host(host, plans)
    assert run.returncode == 0, run.stdout[-3000:]
    for f, plan in enumerate(plans):
        reference = hc.fmpy_reference(plan)
        for k in range(plan.instances):
            assert np.array_equal(run.values(f, k), reference), (plan.folder.name, k)


@pytest.mark.parametrize("name", NAMES)
def test_c_host_exits_cleanly_in_fresh_processes(name, host, extracted):
    """Load, run, unload, exit: FRESH_RUNS processes (20 in the suite), all with status 0
    (pythonfmu's exit-time write into freed memory aborted about 1 run in 3 once)."""
    plan = hc.default_plan(extracted[name])
    plan.steps = 5
    with ThreadPoolExecutor(max_workers=2) as pool:
        runs = list(pool.map(lambda _: hc.run_host(host, [plan]), range(FRESH_RUNS)))
    codes = [run.returncode for run in runs]
    assert codes == [0] * FRESH_RUNS, [r.stdout[-500:] + r.stderr[-500:] for r in runs
                                       if r.returncode]


def test_no_invalid_access_under_valgrind_from_load_to_exit(host, extracted):
    valgrind = hc.required_tool("valgrind")
    plans = [hc.default_plan(extracted[name]) for name in ("BoomMode", "TetherSpacecraft")]
    for plan in plans:
        plan.steps = 3
    run = hc.run_host(host, plans, wrapper=(valgrind, "--error-exitcode=0"), timeout=900)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert "OUT 1 0 2" in run.stdout  # it ran to the end
    assert hc.invalid_accesses(run.stderr) == []


# ---- finding Python, and refusing clearly -----------------------------------------------
def folder_state(folder: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in folder.rglob("*")}


def copy_of(extracted: dict[str, Path], name: str, where: Path) -> Path:
    return Path(shutil.copytree(extracted[name], where / name, symlinks=True))


def python_without_numpy(where: Path) -> Path:
    """A venv of the build's Python with nothing installed (its base's packages hidden)."""
    venv = where / "bare-venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True,
                   capture_output=True)
    return venv


def assert_one_refusal(run: hc.HostRun, *expected: str) -> str:
    assert run.returncode == 3, (run.returncode, run.stdout[-2000:], run.stderr[-2000:])
    assert "NULL" in run.stdout
    assert run.stderr == ""
    assert len(run.log) == 1, run.log
    message = run.log[0]
    assert " 3 " in message  # fmi2Error
    for text in expected:
        assert text in message, (text, message)
    return message


def test_a_record_pointing_at_no_python_is_refused(host, extracted, tmp_path):
    folder = copy_of(extracted, "RfSensor", tmp_path)
    record = folder / "resources" / build.PYTHON_RECORD
    record.write_text(record.read_text()
                      .replace("libpython=", "libpython=/nowhere")
                      .replace("home=", "home=/nowhere"))
    before = folder_state(folder)
    run = hc.run_host(host, [hc.default_plan(folder)])
    assert_one_refusal(run, "no usable Python", "/nowhere", str(record), "COSIM_FMU_PYTHON")
    assert folder_state(folder) == before  # nothing written, nothing half-written


def test_a_python_without_numpy_is_refused(host, extracted, tmp_path):
    folder = copy_of(extracted, "RfSensor", tmp_path)
    venv = python_without_numpy(tmp_path)
    record = subprocess.run([str(venv / "bin" / "python"), "-I",
                             str(folder / "resources" / "fmu_python.py")],
                            capture_output=True, text=True, check=True).stdout
    (folder / "resources" / build.PYTHON_RECORD).write_text(record)
    before = folder_state(folder)
    run = hc.run_host(host, [hc.default_plan(folder)])
    assert_one_refusal(run, "cannot import numpy", "requirements.txt", "COSIM_FMU_PYTHON")
    assert folder_state(folder) == before
    # the same Python named by the variable: the same refusal
    run = hc.run_host(host, [hc.default_plan(folder)],
                      env=hc.CLEARED | {"COSIM_FMU_PYTHON": str(venv)})
    assert_one_refusal(run, "cannot import numpy")


def test_cosim_fmu_python_overrides_the_record(host, extracted, tmp_path):
    """An FMU whose record is stale (moved to another machine) runs with the variable set
    to a venv or to a python executable; without it, it is refused."""
    folder = copy_of(extracted, "BoomMode", tmp_path)
    (folder / "resources" / build.PYTHON_RECORD).write_text(
        "version=3.11\nexecutable=/gone/python\nhome=/gone\nlibpython=/gone/libpython.so\n")
    plan = hc.default_plan(folder)
    reference = hc.fmpy_reference(plan)
    assert_one_refusal(hc.run_host(host, [plan]), "/gone")
    venv = Path(sys.prefix)
    for python in (venv, venv / "bin" / "python"):
        run = hc.run_host(host, [plan], env=hc.CLEARED | {"COSIM_FMU_PYTHON": str(python)})
        assert run.returncode == 0, run.stdout[-2000:]
        assert np.array_equal(run.values(), reference)
    run = hc.run_host(host, [plan], env=hc.CLEARED | {"COSIM_FMU_PYTHON": "/no/python"})
    assert_one_refusal(run, "COSIM_FMU_PYTHON=/no/python", "did not run")


def test_the_hosts_python_variables_do_not_reach_the_fmu(host, extracted):
    """The recipe that killed the host (PYTHONHOME at a venv) is now harmless: the FMU's
    interpreter is isolated from the host's PYTHON* variables."""
    plan = hc.default_plan(extracted["BoomMode"])
    env = hc.CLEARED | {"PYTHONHOME": sys.prefix, "PYTHONPATH": "/nowhere"}
    run = hc.run_host(host, [plan], env=env)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert np.array_equal(run.values(), hc.fmpy_reference(plan))


def test_errors_reach_the_logger_with_logging_off(host, extracted):
    plan = hc.default_plan(extracted["PointingElectronics"])
    parameter = next(v for v in plan.description.modelVariables
                     if v.causality == "parameter" and v.type == "Real")
    plan.sets = {parameter.valueReference: float("nan")}
    run = hc.run_host(host, [plan])  # the host instantiates with loggingOn = false
    assert run.returncode == 4 and "fmi2SetReal" not in run.stderr
    errors = [line for line in run.log if " 3 " in line]
    assert errors and parameter.name in errors[0], run.stdout[-2000:]


# ---- resource locations -----------------------------------------------------------------
@pytest.mark.parametrize("escaped", [True, False], ids=["rfc3986", "unescaped"])
def test_every_fmu_runs_under_a_folder_with_any_legal_characters(escaped, host, extracted,
                                                                 tmp_path):
    """+ % # non-ASCII and spaces (pythonfmu 0.7 alone segfaulted on the first four),
    as a careful host escapes them (RFC 3986) and as a careless one leaves them."""
    plans = []
    for name in NAMES:
        folder = copy_of(extracted, name, tmp_path / WEIRD / "x%20y")
        plans.append(hc.default_plan(folder))
    run = hc.run_host(host, plans, options=() if escaped else ("--unescaped",))
    assert run.returncode == 0, run.stdout[-3000:]
    for f, plan in enumerate(plans):
        assert np.array_equal(run.values(f), hc.fmpy_reference(plan)), plan.folder.name


WEIRD_IN_FMPY = textwrap.dedent("""
    import sys
    from fmpy import simulate_fmu
    for folder in sys.argv[1:]:
        result = simulate_fmu(folder, stop_time=0.1, output_interval=0.01)
        assert len(result) > 5, folder
    print("ok")
""")


def test_fmpy_runs_every_fmu_under_such_a_folder(extracted, tmp_path):
    folders = [str(copy_of(extracted, name, tmp_path / WEIRD)) for name in NAMES]
    run = subprocess.run([sys.executable, "-c", WEIRD_IN_FMPY, *folders],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    assert run.stdout.strip() == "ok"


class Logger:
    """FMI logger callbacks that keep (status, message) pairs."""

    def __init__(self):
        self.messages: list[tuple[int, str]] = []
        self.callback = fmi2CallbackLoggerTYPE(self.log)
        self.functions = fmi2CallbackFunctions()
        self.functions.logger = self.callback

    def log(self, environment, name, status, category, message):
        self.messages.append((status, message.decode(errors="replace")))


def shim(folder: Path) -> ctypes.CDLL:
    library = ctypes.CDLL(str(folder / "binaries" / "linux64" / f"{folder.name}.so"))
    library.fmi2Instantiate.restype = ctypes.c_void_p
    library.fmi2Instantiate.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                                        ctypes.c_char_p, ctypes.c_void_p, ctypes.c_int,
                                        ctypes.c_int]
    return library


@pytest.mark.parametrize("location", [
    None, "", "http://example.com/resources", "file://otherhost/tmp/resources",
    "file:relative/resources", "file:///no/such/folder", "file:///tmp/%zz/resources",
    "file:///tmp/%C3%28/resources"])
def test_an_unusable_resource_location_is_refused_with_a_message(location, extracted):
    logger = Logger()
    library = shim(extracted["AttitudeRamp"])
    guid = hc.default_plan(extracted["AttitudeRamp"]).description.guid.encode()
    component = library.fmi2Instantiate(b"bad", 1, guid,
                                        None if location is None else location.encode(),
                                        ctypes.byref(logger.functions), 0, 0)
    assert component is None
    assert len(logger.messages) == 1 and logger.messages[0][0] == ERROR, logger.messages
    assert "cosim FMU" in logger.messages[0][1]


# ---- ecos ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_ecos_runs_each_fmu(name, extracted, tmp_path):
    """ecos exits 0 even when an FMU fails: the values are what is checked."""
    ecos = hc.ecos_binary(tmp_path)
    plan = hc.default_plan(extracted[name])
    plan.sets = {}  # ecos sets nothing: the inputs keep their start values
    run = hc.run_ecos(ecos, fmu_path(name), plan.step, plan.step * plan.steps, tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    columns = hc.read_ecos_csv(tmp_path / f"{name}.csv")
    reference = hc.fmpy_reference(plan)
    names = [v.name for v in plan.description.modelVariables
             if v.valueReference in plan.outputs and v.type == "Real"]
    # ecos's rows: t = 0 after initialisation, then after each step (the last step's row
    # it may leave out): each matched with FMPy's row of that time
    times = columns["time"][1:]
    assert len(times) >= plan.steps - 1, "ecos did not step the FMU"
    rows = [int(np.argmin(np.abs(reference[:, 0] - t))) for t in times]
    assert np.allclose(reference[rows, 0], times, rtol=0, atol=1e-9)
    for k, variable in enumerate(names):
        theirs = columns[f"instance::{variable}"][1:]
        ours = reference[rows, 1 + k]
        assert np.all(np.abs(theirs - ours) <= hc.printed_precision(ours)), variable
    assert any(np.any(columns[f"instance::{v}"] != 0) for v in names) or name in QUIET


def test_ecos_runs_the_packed_pointing_scenario(tmp_path):
    """`cosim pack` makes one .ssp; ecos runs it in a cleared environment. Every Real
    variable ecos writes equals, to the 6 decimals it writes, ecos's algorithm run on the
    same FMUs in FMPy; the loop's slow variables equal this master's to 1e-6."""
    ecos = hc.ecos_binary(tmp_path)
    for name in ("AttitudeRamp", "RfSensor", "PointingElectronics", "PointingMechanism",
                 "BoomMode"):
        fmu_path(name)
    archive = tmp_path / "pointing.ssp"
    packed = subprocess.run([sys.executable, "-m", "cosim.cli", "pack",
                             str(ORCHESTRATION / "pointing.ssd"), "--output", str(archive)],
                            capture_output=True, text=True, timeout=120)
    assert packed.returncode == 0, packed.stderr
    steps, step = 1500, 0.02  # the scenario's 30 s
    run = hc.run_ecos(ecos, archive, step, steps * step, tmp_path, "--parameterSet", "pointing")
    assert run.returncode == 0, run.stderr[-2000:]
    columns = hc.read_ecos_csv(tmp_path / "pointing.csv")
    assert len(columns["time"]) == steps + 1
    variables = [name for name in columns if name != "time"]
    reference = hc.ecos_algorithm(ORCHESTRATION / "pointing.ssd", steps, variables)
    for variable in variables:
        off = np.abs(columns[variable] - reference[variable])
        assert np.all(off <= hc.printed_precision(reference[variable])), (variable, off.max())
    assert np.max(np.abs(columns["ramp::attitude"])) > 5e-4  # the ramp was applied
    from cosim.scenarios import runner
    ours, _ = runner.run(ORCHESTRATION / "pointing.ssd")
    for variable in ("sensor.pointing_error", "sensor.measured_error", "ape.drive_command"):
        theirs = columns[variable.replace(".", "::")]
        assert np.max(np.abs(theirs - ours[variable])) < 1e-6, variable


# ---- isolation in one Python process ------------------------------------------------------
ISOLATION_SCRIPT = textwrap.dedent("""
    # Every FMU in turn as a notebook would (FMPy extracts and deletes each), then two
    # builds of one FMU side by side, then the first again.
    import importlib.machinery, sys
    blocked = sys.argv[1] == "blocked"
    class NoCosim:
        def find_spec(self, name, path=None, target=None):
            if name == "cosim" or name.startswith("cosim."):
                raise ImportError("the cosim package is not installed here")
    if blocked:
        sys.meta_path.insert(0, NoCosim())
    else:
        import cosim  # the host uses the package itself
        installed = cosim.__file__
    import numpy as np
    from fmpy import simulate_fmu
    from fmpy.fmi2 import FMU2Slave
    from fmpy import extract, read_model_description
    for path in sys.argv[3:]:
        result = simulate_fmu(path, stop_time=0.2, output_interval=0.01)
        assert len(result) > 10, path
    def started(path, name):
        folder = extract(path)
        md = read_model_description(path)
        slave = FMU2Slave(guid=md.guid, unzipDirectory=folder, instanceName=name,
                          modelIdentifier=md.coSimulation.modelIdentifier)
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        refs = [v.valueReference for v in md.modelVariables if v.causality == "output"
                and v.type == "Real"]
        return slave, refs, folder
    one, two = sys.argv[2].split(",")
    a, refs, folder_a = started(one, "a")
    b, _, folder_b = started(two, "b")
    for k in range(20):
        for slave in (a, b):
            slave.doStep(k * 0.01, 0.01)
        assert a.getReal(refs) == b.getReal(refs), k
    import os
    for folder in (folder_a, folder_b):  # each instance's bundle, from its own folder
        resources = os.path.join(folder, "resources")
        (bundle,) = [n for n in os.listdir(resources) if n.startswith("cosim_fmu_")]
        assert sys.modules[bundle].__file__.startswith(resources), bundle
        assert sys.modules[bundle + ".adcs.rf_sensor"].__file__.startswith(resources)
    assert os.listdir(os.path.join(folder_a, "resources")) != os.listdir(
        os.path.join(folder_b, "resources"))
    if blocked:
        assert "cosim" not in sys.modules
    else:
        assert sys.modules["cosim"].__file__ == installed
    for slave in (a, b):
        slave.terminate()
        slave.freeInstance()
    result = simulate_fmu(sys.argv[3], stop_time=0.2, output_interval=0.01)
    assert len(result) > 10
    print("ok")
""")


@pytest.fixture(scope="module")
def second_build(tmp_path_factory) -> Path:
    """RfSensor from another build: one bundled source differs (a comment), so its
    bundle and slave module have another digest."""
    where = tmp_path_factory.mktemp("second_build")
    package = shutil.copytree(build.PACKAGE, where / "src" / "cosim",
                              ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    (package / "constants.py").write_text((package / "constants.py").read_text()
                                          + "# another build\n")
    original = build.PACKAGE
    build.PACKAGE = package
    try:
        fmu = build.build("RfSensor", where / "fmus")
    finally:
        build.PACKAGE = original
    digest = build.digest(ROOT / "fmus" / "rf_sensor.py")  # this tree's
    with zipfile.ZipFile(fmu) as archive:
        assert not any(digest in name for name in archive.namelist())
    return fmu


@pytest.mark.parametrize("package", ["installed", "blocked"])
def test_fmus_coexist_in_one_python_process(package, second_build):
    paths = [str(fmu_path(name)) for name in NAMES]
    side_by_side = f"{fmu_path('RfSensor')},{second_build}"
    run = subprocess.run([sys.executable, "-c", ISOLATION_SCRIPT, package, side_by_side,
                          *paths], capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    assert run.stdout.strip().endswith("ok")


def test_two_builds_coexist_in_the_c_host(host, extracted, second_build, tmp_path):
    other = hc.extract(second_build, tmp_path / "RfSensor")
    plans = [hc.default_plan(extracted["RfSensor"]), hc.default_plan(other)]
    run = hc.run_host(host, plans)
    assert run.returncode == 0, run.stdout[-2000:]
    assert np.array_equal(run.values(0), run.values(1))
    assert np.array_equal(run.values(0), hc.fmpy_reference(plans[0]))


# ---- FMU states (issue 8) -----------------------------------------------------------------
class Instance:
    """An FMU instance in this process, with a logger that keeps what it is told."""

    def __init__(self, folder: Path, name: str):
        self.logger = Logger()
        md = hc.default_plan(folder).description
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=str(folder), instanceName=name,
                               modelIdentifier=md.coSimulation.modelIdentifier)
        self.slave.instantiate(callbacks=self.logger.functions)
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        self.slave.exitInitializationMode()
        self.outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"
                        and v.type == "Real"]
        self.raw = self.slave.dll
        self.folder = folder
        self.time = 0.0

    def get_state(self, state: fmi2FMUstate) -> float:
        assert self.call("fmi2GetFMUstate", ctypes.byref(state)) == OK
        return self.time

    def set_state(self, state: fmi2FMUstate, time: float) -> None:
        assert self.call("fmi2SetFMUstate", state) == OK
        self.time = time

    def step(self, n: int = 1, h: float = 0.01) -> list[float]:
        for _ in range(n):
            self.slave.doStep(self.time, h)
            self.time += h
        return self.slave.getReal(self.outputs)

    def call(self, name: str, *args) -> int:
        function = getattr(self.raw, name)
        function.restype = ctypes.c_int
        return function(self.slave.component, *args)

    def free(self):
        self.slave.terminate()
        self.slave.freeInstance()


@pytest.fixture
def pair(extracted):
    a, b = Instance(extracted["BoomMode"], "a"), Instance(extracted["BoomMode"], "b")
    other = Instance(extracted["PointingMechanism"], "other")
    yield a, b, other
    for instance in (a, b, other):
        instance.free()


def test_free_sets_the_state_to_null_and_a_second_free_is_harmless(pair):
    a, _, _ = pair
    a.slave.setReal([5], [0.1])
    state = fmi2FMUstate()
    assert a.call("fmi2GetFMUstate", ctypes.byref(state)) == OK and state.value
    stale = state.value
    assert a.call("fmi2FreeFMUstate", ctypes.byref(state)) == OK
    assert state.value is None
    assert a.call("fmi2FreeFMUstate", ctypes.byref(state)) == OK  # NULL: nothing
    assert a.call("fmi2FreeFMUstate", None) == OK
    assert a.logger.messages == []
    again = fmi2FMUstate(stale)  # the freed pointer, kept by a careless host
    assert a.call("fmi2FreeFMUstate", ctypes.byref(again)) == ERROR
    assert a.call("fmi2SetFMUstate", again) == ERROR
    assert len(a.logger.messages) == 2 and "not an FMU state" in a.logger.messages[0][1]
    a.step()  # the instance is still usable


def test_a_foreign_or_garbage_state_is_refused_and_changes_nothing(pair):
    a, b, other = pair
    a.slave.setReal([5], [0.1])
    b.slave.setReal([5], [0.1])
    mine, theirs, foreign = fmi2FMUstate(), fmi2FMUstate(), fmi2FMUstate()
    saved = a.get_state(mine)
    b.get_state(theirs)
    other.get_state(foreign)
    before = a.step(3)
    for bad in (theirs, foreign, fmi2FMUstate(0xDEADBEEF)):
        assert a.call("fmi2SetFMUstate", bad) == ERROR
        size = ctypes.c_size_t()
        assert a.call("fmi2SerializedFMUstateSize", bad, ctypes.byref(size)) == ERROR
    assert len(a.logger.messages) == 6
    # nothing changed: the instance goes on as one that never got those calls
    b.step(3)
    assert a.step(2) == b.step(2)
    a.set_state(mine, saved)  # its own state: back to the start
    assert a.step(3) == before
    for instance, state in ((a, mine), (b, theirs), (other, foreign)):
        assert instance.call("fmi2FreeFMUstate", ctypes.byref(state)) == OK


def test_get_into_an_existing_state_updates_it(pair):
    a, _, _ = pair
    a.slave.setReal([5], [0.1])
    state = fmi2FMUstate()
    a.get_state(state)
    handle = state.value
    a.step(5)
    saved = a.get_state(state)
    assert state.value == handle  # the caller's handle, now holding the later state
    expected = a.step(2)
    a.step(4)
    a.set_state(state, saved)
    assert a.step(2) == expected
    assert a.call("fmi2FreeFMUstate", ctypes.byref(state)) == OK


def serialization_merged(instance: Instance) -> bool:
    """Whether the FMU's slave serializes its own states. pythonfmu's default (json of the
    state dict) raises on ours, and pythonfmu then frees the instance's Python side: the
    calls are not made then, or this process would crash."""
    resources = Path(instance.folder) / "resources"
    return any("def _fmu_state_from_bytes" in path.read_text()
               for path in resources.glob("cosim_fmu_*/fmi/slave.py"))


def test_deserializing_bad_bytes_gives_an_error_and_no_state(pair):
    """Needs the Python side's checked serialization (slave.py, issue 8): today pythonfmu's
    json loader raises and pythonfmu answers fmi2Fatal."""
    a, _, _ = pair
    if not serialization_merged(a):
        pytest.xfail("slave.py's checked _fmu_state_from_bytes is not merged yet")
    state = fmi2FMUstate()
    garbage = (ctypes.c_char * 16)(*b"not a state.....")
    status = a.call("fmi2DeSerializeFMUstate", garbage, ctypes.c_size_t(16),
                    ctypes.byref(state))
    assert status == ERROR and state.value is None
    a.step()


def test_serialized_states_round_trip(pair):
    a, _, _ = pair
    if not serialization_merged(a):
        pytest.xfail("slave.py's _fmu_state_to_bytes is not merged yet")
    a.slave.setReal([5], [0.1])
    state = fmi2FMUstate()
    saved = a.get_state(state)
    size = ctypes.c_size_t()
    assert a.call("fmi2SerializedFMUstateSize", state, ctypes.byref(size)) == OK, [
        m for instance in pair for m in instance.logger.messages]
    data = (ctypes.c_char * size.value)()
    assert a.call("fmi2SerializeFMUstate", state, data, size) == OK
    expected = a.step(3)
    copy = fmi2FMUstate()
    assert a.call("fmi2DeSerializeFMUstate", data, size, ctypes.byref(copy)) == OK
    a.set_state(copy, saved)
    assert a.step(3) == expected
    for s in (state, copy):
        assert a.call("fmi2FreeFMUstate", ctypes.byref(s)) == OK


# ---- cosim pack ---------------------------------------------------------------------------
def cosim_pack(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", "pack", *args],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("scenario", ["pointing", "mission", "deployment"])
def test_pack_gives_an_archive_that_reads_as_the_scenario(scenario, tmp_path):
    from cosim.ssp import read_ssd

    archive = tmp_path / f"{scenario}.ssp"
    run = cosim_pack(str(ORCHESTRATION / f"{scenario}.ssd"), "--output", str(archive))
    assert run.returncode == 0, run.stderr
    unpacked = tmp_path / "unpacked"
    with zipfile.ZipFile(archive) as files:
        names = files.namelist()
        files.extractall(unpacked)
    assert names[0] == "SystemStructure.ssd"
    assert all(n == "SystemStructure.ssd" or n.startswith("resources/") for n in names)
    original = read_ssd(ORCHESTRATION / f"{scenario}.ssd")
    packed = read_ssd(unpacked / "SystemStructure.ssd")
    assert packed.connections == original.connections
    assert (packed.start_time, packed.stop_time, packed.base_step) == (
        original.start_time, original.stop_time, original.base_step)
    assert (packed.algorithm, packed.extrapolation, packed.outputs) == (
        original.algorithm, original.extrapolation, original.outputs)
    for name, component in original.components.items():
        copy = packed.components[name]
        assert copy.parameters == component.parameters and copy.step == component.step
        assert copy.source.read_bytes() == component.source.read_bytes()


def test_pack_refuses_bad_input_in_one_line(tmp_path):
    broken = tmp_path / "broken.ssd"
    broken.write_text(scenario_text("pointing").replace(str(FMU_DIR / "BoomMode.fmu"),
                                                          "nowhere/BoomMode.fmu"))
    shutil.copytree(ORCHESTRATION / "pointing", tmp_path / "pointing")
    cases = [(str(tmp_path / "none.ssd"), str(tmp_path / "a.ssp"), "not found"),
             (str(broken), str(tmp_path / "b.ssp"), "BoomMode.fmu"),
             (str(ORCHESTRATION / "pointing.ssd"), str(tmp_path / "no" / "c.ssp"),
              "does not exist")]
    for scenario, output, expected in cases:
        run = cosim_pack(scenario, "--output", output)
        assert run.returncode == 2, run.stderr
        assert len(run.stderr.strip().splitlines()) == 1 and expected in run.stderr, run.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.ssd", "pointing"]
