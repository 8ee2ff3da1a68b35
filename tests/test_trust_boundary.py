"""The FMUs' trust boundary (issue 15): in-band status from whatever copy of the binary, no
code from state bytes, the bundled pythonfmu in any Python host, one Python per process,
interrupts that leave an instance as it was, and the small refusals.

Each host-facing check runs in a subprocess: a failure there is a crash, and a crash must
not take the test run with it."""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import host_checks as hc
import pytest
from conftest import ROOT, fmu_path
from fmi_contract import CASES, ERROR, OK, Instance
from fmpy.fmi1 import FMICallException

from cosim.fmi import build, state_codec

NAMES = list(build.FMUS)
PINS = dict(build.PINS)
FMPY_PIN = "fmpy==0.3.32"


def run_python(script: str, python: str = sys.executable, timeout: float = 300,
               env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([python, "-c", textwrap.dedent(script)], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT / "tests",
                          env=env if env is not None else os.environ.copy())


def last_json(run: subprocess.CompletedProcess):
    assert run.returncode == 0, (run.returncode, run.stdout[-3000:], run.stderr[-3000:])
    return json.loads(run.stdout.strip().splitlines()[-1])


# ---- states: data, never code -----------------------------------------------------------
def slave_state(name: str) -> tuple[type, dict]:
    """A project FMU's slave class, used from Python, initialised and stepped: its state."""
    sys.path.insert(0, str(ROOT / "fmus"))
    try:
        module = __import__(build.FMUS[name].script[:-3])
    finally:
        sys.path.remove(str(ROOT / "fmus"))
    cls = max((c for c in vars(module).values()
               if isinstance(c, type) and "_cosim_protocol" in dir(c)),
              key=lambda c: len(c.__mro__))
    slave = cls(instance_name="x", resources=str(ROOT))
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    slave.set_real(list(slave._setters["Real"])[:0], [])
    slave.do_step(0.0, CASES[name].step)
    return cls, slave._get_fmu_state()


@pytest.mark.parametrize("name", NAMES)
def test_every_fmu_state_round_trips_through_the_codec(name):
    cls, state = slave_state(name)
    data = cls._fmu_state_to_bytes(state)
    again = cls._fmu_state_from_bytes(data)
    assert cls._fmu_state_to_bytes(again) == data  # the same values, to the bit
    assert repr(again["values"]) == repr(state["values"])
    assert type(again["core"]) is type(state["core"])


def crafted_pickle(marker: Path) -> bytes:
    """Bytes in the old format (magic, SHA-256, pickle) whose unpickling runs a command."""
    class Payload:
        def __reduce__(self):
            return os.system, (f"touch {marker}",)
    payload = pickle.dumps(Payload())
    return b"cosim-fmu-state-1\n" + hashlib.sha256(payload).digest() + payload


def test_a_crafted_pickle_is_refused_and_runs_nothing(tmp_path):
    cls, _ = slave_state("BoomMode")
    marker = tmp_path / "ran"
    with pytest.raises(state_codec.BadStateError, match="not a serialized cosim FMU state"):
        cls._fmu_state_from_bytes(crafted_pickle(marker))
    assert not marker.exists()


def forged(body: dict, model: str = "BoomMode") -> bytes:
    """Well-formed bytes of the new format around a crafted body."""
    header = json.dumps({"model": model, "identity": state_codec.PACKAGE,
                         "arrays": []}).encode()
    raw = json.dumps(body).encode()
    rest = b"".join([state_codec._U32.pack(len(header)), header,
                     state_codec._U32.pack(len(raw)), raw])
    return (state_codec.MAGIC + state_codec._U16.pack(state_codec.FORMAT)
            + hashlib.sha256(rest).digest() + rest)


@pytest.mark.parametrize(("body", "reason"), [
    ({"o": "os:system", "attrs": {}}, "not of this FMU"),
    ({"o": "cosim.fmi.slave:FmiCallError", "attrs": {}}, "not a plain class"),
    ({"o": "cosim.nowhere:Thing", "attrs": {}}, "does not have"),
    ({"e": "cosim.tether.parameters:Mode", "value": 0}, "not an FMU state"),  # a value
    ({"g": "os.system", "state": {}}, "bit generator"),
    ({"a": 0, "dtype": "|O", "shape": [1]}, "array of object"),
    ({"x": 1}, "unknown value"),
])
def test_a_crafted_state_builds_nothing_it_should_not(body, reason):
    cls, _ = slave_state("BoomMode")
    with pytest.raises(state_codec.BadStateError, match=reason):
        cls._fmu_state_from_bytes(forged(body))


def test_states_of_another_model_or_build_or_format_are_refused():
    cls, state = slave_state("BoomMode")
    with pytest.raises(state_codec.BadStateError, match="a state of BoomMode, not of Other"):
        state_codec.decode(cls._fmu_state_to_bytes(state), "Other", state_codec.PACKAGE)
    with pytest.raises(state_codec.BadStateError, match="another build"):
        state_codec.decode(cls._fmu_state_to_bytes(state), "BoomMode", "cosim_fmu_0123")
    data = bytearray(cls._fmu_state_to_bytes(state))
    data[len(state_codec.MAGIC)] = 7
    with pytest.raises(state_codec.BadStateError, match="format 7"):
        cls._fmu_state_from_bytes(bytes(data))


def test_a_crafted_pickle_through_fmpy_runs_nothing(tmp_path):
    """The finding: crafted bytes through FMPy's deSerializeFMUstate ran os.system."""
    marker = tmp_path / "ran"
    with Instance("BoomMode", "pickle") as inst:
        inst.setup()
        seen = len(inst.log)
        with pytest.raises(FMICallException) as info:
            inst.slave.deSerializeFMUstate(crafted_pickle(marker))
        assert info.value.status == ERROR
        assert any("not a serialized cosim FMU state" in m for m in inst.errors_since(seen))
        assert inst.call("doStep", 0.0, 0.02) == OK
    assert not marker.exists()


# ---- in-band status, whatever copy of the binary ----------------------------------------
COPY_HOST = """
import ctypes, json, math, shutil, sys
from pathlib import Path
from fmpy import extract, read_model_description
from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

fmu, cache = sys.argv[1], Path(sys.argv[2])
folders = [Path(extract(fmu)) for _ in range(2)]  # one FMU extracted twice
md = read_model_description(fmu)
name = md.coSimulation.modelIdentifier
statuses, logged = [], []

@fmi2CallbackLoggerTYPE
def logger(env, instance, status, category, message):
    logged.append(message.decode())

callbacks = fmi2CallbackFunctions()
callbacks.logger = logger
for k, folder in enumerate(folders):
    binary = folder / "binaries" / "linux64" / f"{name}.so"
    copy = cache / f"{k}" / binary.name  # a binary cache: the library alone, elsewhere
    copy.parent.mkdir(parents=True)
    shutil.copy(binary, copy)
    lib = ctypes.CDLL(str(copy))
    lib.fmi2Instantiate.restype = ctypes.c_void_p
    lib.fmi2Instantiate.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                                    ctypes.c_char_p, ctypes.c_void_p, ctypes.c_int,
                                    ctypes.c_int]
    c = lib.fmi2Instantiate(b"copy", 1, md.guid.encode(),
                            (folder / "resources").as_uri().encode(),
                            ctypes.byref(callbacks), 0, 0)
    assert c, logged
    c = ctypes.c_void_p(c)
    lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    for call in ("fmi2SetupExperiment", "fmi2EnterInitializationMode",
                 "fmi2ExitInitializationMode"):
        args = (c, 0, ctypes.c_double(0.0), ctypes.c_double(0.0), 0,
                ctypes.c_double(0.0)) if call == "fmi2SetupExperiment" else (c,)
        assert getattr(lib, call)(*args) == 0, logged
    vr = next(v.valueReference for v in md.modelVariables if v.causality == "input")
    refs, values = (ctypes.c_uint * 1)(vr), (ctypes.c_double * 1)(math.nan)
    statuses.append(lib.fmi2SetReal(c, refs, 1, values))  # NaN: refused
    statuses.append(lib.fmi2DoStep(c, 5.0, 0.02, 1))  # not the communication point
    statuses.append(lib.fmi2DoStep(c, 0.0, 0.02, 1))  # fine
print(json.dumps({"statuses": statuses, "logged": logged}))
"""


def test_refusals_are_fmi2error_from_a_copy_of_the_binary(tmp_path):
    result = last_json(run_python(COPY_HOST.replace("sys.argv[1]", repr(str(
        fmu_path("BoomMode")))).replace("sys.argv[2]", repr(str(tmp_path)))))
    assert result["statuses"] == [ERROR, ERROR, OK] * 2, result["logged"]


# ---- any Python host --------------------------------------------------------------------
@pytest.fixture(scope="module")
def bare_venv(tmp_path_factory) -> Path:
    """A venv with fmpy and the FMUs' requirements only: no pythonfmu, no cosim."""
    where = tmp_path_factory.mktemp("bare") / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(where)], check=True)
    install = subprocess.run([str(where / "bin" / "python"), "-m", "pip", "install", "-q",
                              FMPY_PIN, PINS["numpy"], PINS["scipy"]],
                             capture_output=True, text=True, timeout=900)
    assert install.returncode == 0, install.stderr[-2000:]
    return where


SIMULATE_ALL = """
import json, sys
from fmpy import simulate_fmu
host = {}
try:
    import pythonfmu
    host["pythonfmu"] = (pythonfmu.__version__, pythonfmu.__file__)
except ImportError:
    host["pythonfmu"] = None
result = {}
for path, step in json.loads(sys.argv[1]):
    run = simulate_fmu(path, stop_time=20 * step, output_interval=step,
                       step_size=step)
    result[path] = len(run)
slaves = [m for name, m in sys.modules.items() if name.startswith("cosim_fmu_")
          and name.endswith(".fmi.slave")]
bases = sorted({s.Fmi2Slave.__module__ + ":" + s.Fmi2Slave.__init__.__code__.co_filename
                for s in slaves})
after = sys.modules.get("pythonfmu")
print(json.dumps({"rows": result, "host": host, "bases": bases,
                  "host_module_kept": None if after is None else after.__file__}))
"""


def simulate_all(python: Path) -> dict:
    plan = [(str(fmu_path(name)), CASES[name].step) for name in NAMES]
    script = SIMULATE_ALL.replace("sys.argv[1]", repr(json.dumps(plan)))
    return last_json(run_python(script, python=str(python), timeout=600,
                                env={"PATH": "/usr/bin:/bin", "HOME": os.environ["HOME"]}))


def test_every_fmu_runs_in_a_venv_without_pythonfmu(bare_venv):
    result = simulate_all(bare_venv / "bin" / "python")
    assert result["host"]["pythonfmu"] is None
    assert all(rows == 21 for rows in result["rows"].values()), result["rows"]
    assert len(result["rows"]) == len(NAMES)
    assert result["host_module_kept"] is None  # the host's modules hold no pythonfmu after


def test_the_bundled_pythonfmu_is_used_beside_another_version(bare_venv, tmp_path):
    """A host with another pythonfmu imported keeps it; the FMUs use their own."""
    other = tmp_path / "other"
    (other / "pythonfmu").mkdir(parents=True)
    (other / "pythonfmu" / "__init__.py").write_text("__version__ = '0.0.1-host'\n")
    script = f"import sys; sys.path.insert(0, {str(other)!r}); import pythonfmu\n" + (
        SIMULATE_ALL.replace("sys.argv[1]", repr(json.dumps(
            [(str(fmu_path("BoomMode")), 0.02)]))))
    result = last_json(run_python(script, python=str(bare_venv / "bin" / "python"),
                                  env={"PATH": "/usr/bin:/bin", "HOME": os.environ["HOME"]}))
    assert result["host"]["pythonfmu"][0] == "0.0.1-host"
    assert result["host_module_kept"] == str(other / "pythonfmu" / "__init__.py")
    assert result["bases"] and all("/resources/pythonfmu/" in b for b in result["bases"])


def test_a_c_host_with_cosim_fmu_python_at_a_bare_venv(bare_venv, tmp_path):
    host = hc.compile_host(tmp_path)
    plans = [hc.default_plan(hc.extract(fmu_path(name), tmp_path / name)) for name in NAMES]
    run = hc.run_host(host, plans, env=hc.CLEARED | {"COSIM_FMU_PYTHON": str(bare_venv)})
    assert run.returncode == 0, (run.stdout[-3000:], run.stderr[-2000:])
    for k, plan in enumerate(plans):
        assert len(run.values(k)) == plan.steps


def test_cosim_fmu_python_may_name_a_command_on_path(tmp_path):
    host = hc.compile_host(tmp_path)
    plan = hc.default_plan(hc.extract(fmu_path("BoomMode"), tmp_path / "BoomMode"))
    venv_bin = Path(sys.executable).parent
    run = hc.run_host(host, [plan], env=hc.CLEARED | {
        "PATH": f"{venv_bin}:/usr/bin:/bin", "COSIM_FMU_PYTHON": "python"})
    assert run.returncode == 0, (run.stdout[-3000:], run.stderr[-2000:])


# ---- one Python per process -------------------------------------------------------------
OTHER_LIBPYTHON = Path("/usr/lib/x86_64-linux-gnu/libpython3.11.so.1.0")  # Debian's
INIT_PYTHON = """
extern void Py_InitializeEx(int);
#include <stdlib.h>
__attribute__((constructor)) static void start(void) {
    if (getenv("HOST_STARTS_PYTHON")) Py_InitializeEx(0);
}
"""


@pytest.fixture(scope="module")
def linked_host(tmp_path_factory) -> Path:
    """The C host linked to another libpython than the FMUs' record names."""
    if not OTHER_LIBPYTHON.is_file():
        pytest.fail(f"{OTHER_LIBPYTHON} is missing (Debian's libpython3.11, in .ci/run)")
    where = tmp_path_factory.mktemp("linked")
    (where / "start.c").write_text(INIT_PYTHON)
    host = where / "fmi_host_linked"
    subprocess.run([hc.native.compiler(), "-O2", "-std=c99", str(hc.HOSTS / "fmi_host.c"),
                    str(where / "start.c"), "-o", str(host), "-ldl", "-Wl,--no-as-needed",
                    str(OTHER_LIBPYTHON)], check=True, capture_output=True, text=True)
    return host


def test_a_host_with_another_libpython_not_started_is_refused(linked_host, tmp_path):
    plan = hc.default_plan(hc.extract(fmu_path("BoomMode"), tmp_path / "BoomMode"))
    run = hc.run_host(linked_host, [plan])
    assert run.returncode == 3, (run.returncode, run.stdout[-2000:], run.stderr[-2000:])
    refusals = [line for line in run.log if "another Python's library" in line]
    assert len(refusals) == 1 and OTHER_LIBPYTHON.name in refusals[0], run.log


def test_a_host_that_started_another_libpython_is_used_as_it_is(linked_host, tmp_path):
    """Its interpreter is the process's Python: the FMU runs in it, or says in one message
    what that Python lacks (Debian's Python here may have no numpy); it never crashes."""
    plan = hc.default_plan(hc.extract(fmu_path("BoomMode"), tmp_path / "BoomMode"))
    run = hc.run_host(linked_host, [plan], env=hc.CLEARED | {"HOST_STARTS_PYTHON": "1"})
    assert run.returncode in (0, 3), (run.returncode, run.stdout[-2000:], run.stderr[-2000:])
    if run.returncode == 3:
        assert len(run.log) == 1 and "cannot import" in run.log[0], run.log
        assert "COSIM_FMU_PYTHON applies only" in run.log[0]  # not the wrong hint
    else:
        assert len(run.values()) == plan.steps


# ---- interrupts -------------------------------------------------------------------------
INTERRUPT = """
import json, signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a notebook or a shell
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

path = sys.argv[1]
md = read_model_description(path)
outputs = [v.valueReference for v in md.modelVariables
           if v.causality == "output" and v.type == "Real"]

def instance(name):
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    return slave

reference, victim = instance("reference"), instance("victim")
for k in range(4):
    reference.doStep(k * 0.5, 0.5)
    victim.doStep(k * 0.5, 0.5)
model = next(m for n, m in sys.modules.items() if n.endswith(".tether.model"))
original = model.TetherModel._advance

def interrupted(self, t_end):
    self.y[:] += 1.0  # half-stepped state
    raise KeyboardInterrupt

model.TetherModel._advance = interrupted
before = victim.getReal(outputs)
raised = None
try:
    victim.doStep(2.0, 0.5)
    x = [0] * 3  # the interrupt is pending until Python runs again
except BaseException as error:
    raised = type(error).__name__
model.TetherModel._advance = original
after = victim.getReal(outputs)
reference.doStep(2.0, 0.5)
victim.doStep(2.0, 0.5)
print(json.dumps({"raised": raised, "unchanged": before == after,
                  "same_as_reference": victim.getReal(outputs) == reference.getReal(outputs)}))
"""


def test_an_interrupt_reaches_the_host_and_leaves_the_instance_as_it_was():
    result = last_json(run_python(INTERRUPT.replace("sys.argv[1]", repr(str(fmu_path(
        "TetherSpacecraft"))))))
    assert result == {"raised": "KeyboardInterrupt", "unchanged": True,
                      "same_as_reference": True}


# ---- the small refusals (item 7) --------------------------------------------------------
OPEN = """
import json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
path, folder, guid = sys.argv[1], sys.argv[2] or None, sys.argv[3] or None
md = read_model_description(path)
messages = []

@fmi2CallbackLoggerTYPE
def logger(env, instance, status, category, message):
    messages.append(message.decode())

callbacks = fmi2CallbackFunctions()
callbacks.logger = logger
slave = FMU2Slave(guid=guid or md.guid, unzipDirectory=folder or extract(path),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="open")
try:
    slave.instantiate(callbacks=callbacks)
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.doStep(0.0, 0.02)
    ran = True
except Exception:
    ran = False
print(json.dumps({"ran": ran, "messages": messages}))
"""


def open_fmu(name: str, folder: Path | None = None, guid: str | None = None) -> dict:
    script = OPEN.replace("sys.argv[1], sys.argv[2] or None, sys.argv[3] or None",
                          f"{str(fmu_path(name))!r}, {str(folder) if folder else None!r}, "
                          f"{guid!r}")
    return last_json(run_python(script))


def test_a_wrong_guid_is_refused():
    result = open_fmu("BoomMode", guid="{00000000-0000-0000-0000-000000000000}")
    assert not result["ran"]
    assert len(result["messages"]) == 1 and "is not this FMU's" in result["messages"][0]


def test_a_freed_state_handle_is_never_valid_again():
    with Instance("BoomMode", "handles") as inst:
        inst.setup()
        handles = []
        for _ in range(50):
            state = inst.slave.getFMUstate()
            handles.append(state.value)
            inst.slave.freeFMUstate(state)
        assert len(set(handles)) == len(handles)  # malloc reuses addresses; tokens no
        live = inst.slave.getFMUstate()
        with pytest.raises(FMICallException):
            inst.slave.setFMUstate(type(live)(handles[0]))
        inst.slave.setFMUstate(live)
        inst.slave.freeFMUstate(live)


RESET_FAILS = """
import sys
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
path = sys.argv[1]
md = read_model_description(path)
slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="r")
slave.instantiate()
slave.setupExperiment(startTime=0.0)
slave.enterInitializationMode()
slave.exitInitializationMode()
slave.doStep(0.0, 0.02)
state = slave.getFMUstate()
cls = next(c for n, m in list(sys.modules.items()) if n.startswith("boom_mode_")
           for c in vars(m).values() if isinstance(c, type) and c.__module__ == n
           and "_cosim_protocol" in dir(c))
def broken(self, **kwargs):
    raise RuntimeError("cannot build")
cls.__init__ = broken
try:
    slave.reset()
except FMICallException:
    print("reset refused")
slave.setFMUstate(state)
slave.doStep(0.02, 0.02)
print("stepped on")
"""


def test_set_fmu_state_after_a_failed_reset():
    run = run_python(RESET_FAILS.replace("sys.argv[1]", repr(str(fmu_path("BoomMode")))))
    assert run.returncode == 0, (run.returncode, run.stderr[-2000:])
    said = run.stdout.splitlines()  # FMPy's own logger prints the refusal's reason too
    assert "reset refused" in said and said[-1] == "stepped on", run.stdout


REENTRANT_LOGGER = """
import json, math, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
path = sys.argv[1]
md = read_model_description(path)
inputs = [v.valueReference for v in md.modelVariables if v.causality == "input"]
outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"
           and v.type == "Real"]
slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="re")
messages = []

@fmi2CallbackLoggerTYPE
def logger(env, instance, status, category, message):
    messages.append(message.decode())
    slave.getReal(outputs)  # the host reads the instance from inside its logger

callbacks = fmi2CallbackFunctions()
callbacks.logger = logger
slave.instantiate(callbacks=callbacks)
slave.setupExperiment(startTime=0.0)
slave.enterInitializationMode()
slave.exitInitializationMode()
try:
    slave.setReal(inputs[:1], [math.nan])
except Exception:
    pass
slave.doStep(0.0, 0.02)
print(json.dumps(messages))
"""


def test_a_logger_that_calls_back_gets_each_message_once():
    messages = last_json(run_python(REENTRANT_LOGGER.replace("sys.argv[1]", repr(str(
        fmu_path("BoomMode"))))))
    assert len(messages) == 1 and "is not finite" in messages[0], messages


def test_a_folder_named_with_a_percent_escape(tmp_path):
    """FMPy escapes "%" in the URI as "%25": decoded once it is the folder, decoded twice
    (as the bridge did) it named "odd" + "A" + "name"."""
    folder = tmp_path / "odd%41name"
    with zipfile.ZipFile(fmu_path("BoomMode")) as archive:
        archive.extractall(folder)
    result = open_fmu("BoomMode", folder=folder)
    assert result["ran"], result["messages"]


def test_a_getter_that_gives_no_number_is_an_error():
    """The step path reads outputs right after the step: a getter that gives a string there
    was served as -1.0 with fmi2OK."""
    import gc

    with Instance("BoomMode", "nan") as inst:
        inst.setup()
        vr = next(v.valueReference for v in inst.outputs if v.name == "tip_rotation")
        assert inst.call("doStep", 0.0, 0.02) == OK
        assert inst.call("getReal", [vr]) == OK  # wanted from now on: read with each step
        slave = next(o for o in gc.get_objects() if type(o).__name__ == "BoomMode"
                     and getattr(o, "instance_name", None) == "nan")
        core_class = type(slave.core)
        read = core_class.tip_rotation
        core_class.tip_rotation = property(lambda self: "not a number")
        try:
            assert inst.call("doStep", 0.02, 0.02) == OK
            assert inst.call("getReal", [vr]) == ERROR
        finally:
            core_class.tip_rotation = read


def test_loads_in_one_process_leave_no_sys_path_entries():
    script = f"""
    import json, sys
    from fmpy import simulate_fmu
    before = len(sys.path)
    for _ in range(3):
        simulate_fmu({str(fmu_path("BoomMode"))!r}, stop_time=0.1, output_interval=0.02)
    print(json.dumps(len(sys.path) - before))
    """
    assert last_json(run_python(script)) == 0


def test_the_slave_module_has_no_side_channel():
    text = (ROOT / "src" / "cosim" / "fmi" / "slave.py").read_text()
    assert "ctypes" not in text and "pickle" not in text
    layer = "".join(path.read_text() for path in (ROOT / "src" / "cosim" / "fmi").glob("*.c"))
    assert "flag_error" not in layer


def test_the_shim_loads_its_bridge_from_the_fmu_not_from_its_own_path():
    layer = "".join(path.read_text() for path in (ROOT / "src" / "cosim" / "fmi").glob("*.c"))
    assert "dladdr" not in layer
