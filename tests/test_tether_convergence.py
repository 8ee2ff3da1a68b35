"""Convergence of the tether in the number of segments (EA and mass per length kept): the
chain's modes approach the continuous tether's, and the simulated chain rings at its own
modes, so the 1.36 Hz of n = 4 is a property of the lumping (docs/tether-model.md,
"Convergence in the number of segments"; the full runs: benchmarks/tether_convergence.py)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import record

from cosim.tether import Mode, TetherModel, TetherParameters
from cosim.tether.modes import chain_frequencies, continuum_frequencies, spectral_peak

SAMPLE = 0.05  # s


def test_continuum_frequencies_solve_the_end_conditions():
    """Limits of the rod between two masses: a light tether (1 g) has the two-body spring's
    frequency sqrt(EA/L (1/mB + 1/mP)); with both end masses tiny (1 g), the free-free
    rod's n c / (2 L)."""
    p = TetherParameters(tether_mass=1e-3)
    two_body = np.sqrt(p.axial_stiffness / p.tether_length
                       * (1 / p.spacecraft_mass + 1 / p.payload_mass)) / (2 * np.pi)
    assert continuum_frequencies(p, 1)[0] == pytest.approx(two_body, rel=1e-4)
    free = TetherParameters(spacecraft_mass=1e-3, payload_mass=1e-3)
    speed = np.sqrt(free.axial_stiffness * free.tether_length / free.tether_mass)
    expected = speed / (2 * free.tether_length) * np.arange(1, 4)
    assert continuum_frequencies(free, 3) == pytest.approx(expected, rel=1e-4)


def test_chain_modes_converge_to_the_continuous_tether_at_first_order():
    """The deploying segment is a rigid constraint, so one segment in n carries no strain:
    the chain is too stiff by about 1/n and its modes converge at first order. Measured
    errors of the second mode: 24.8 % (n = 4), 1.9 % (50), 0.96 % (100), 0.48 % (200)."""
    continuum = continuum_frequencies(TetherParameters(), 3)
    assert continuum[1] == pytest.approx(1.0899, abs=1e-4)  # not the n = 4 chain's 1.3607
    errors = {n: np.array(chain_frequencies(TetherParameters(n_segments=n), 3)) / continuum - 1
              for n in (4, 50, 100, 200)}
    assert np.all(errors[200] > 0) and np.all(errors[200] < 0.01)
    for n in (50, 100):
        assert errors[n] / errors[2 * n] == pytest.approx(2.0, abs=0.1)  # first order
    assert errors[4][1] == pytest.approx(0.248, abs=0.002)


@pytest.mark.parametrize("n_segments", [4, 8])
def test_stationkeeping_tension_rings_at_the_chains_own_first_mode(n_segments):
    """Laid out at natural length at 1 km, gravity gradient loads the chain and it rings:
    400 s of tension at 20 Hz peak at the chain's first mode for this n (resolution
    0.0025 Hz, refined; measured 0.27252 Hz against 0.27254 for n = 4 and 0.25093 against
    0.25143 for n = 8), which moves 0.021 Hz between n = 4 and 8, 9x the bin spacing."""
    params = TetherParameters(mode=Mode.STATIONKEEPING, n_segments=n_segments)
    run = record(TetherModel(params), SAMPLE * np.arange(1, 8001), fields=("tension",))
    first = chain_frequencies(params, 1)[0]
    assert spectral_peak(run["tension"], SAMPLE)[0] == pytest.approx(first, abs=1e-3)
    other = chain_frequencies(TetherParameters(n_segments=12 - n_segments), 1)[0]
    assert abs(other - first) > 0.02
