"""The mission scenario against a monolithic integration of the same equations: the cores
of every FMU stepped together at 1 ms, every value exchanged at every step (no hold), over
a window around the first particle insertion."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import ROOT

from cosim.adcs.attitude_control import AcsParameters, AttitudeController
from cosim.adcs.boom import BoomMode
from cosim.adcs.drives import SUBREFLECTOR
from cosim.adcs.pointing_electronics import PointingElectronics
from cosim.adcs.pointing_mechanism import PointingMechanism
from cosim.adcs.rf_sensor import RfSensor
from cosim.scenarios import runner
from cosim.tether import TetherModel, TetherParameters

START_LENGTH = 249.0  # m: the first insertion (250.1 m) comes 6.5 s into the run
WINDOW = 40.0  # s
QUIET = {"noise_std": 0.0}  # noise sequences differ with the step: compare without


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
        measured, valid = self.sensor.measured(error), self.sensor.valid(error)
        command = self.ape.command
        torque = self.apm.torque(command)
        self.ape.step(t, h, measured, valid)
        self.apm.step(h, command, self.boom.tip_angular_acceleration(torque, 0.0))
        self.boom.step(h, torque, 0.0)
        self.sensor.step(h, error)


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
    columns, _ = runner.run(ROOT / "orchestration" / "mission.ssd", WINDOW, overrides)
    return columns


def test_mission_pointing_error_matches_monolithic_integration(cosimulated):
    times = cosimulated["time"]
    reference = monolithic(times)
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
