"""The master on FMI 3.0 instances (issue 19): the scenarios on the FMI 3 twins
(build/fmus/fmi3/NAME.fmu), alone and mixed with FMI 2.0 ones, give today's FMI 2 runs bit
for bit (every recorded column), in the C executor and in the Python loop; `cosim pack`,
`info` and `validate` take them; an FMI 3 doStep error is handled as an FMI 2 one; and
early return (fmi3DoStep's earlyReturn, lastSuccessfulTime) cuts the step for every
instance, as an announced event does.

The tether and the APE declare mightReturnEarlyFromDoStep, and announce their events
(next_event_time), which the master lands on: by default it does not ask them for early
return, and the C executor runs them. Asked for (early_return=True), the master runs its
Python loop from saved states; it still lands on the announced events first, so none
returns early, and the numbers are the FMI 2 run's. With the tether's announcement hidden
from the master it does return early at its events, and the master cuts the steps there:
the same communication points and numbers again. A fake (the boom's fmi3DoStep wrapped
to return early at a chosen instant) checks the cut for every instance against a step cut
by hand.

Event Mode (eventModeUsed) is on by default for the FMUs declaring hasEventMode (the tether,
the APE): the master settles each event a step reports (fmi3EnterEventMode,
fmi3UpdateDiscreteStates, fmi3EnterStepMode), once per event, and the numbers stay the FMI
2 run's to the bit; with eventMode off too. Early return forced on (`always`) with Event
Mode: the tether's joins and insertions, from the length law, are communication points,
each settled in Event Mode, and the run is the FMI 2 run's. An FMU asking to terminate in
Event Mode ends the run cleanly, in C and in Python alike."""

from __future__ import annotations

import copy
import ctypes
import shutil
import subprocess
import sys
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import FMU_DIR, ROOT, fmu_path
from fmpy.fmi1 import FMICallException
from test_mission import law_events_until

from cosim.master import instance as instance_module
from cosim.master.instance import ERROR, FmuCallError, FmuInstance
from cosim.master.master import Master, MasterSettings, RunFailedError
from cosim.master.system import System
from cosim.scenarios import runner
from cosim.tether import TetherParameters

FMI3 = "fmi3"
FROM_249_M = {"tether": {"initial_length": 249.0}}
# the mission's and the deployment's tether (their tether.ssv: alpha 0.7), from 249 m
LAW = TetherParameters(alpha=0.7, initial_length=249.0)


@pytest.fixture(scope="module")
def scenarios(tmp_path_factory) -> Path:
    """orchestration/ copied, its ../build/fmus the FMUs in use, and the FMI 3 variants:
    NAME3.ssd every component on its FMI 3 twin, mission_mixed.ssd the tether only."""
    fmu_path("TetherSpacecraft")
    if not (FMU_DIR / FMI3 / "TetherSpacecraft.fmu").is_file():
        pytest.fail(f"{FMU_DIR / FMI3} is missing the FMI 3 twins: run `make fmus`")
    root = tmp_path_factory.mktemp("fmi3-scenarios")
    shutil.copytree(ROOT / "orchestration", root / "orchestration")
    (root / "build").mkdir()
    (root / "build" / "fmus").symlink_to(FMU_DIR.resolve())
    where = root / "orchestration"
    for name in ("pointing", "deployment", "mission"):
        text = (where / f"{name}.ssd").read_text()
        assert text.count('source="../build/fmus/') >= 1
        (where / f"{name}3.ssd").write_text(
            text.replace('source="../build/fmus/', f'source="../build/fmus/{FMI3}/'))
    text = (where / "mission.ssd").read_text()
    (where / "mission_mixed.ssd").write_text(text.replace(
        'source="../build/fmus/TetherSpacecraft.fmu"',
        f'source="../build/fmus/{FMI3}/TetherSpacecraft.fmu"'))
    return where


def same_bits(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for name in a:
        assert a[name].dtype == b[name].dtype and a[name].tobytes() == b[name].tobytes(), name


def versions(ssd: Path) -> dict[str, str]:
    scenario = runner.read_ssd(ssd)
    return {name: instance_module.model_description(str(c.source)).fmiVersion
            for name, c in scenario.components.items()}


# ---- the scenarios on FMI 3 FMUs: bit-identical ------------------------------------------
@pytest.mark.parametrize("name, stop, overrides", [
    ("pointing", 20.0, {}),
    # the first insertion (250.1 m) comes 6.5 s in
    ("deployment", 60.0, {"tether": {"initial_length": 249.0}}),
])
def test_a_scenario_on_fmi3_fmus_gives_its_fmi2_run_bit_for_bit(scenarios, name, stop,
                                                                 overrides):
    assert set(versions(scenarios / f"{name}3.ssd").values()) == {"3.0"}
    assert set(versions(scenarios / f"{name}.ssd").values()) == {"2.0"}
    two, meta2 = runner.run(scenarios / f"{name}.ssd", stop, overrides)
    three, meta3 = runner.run(scenarios / f"{name}3.ssd", stop, overrides)
    # the tether and the APE announce their events: the master lands on them, and does
    # not ask for early return; the C executor calls the fmi3 functions
    assert meta2["executor"] == meta3["executor"] == "C" and "early_returns" not in meta3
    assert len(two["time"]) > 10
    same_bits(two, three)
    assert meta3.get("events_landed") == meta2.get("events_landed")
    # Event Mode, by default, once per event: each APE step ends on its next sample; the
    # tether's events are the length law's
    scenario = runner.read_ssd(scenarios / f"{name}3.ssd")
    expected = ({"ape": round(stop / scenario.step_of("ape"))} if name == "pointing" else
                {"tether": len(law_events_until(LAW, stop))})
    assert min(expected.values()) > 0
    assert meta3["event_mode_entered"] == expected and "event_mode_entered" not in meta2
    off, meta_off = runner.run(replace(scenario, event_mode="off"), stop, overrides)
    assert "event_mode_entered" not in meta_off and meta_off["event_mode"] == "off"
    same_bits(two, off)
    # early return allowed all the same: the Python loop from saved states; the master
    # lands on the announced events first, so none returns early
    scenario, system, master, stop = runner.prepare(scenarios / f"{name}3.ssd", stop,
                                                    overrides, early_return=True)
    try:
        assert master.executor is None and master.early
        ready, meta = master.run(stop, scenario.outputs, scenario.output_interval)
    finally:
        system.free()
    assert meta["early_returns"] == []
    same_bits(two, ready)
    if name == "deployment":
        assert two["tether.n_particles"][-1] > two["tether.n_particles"][0]  # inserted


def test_the_python_loop_and_the_c_executor_agree_on_fmi3_instances(scenarios):
    """Master._micro_steps calls the fmi3 functions through ctypes, executor.c directly:
    the same numbers."""
    runs = {}
    for native in (True, False):
        scenario, system, master, stop = runner.prepare(scenarios / "pointing3.ssd", 4.0)
        try:
            master = Master(system, replace(master.settings, native=native))
            assert (master.executor is not None) == native
            runs[native], _ = master.run(stop, scenario.outputs, scenario.output_interval)
        finally:
            system.free()
    same_bits(runs[True], runs[False])


@pytest.mark.parametrize("settings, stop", [
    ({"step_control": "indicator", "substeps": {}}, 1.0),
    ({"step_control": "richardson", "substeps": {}}, 0.1),  # FMI 3 states: rollback
    ({"iterative": True}, 1.0),  # FMI 3 states: each pass from the step's start
])
def test_step_control_and_iterative_coupling_on_fmi3_give_the_fmi2_numbers(scenarios,
                                                                           settings, stop):
    runs = {}
    for name in ("pointing", "pointing3"):
        scenario = runner.read_ssd(scenarios / f"{name}.ssd")
        if "step_control" in settings:  # instantiated as runner does for it: no early return
            scenario = replace(scenario, step_control=settings["step_control"])
        scenario, system, master, stop = runner.prepare(scenario, stop)
        try:
            master = Master(system, replace(master.settings, **settings))
            interval = None if "step_control" in settings else scenario.output_interval
            runs[name], meta = master.run(stop, scenario.outputs, interval)
        finally:
            system.free()
    assert len(runs["pointing"]["time"]) > 5
    same_bits(runs["pointing"], runs["pointing3"])
    # the APE in Event Mode at its samples, each pass that reaches one counted: once per
    # sample (the indicator), once per pass (iteration: each pass steps it again from the
    # macro step's start), at least once per sample and at most once per doStep (step
    # doubling: the full step and the halves that reach a sample, the rejected ones too)
    samples, entered = round(stop / scenario.step_of("ape")), meta["event_mode_entered"]["ape"]
    if settings.get("iterative"):
        assert entered == meta["iterations"] > samples
    elif settings["step_control"] == "indicator":
        assert entered == samples
    else:
        assert samples < entered <= master.calls["ape"]["doStep"]


def test_the_mission_mixed_tether_fmi3_rest_fmi2_is_bit_identical(scenarios):
    """Over its first insertion (the tether starting at 249 m: the insertion 6.5 s in,
    an announced event the master cuts the step at) and 4 s beyond."""
    mixed = versions(scenarios / "mission_mixed.ssd")
    assert mixed.pop("tether") == "3.0" and set(mixed.values()) == {"2.0"}
    overrides = FROM_249_M
    two, meta2 = runner.run(scenarios / "mission.ssd", 10.0, overrides)
    three, meta3 = runner.run(scenarios / "mission_mixed.ssd", 10.0, overrides)
    assert meta3["executor"] == "C" and "early_returns" not in meta3
    assert meta3["event_mode_entered"] == {"tether": 2}
    inserted = two["time"][np.argmax(two["tether.n_particles"] > 1)]
    assert 5.0 < inserted < 8.0
    off_grid = [t for t in meta2["events_landed"] if abs(t / 0.02 - round(t / 0.02)) > 1e-6]
    assert len(off_grid) == 2  # the tether's two events in the window
    assert meta3["events_landed"] == meta2["events_landed"]
    same_bits(two, three)
    # early return allowed, the tether's announcement hidden from the master: it returns
    # early at its events
    scenario, system, master, stop = runner.prepare(scenarios / "mission_mixed.ssd", 10.0,
                                                    overrides, early_return=True)
    try:
        del system.instances["tether"].variables["next_event_time"]
        early, meta = master.run(stop, scenario.outputs, scenario.output_interval)
    finally:
        system.free()
    assert meta["events_landed"] == []  # nothing announced to the master
    assert meta["early_returns"] == pytest.approx(off_grid, rel=1e-12, abs=0)
    same_bits(two, early)



def test_the_mission_on_fmi3_twins_only_is_bit_identical(scenarios):
    """The third scenario with every component on its FMI 3 twin (all 11 instances, the
    APEs' samples and the tether's insertion among them), over the same window."""
    assert set(versions(scenarios / "mission3.ssd").values()) == {"3.0"}
    overrides = {"tether": {"initial_length": 249.0}}
    two, meta2 = runner.run(scenarios / "mission.ssd", 10.0, overrides)
    three, meta3 = runner.run(scenarios / "mission3.ssd", 10.0, overrides)
    assert meta2["executor"] == meta3["executor"] == "C" and "early_returns" not in meta3
    assert two["tether.n_particles"][-1] > two["tether.n_particles"][0]  # inserted
    assert meta3["events_landed"] == meta2["events_landed"]
    same_bits(two, three)


@pytest.mark.parametrize("announced", [True, False])
def test_the_mixed_mission_with_early_return_always_and_event_mode(scenarios, announced):
    """`earlyReturn="always"` (as `cosim run --early-return always` sets it) and Event
    Mode, the tether FMI 3: its length law's events in the window (the join at 5.878 s,
    the insertion at 6.465 s, computed from the law, not from the master) are
    communication points to 1e-12 relative, Event Mode is entered once at each (and
    fmi3UpdateDiscreteStates names the law's next event), and every column is the FMI 2
    run's, byte for byte. announced: the master sees the tether's next_event_time and
    lands on it (no early return); hidden, the tether returns early there."""
    events = law_events_until(LAW, 10.0)
    assert len(events) == 2 and 5.8 < events[0] < events[1] < 6.5
    later = law_events_until(LAW, 1e5)[2]  # the event after the window's (the next join)
    two, _ = runner.run(scenarios / "mission.ssd", 10.0, FROM_249_M)
    scenario = replace(runner.read_ssd(scenarios / "mission_mixed.ssd"),
                       early_return="always")
    scenario, system, master, stop = runner.prepare(scenario, 10.0, FROM_249_M)
    tether = system.instances["tether"]
    steps, settled = [], []
    try:
        assert tether.returns_early and tether.uses_event_mode and master.executor is None
        if not announced:
            del tether.variables["next_event_time"]
            master = Master(system, master.settings)  # its event getters without it
        calls, real_step, real_event = tether.calls, tether.calls._do_step, None
        real_event = calls.handle_event

        def do_step(component, t, h, *rest):
            steps.append((t, h))
            return real_step(component, t, h, *rest)

        def handle_event(time):
            real_event(time)
            settled.append((time, calls.next_event))
        calls._do_step, calls.handle_event = do_step, handle_event
        columns, meta = master.run(stop, scenario.outputs, scenario.output_interval)
    finally:
        system.free()
    assert meta["event_mode_entered"] == {"tether": 2}
    assert [time for time, _ in settled] == pytest.approx(events, rel=1e-12, abs=0)
    assert [after for _, after in settled] == pytest.approx([events[1], later], rel=1e-12)
    starts = np.array([t for t, _ in steps])
    ends = np.array([t + h for t, h in steps])
    for e in events:  # a step ends there and the next starts there
        assert np.min(np.abs(ends - e)) <= 1e-12 * e and np.min(np.abs(starts - e)) <= 1e-12 * e
    if announced:
        assert meta["early_returns"] == [] and len(meta["events_landed"]) > 2
    else:
        assert meta["early_returns"] == pytest.approx(events, rel=1e-12, abs=0)
        assert meta["events_landed"] == []
    same_bits(two, columns)


# ---- pack, info, validate -----------------------------------------------------------------
def cosim(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_a_pack_of_fmi3_and_mixed_scenarios_runs_as_the_scenario(scenarios, tmp_path):
    for name in ("pointing3", "mission_mixed"):
        archive = tmp_path / f"{name}.ssp"
        packed = cosim("pack", str(scenarios / f"{name}.ssd"), "--output", str(archive))
        assert packed.returncode == 0, packed.stderr
        unpacked = tmp_path / name
        with zipfile.ZipFile(archive) as files:
            files.extractall(unpacked)
        ssd = unpacked / "SystemStructure.ssd"
        expected = versions(scenarios / f"{name}.ssd")
        assert versions(ssd) == expected
        stop = 1.0 if name == "mission_mixed" else 2.0
        same_bits(runner.run(scenarios / f"{name}.ssd", stop)[0], runner.run(ssd, stop)[0])
    # the packed FMI 3 FMU, as `cosim info` and `validate` see it; the unpacked scenario
    fmu = next((tmp_path / "pointing3" / "resources").glob("BoomMode*.fmu"))
    info = cosim("info", str(fmu))
    assert info.returncode == 0 and "(FMI 3.0," in info.stdout.splitlines()[0], info.stderr
    valid = cosim("validate", str(fmu), str(tmp_path / "pointing3" / "SystemStructure.ssd"))
    assert valid.returncode == 0, (valid.stdout, valid.stderr)
    lines = valid.stdout.strip().splitlines()
    assert lines[0].split() == [fmu.name, "valid"]
    assert lines[1].startswith("SystemStructure.ssd") and " valid (SSP 1.0" in lines[1], lines


def with_run_attributes(scenarios: Path, name: str, attributes: str, label: str) -> Path:
    """NAME.ssd with `attributes` added to its cosim:Run, as NAME_LABEL.ssd."""
    text = (scenarios / f"{name}.ssd").read_text()
    assert text.count('<cosim:Run algorithm="jacobi"') == 1
    out = scenarios / f"{name}_{label}.ssd"
    out.write_text(text.replace('<cosim:Run algorithm="jacobi"',
                                f'<cosim:Run {attributes} algorithm="jacobi"'))
    return out


def test_early_return_and_event_mode_from_the_scenario_and_the_command_line(scenarios,
                                                                            tmp_path):
    """earlyReturn and eventMode in the scenario's cosim:Run, `cosim run --early-return`
    and `--event-mode` over them: they reach the instances (the APE returns early when
    allowed, or is settled in Event Mode), the CSV's metadata says which, and the
    numbers do not change; a bad value, or early return always under step control, is
    one line and exit status 2."""
    from cosim import results

    ssd = with_run_attributes(scenarios, "pointing3", 'earlyReturn="always"', "always")
    out = {}
    for label, extra in (("scenario", []),
                         ("overridden", ["--early-return", "never", "--event-mode", "off"])):
        run = cosim("run", str(ssd), "--stop-time", "0.5", "--output",
                    str(tmp_path / label), *extra)
        assert run.returncode == 0, run.stderr
        csv = next(line for line in run.stdout.splitlines() if line.startswith("results: "))
        out[label] = results.read_csv(Path(csv.removeprefix("results: ")))
    (asked, meta_asked), (plain, meta_plain) = out["scenario"], out["overridden"]
    assert (meta_asked["early_return"], meta_asked["event_mode"]) == ("always", "on")
    assert meta_asked["executor"] == "Python" and meta_asked["early_returns"] == []
    assert meta_asked["event_mode_entered"] == {"ape": 25}  # 0.5 s of 0.02 s samples
    assert (meta_plain["early_return"], meta_plain["event_mode"]) == ("never", "off")
    assert meta_plain["executor"] == "C" and "early_returns" not in meta_plain
    assert "event_mode_entered" not in meta_plain
    assert list(asked) == list(plain) and len(plain["time"]) == 26
    for name in plain:
        assert np.array_equal(asked[name], plain[name]), name
    bad = with_run_attributes(scenarios, "pointing3", 'earlyReturn="sometimes"', "bad")
    for args, says in (
            ([str(bad)], f"cosim: {bad.name}: earlyReturn 'sometimes' is not one of auto, "
                         "always, never"),
            ([str(ssd), "--event-mode", "maybe"], "invalid choice: 'maybe'"),
            ([str(ssd), "--step-control", "indicator"],
             "ape may return early from fmi3DoStep, which step control 'indicator' does "
             "not take")):
        run = cosim("run", *args, "--stop-time", "0.1", "--output", str(tmp_path / "bad"))
        assert run.returncode == 2 and says in run.stderr, run.stderr
        assert len(run.stderr.strip().splitlines()) == 1, run.stderr


# ---- errors as FMI 2's ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def crashers(crasher_fmu, tmp_path_factory) -> dict[int, Path]:
    from cosim.fmi.build import build_fmi3

    return {2: crasher_fmu, 3: build_fmi3(crasher_fmu, tmp_path_factory.mktemp("crasher3"))}


def failing_run(fmu: Path, terminated: list[str]):
    """The crasher with value = fail_value: its doStep fails from 0.5 s on."""
    inst = FmuInstance(fmu, "crasher")
    original = inst.slave.terminate
    inst.slave.terminate = lambda: (terminated.append(inst.version), original())[1]
    system = System({"crasher": inst}, [])
    try:
        master = Master(system, MasterSettings(macro_step=0.1))
        system.initialize({"crasher": {"value": -2.0}}, 0.0, 1.0)
        with pytest.raises(RunFailedError) as failed:
            master.run(1.0, [("crasher", "y")])
        return failed.value, inst.status, master.executor is not None
    finally:
        system.free()


def test_an_fmi3_dostep_error_is_handled_as_an_fmi2_one(crashers):
    out, terminated = {}, []
    for version, fmu in crashers.items():
        assert instance_module.model_description(str(fmu)).fmiVersion == f"{version}.0"
        out[version] = failing_run(fmu, terminated)
    (two, status2, c2), (three, status3, c3) = out[2], out[3]
    assert c2 and c3  # both failed inside the C executor
    assert status2 == status3 == ERROR
    assert terminated == []  # no terminate after an Error status
    assert isinstance(three.error, FmuCallError) and three.error.instance == "crasher"
    assert three.error.function == "fmi3DoStep" and two.error.function == "fmi2DoStep"
    # the FMU's one line, naming its standard's call (test_fmi_messages.py)
    assert str(three) == str(two).replace("doStep", "fmi3DoStep") and "\n" not in str(three)
    assert three.metadata["failed"] == two.metadata["failed"] | {
        "message": two.metadata["failed"]["message"].replace("doStep", "fmi3DoStep")}
    assert three.metadata["failed"]["time"] == pytest.approx(0.5)
    same_bits(two.columns, three.columns)


def test_an_fmi3_instance_refuses_like_its_fmi2_twin():
    for path, call in ((fmu_path("BoomMode"), "doStep"),
                       (FMU_DIR / FMI3 / "BoomMode.fmu", "fmi3DoStep")):
        with FmuInstance(path, "boom") as inst:
            inst.initialize()
            with pytest.raises(FmuCallError) as wrong_time:
                inst.step(0.5, 0.01)
            assert str(wrong_time.value) == (f"boom: {call} at t = 0.5 s, but the current "
                                             "communication point is 0.0 s")
            assert inst.status == ERROR


# ---- early return ---------------------------------------------------------------------------
def test_earlyreturnallowed_is_given_where_declared_and_needed(
        scenarios, monkeypatch):
    given: dict[str, bool] = {}
    event_mode: dict[str, bool] = {}
    real_instantiate = instance_module.FMU3SlaveWithStatus.instantiate_with

    def spy(self, environment, logging_on, early_return, event_mode_used):
        given[self.instanceName] = early_return
        event_mode[self.instanceName] = event_mode_used
        real_instantiate(self, environment, logging_on, early_return, event_mode_used)
    monkeypatch.setattr(instance_module.FMU3SlaveWithStatus, "instantiate_with", spy)
    scenario = runner.read_ssd(scenarios / "pointing3.ssd")
    for step_control, early_return, expected in (
            ("none", None, set()),  # the APE announces its samples: not needed
            ("none", True, {"ape"}),
            ("indicator", None, set()),  # step control cannot take it
            ("indicator", True, {"ape"})):  # asked for: Master refuses the pair
        given.clear()
        system = runner.build_system(replace(scenario, step_control=step_control),
                                     early_return=early_return)
        try:
            declared = {n for n, i in system.instances.items()
                        if i.description.coSimulation.mightReturnEarlyFromDoStep}
            assert declared == {"ape"}
            assert {n for n, flag in given.items() if flag} == expected
            assert {n for n, i in system.instances.items() if i.returns_early} == expected
            # eventModeUsed: to those declaring hasEventMode, whatever the early return
            assert {n for n, flag in event_mode.items() if flag} == {"ape"}
        finally:
            system.free()


def returning_early_at(inst: FmuInstance, instant: float) -> list[tuple[float, float]]:
    """Wrap inst's fmi3DoStep: a step holding `instant` steps the FMU only to it and says
    so (earlyReturn, lastSuccessfulTime), as an FMU with an event there would. Returns the
    list of the steps it was asked for (t, h)."""
    calls = inst.calls
    real, asked = calls._do_step, []

    def do_step(component, t, h, no_set_prior, event, terminate, early, last):
        asked.append((t, h))
        if t < instant < t + h:
            status = real(component, t, instant - t, no_set_prior, event, terminate, early,
                          last)
            ctypes.cast(early, ctypes.POINTER(ctypes.c_bool)).contents.value = True
            ctypes.cast(last, ctypes.POINTER(ctypes.c_double)).contents.value = instant
            return status
        return real(component, t, h, no_set_prior, event, terminate, early, last)

    calls._do_step = do_step
    calls.returns_early = True  # as if instantiated with earlyReturnAllowed
    return asked


def prepared(scenarios: Path, name: str, stop: float):
    """The scenario's system, initialised, and its master's settings."""
    scenario, system, master, stop = runner.prepare(scenarios / f"{name}.ssd", stop)
    return scenario, system, master.settings, stop


def test_an_early_return_cuts_the_step_for_every_instance_as_an_event_would(scenarios):
    """The pointing loop on FMI 3 twins, the boom returning early at 1.234 s (inside the
    step 1.22..1.24 s): every instance is rolled back and steps to 1.234 s, then on; the
    run equals the FMI 2 run whose step is cut there by hand, bit for bit."""
    instant, stop = 1.234, 2.0
    scenario, system, settings, stop = prepared(scenarios, "pointing", stop)
    try:  # the reference: FMI 2, the step holding the instant cut there
        reference = Master(system, settings)
        whole = reference.advance_fixed

        def cut(t: float, H: float) -> None:
            if t < instant < t + H:
                end = t + H
                whole(t, instant - t)
                t += instant - t
                whole(t, end - t)
            else:
                whole(t, H)
        reference.advance_fixed = cut
        expected, _ = reference.run(stop, scenario.outputs, scenario.output_interval)
    finally:
        system.free()
    scenario, system, settings, stop = prepared(scenarios, "pointing3", stop)
    try:
        asked = returning_early_at(system.instances["boom"], instant)
        with pytest.raises(ValueError, match="boom may return early from fmi3DoStep, which "
                                             "step control 'indicator' does not take"):
            Master(system, replace(settings, step_control="indicator", substeps={}))
        master = Master(system, settings)
        assert master.executor is None and not master.no_set_prior
        columns, metadata = master.run(stop, scenario.outputs, scenario.output_interval)
    finally:
        system.free()
    assert len(metadata["early_returns"]) == 1
    assert metadata["early_returns"][0] == pytest.approx(instant, rel=1e-12, abs=0)
    # every instance was rolled back once, from the step's start
    assert {n: c["setFMUstate"] for n, c in master.calls.items()} == dict.fromkeys(
        master.calls, 1)
    early = asked.index(next(a for a in asked if a[0] < instant < a[0] + a[1]))
    t = asked[early][0]
    assert t == pytest.approx(1.22, abs=1e-12)
    assert asked[early + 1] == (t, instant - t)  # from the step's start again, to the instant
    assert asked[early + 2][0] == t + (instant - t)  # and the piece after starts there
    same_bits(expected, columns)


def test_an_early_return_without_progress_is_an_fmi_error_in_one_line(scenarios):
    scenario, system, settings, stop = prepared(scenarios, "pointing3", 0.1)
    try:
        calls = system.instances["ape"].calls
        real = calls._do_step

        def no_progress(component, t, h, no_set_prior, event, terminate, early, last):
            status = real(component, t, h, no_set_prior, event, terminate, early, last)
            ctypes.cast(early, ctypes.POINTER(ctypes.c_bool)).contents.value = True
            ctypes.cast(last, ctypes.POINTER(ctypes.c_double)).contents.value = t
            return status
        calls._do_step, calls.returns_early = no_progress, True
        master = Master(system, settings)
        with pytest.raises(Exception, match=r"fmi3DoStep \(returned early at 0.0 s, not "
                                            r"after the step's start 0.0 s\)") as error:
            master.run(stop, scenario.outputs, scenario.output_interval)
        assert "\n" not in str(error.value)
    finally:
        system.free()


def test_an_fmi3_fmu_refusing_to_instantiate_says_why_in_one_line(monkeypatch):
    """A wrong instantiationToken: fmi3InstantiateCoSimulation returns NULL and logs why
    (through the instance environment, FMI 3's only way to say whose message it is)."""
    path = (FMU_DIR / FMI3 / "BoomMode.fmu").resolve()
    description = copy.deepcopy(instance_module.model_description(str(path)))
    description.guid = "{00000000-0000-0000-0000-000000000000}"
    monkeypatch.setattr(instance_module, "model_description", lambda p: description)
    with pytest.raises(instance_module.InstantiationError) as refused:
        FmuInstance(path, "boom")
    text = str(refused.value)
    assert text.startswith("boom: BoomMode.fmu refused to instantiate: ") and "\n" not in text
    assert "token" in text.lower() or "guid" in text.lower(), text
    assert "fmi3InstantiateCoSimulation returned NULL" not in text  # the FMU's reason


# ---- Event Mode: a terminate asked --------------------------------------------------------
UPDATE = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, *[ctypes.POINTER(ctypes.c_bool)] * 5,
                          ctypes.POINTER(ctypes.c_double))


def terminating_at(inst: FmuInstance, nth: int, never_settled: bool = False):
    """Wrap inst's fmi3UpdateDiscreteStates (in FMPy's function table, which the Python
    loop calls through and the C executor takes its address from): its nth call from now
    says terminateSimulation, as an FMU ending the simulation at an event would (or,
    never_settled, every call says discreteStatesNeedUpdate). Returns the wrapper (keep
    it alive)."""
    table = inst.slave._functions
    real, count = table["fmi3UpdateDiscreteStates"], [0]

    def update(component, again, terminate, nominals, values, defined, next_time):
        status = real(component, again, terminate, nominals, values, defined, next_time)
        count[0] += 1
        if count[0] == nth:
            terminate[0] = True
        if never_settled:
            again[0] = True
        return status
    table["fmi3UpdateDiscreteStates"] = wrapper = UPDATE(update)
    return wrapper


def test_an_fmu_asking_to_terminate_in_event_mode_ends_the_run_cleanly(scenarios):
    """The pointing loop on FMI 3 twins, the APE's 10th event (its sample at 10 T_s = 0.2
    s) answering terminateSimulation: the run ends there, in C and in Python alike, with
    what was recorded before it (the uninterrupted run's rows, byte for byte) and one
    line saying who asked, when and in which call; the APE is terminated from Event Mode
    without an error."""
    stop, runs = 1.0, {}
    for native in (None, True, False):  # None: the run without a terminate
        scenario, system, settings, stop = prepared(scenarios, "pointing3", stop)
        try:
            ape = system.instances["ape"]
            keep = terminating_at(ape, 10) if native is not None else None
            master = Master(system, replace(settings, native=native is not False))
            assert (master.executor is not None) == (native is not False)
            runs[native] = master.run(stop, scenario.outputs, scenario.output_interval)
        finally:
            system.free()
        assert ape.status < ERROR and not ape.errors(), ape.errors()
        del keep
    full, meta_full = runs[None]
    assert "terminated" not in meta_full and meta_full["event_mode_entered"]["ape"] == 50
    T = scenario.step_of("ape")
    for native in (True, False):
        columns, meta = runs[native]
        assert meta["terminated"] == {
            "time": pytest.approx(10 * T, rel=1e-12, abs=0), "instance": "ape",
            "message": f"ape asked to terminate the simulation at t = "
                       f"{meta['terminated']['time']!r} s (fmi3UpdateDiscreteStates "
                       "returned terminateSimulation)"}
        assert meta["event_mode_entered"]["ape"] == 10
        n = len(columns["time"])
        assert 1 < n < len(full["time"]) and columns["time"][-1] < 10 * T
        same_bits(columns, {k: v[:n] for k, v in full.items()})
    assert runs[True][1]["terminated"] == runs[False][1]["terminated"]
    same_bits(runs[True][0], runs[False][0])


def ape_terminating_at(monkeypatch, call: int) -> list:
    """Every system the runner builds gets its APE answering terminateSimulation at its
    `call`-th fmi3UpdateDiscreteStates (the patched builder keeps the wrappers alive)."""
    build, kept = runner.build_system, []

    def building(*args, **kwargs):
        system = build(*args, **kwargs)
        kept.append(terminating_at(system.instances["ape"], call))
        return system
    monkeypatch.setattr(runner, "build_system", building)
    return kept


def test_a_terminate_asked_as_initialisation_ends_is_a_set_up_error(scenarios, monkeypatch):
    """With eventModeUsed, fmi3ExitInitializationMode ends in Event Mode, which the master
    settles: an FMU asking to terminate there leaves nothing to run, one line."""
    from cosim.errors import ScenarioError

    ape_terminating_at(monkeypatch, 1)
    with pytest.raises(ScenarioError) as refused:
        runner.prepare(scenarios / "pointing3.ssd", 0.1)
    assert str(refused.value) == ("ape asked to terminate the simulation at t = 0.0 s "
                                  "(fmi3UpdateDiscreteStates returned terminateSimulation)")


def test_discrete_states_that_never_settle_are_an_fmi_error_in_one_line(scenarios):
    """fmi3UpdateDiscreteStates saying discreteStatesNeedUpdate at every call: after 100
    calls the master stops with fmi3Error, in C and in Python alike, the APE's state
    machine knowing it (no terminate after it)."""
    said = {}
    for native in (True, False):
        scenario, system, settings, stop = prepared(scenarios, "pointing3", 0.1)
        try:
            keep = terminating_at(system.instances["ape"], 0, never_settled=True)
            master = Master(system, replace(settings, native=native))
            with pytest.raises(FMICallException) as error:
                master.run(stop, scenario.outputs, scenario.output_interval)
            said[native] = str(error.value)
            assert system.instances["ape"].status == ERROR
        finally:
            system.free()
        del keep
    assert said[True] == said[False] and "\n" not in said[True]
    assert said[True].startswith("fmi3UpdateDiscreteStates (discrete states still changing "
                                 "after 100 calls)"), said


def test_cosim_run_says_an_fmu_ended_the_run_and_keeps_its_results(scenarios, tmp_path,
                                                                   monkeypatch, capsys):
    """`cosim run` (in process, the APE's 10th event answering terminateSimulation: the
    11th fmi3UpdateDiscreteStates, the first settling initialisation): exit status 0,
    the line after "simulated" names who ended it, the CSV holds the rows before it and
    the metadata's `terminated`."""
    from cosim import cli, results

    ape_terminating_at(monkeypatch, 11)
    status = cli.main(["run", str(scenarios / "pointing3.ssd"), "--stop-time", "1",
                       "--output", str(tmp_path)])
    out = capsys.readouterr().out
    assert status == 0, out
    csv = next(x for x in out.splitlines() if x.startswith("results: "))
    columns, metadata = results.read_csv(Path(csv.removeprefix("results: ")))
    when = metadata["terminated"]["time"]  # 0.18 + 0.02, lastSuccessfulTime
    assert when == pytest.approx(0.2, rel=1e-12) and metadata["terminated"]["instance"] == "ape"
    line = next(x for x in out.splitlines() if x.startswith("simulated "))
    assert line.endswith(f" - ended: ape asked to terminate the simulation at t = {when!r} s "
                         "(fmi3UpdateDiscreteStates returned terminateSimulation)"), line
    assert np.allclose(columns["time"], 0.02 * np.arange(10), rtol=0, atol=1e-12)
