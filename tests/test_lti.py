"""lti.expm (numpy, not scipy's threaded OpenBLAS) against the exponential at 50 digits,
on the boom's and the mechanism's input blocks from 10 us to 10 s; a copied core shares
its HeldInputSystem (immutable), so a restored FMU state keeps the step-size cache."""

from __future__ import annotations

import copy
from decimal import Decimal, getcontext

import numpy as np
import pytest

from cosim.adcs.boom import BoomMode
from cosim.adcs.lti import expm
from cosim.adcs.pointing_mechanism import PointingMechanism


def _exact(a: np.ndarray) -> np.ndarray:
    """exp(a) by scaling and squaring a 30-term Taylor series in 50-digit decimals."""
    getcontext().prec = 50
    n = len(a)
    d = [[Decimal(float(x)) for x in row] for row in a]
    norm, s = max(sum(abs(d[i][j]) for i in range(n)) for j in range(n)), 0
    while norm > Decimal("0.01"):
        norm, s = norm / 2, s + 1
    d = [[x / Decimal(2) ** s for x in row] for row in d]

    def mul(x, y):
        return [[sum(x[i][k] * y[k][j] for k in range(n)) for j in range(n)] for i in range(n)]

    out = [[Decimal(int(i == j)) for j in range(n)] for i in range(n)]
    term = [row[:] for row in out]
    for k in range(1, 30):
        term = [[x / k for x in row] for row in mul(term, d)]
        out = [[out[i][j] + term[i][j] for j in range(n)] for i in range(n)]
    for _ in range(s):
        out = mul(out, out)
    return np.array([[float(x) for x in row] for row in out])


def _block(system) -> np.ndarray:
    n, m = system.B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = system.A, system.B
    return block


@pytest.mark.parametrize("system", [BoomMode().system, PointingMechanism()._linear],
                         ids=["boom", "apm"])
@pytest.mark.parametrize("h", [1e-5, 1e-3, 0.02, 0.1, 1.0, 10.0])
def test_expm_is_the_exponential_to_rounding(system, h):
    block = _block(system) * h
    exact = _exact(block)
    # measured: at most 1.5e-13 of the largest entry (h = 10 s, 13 squarings); scipy's
    # expm is within 1.4e-13 on the same cases
    assert np.max(np.abs(expm(block) - exact)) <= 1e-12 * np.max(np.abs(exact))


def test_expm_of_zero_and_of_a_non_finite_matrix():
    assert np.max(np.abs(expm(np.zeros((3, 3))) - np.eye(3))) <= 1e-15
    assert np.all(np.isnan(expm(np.array([[np.inf, 0.0], [0.0, 1.0]]))))


def test_a_copied_core_shares_its_step_cache():
    boom = BoomMode()
    boom.step(0.001, 1e-4, 0.0)
    saved = copy.deepcopy(boom)
    assert saved.system is boom.system and 0.001 in saved.system._cache
    saved.step(0.001, 1e-4, 0.0)
    assert saved.x != boom.x  # the state itself is copied, not shared
