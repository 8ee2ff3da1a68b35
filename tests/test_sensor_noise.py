"""The rf sensor's noise is a function of time (sample k on [k T_n, (k + 1) T_n)), not of
the steps taken: the same realisation under any step pattern, white, of the declared
sigma, and a noisy coupled run that converges under step refinement."""

from __future__ import annotations

import copy
import dataclasses
import itertools
import math

import numpy as np
import pytest
from conftest import FMU_DIR, ROOT, fmu_path

from cosim.adcs.rf_sensor import NOISE_BLOCK, RfSensor, RfSensorParameters
from cosim.scenarios import runner
from cosim.ssp import read_ssd

SIGMA = math.radians(1e-4)
T_N = 0.02
TRUE_ERROR = 1e-5  # rad, held: with it constant the measurement is exactly it + noise


def sensor(**changes) -> RfSensor:
    return RfSensor(RfSensorParameters(noise_std=SIGMA, noise_period=T_N, **changes))


def measured_on_the_grid(steps: list[float], grid: float, stop: float) -> dict[int, float]:
    """Step a sensor by `steps` (repeated) to `stop`; its measurement at each multiple of
    `grid` passed (keyed by the multiple)."""
    s = sensor()
    out, t, j = {}, 0.0, 0
    while t < stop - 1e-12:
        k = round(t / grid)
        if abs(t - k * grid) < 1e-9:  # t is a sum of steps
            out[k] = s.measured(TRUE_ERROR, t)
        h = steps[j % len(steps)]
        s.step(t, h, TRUE_ERROR)
        t, j = t + h, j + 1
    return out


def test_the_noise_is_the_same_under_any_step_pattern():
    """Fixed 0.02 s, sub-steps of 0.004 s, and steps split at an off-grid event (0.0123 s
    into every other sample): the measurements at the samples are the same bits."""
    fixed = measured_on_the_grid([0.02], T_N, 20.0)
    substeps = measured_on_the_grid([0.004] * 5, T_N, 20.0)
    split = measured_on_the_grid([0.0123, 0.0077, 0.02], T_N, 20.0)
    assert len(fixed) == 1000
    for run in (substeps, split):
        assert set(run) == set(fixed)
        assert all(run[k] == fixed[k] for k in fixed)
    # and the noise changes only at the samples: constant inside each
    s = sensor()
    inside = [s.noise(0.4 + x) for x in (0.0, 0.005, 0.0199)]
    assert inside[0] == inside[1] == inside[2] != s.noise(0.42)


def test_the_noise_is_white_with_the_declared_sigma():
    s = sensor()
    n = 20 * NOISE_BLOCK  # across 20 generator blocks
    z = np.array([s.noise((k + 0.5) * T_N) for k in range(n)]) / SIGMA
    bound = 4 / math.sqrt(n)
    assert abs(z.mean()) < bound
    assert z.std() == pytest.approx(1.0, abs=4 / math.sqrt(2 * n))
    lag1 = float(np.corrcoef(z[:-1], z[1:])[0, 1])
    assert abs(lag1) < bound
    # neighbouring blocks are not the same draws, nor are two seeds'
    assert not np.array_equal(z[:NOISE_BLOCK], z[NOISE_BLOCK:2 * NOISE_BLOCK])
    other = sensor(seed=2)
    z2 = np.array([other.noise((k + 0.5) * T_N) for k in range(n)]) / SIGMA
    assert abs(float(np.corrcoef(z, z2)[0, 1])) < bound


def test_a_time_a_rounding_below_a_sample_instant_is_that_sample():
    """k T_n computed as a sum of steps may come out a rounding below k T_n."""
    s = sensor()
    t = sum([0.02] * 15)  # 0.30000000000000004 or a rounding below 0.3
    assert s.noise(0.3 - 1e-16) == s.noise(0.3) == s.noise(t)
    assert s.noise(0.3 - 1e-6) != s.noise(0.3)


def test_a_copied_core_continues_with_the_same_noise():
    """A saved and restored core (the FMU's state) and a fresh one agree: nothing about the
    noise is drawn from a generator's running state."""
    a = sensor()
    for k in range(300):
        a.step(k * 0.02, 0.02, TRUE_ERROR)
    saved = copy.deepcopy(a)
    fresh = sensor()
    for t in (6.0, 40.0, 0.01):  # ahead, far ahead (another block), back
        assert saved.noise(t) == a.noise(t) == fresh.noise(t)


@pytest.mark.parametrize("changes, message", [
    ({"noise_period": 0.0}, "noise_period = 0.0 must be > 0"),
    ({"seed": -1}, "seed = -1 must be >= 0"),
])
def test_bad_noise_settings_are_refused(changes, message):
    assert message in RfSensorParameters(**changes).problems()


def test_a_noisy_pointing_run_converges_under_step_refinement():
    """The pointing scenario with the sensor's noise on, at communication steps 0.02,
    0.01, 0.005, 0.0025 s: on the 0.02 s grid the pointing error's change per halving
    falls as the coupling's order (zoh, first: about 2x per halving). With one noise draw
    per step the realisation changed with the step and nothing converged."""
    fmu_path("RfSensor")
    ssd = ROOT / "orchestration" / "pointing.ssd"
    runs = []
    for step in (0.02, 0.01, 0.005, 0.0025):
        scenario = read_ssd(ssd)
        components = {name: dataclasses.replace(c, source=FMU_DIR / c.source.name)
                      for name, c in scenario.components.items()}  # COSIM_FMU_DIR's
        scenario = dataclasses.replace(scenario, components=components, base_step=step,
                                       output_interval=step)
        columns, _ = runner.run(scenario, 4.0)
        every = round(0.02 / step)
        runs.append(columns["sensor.pointing_error"][::every])
    noise_level = SIGMA  # the size of a noise sample: what a new realisation changes
    changes = [float(np.max(np.abs(b - a))) for a, b in itertools.pairwise(runs)]
    assert changes[-1] < 0.1 * noise_level, changes
    assert all(c2 < 0.7 * c1 for c1, c2 in itertools.pairwise(changes)), changes
