"""The pointing loop assembled from its FMUs: the fragment's Eq. (1), the APE's sample
timing, stability against the linear analysis (the 1/10 rule), the fragment's conclusion,
the boom mode's exactness, and the ACS under a constant disturbance."""

from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np
import pytest
from conftest import fmu_path
from fmpy.fmi1 import FMICallException

from cosim.adcs import analysis
from cosim.adcs.attitude_control import AcsParameters
from cosim.adcs.boom import BoomParameters
from cosim.adcs.drives import MAIN_REFLECTOR, SUBREFLECTOR
from cosim.master import FmuInstance, Master, MasterSettings
from cosim.scenarios import pointing, pointing_study
from cosim.scenarios.pointing_study import TARGET_DEG
from cosim.tether import TetherParameters

RATES_DEG = [0.0005, 0.001, 0.002]
CONTROL_FREQUENCIES = [0.05, 0.1, 0.2, 0.5, 1.0, 2.0]


def loop_run(drive, f_a, rate, duration, step, **options):
    system = pointing.pointing_loop(drive, f_a, rate=rate, **options)
    return pointing.run_loop(system, step, duration,
                             [("sensor", "pointing_error"), ("sensor", "measured_error"),
                              ("ape", "drive_command")])


@pytest.mark.parametrize("f_a", CONTROL_FREQUENCIES)
def test_eq1_steady_pointing_error(f_a):
    """Rigid boom, ideal sensor, ramp w_m t: at the sample instants the steady error is
    w_m / (2 pi f_a) to 1e-12 relative (measured: at worst 2.4e-13, at f_a = 0.1 Hz)."""
    ts = SUBREFLECTOR.sample_period
    duration = 10.0 + 10.0 / f_a  # ten closed-loop time constants 1/(2 pi f_a) and more
    for rate_deg in RATES_DEG:
        rate = math.radians(rate_deg)
        run = loop_run(SUBREFLECTOR, f_a, rate, duration, ts, rigid=True, ideal_sensor=True)
        steady = run["sensor.pointing_error"][-1]  # at a sample instant
        assert steady == pytest.approx(analysis.eq1_error(rate, f_a), rel=1e-12), rate_deg


def ape_alone(step: float, duration: float = 2.0) -> np.ndarray:
    """The APE fed a measured error that changes at every communication point."""
    ts = SUBREFLECTOR.sample_period
    with FmuInstance(fmu_path("PointingElectronics"), "ape") as ape:
        ape.initialize(asdict(SUBREFLECTOR.ape()))
        out = []
        for k in range(round(duration / step)):
            t = k * step
            ape.set({"measured_error": 1e-4 * math.sin(3.0 * t + 0.3 * (t % ts) / ts)})
            ape.step(t, step)
            out.append(ape.get(["drive_command"])[0])
    return np.array(out)


def test_ape_gives_the_same_samples_for_any_dividing_step():
    ts = SUBREFLECTOR.sample_period
    runs = {k: ape_alone(ts / k) for k in (1, 2, 5)}
    # at sample instants, the same numbers to the last bit; between them, held
    for k, run in runs.items():
        assert np.array_equal(run[k - 1::k], runs[1]), k
        changes = np.nonzero(np.diff(run))[0] + 1  # after the step that ends at a sample
        assert len(changes) > 10 and np.all(changes % k == k - 1), k
    # in the assembled loop, only the plant's integration differs (RK4 sub-steps)
    loops = [loop_run(SUBREFLECTOR, 1.0, math.radians(0.001), 4.0, ts / k, rigid=True,
                      ideal_sensor=True)["ape.drive_command"][::k] for k in (1, 2, 4)]
    for other in loops[1:]:
        assert np.allclose(other, loops[0], rtol=1e-6, atol=1e-15)


@pytest.mark.parametrize(("steps", "says"), [
    ((0.04,), "longer than the sample period 0.02"),
    ((0.015, 0.01), "from t = 0.015 s steps over the sample instant 0.02 s"),
    ((0.03,), "longer than the sample period 0.02"),
])
def test_ape_refuses_a_step_over_a_sample_instant(steps, says):
    with FmuInstance(fmu_path("PointingElectronics"), "ape") as ape:
        ape.initialize(asdict(SUBREFLECTOR.ape()))
        t = 0.0
        for h in steps[:-1]:
            ape.step(t, h)
            t += h
        with pytest.raises(FMICallException) as info:
            ape.step(t, steps[-1])
        assert info.value.status == 3
        assert any(says in m for m in ape.errors()), ape.errors()


def test_ape_takes_steps_cut_at_other_events_if_they_land_on_its_samples():
    """0.015 + 0.005 + 0.02: every sample instant is a communication point, so the
    commands equal those of 0.02 s steps (the master cuts steps at announced events)."""
    def commands(steps):
        with FmuInstance(fmu_path("PointingElectronics"), "ape") as ape:
            ape.initialize(asdict(SUBREFLECTOR.ape()))
            t, out = 0.0, {}
            for h in steps:
                ape._set({"measured_error": 1e-6})
                ape.step(t, h)
                t = round(t + h, 12)
                out[t] = ape.get(["drive_command"])[0]
            return {k: v for k, v in out.items() if round(k / 0.02, 9).is_integer()}
    cut = commands([0.015, 0.005] * 5)
    whole = commands([0.02] * 5)
    assert cut == whole and len(whole) == 5 and any(v != 0 for v in whole.values())


RAMP = math.radians(0.001)
BEACON_LOST_DEG = 0.5  # the rf sensor's range: beyond it the measured error is invalid


def flexible_loop_run(drive, ratio: float, sub: int = 8, duration: float | None = None,
                      ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Flexible boom, lagged noise-free sensor, the ramp from rest, coupled at T_s / sub.
    Returns the sample times, the sampled measured error relative to Eq. (1) minus one,
    and the run."""
    f_a = ratio * drive.boom_frequency
    system = pointing.pointing_loop(drive, f_a, overrides={"sensor": {"noise_std": 0.0}},
                                    rate=RAMP)
    run = pointing.run_loop(system, drive.sample_period / sub,
                            duration or 100.0 / drive.boom_frequency,
                            [("sensor", "measured_error"), ("sensor", "pointing_error"),
                             ("sensor", "valid")])
    deviation = run["sensor.measured_error"][::sub] / analysis.eq1_error(RAMP, f_a) - 1
    return run["time"][::sub], deviation, run


def simulated_outcome(drive, ratio) -> str:
    """'settles' on Eq. (1) (the last tenth of the samples within 1e-6 of it), 'diverges'
    (the error grows past the sensor's range and the beacon is lost), or 'neither'."""
    _, deviation, run = flexible_loop_run(drive, ratio)
    if np.all(np.abs(deviation[-len(deviation) // 10:]) < 1e-6):
        return "settles"
    peak_deg = np.degrees(np.max(np.abs(run["sensor.pointing_error"])))
    if peak_deg > BEACON_LOST_DEG and not np.all(run["sensor.valid"]):
        return "diverges"
    return "neither"


# docs/pointing-loop.md's figures, from the linear analysis on the study's grid (step 0.001)
STABILITY_LIMITS = {"subreflector": 0.49, "main reflector": 0.26}


@pytest.mark.parametrize("drive", [SUBREFLECTOR, MAIN_REFLECTOR], ids=lambda d: d.name)
def test_stability_limit_matches_linear_analysis(drive):
    """The analysis puts the limit at 0.49 (subreflector) and 0.26 (main reflector):
    measured 0.4905 and 0.2593 on the grid. The simulated loop settles at 0.3x and 0.8x of
    it (to 3e-13 of Eq. (1)) and diverges at 1.2x (peaks 1.0 and 0.56 deg, beacon lost)."""
    limit = analysis.stability_limit(drive, np.linspace(0.01, 0.9, 890))
    assert limit == pytest.approx(STABILITY_LIMITS[drive.name], abs=0.005)
    for factor in (0.3, 0.8, 1.2):
        ratio = factor * limit
        loop = analysis.Loop(drive.boom(), drive.apm(ratio * drive.boom_frequency),
                             drive.ape(ratio * drive.boom_frequency),
                             drive.sensor(noise_std=0.0))
        assert loop.stable() == (factor < 1)
        expected = "settles" if factor < 1 else "diverges"
        assert simulated_outcome(drive, ratio) == expected, (drive.name, ratio)


def test_main_reflector_near_its_limit_is_stabilised_by_the_explicit_coupling():
    """At f_a / f_n = 0.275 the analysis has a spectral radius of 1.02, yet the loop
    coupled at T_s / 8 settles (measured: from 5e-2 of Eq. (1) at 20-40 s to 1e-5 at
    100-120 s). Coupled at T_s / 16 it diverges, as the analysis says (from 1 to 9 times
    Eq. (1)): the explicit APM/boom coupling at T_s / 8 is what stabilises it."""
    drive, ratio = MAIN_REFLECTOR, 0.275
    f_a = ratio * drive.boom_frequency
    loop = analysis.Loop(drive.boom(), drive.apm(f_a), drive.ape(f_a),
                         drive.sensor(noise_std=0.0))
    assert loop.spectral_radius() == pytest.approx(1.02, abs=0.005)
    for sub, settles in ((8, True), (16, False)):
        times, deviation, _ = flexible_loop_run(drive, ratio, sub, duration=120.0)
        early = np.max(np.abs(deviation[(times >= 20) & (times < 40)]))
        late = np.max(np.abs(deviation[times >= 100]))
        assert (late < early / 100) if settles else (late > 2 * early), (sub, early, late)


def test_linear_analysis_rigid_limit_is_the_sampled_integrators():
    """A check of the analysis itself: rigid boom, ideal servo-free limit g < 1 with one
    sample of delay, i.e. 2 pi f_a T_s < 1 (z^2 - z + g = 0)."""
    ts = SUBREFLECTOR.sample_period
    stable_f = 0.9 / (2 * math.pi * ts)
    unstable_f = 1.2 / (2 * math.pi * ts)
    for f_a, expected in ((stable_f, True), (unstable_f, False)):
        loop = analysis.Loop(SUBREFLECTOR.boom(), SUBREFLECTOR.apm(f_a, servo_bandwidth=1e3),
                             SUBREFLECTOR.ape(f_a), SUBREFLECTOR.sensor(bandwidth=0.0),
                             rigid=True)
        poles = loop.closed_loop_poles()
        interesting = poles[np.abs(poles - np.exp(-0.005 * 2 * math.pi * 10 * ts)) > 0.05]
        assert (np.max(np.abs(interesting)) < 1) == expected


# docs/pointing-loop.md's table: drive -> (Eq. (1), steady peak, steady RMS [deg],
# margin to 0.001 deg)
CONCLUSION = {"subreflector": (1.6e-4, 2.4e-4, 1.6e-4, 4.2),
              "main reflector": (8.0e-4, 9.2e-4, 8.0e-4, 1.09)}


@pytest.mark.parametrize("drive", [SUBREFLECTOR, MAIN_REFLECTOR], ids=lambda d: d.name)
def test_fragment_conclusion_each_drive_holds_0_001_deg(drive):
    """Flexible boom, the real sensor (lag, 1e-4 deg noise), each drive at its own
    f_a = f_n / 10, coupled at T_s / 4, under 0.001 deg/s: the steady true pointing error
    (second half of the run) stays below 0.001 deg. Each figure of docs/pointing-loop.md's table,
    to the digits it gives (measured: subreflector peak 2.385e-4, RMS 1.565e-4, margin
    4.19; main reflector peak 9.175e-4, RMS 8.02e-4, margin 1.090; the noise a function
    of time, a new sample every T_s)."""
    eq1, peak, rms, margin = CONCLUSION[drive.name]
    result = pointing_study.conclusion(drive)
    assert result["peak_deg"] < TARGET_DEG  # holds 0.001 deg
    assert result["eq1_deg"] == pytest.approx(eq1, abs=0.05e-4)
    assert result["peak_deg"] == pytest.approx(peak, abs=0.05e-4)
    assert result["rms_deg"] == pytest.approx(rms, abs=0.05e-4)
    assert result["margin"] == pytest.approx(margin, abs=0.05 if margin > 2 else 0.005)
    # the RMS is the error Eq. (1) predicts: the noise averages out
    assert result["rms_deg"] == pytest.approx(result["eq1_deg"], rel=0.02)


def test_boom_mode_is_exact_at_a_0_02_s_step():
    """10 Hz mode, torque step held: q(t) against the closed-form step response."""
    p = BoomParameters()
    torque = 0.01
    with FmuInstance(fmu_path("BoomMode"), "boom") as boom:
        boom.initialize(asdict(p))
        boom.set({"drive_torque": torque})
        q = []
        for k in range(100):
            boom.step(k * 0.02, 0.02)
            q.append(boom.get(["modal_coordinate"])[0])
    w = 2 * math.pi * p.frequency
    wd = w * math.sqrt(1 - p.damping**2)
    t = 0.02 * np.arange(1, 101)
    static = -p.modal_slope * torque / w**2
    exact = static * (1 - np.exp(-p.damping * w * t) * (np.cos(wd * t) + p.damping * w / wd
                                                        * np.sin(wd * t)))
    assert np.allclose(q, exact, rtol=1e-9, atol=1e-12 * abs(static))
    assert np.max(np.abs(np.array(q) - static)) > 0.5 * abs(static)  # visibly excited


def test_acs_holds_attitude_under_constant_disturbance_to_the_predicted_error():
    acs_params = AcsParameters()
    disturbance = np.array([0.001, -0.003, 0.005])  # N m about b1, b2, b3
    tether = TetherParameters(mode=1, stationkeeping_length=20.0)
    step = 0.1
    with FmuInstance(fmu_path("TetherSpacecraft"), "sc") as sc, \
            FmuInstance(fmu_path("AttitudeControl"), "acs") as acs:
        sc.initialize({"mode": 1, "stationkeeping_length": tether.stationkeeping_length})
        acs.initialize(asdict(acs_params))
        angles = ["att_roll", "att_pitch", "att_yaw", "rate_roll", "rate_pitch", "rate_yaw"]
        for k in range(3000):
            acs.set(dict(zip(angles, sc.get(angles), strict=True)))
            torque = np.array(acs.get(["torque_1", "torque_2", "torque_3"])) + disturbance
            sc.set({"torque_1": torque[0], "torque_2": torque[1], "torque_3": torque[2]})
            sc.step(k * step, step)
            acs.step(k * step, step)
        yaw, roll, pitch = (sc.get([a])[0] for a in ("att_yaw", "att_roll", "att_pitch"))
    for axis, angle in enumerate((yaw, roll, pitch)):
        predicted = acs_params.predicted_error(axis, disturbance[axis])
        assert angle == pytest.approx(predicted, rel=0.02), axis


def test_roll_and_pitch_loops_in_one_process_are_independent():
    """One loop per axis, stepped in turn in one process, each as if alone."""
    step, steps = SUBREFLECTOR.sample_period, 200
    rates = {"roll": math.radians(0.001), "pitch": math.radians(-0.002)}
    record = [("sensor", "pointing_error")]
    alone = {axis: pointing.run_loop(pointing.pointing_loop(SUBREFLECTOR, prefix=f"{axis}_",
                                                            rate=rate),
                                     step, steps * step, record)["sensor.pointing_error"]
             for axis, rate in rates.items()}
    loops = {axis: pointing.pointing_loop(SUBREFLECTOR, prefix=f"{axis}2_", rate=rate)
             for axis, rate in rates.items()}
    try:
        masters = {axis: Master(system, MasterSettings(macro_step=step))
                   for axis, system in loops.items()}
        values = {axis: m.propagate(m.propagate(np.zeros(len(m.connections))))
                  for axis, m in masters.items()}
        for axis, m in masters.items():  # the coupled values at the start, as run() keeps
            m._start_history(values[axis], 0.0)  # them (the sensor's noise makes its
            if m.executor is not None:  # output at t = 0 nonzero)
                m.executor.start(values[axis], 0.0)
        together = {axis: [] for axis in rates}
        for k in range(steps + 1):
            for axis, master in masters.items():  # interleaved, step by step
                sensor = loops[axis].instances["sensor"]
                together[axis].append(sensor.get(["pointing_error"])[0])
                if k < steps:
                    values[axis] = master.step(k * step, values[axis], values[axis])
    finally:
        for system in loops.values():
            system.free()
    for axis in rates:
        assert np.array_equal(together[axis], alone[axis]), axis
    assert not np.allclose(together["roll"], together["pitch"])
