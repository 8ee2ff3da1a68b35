"""ecos against this master on the pointing loop (issue 17; benchmarks/ecos_compare.py
measures it in full, 30 s and down to 0.02 / 128 s).

- This master's APM torque converges under step halving, at first order (its Jacobi zoh
  coupling), on the noise-free loop (the sensor draws one noise sample per step, so with
  noise the answer moves with the step and never converges).
- The difference of ecos and this master is the exchange at each communication point,
  and nothing else: ecos equals ecos's algorithm replayed in FMPy with one exchange after
  each step (one level of direct feedthrough), this master the same replay with three (the
  chain APE -> APM torque -> boom tip acceleration -> APM), both to round-off.
The first second holds the torque's peak and its largest differences.
"""

from __future__ import annotations

import itertools
import math

import host_checks as hc
import numpy as np
import pytest
from conftest import fmu_path

from cosim.scenarios import runner
from cosim.ssp import read_ssd

STOP = 1.0
STEP = 0.02  # the scenario's step, and the APE's sample period
TORQUE, ERROR = "apm.drive_torque", "sensor.pointing_error"


@pytest.fixture(scope="module")
def noise_free(tmp_path_factory):
    for name in ("AttitudeRamp", "RfSensor", "PointingElectronics", "PointingMechanism",
                 "BoomMode"):
        fmu_path(name)  # built, or the test fails saying so
    return hc.pointing_scenario(tmp_path_factory.mktemp("pointing"), noise=False)


def master(ssd, step: float) -> dict[str, np.ndarray]:
    scenario = read_ssd(ssd)
    scenario.base_step, scenario.output_interval = step, step
    columns, _ = runner.run(scenario, STOP)
    assert np.allclose(columns["time"], step * np.arange(len(columns["time"])), atol=1e-9)
    return columns


def test_the_masters_apm_torque_converges_at_first_order(noise_free):
    ssd, _ = noise_free
    steps = [STEP / 2 ** j for j in range(5)]
    torques = [master(ssd, h)[TORQUE] for h in steps]
    # each halving's largest change, at the coarser run's points, of the finer's peak
    changes = [np.max(np.abs(coarse - fine[::2])) / np.max(np.abs(fine))
               for coarse, fine in itertools.pairwise(torques)]
    assert all(b < a for a, b in itertools.pairwise(changes)), changes
    orders = [math.log2(a / b) for a, b in itertools.pairwise(changes)]
    # first order: the changes halve (pre-asymptotic at 0.02 s: 1.33, 1.23, then 1.09)
    assert abs(orders[-1] - 1) < 0.2, orders
    assert changes[-1] < 0.01, changes  # 0.0025 -> 0.00125 s: under 1 % of the peak


def test_ecos_and_this_master_differ_by_the_exchanges_per_step(noise_free, tmp_path):
    ssd, ssp = noise_free
    hc.ecos_binary(tmp_path)  # skips where ecospy is absent (fails under CI)
    steps = round(STOP / STEP)
    names = [v.replace(".", "::") for v in (TORQUE, ERROR)]
    ecos = hc.ecos_values(ssp, STEP, steps, names)
    ours = master(ssd, STEP)
    one, three = (hc.ecos_algorithm(ssd, steps, names, levels=n) for n in (1, 3))
    for k, (name, replayed) in enumerate(zip(names, (TORQUE, ERROR), strict=True)):
        peak = np.max(np.abs(ours[replayed]))
        assert np.max(np.abs(ecos[:, 1 + k] - one[name])) <= 1e-12 * peak, name
        assert np.max(np.abs(ours[replayed] - three[name])) <= 1e-12 * peak, name
    # and the exchanges do matter: ecos and this master differ by percents of the peak
    peak = np.max(np.abs(ours[TORQUE]))
    assert np.max(np.abs(ecos[:, 1] - ours[TORQUE])) > 0.01 * peak
