"""The mission scenario against a monolithic integration of the same equations: the cores
of every FMU stepped together at 1 ms, every value exchanged at every step (no hold), over
a window around the first particle insertion. Then the full mission, run once as
`cosim run orchestration/mission.ssd` (about 2 minutes), against each figure docs/scenarios.md
(The mission) gives for it, to the digits it gives them."""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from conftest import ORCHESTRATION, fmu_path

from cosim import results
from cosim.adcs.attitude_control import AcsParameters, AttitudeController
from cosim.adcs.boom import BoomMode
from cosim.adcs.drives import SUBREFLECTOR
from cosim.adcs.pointing_electronics import PointingElectronics
from cosim.adcs.pointing_mechanism import PointingMechanism
from cosim.adcs.rf_sensor import RfSensor
from cosim.scenarios import runner
from cosim.scenarios.pointing_study import TARGET_DEG
from cosim.tether import TetherModel, TetherParameters

START_LENGTH = 249.0  # m: the first insertion (250.1 m) comes 6.5 s into the run
WINDOW = 40.0  # s
QUIET = {"noise_std": 0.0}  # the reference and the run compared without the noise


class Loop:
    """One pointing axis from the cores, stepped as the FMUs step them."""

    def __init__(self):
        self.sensor = RfSensor(replace(SUBREFLECTOR.sensor(), **QUIET))
        self.ape = PointingElectronics(SUBREFLECTOR.ape())
        self.apm = PointingMechanism(SUBREFLECTOR.apm())
        self.boom = BoomMode(SUBREFLECTOR.boom())

    def true_error(self, attitude: float) -> float:
        return self.sensor.pointing_error(attitude, self.apm.angle, self.boom.tip_rotation,
                                          self.boom.tip_displacement)

    def step(self, t: float, h: float, attitude: float) -> None:
        error = self.true_error(attitude)
        measured, valid = self.sensor.measured(error, t), self.sensor.valid(error)
        command = self.ape.command
        torque = self.apm.torque(command)
        self.ape.step(t, h, measured, valid)
        self.apm.step(h, command, self.boom.tip_angular_acceleration(torque, 0.0))
        self.boom.step(h, torque, 0.0)
        self.sensor.step(t, h, error)


def monolithic(times: np.ndarray, h: float = 0.001) -> dict[str, np.ndarray]:
    tether = TetherModel(TetherParameters(alpha=0.7, initial_length=START_LENGTH))
    acs = AttitudeController(AcsParameters())
    loops = {"roll": Loop(), "pitch": Loop()}
    out = {axis: [] for axis in loops} | {"n": []}
    record_at = set(np.round(times / h).astype(int))
    for k in range(round(times[-1] / h) + 1):
        t = k * h
        att = tether.outputs().attitude
        angles = {"roll": att.roll, "pitch": att.pitch, "yaw": att.yaw}
        rates = {"roll": att.rate_roll, "pitch": att.rate_pitch, "yaw": att.rate_yaw}
        if k in record_at:
            for axis, loop in loops.items():
                out[axis].append(loop.true_error(angles[axis]))
            out["n"].append(tether.n)
        if k == round(times[-1] / h):
            break
        tether.set_torque(acs.torques(angles, rates))
        for axis, loop in loops.items():
            loop.step(t, h, angles[axis])
        tether.advance(t + h)
    return {key: np.array(v) for key, v in out.items()}


@pytest.fixture(scope="module")
def cosimulated():
    overrides = {"tether": {"initial_length": START_LENGTH},
                 "roll_sensor": QUIET, "pitch_sensor": QUIET}
    columns, _ = runner.run(ORCHESTRATION / "mission.ssd", WINDOW, overrides)
    return columns


@pytest.fixture(scope="module")
def reference(cosimulated):
    return monolithic(cosimulated["time"])


def test_mission_pointing_error_matches_monolithic_integration(cosimulated, reference):
    times = cosimulated["time"]
    inserted = times[np.argmax(cosimulated["tether.n_particles"] > 1)]
    assert 5.0 < inserted < 8.0  # the window holds the first insertion
    assert times[np.argmax(reference["n"] > 1)] == pytest.approx(inserted, abs=0.21)
    # the deployment stays in the orbit plane: nothing turns B about the velocity axis
    assert np.max(np.abs(reference["roll"])) < 1e-15
    assert np.max(np.abs(cosimulated["roll_sensor.pointing_error"])) < 1e-15
    ours, theirs = cosimulated["pitch_sensor.pointing_error"], reference["pitch"]
    scale = np.max(np.abs(theirs))
    assert scale > 5e-8  # a real signal: 1.3e-7 rad (7.7e-6 deg) at its peak
    # the scenario's linear extrapolation of the 0.1 s attitude into the 0.02 s loops:
    # measured 3.1 % of the peak (holding it instead: 27 %)
    assert np.max(np.abs(ours - theirs)) < 0.05 * scale


# ---- the window under step control (docs/master.md) --------------------------------
LOOPS = [f"{axis}_{part}" for axis in ("roll", "pitch")
         for part in ("sensor", "ape", "apm", "boom")]
SAMPLE = 0.02  # s: the loops' period (their StepSizeHint)


def law_events_until(params: TetherParameters, stop: float) -> list[float]:
    """The length law's joins and insertions in (0, stop), from the law's pieces and
    TETHER.md's insertion rule (l = n Ls + delta), not from the master."""
    model = TetherModel(params)
    n, out = model.n, []
    for piece in model.pieces:
        while n < params.n_segments:
            t = piece.time_of(n * params.segment_length + params.insertion_offset)
            if not math.isfinite(t):
                break
            out.append(t)
            n += 1
        out.append(piece.t_end)
    return sorted(t for t in out if 0.0 < t < stop)


def window_under_indicator(native: bool, interpolation: str = "linear"
                            ) -> tuple[dict, dict]:
    """The window under the indicator (below), in C or in the Python loop; the trailing
    loops' interpolation of the attitude inside each step (trailing_interpolation)."""
    from cosim.ssp import read_ssd

    scenario = read_ssd(ORCHESTRATION / "mission.ssd")
    scenario.step_control, scenario.rtol, scenario.atol = "indicator", 0.1, 1e-9
    scenario.error_scale, scenario.sampled = "range", LOOPS
    scenario.trailing_interpolation = interpolation
    overrides = {"tether": {"initial_length": START_LENGTH},
                 "roll_sensor": QUIET, "pitch_sensor": QUIET}
    return runner.run(scenario, WINDOW, overrides, native=native)


def test_mission_window_under_step_control(cosimulated, reference):
    """The window with the tether and the ACS under the indicator (rtol 0.1 of each
    signal's range), the eight loop instances at their 0.02 s samples, trailing (they feed
    nothing back). Its coupling error is within the fixed-step run's bound above (5 % of
    the peak; measured 3.67 %, fixed 3.06 %: the loops read the attitude along the line
    through the last two communication points, whose chord misses it by h^2 f''/8 inside
    the 0.2 s steps; the parabola, below, does not) with fewer tether and ACS steps than
    the fixed run's 400 macro steps (measured 214). The join and the insertion are
    communication points to 1e-12 relative, and each APE is called once per sample
    instant. The FMU calls run in C (NativeParts) and give the Python loop's numbers to
    the bit."""
    columns, meta = window_under_indicator(native=True)
    py_columns, py_meta = window_under_indicator(native=False)
    assert (meta["executor"], py_meta["executor"]) == ("C", "Python")
    for name, values in py_columns.items():
        assert np.array_equal(columns[name], values), name
    assert meta["coupling_error"] == py_meta["coupling_error"]
    assert meta["step_control"] == py_meta["step_control"]
    assert np.array_equal(columns["time"], cosimulated["time"])  # the same 0.2 s rows
    theirs = reference["pitch"]
    error = np.max(np.abs(columns["pitch_sensor.pointing_error"] - theirs))
    assert error < 0.05 * np.max(np.abs(theirs))
    control = meta["step_control"]
    calls = {n: c["doStep"] for n, c in control["calls"].items()}
    assert calls["tether"] == calls["acs"] == control["accepted_steps"] < WINDOW / 0.1
    events = law_events_until(TetherParameters(alpha=0.7, initial_length=START_LENGTH),
                              WINDOW)
    assert len(events) == 2  # the join l1 and the first insertion
    for e in events:
        assert any(abs(t - e) <= 1e-12 * e for t in control["events_landed"]), e
    for name in LOOPS:  # the APEs, and the loop's other instances, once per sample
        assert calls[name] == round(WINDOW / SAMPLE), name
        assert control["calls"][name]["getFMUstate"] == 0


def test_the_window_with_the_loops_reading_the_parabola_beats_the_fixed_run(cosimulated,
                                                                            reference):
    """trailing_interpolation "quadratic": the loops read the attitude inside each step
    along the parabola through its last three communication points. The same steps as
    with the line (the loops feed nothing back: measured 214, about half the fixed run's
    410), and a coupling error below the fixed run's own (measured 0.71 % of the peak
    against 3.06 %). In C and in the Python loop, to the bit."""
    columns, meta = window_under_indicator(native=True, interpolation="quadratic")
    py_columns, py_meta = window_under_indicator(native=False, interpolation="quadratic")
    for name, values in py_columns.items():
        assert np.array_equal(columns[name], values), name
    assert meta["step_control"] == py_meta["step_control"]
    theirs = reference["pitch"]
    error = np.max(np.abs(columns["pitch_sensor.pointing_error"] - theirs))
    fixed = np.max(np.abs(cosimulated["pitch_sensor.pointing_error"] - theirs))
    assert error < 0.5 * fixed
    control = meta["step_control"]
    assert control["calls"]["tether"]["doStep"] == control["accepted_steps"] < 0.6 * (
        WINDOW / 0.1)


# ---- the full mission ------------------------------------------------------------------
AFTER_INSERTION = 60.0  # s: the window after an insertion where its peak falls


@pytest.fixture(scope="module")
def mission_run(tmp_path_factory):
    """The full run, as `make run` does it: 21 600 s, recorded every 0.2 s: its columns
    and its CSV's metadata."""
    fmu_path("TetherSpacecraft")
    out = tmp_path_factory.mktemp("mission")
    run = subprocess.run([sys.executable, "-m", "cosim.cli", "run",
                          str(ORCHESTRATION / "mission.ssd"), "--output", str(out)],
                         capture_output=True, text=True, timeout=1800)
    assert run.returncode == 0, run.stderr[-2000:]
    columns, metadata = results.read_csv(out / "mission.csv")
    assert metadata["interrupted"] is False
    assert columns["time"][-1] == pytest.approx(21600.0)
    return columns, metadata


@pytest.fixture(scope="module")
def mission(mission_run):
    return mission_run[0]


@pytest.mark.slow
def test_full_mission_lands_on_every_insertion_and_join(mission_run):
    """Every join and insertion of the length law is a communication point of the
    mission (the tether announces them: docs/fmi-contract.md), to 1e-12 relative; the
    other landings are the APEs' samples inside those steps; the insertions seen in the
    record are these."""
    from test_announced_events import law_events

    landed = mission_run[1]["events_landed"]
    expected = [t for t, _ in law_events(TetherParameters(alpha=0.7))]
    # a step holding an insertion is split there and at the APEs' samples inside it
    off_grid = [t for t in landed if abs(t / 0.02 - round(t / 0.02)) > 1e-6]
    assert len(off_grid) == len(expected), (off_grid, expected)
    for t, e in zip(off_grid, expected, strict=True):
        assert abs(t - e) <= 1e-12 * e, (t, e)
    assert len(landed) <= 5 * len(expected)  # only those steps: at most 4 samples each
    inserted = [e for e, (_, what) in zip(expected, law_events(TetherParameters(alpha=0.7)),
                                          strict=True) if what.startswith("insertion")]
    assert insertions(mission_run[0]) == pytest.approx(inserted, abs=0.2)  # 0.2 s records


def insertions(columns) -> np.ndarray:
    return columns["time"][1:][np.diff(columns["tether.n_particles"]) > 0]


def after_insertions(columns) -> list[np.ndarray]:
    t = columns["time"]
    return [(t >= ti) & (t < ti + AFTER_INSERTION) for ti in insertions(columns)]


def peak(values: np.ndarray) -> float:
    return float(np.max(np.abs(values)))


@pytest.mark.slow
def test_full_mission_attitude(mission):
    """The ACS holds pitch within 0.030 deg of LVLH (measured peak 0.0296 deg, at
    t = 9647 s) with a peak torque of 0.0302 N m (limit 0.1 N m); the pitch rate peaks at
    8.1e-4 deg/s. The deployment stays in the orbit plane: roll and yaw stay zero."""
    assert math.degrees(peak(mission["tether.att_pitch"])) < 0.030
    assert math.degrees(peak(mission["tether.att_pitch"])) == pytest.approx(0.0296, abs=5e-5)
    assert peak(mission["acs.torque_3"]) == pytest.approx(0.0302, abs=5e-5)
    assert peak(mission["acs.torque_3"]) < AcsParameters().torque_limit
    assert math.degrees(peak(mission["tether.rate_pitch"])) == pytest.approx(8.1e-4,
                                                                             abs=0.05e-4)
    for name in ("tether.att_roll", "tether.att_yaw", "acs.torque_1", "acs.torque_2"):
        assert peak(mission[name]) < 1e-15, name


@pytest.mark.slow
def test_full_mission_pointing_error_at_the_insertions(mission):
    """Three insertions (t = 8098, 9565, 11031 s). In the minute after each, the pitch
    pointing error peaks at 1.46e-4, 1.71e-4 and 0.91e-4 deg; roll, which sees only its
    own sensor's noise (seed 2), at 1.16e-4, 0.88e-4 and 0.82e-4 deg. The worst error of
    the run on either axis is the second pitch peak: a margin of 5.8 on the 0.001 deg
    target. The noise is a function of time (docs/adcs-model.md), so these are the seeds'
    realisation whatever the master's steps. (With one draw per step they moved with the
    step pattern: 1.80e-4, 1.64e-4, 1.13e-4 before the master landed on the insertions,
    1.46e-4, 1.95e-4, 0.91e-4 after, margins 5.6 and 5.1.)"""
    assert len(insertions(mission)) == 3
    pitch = np.degrees(mission["pitch_sensor.pointing_error"])
    roll = np.degrees(mission["roll_sensor.pointing_error"])
    windows = after_insertions(mission)
    pitch_peaks = [peak(pitch[w]) for w in windows]
    assert pitch_peaks == pytest.approx([1.46e-4, 1.71e-4, 0.91e-4], abs=0.05e-4)
    assert [peak(roll[w]) for w in windows] == pytest.approx([1.16e-4, 0.88e-4, 0.82e-4],
                                                             abs=0.05e-4)
    worst = max(peak(pitch), peak(roll))
    assert worst == pitch_peaks[1]
    assert TARGET_DEG / worst == pytest.approx(5.8, abs=0.05)


@pytest.mark.slow
def test_full_mission_pointing_error_between_insertions(mission):
    """Outside the minute after each insertion the error is mostly the sensor's noise
    (1e-4 deg per sample, filtered by the loop): RMS 3.1e-5 deg in roll, 3.3e-5 deg in
    pitch, where the attitude's slow recovery after each insertion adds to it (measured
    3.10e-5 and 3.27e-5)."""
    quiet = ~np.logical_or.reduce(after_insertions(mission))
    for axis, rms in (("roll", 3.1e-5), ("pitch", 3.3e-5)):
        error = np.degrees(mission[f"{axis}_sensor.pointing_error"][quiet])
        assert float(np.sqrt(np.mean(error**2))) == pytest.approx(rms, abs=0.05e-5), axis
