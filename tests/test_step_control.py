"""Step control (docs/master.md): a step repeated from a restored state is bit-identical;
FMUs that cannot roll back are refused by name; at hmin the run ends; the step-doubling
estimate is the true local error within a factor of 3; tighter tolerances give smaller
errors; announced events are landed on exactly, in fixed-step and adaptive runs; a
fixed-period instance is stepped exactly once per sample; iterative coupling works."""

from __future__ import annotations

import math
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, fmu_path
from pythonfmu import FmuBuilder
from scipy.linalg import expm
from test_master import (  # noqa: F401 (the fixture)
    CONNECTIONS,
    K1,
    K2,
    K3,
    M1,
    M2,
    X1_0,
    X2_0,
    mass_fmu,
    monolithic,
    oscillator_run,
)

from cosim.fmi.build import FmuSpec, build
from cosim.master import Connection, FmuInstance, Master, MasterSettings, System

HERE = Path(__file__).parent


@pytest.fixture(scope="module")
def clock_fmu(tmp_path_factory) -> Path:
    return build("EventClock", tmp_path_factory.mktemp("fmus"),
                 spec=FmuSpec("event_clock.py", (), ()), script_dir=HERE / "fmus")


@pytest.fixture(scope="module")
def trivial_fmu(tmp_path_factory) -> Path:
    """pythonfmu's defaults: no canGetAndSetFMUstate."""
    return Path(FmuBuilder.build_FMU(ROOT / "benchmarks" / "fmus" / "trivial.py",
                                     dest=tmp_path_factory.mktemp("trivial")))


CLOCKS_SSD = """<?xml version='1.0' encoding='UTF-8'?>
<ssd:SystemStructureDescription xmlns:cosim="urn:cosim:run-settings"
  xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations"
  xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
  xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" name="clocks" version="1.0">
  <ssd:System name="clocks"><ssd:Elements>
    <ssd:Component name="a" source="{fmu}" /><ssd:Component name="b" source="{fmu}" />
  </ssd:Elements><ssd:Connections>
    <ssd:Connection startElement="a" startConnector="y" endElement="b" endConnector="u" />
    <ssd:Connection startElement="b" startConnector="y" endElement="a" endConnector="u" />
  </ssd:Connections></ssd:System>
  <ssd:DefaultExperiment startTime="0.0" stopTime="1.0"><ssd:Annotations>
    <ssc:Annotation type="com.opensimulationplatform"><osp:Algorithm>
      <osp:FixedStepAlgorithm baseStepSize="0.02" /></osp:Algorithm></ssc:Annotation>
    <ssc:Annotation type="org.cosim.run">
      <cosim:Run algorithm="jacobi" extrapolation="zoh" outputInterval="0.1" {run}>
        <cosim:Output variable="a.y" /><cosim:Output variable="b.crossed" /></cosim:Run>
    </ssc:Annotation>
  </ssd:Annotations></ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""


def clocks_scenario(folder, fmu, run: str = "") -> str:
    path = folder / "clocks.ssd"
    path.write_text(CLOCKS_SSD.format(fmu=fmu, run=run))
    return str(path)


def test_a_step_repeated_from_a_restored_state_is_bit_identical():
    """The tether FMU (its RK4 kernel and particle list) a few steps into a deployment:
    the same step from the same restored state, twice, gives the same bits."""
    inst = FmuInstance(fmu_path("TetherSpacecraft"), "tether")
    try:
        inst.initialize()
        reals = [v.name for v in inst.description.modelVariables
                 if v.causality == "output" and v.type == "Real"]
        t = 0.0
        for _ in range(20):
            inst.step(t, 0.5)
            t += 0.5
        state = inst.slave.getFMUstate()
        outcomes = []
        for _ in range(3):
            inst.slave.setFMUstate(state)
            inst.step(t, 0.37)
            inst.step(t + 0.37, 0.5)
            outcomes.append(np.array(inst.get(reals)))
        inst.slave.freeFMUstate(state)
        assert len(reals) > 3
        assert outcomes[0].tobytes() == outcomes[1].tobytes() == outcomes[2].tobytes()
    finally:
        inst.free()


def ring(fmu: Path, names=("a", "b")) -> System:
    instances = {n: FmuInstance(fmu, n) for n in names}
    connections = [Connection(n, "y", m, "u") for n, m in zip(names, names[1:] + names[:1],
                                                               strict=True)]
    system = System(instances, connections)
    system.initialize()
    return system


def test_fmus_that_cannot_roll_back_are_refused_by_name(trivial_fmu, clock_fmu):
    system = ring(trivial_fmu)
    try:
        with pytest.raises(ValueError) as refusal:
            Master(system, MasterSettings(0.01, step_control="richardson"))
        message = str(refusal.value)
        assert "\n" not in message
        assert "a (Trivial.fmu) cannot roll back" in message and "b (Trivial.fmu)" in message
        assert "canGetAndSetFMUstate" in message
        # without rollback, the indicator may control it
        Master(system, MasterSettings(0.01, step_control="indicator"))
        # the same FMU outside the adaptive part, at its own sample period, is accepted
        Master(system, MasterSettings(0.01, step_control="richardson",
                                      sample_periods={"a": 0.01, "b": 0.01}))
    finally:
        system.free()


def test_cosim_run_refuses_in_one_line_with_status_2(tmp_path, trivial_fmu):
    ssd = clocks_scenario(tmp_path, trivial_fmu)
    Path(ssd).write_text(Path(ssd).read_text().replace('<cosim:Output variable="b.crossed" />',
                                                       ""))
    run = subprocess.run([sys.executable, "-m", "cosim.cli", "run", ssd, "--step-control",
                          "richardson", "--output", str(tmp_path / "out")],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "a (Trivial.fmu) cannot roll back" in lines[0], run.stderr


def test_at_hmin_the_step_is_accepted_and_the_run_ends(mass_fmu):  # noqa: F811
    """A tolerance no step can meet: every step shrinks to hmin, is accepted there with
    one warning, and the run reaches its stop time."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        columns, meta = oscillator_run(mass_fmu, 0.2, macro_step=0.01, step_control="richardson",
                                       atol=1e-300, rtol=1e-300, hmin=0.005)
    control = meta["step_control"]
    assert meta["reached_time"] == 0.2 and columns["time"][-1] == 0.2
    assert control["accepted_at_hmin"] >= 30
    assert control["smallest_step"] == pytest.approx(0.005)
    assert sum("hmin" in str(w.message) for w in caught) == 1


V1, V2 = 0.3, -0.2  # m/s: a moving state, so the held inputs are wrong from the start


def exact_positions(h: float) -> np.ndarray:
    A = np.array([[0, 1, 0, 0], [-(K1 + K2) / M1, 0, K2 / M1, 0],
                  [0, 0, 0, 1], [K2 / M2, 0, -(K2 + K3) / M2, 0]])
    return (expm(A * h) @ np.array([X1_0, V1, X2_0, V2]))[[0, 2]]


@pytest.mark.parametrize("h", [0.2, 0.1, 0.05, 0.025])
def test_the_doubling_estimate_is_the_true_local_error_within_3(mass_fmu, h):  # noqa: F811
    """One step from a moving state: the estimate (atol 1 m, rtol 0: in metres) against
    the accepted result's distance to the exact solution from the same state (RMS over
    both positions). Measured: 0.60 at every h (the positions' local error is O(h^3)
    here, the inputs acting on their second derivatives)."""
    instances = {"m1": FmuInstance(mass_fmu, "m1"), "m2": FmuInstance(mass_fmu, "m2")}
    system = System(instances, CONNECTIONS)
    try:
        system.initialize({"m1": {"mass": M1, "k_wall": K1, "k_coupling": K2, "x0": X1_0,
                                  "v0": V1},
                           "m2": {"mass": M2, "k_wall": K3, "k_coupling": K2, "x0": X2_0,
                                  "v0": V2}})
        master = Master(system, MasterSettings(h, step_control="richardson", atol=1.0,
                                               rtol=0.0, hmax=h))
        columns, _ = master.run(h, [("m1", "x"), ("m2", "x")])
    finally:
        system.free()
    ((_, step, estimate, accepted),) = master.stepper.trace
    assert step == h and accepted
    result = np.array([columns["m1.x"][-1], columns["m2.x"][-1]])
    true = float(np.sqrt(np.mean((result - exact_positions(h)) ** 2)))
    assert 1 / 3 < estimate / true < 3


def test_tighter_tolerances_give_smaller_errors_and_more_steps(mass_fmu):  # noqa: F811
    errors, calls = [], []
    for tol in (1e-3, 1e-4, 1e-5):
        columns, meta = oscillator_run(mass_fmu, macro_step=0.01, step_control="richardson",
                                       rtol=tol, atol=tol * 0.1)
        errors.append(np.max(np.abs(columns["m1.x"] - monolithic(columns["time"]))))
        calls.append(meta["step_control"]["calls"]["m1"]["doStep"])
        control = meta["step_control"]
        assert control["calls"]["m1"]["getFMUstate"] == control["accepted_steps"]
        assert control["calls"]["m1"]["doStep"] == 3 * (control["accepted_steps"]
                                                        + control["rejected_steps"])
    assert errors[0] > errors[1] > errors[2]
    assert calls[0] < calls[1] < calls[2]


def test_iterative_coupling_works_under_step_control(mass_fmu):  # noqa: F811
    plain, _ = oscillator_run(mass_fmu, macro_step=0.01, step_control="richardson",
                              rtol=1e-4, atol=1e-5, extrapolation="linear")
    columns, meta = oscillator_run(mass_fmu, macro_step=0.01, step_control="richardson",
                                   rtol=1e-4, atol=1e-5, extrapolation="linear",
                                   iterative=True, tolerance=1e-10)
    error = np.max(np.abs(columns["m1.x"] - monolithic(columns["time"])))
    assert meta["iterations"] > 2 * meta["step_control"]["accepted_steps"]
    assert meta["unconverged_steps"] == 0
    assert error < np.max(np.abs(plain["m1.x"] - monolithic(plain["time"])))


def clocks(fmu: Path, settings: MasterSettings, stop: float = 1.0,
           record=(("a", "hits"), ("a", "crossed"), ("a", "steps"), ("b", "steps"))):
    system = ring(fmu)
    try:
        master = Master(system, settings)
        return master.run(stop, list(record), None)
    finally:
        system.free()


@pytest.mark.parametrize("control", ["none", "richardson", "indicator"])
def test_announced_events_are_landed_on_exactly(clock_fmu, control):
    """Events at 0.05 + 0.1 k s, steps of 0.02 s (fixed: each step crossing one is split
    at it). Every event is a communication point, none is stepped over."""
    events = [0.05 + 0.1 * k for k in range(10)]
    columns, meta = clocks(clock_fmu, MasterSettings(0.02, step_control=control, rtol=1e-3,
                                                     atol=1e-3))
    landed = meta["events_landed"] if control == "none" else meta["step_control"][
        "events_landed"]
    assert landed == pytest.approx(events, abs=1e-15)
    assert columns["a.hits"][-1] == 10 and columns["a.crossed"][-1] == 0
    if control == "none":  # 50 steps, 10 of them split
        assert columns["a.steps"][-1] == 60


def test_the_landing_is_the_announced_value_itself(clock_fmu):
    """With no output interval every communication point is a row: each announced float
    is one of them, exactly (not t + h recomputed)."""
    columns, meta = clocks(clock_fmu, MasterSettings(0.013, step_control="richardson"))
    events = {0.05 + 0.1 * k for k in range(10)}
    assert events <= set(columns["time"].tolist())
    assert set(meta["step_control"]["events_landed"]) == events


def test_a_fixed_period_instance_is_stepped_once_per_sample(clock_fmu):
    """b keeps a sample period of 0.04 s; a is adaptive (step doubling). b is called once
    per sample (25 in 1 s) and every one of its sample instants is a communication point."""
    columns, meta = clocks(clock_fmu, MasterSettings(0.01, step_control="richardson",
                                                     sample_periods={"b": 0.04}),
                           record=(("a", "steps"), ("b", "steps")))
    control = meta["step_control"]
    assert columns["b.steps"][-1] == 25 == control["calls"]["b"]["doStep"]
    assert control["calls"]["b"]["getFMUstate"] == 0
    assert control["calls"]["a"]["doStep"] > 25
    assert math.isclose(control["largest_step"], 0.04) or control["largest_step"] < 0.04


def test_the_scenario_annotation_sets_step_control(tmp_path, clock_fmu):
    """stepControl, rtol, errorScale, hmax and sampled in the scenario's cosim:Run: b
    keeps the base step (0.02 s) as its sample period, a is controlled."""
    from cosim.scenarios import runner

    ssd = clocks_scenario(tmp_path, clock_fmu,
                          'stepControl="richardson" rtol="1e-4" hmax="0.05" sampled="b" '
                          'errorScale="range"')
    columns, meta = runner.run(ssd)
    settings, control = meta["settings"], meta["step_control"]
    assert settings["step_control"] == "richardson" and settings["rtol"] == 1e-4
    assert settings["error_scale"] == "range"
    assert settings["sample_periods"] == {"b": 0.02} and settings["hmax"] == 0.05
    assert control["calls"]["b"]["doStep"] == 50
    assert control["largest_step"] <= 0.05 + 1e-15
    assert columns["time"].tolist() == pytest.approx([0.1 * k for k in range(11)], abs=1e-12)


def test_cosim_validate_checks_a_step_controlled_scenario(tmp_path, clock_fmu):
    """validate runs the first output interval, under step control too."""
    ssd = clocks_scenario(tmp_path, clock_fmu, 'stepControl="richardson" sampled="b"')
    run = subprocess.run([sys.executable, "-m", "cosim.cli", "validate", ssd],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr


def test_the_range_scale_holds_a_signal_through_zero_to_rtol_of_its_swing():
    from cosim.master.estimate import weighted_rms

    a, b = np.array([1e-9, 2.0]), np.array([-1e-9, 2.0])  # the first crosses zero
    assert weighted_rms(a, b, 1e-12, 1e-2) == pytest.approx(math.sqrt(0.5) * 2e-9 / (
        1e-12 + 1e-11), rel=1e-12)
    span = np.array([1e-4, 0.0])  # what its source has swung through so far
    assert weighted_rms(a, b, 1e-12, 1e-2, span) == pytest.approx(
        math.sqrt(0.5) * 2e-9 / (1e-12 + 1e-6), rel=1e-12)


def test_an_unknown_error_scale_is_refused_in_one_line():
    problems = MasterSettings(0.01, error_scale="nominal").problems([])
    assert problems == ["error scale 'nominal' is not one of value, range"]


def _pointing(tmp_path, stop: float, step: float, **settings) -> tuple[np.ndarray, dict]:
    """The subreflector loop near its limit (benchmarks/step_control.py's), with the
    FMUs under test."""
    import shutil

    from conftest import FMU_DIR

    from cosim.scenarios import runner
    from cosim.ssp import read_ssd

    studies = ROOT / "orchestration" / "studies"
    shutil.copytree(studies / "pointing-subreflector", tmp_path / "pointing-subreflector",
                    dirs_exist_ok=True)
    ssd = tmp_path / "pointing.ssd"
    ssd.write_text((studies / "pointing-subreflector.ssd").read_text().replace(
        "../../build/fmus", str(FMU_DIR)))
    overrides = {"ape": {"control_frequency": 4.5}, "apm": {"servo_bandwidth": 22.5},
                 "sensor": {"noise_std": 0.0}, "boom": {"damping": 0.02}}
    scenario = read_ssd(ssd)
    start_values = runner.check_scenario(scenario, overrides)
    system = runner.build_system(scenario, overrides)
    try:
        system.initialize(start_values, 0.0, stop)
        columns, meta = Master(system, MasterSettings(step, **settings)).run(
            stop, [("sensor", "pointing_error")], 0.02)
    finally:
        system.free()
    return columns["sensor.pointing_error"], meta


def test_pointing_loop_under_the_range_scale_rejects_few_steps(tmp_path):
    """The APE's command jumps at each of its samples: the step restarts there at what
    the previous sample's first step proposed, instead of being rejected down from the
    grown h each time (measured over 0.5 s: 11 rejected for 164 accepted; 129 for 156
    without the restart, 262 for 434 with the value scale and no restart). And it is
    more accurate than fixed T_s / 16 against T_s / 64 (0.14 against 0.21 of the
    largest error over 0.5 s)."""
    stop, T = 0.3, 0.02
    reference, _ = _pointing(tmp_path, stop, T / 64)
    fixed, _ = _pointing(tmp_path, stop, T / 16)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no step at hmin
        adaptive, meta = _pointing(tmp_path, stop, T, step_control="richardson", rtol=1e-2,
                                   atol=1e-8, hmax=T, sample_periods={"ape": T},
                                   error_scale="range")
    control = meta["step_control"]
    assert control["rejected_steps"] <= 0.2 * control["accepted_steps"]
    assert np.max(np.abs(adaptive - reference)) < np.max(np.abs(fixed - reference))


def test_a_fixed_period_consumer_trails_the_adaptive_part(clock_fmu):
    """b (0.04 s) only reads a: its samples do not cut a's steps (a grows past 0.04 s),
    it is still stepped once per sample (25 in 1 s, the stop time included) and never
    rolled back, and a still lands on each of its own events (b's are its samples)."""
    instances = {n: FmuInstance(clock_fmu, n) for n in ("a", "b")}
    system = System(instances, [Connection("a", "y", "b", "u")])
    system.initialize()
    try:
        master = Master(system, MasterSettings(0.01, step_control="richardson",
                                               sample_periods={"b": 0.04}))
        columns, meta = master.run(1.0, [("a", "hits"), ("a", "crossed"), ("b", "steps")],
                                   None)
    finally:
        system.free()
    control = meta["step_control"]
    assert master.stepper.trailing
    assert columns["b.steps"][-1] == 25 == control["calls"]["b"]["doStep"]
    assert control["calls"]["b"]["getFMUstate"] == 0
    assert control["largest_step"] > 0.04
    assert columns["a.hits"][-1] == 10 and columns["a.crossed"][-1] == 0
    assert all(0.05 + 0.1 * k in control["events_landed"] for k in range(10))


@pytest.mark.parametrize("native", [True, False])
def test_a_trailing_parts_rows_follow_from_its_inputs_at_the_rows_time(native):
    """The pointing loop trailing the attitude ramp (sensor, APE, APM and boom at 0.02 s,
    the ramp adaptive): at every row the sensor's recorded pointing error, which has
    direct feedthrough, is its equation of the recorded inputs at that row, the ramp's
    attitude included. (It was read with the attitude its last step was given, the value
    at that step's midpoint: off by up to 3.8e-7 rad here.)"""
    from dataclasses import replace

    from conftest import FMU_DIR

    from cosim.adcs.drives import SUBREFLECTOR
    from cosim.scenarios import runner
    from cosim.ssp import read_ssd

    fmu_path("RfSensor")
    scenario = read_ssd(ROOT / "orchestration" / "pointing.ssd")
    components = {n: replace(c, source=FMU_DIR / c.source.name)
                  for n, c in scenario.components.items()}
    loop = ["sensor", "ape", "apm", "boom"]
    scenario = replace(scenario, components=components, step_control="indicator",
                       rtol=1e-2, atol=1e-9, sampled=loop, output_interval=0.1,
                       outputs=[("sensor", "pointing_error"), ("ramp", "attitude"),
                                ("apm", "drive_angle"), ("boom", "tip_rotation"),
                                ("boom", "tip_displacement")])
    columns, meta = runner.run(scenario, 2.0, {"sensor": {"noise_std": 0.0}}, native=native)
    assert meta["step_control"]["largest_step"] > 0.02  # the loop trails: not cut at T_s
    p = SUBREFLECTOR.sensor()
    expected = columns["ramp.attitude"] + p.drive_ratio * (
        columns["apm.drive_angle"] + columns["boom.tip_rotation"]
        + p.drive_angle_factor * columns["boom.tip_displacement"]) - p.reference
    assert len(columns["time"]) == 21 and np.ptp(columns["ramp.attitude"]) > 0
    assert np.max(np.abs(columns["sensor.pointing_error"] - expected)) < 1e-15


def test_the_error_norm_over_all_outputs_sees_the_unconnected_velocities(mass_fmu):  # noqa: F811
    """The oscillator's connected outputs are positions; its first-order global error
    builds up in the velocities, which no connection carries. With error_outputs "all"
    step doubling holds them to the tolerance too: more steps, a smaller global error."""
    errors, steps = {}, {}
    for outputs in ("connected", "all"):
        columns, meta = oscillator_run(mass_fmu, macro_step=0.01, step_control="richardson",
                                       rtol=1e-3, atol=1e-4, error_outputs=outputs)
        errors[outputs] = float(np.max(np.abs(columns["m1.x"] - monolithic(columns["time"]))))
        steps[outputs] = meta["step_control"]["accepted_steps"]
    assert steps["all"] > 2 * steps["connected"]
    assert errors["all"] < 0.5 * errors["connected"]


def test_an_unknown_error_outputs_is_refused():
    assert MasterSettings(0.1, error_outputs="some").problems([]) == [
        "error outputs 'some' is not one of connected, all"]


def _same_run(c: tuple[dict, dict], py: tuple[dict, dict]) -> None:
    """Two runs with identical columns (to the bit), coupling error and step-control
    metadata (every step, rejection and call count), one in C and one in Python."""
    (c_columns, c_meta), (py_columns, py_meta) = c, py
    assert (c_meta["executor"], py_meta["executor"]) == ("C", "Python")
    assert c_columns.keys() == py_columns.keys()
    for name, values in py_columns.items():
        assert np.array_equal(c_columns[name], values), name
    assert c_meta["coupling_error"] == py_meta["coupling_error"]
    assert c_meta["step_control"] == py_meta["step_control"]


@pytest.mark.parametrize("settings", [
    {"step_control": "indicator", "rtol": 1e-3, "atol": 1e-4},  # zoh: h ~ tol
    {"step_control": "indicator", "rtol": 1e-4, "atol": 1e-5, "algorithm": "gauss-seidel",
     "extrapolation": "linear", "error_scale": "range"},
    {"step_control": "richardson", "rtol": 1e-4, "atol": 1e-5},
    {"step_control": "richardson", "rtol": 1e-4, "atol": 1e-5, "algorithm": "gauss-seidel",
     "extrapolation": "linear", "error_outputs": "all"},
], ids=["indicator-zoh", "indicator-seidel-linear-range", "richardson-zoh",
        "richardson-seidel-linear-all"])
def test_controlled_steps_in_c_give_the_python_loops_numbers(mass_fmu, settings):  # noqa: F811
    """Under step control the FMU calls run in C (NativeParts), the step rule in Python;
    the Python loop is the reference, and the arithmetic is in the same order: the same
    bits, the same steps, rejections and calls."""
    record = (("m1", "x"), ("m2", "x"), ("m2", "v"))
    c = oscillator_run(mass_fmu, 1.0, record, macro_step=0.01, native=True,
                       error_columns=True, **settings)
    _same_run(c, oscillator_run(mass_fmu, 1.0, record, macro_step=0.01, native=False,
                                error_columns=True, **settings))
    assert c[1]["step_control"]["accepted_steps"] > 10
    if settings["step_control"] == "richardson":
        assert c[1]["step_control"]["rejected_steps"] > 0  # the rollback was exercised


@pytest.mark.parametrize("control", ["indicator", "richardson"])
@pytest.mark.parametrize("layout", ["feeding-back", "trailing", "trailing-two-periods"])
def test_fixed_period_samples_in_c_give_the_python_loops_numbers(clock_fmu, control, layout):
    """b at a fixed 0.04 s period beside an adaptive a, with events: b feeding a back
    (its samples cut a's steps), or trailing (one period: the samples a step covers in
    one call into C), or trailing with c at 0.03 s beside it (two periods, their
    schedule in Python, a batch of samples per call)."""
    runs = []
    names = ("a", "b", "c") if layout == "trailing-two-periods" else ("a", "b")
    periods = {"b": 0.04, "c": 0.03} if "c" in names else {"b": 0.04}
    for native in (True, False):
        instances = {n: FmuInstance(clock_fmu, n) for n in names}
        connections = [Connection("a", "y", n, "u") for n in names[1:]]
        if layout == "feeding-back":
            connections.append(Connection("b", "y", "a", "u"))
        system = System(instances, connections)
        system.initialize()
        try:
            master = Master(system, MasterSettings(
                0.01, step_control=control, sample_periods=periods, native=native,
                extrapolation="linear", rtol=1e-3, atol=1e-3))
            runs.append(master.run(1.0, [("a", "hits"), ("a", "y")] + [
                (n, v) for n in names[1:] for v in ("y", "steps")], 0.1))
            assert master.stepper.trailing == (layout != "feeding-back")
        finally:
            system.free()
    _same_run(*runs)
    assert runs[0][0]["b.steps"][-1] == 25
    if "c" in names:
        assert runs[0][0]["c.steps"][-1] == 34  # 0.03 k < 1 for k = 0 .. 33
