"""One step of the kernel's embedded pairs against the same tableau stepped in Python
(docs/tether-model.md, "DOP853 on the note's case"): the stage sums (row_sum), DOP853's
new solution and error estimates in one pass (final_sums), the error norm and the H211b
controller's proposal, on a laid-out chain whose springs ring, so that every stage and
every slot of the state counts."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate._ivp import dop853_coefficients as d8

from cosim.tether import Mode, TetherModel, TetherParameters, kernel
from cosim.tether.dynamics import BODY_STATES as BODY
from cosim.tether.dynamics import PARTICLE_STATES as PART

H = 0.3  # s: omega_max h = 5, inside DOP853's stability (5.96), its error far above roundoff
SAFE, BETA = 0.9, 0.04  # tether_adaptive's controller, DOP853's beta (a rejected retry's)
EXPO = 1.0 / 8.0 - 0.75 * BETA  # a rejected step's retry exponent for DOP853 (order 7 + 1)
K = 8  # H211b's k for DOP853: the error estimate's order + 1


def ringing_chain() -> TetherModel:
    """Stationkeeping at n = 4, each spring stretched 1.25 times what the gravity gradient
    stretches it at the payload (0.13 N): the springs ring and stay taut."""
    params = TetherParameters(mode=Mode.STATIONKEEPING, n_segments=4, integrator="dop853")
    return TetherModel(params, initial_stretch=1.25 * 0.13 / params.spring_stiffness)


def python_dop853(model: TetherModel, h: float):
    """The new solution (quaternion renormalised), and the two error vectors."""
    t, y = model.time, model.y.copy()
    f = lambda tt, yy: model.kernel_derivatives(tt, yy)[0]  # noqa: E731
    k = np.zeros((13, y.size))
    k[0] = f(t, y)
    for s in range(1, 12):
        k[s] = f(t + d8.C[s] * h, y + h * (d8.A[s, :s] @ k[:s]))
    z = y + h * (d8.B @ k[:12])
    z[9:13] /= np.linalg.norm(z[9:13])
    k[12] = f(t + h, z)
    return y, z, h * (d8.E5 @ k), h * (d8.E3 @ k)


def dop853_error(y, z, e5, e3, tol: float) -> float:
    """tether_adaptive's norm: a particle's velocity relative to C's, one scale for both
    estimates, Hairer's combination of the two."""
    rel = lambda v: np.concatenate([v[:BODY], *(  # noqa: E731
        np.concatenate([v[i:i + 3] - v[3:6], v[i + 3:i + PART]])
        for i in range(BODY, v.size, PART))])
    scale = tol + tol * np.maximum(np.abs(rel(y)), np.abs(rel(z)))
    s5, s3 = np.sum((rel(e5) / scale) ** 2), np.sum((rel(e3) / scale) ** 2)
    return s5 / np.sqrt((s5 + 0.01 * s3) * y.size)


def kinds(size: int) -> list[list[int]]:
    """The state's slots by kind: w, vC, rC, the quaternion, the particles' v, their q."""
    starts = range(BODY, size, PART)
    return [[0, 1, 2], [3, 4, 5], [6, 7, 8], [9, 10, 11, 12],
            [j + i for j in starts for i in range(3)],
            [j + i for j in starts for i in range(3, PART)]]


def kernel_try(model: TetherModel, h: float, tol: float, memory: tuple = (0.0, 0.0)
               ) -> tuple[np.ndarray, float, list]:
    """One attempt of tether_adaptive (DOP853) from t to t + h, h to try, at most one step
    (max_steps 1), the controller's memory (err_old, h_old; h_old 0: none): the state
    after, the step it proposes next, its counts."""
    model._load_kernel_arrays(model.pieces[0])
    y, masses, constants, piece, work, _ = model._pointers()
    step, tolerances = np.array([h, *memory]), np.array([tol, tol, 5.0, 1.0])
    counts = np.zeros(5)
    model._lib.tether_adaptive(1, model.time, model.time + h, kernel.pointer(step),
                               kernel.pointer(tolerances), y, model.n, masses, constants,
                               piece, 0, work, kernel.pointer(counts))
    return model.y.copy(), float(step[0]), [int(c) for c in counts[:3]]


@pytest.mark.skipif(kernel.choice() != "compiled", reason="the compiled kernel's step")
def test_one_dop853_step_is_the_tableau_stepped_in_python():
    """The kernel's step and its proposal for the next one are DOP853's (scipy's
    coefficients) stepped with the kernel's derivatives."""
    model = ringing_chain()
    y, z, e5, e3 = python_dop853(model, H)
    tol = dop853_error(y, z, e5, e3, 1.0) / 0.3  # the step's error: 0.3 of the tolerance
    err = dop853_error(y, z, e5, e3, tol)
    assert err == pytest.approx(0.3, rel=1e-3)  # (rtol enters the scale too)
    state, proposal, counts = kernel_try(model, H, tol)
    assert counts == [1, 0, 13]  # one accepted step, no kink: f(y) and 12 stages
    # the state: to 1e-6 of each kind's increment, above the roundoff that the stiff springs
    # carry from the inertial velocities (km/s) into every stage: 256 ulp of its magnitude
    increment, difference = z - y, np.abs(state - z)
    for kind in kinds(y.size):
        allowed = (1e-6 * np.max(np.abs(increment[kind]))
                   + 256 * np.spacing(np.max(np.abs(y[kind]))))
        assert np.max(difference[kind]) <= allowed, kind
    # the proposal from that error, with no memory (a restart's): h safe err^(-1/k)
    # (the two norms differ by the roundoff in the error estimates, 1e-4 of it at this h)
    assert proposal == pytest.approx(H * SAFE * err ** (-1 / K), rel=1e-5)
    # and H211b's after an accepted step (err_old, h_old) = (0.5, 0.2 s):
    # h safe (err err_old)^(-1/(4k)) (h / h_old)^(-1/4)
    _, proposal, _ = kernel_try(ringing_chain(), H, tol, memory=(0.5, 0.2))
    assert proposal == pytest.approx(
        H * SAFE * (err * 0.5) ** (-1 / (4 * K)) * (H / 0.2) ** -0.25, rel=1e-5)


@pytest.mark.skipif(kernel.choice() != "compiled", reason="the compiled kernel's step")
def test_a_step_over_its_tolerance_is_rejected_with_the_error_of_the_tableau():
    """At a tolerance that puts the same step's error at 3 the step is rejected and the
    next try is h / (err^expo / safe): the error estimate is the tableau's, not zero."""
    model = ringing_chain()
    y, z, e5, e3 = python_dop853(model, H)
    tol = dop853_error(y, z, e5, e3, 1.0) / 3.0
    err = dop853_error(y, z, e5, e3, tol)
    state, proposal, counts = kernel_try(model, H, tol)
    assert counts == [0, 1, 13]
    assert np.array_equal(state, y)  # nothing taken
    assert proposal == pytest.approx(H / (err**EXPO / SAFE), rel=1e-5)
