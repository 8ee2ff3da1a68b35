"""The exponential (ETD2RK) prototype of benchmarks/tether_trig.py (issue 18;
docs/tether-model.md, "A trigonometric integrator for the artefact modes: feasibility"):
exact on a linear chain at steps far past the explicit bound, second order with a frozen
linear part on a nonlinear problem, and on the tether close to RK4 at omega_max h = 3."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import benchmark_module
from scipy.linalg import expm


@pytest.fixture(scope="module")
def bench():
    return benchmark_module("tether_trig")


def linear_chain(n: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """y = [x, v] of n unit masses in a fixed-free spring chain (k = 100), and a constant
    force: y' = A y + b."""
    k = np.zeros((n, n))
    for i in range(n):
        k[i, i] = 200.0 if i < n - 1 else 100.0
        if i:
            k[i, i - 1] = k[i - 1, i] = -100.0
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-k, np.zeros((n, n))]])
    b = np.concatenate([np.zeros(n), np.linspace(0.1, 1.0, n)])
    return a, b


def test_exact_on_a_linear_chain_at_omega_h_30(bench):
    """Affine f: every step is the exact flow, whatever h omega (here 30 for the top mode,
    100 steps), and the oscillators' energy is kept."""
    a, b = linear_chain()
    omega_top = np.max(np.abs(np.linalg.eigvals(a).imag))
    h = 30.0 / omega_top
    p1, p2 = bench.phi_matrices(a, h)
    y0 = np.concatenate([np.linspace(0.0, 0.01, 6), np.zeros(6)])
    y = y0.copy()
    for _ in range(100):
        y = bench.etd2_step(lambda z: a @ z + b, y, a, p1, p2)
    # exact: y(t) = e^{At} (y0 + A^-1 b) - A^-1 b
    shift = np.linalg.solve(a, b)
    exact = expm(100 * h * a) @ (y0 + shift) - shift
    assert np.max(np.abs(y - exact)) < 1e-10 * np.max(np.abs(exact))


def test_second_order_with_a_frozen_linear_part(bench):
    """A stiff oscillator with a cubic term (x'' = -w^2 x - x^3 + slow forcing), A the
    linear part only: halving h divides the error at t = 2 by about 4 while h w >> 1."""
    w = 200.0
    a = np.array([[0.0, 1.0], [-w * w, 0.0]])

    def f(y):
        return np.array([y[1], -w * w * y[0] - 50.0 * y[0] ** 3 + 1e3])

    def run(h):
        p1, p2 = bench.phi_matrices(a, h)
        y = np.array([0.1, 0.0])
        for _ in range(round(2.0 / h)):
            y = bench.etd2_step(f, y, a, p1, p2)
        return y

    ref = run(2.0 / 64000)
    errors = [np.abs(run(2.0 / s) - ref)[0] for s in (400, 800, 1600)]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(3.0 < r < 5.5 for r in ratios), (errors, ratios)


def test_the_jacobian_sees_each_spring_whole(bench):
    """The kernel's Jacobian by differences: a middle particle's axial acceleration against
    its own axial position is -2 k_s / m_s (both springs taut on both sides of the
    difference; a step larger than the stretch would unload one and halve it)."""
    model = bench.start(30, 3.83e-5)  # n = 30's mean static stretch; P25 is 830 m out
    a = bench.jacobian(lambda y: model.kernel_derivatives(0.0, y)[0], model.y)
    p = model.params
    j = 13 + 6 * 24  # P25's row: v (3), then q (3); the chain hangs along body x
    assert a[j, j + 3] == pytest.approx(-2 * p.spring_stiffness / p.segment_mass, rel=1e-4)


@pytest.mark.parametrize("omega_h", [3.0, 30.0])
def test_tether_within_1e_4_of_rk4_far_past_the_explicit_bound(bench, omega_h):
    """Stationkeeping at n = 10 from the statically stretched chain, 5 s: the 1 s window
    means of tension and angle against the kernel's RK4 (omega h 0.1), on the same
    samples, at omega_max h = 3 and 30 (h = 0.07 s and 0.73 s against RK4's 2.4 ms)."""
    stretch = 1.14e-4  # the mean static stretch at n = 10 (static_stretch(10))
    (ref, modal_ref), _, _ = bench.run_rk4(10, stretch, 5.0, 0.1)
    wmax = bench.omega_max(bench.start(10, stretch))
    h = bench.on_grid(omega_h / wmax)
    (out, modal), stepper, _ = bench.run_etd(10, stretch, 5.0, h, 2.0)
    assert stepper.steps == int(5.0 / h + 1e-9) and 0.9 < wmax * h / omega_h < 1.1
    stride = round(h / bench.GRID) if h >= bench.GRID else None
    row = bench.compare(ref, out, stride, 1.2, modal_ref, modal,
                        bench.chain_modes(bench.start(10, stretch))[0])
    assert row["window_tension_rel_max"] < 1e-4
    assert row["window_theta_max"] < 1e-10
