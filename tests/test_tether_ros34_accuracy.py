"""How accurate ROS34PW2 is where it was seen to be off (docs/tether-model.md, "ROS34PW2
against a converged reference"): with one particle out it is a correct third-order method
whose error falls with the tolerance (not a bug; the window means move because its error
is about its tolerance, and the 0.2 mN tension of a 1-3 m tether is that error's
Baumgarte force), and the hybrid's first ROS34PW2 window, which holds the last insertion,
is nearer a converged RK4 than RK4 at omega_max h = 2 is."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from cosim.tether import TetherModel, TetherParameters

DAMPING = 4.51  # N s/m, as the measured runs (tests/test_tether_ros34.py)
SAMPLE, WINDOW = 0.5, 200.0


class PureRos34(TetherModel):
    """Integrator "ros34pw2" without the hybrid's RK4 phase (what n_segments = 1 got before
    ros34pw2 was refused below n_segments = 4 for this inaccuracy)."""

    def insertions_ahead(self) -> bool:
        return False


def ros34(rtol: float, max_step: float = 5.0, n: int = 4) -> TetherModel:
    return PureRos34(TetherParameters(n_segments=n, segment_damping=DAMPING,
                                      integrator="ros34pw2", rtol=rtol, atol=rtol,
                                      max_step=max_step))


def rk4(omega_h: float, max_substep: float, n: int = 4) -> TetherModel:
    return TetherModel(TetherParameters(n_segments=n, segment_damping=DAMPING,
                                        rk4_omega_h=omega_h, max_substep=max_substep))


def windows(model: TetherModel, t0: float, t1: float) -> np.ndarray:
    """Means of (tension, constraint residual e) over each 200 s window of [t0, t1]."""
    times = t0 + SAMPLE * np.arange(1, round((t1 - t0) / SAMPLE) + 1)
    rows = []
    for t in times:
        model.advance(float(t))
        out = model.outputs()
        rows.append((out.tension, out.constraint_error))
    return np.array(rows).reshape(-1, round(WINDOW / SAMPLE), 2).mean(axis=1)


@pytest.fixture(scope="module")
def one_particle_reference():
    """RK4 at omega_max h = 0.1, 5 ms at most, the first 400 s (one particle out)."""
    return windows(rk4(0.1, 0.005), 0.0, 400.0)


def tension_error(means: np.ndarray, reference: np.ndarray) -> float:
    return float(np.max(np.abs(means[:, 0] / reference[:, 0] - 1)))


def test_ros34pw2_is_third_order_with_one_particle_out(one_particle_reference):
    """At fixed steps (error control off: rtol = atol = 1, every step max_step) the tension
    window means' error falls 8x a halving, order 3 (measured 9.2x and 8.5x from 0.1 s;
    4.3e-4 at 0.1 s): the tableau and the stages are right, the error is truncation."""
    errors = [tension_error(windows(ros34(1.0, h), 0.0, 400.0), one_particle_reference)
              for h in (0.1, 0.05, 0.025)]
    ratios = [a / b for a, b in itertools.pairwise(errors)]
    assert all(6.0 < r < 11.0 for r in ratios), (errors, ratios)


def test_ros34pw2s_error_falls_with_its_tolerance(one_particle_reference):
    """Error-controlled, one particle out: 10x tighter tolerance, at least 4x smaller
    window-mean error (measured 6.8x and 6.2x: 1.4e-3, 2.1e-4, 3.3e-5 of the tension at
    1e-9, 1e-10, 1e-11 over the first 400 s), and the constraint residual e, through which
    the error reaches the tension (kp e and kv e' in the constraint force), falls with it
    (1.5e-9, 1.9e-10, 2.8e-11 m^2 in window 1) and is over 100x DOP853's at the same
    tolerance (2.9e-15 at 1e-10): ROS34PW2's error is about its tolerance, DOP853's far
    below it."""
    runs = {tol: windows(ros34(tol), 0.0, 400.0) for tol in (1e-9, 1e-10, 1e-11)}
    errors = [tension_error(runs[tol], one_particle_reference) for tol in sorted(runs)[::-1]]
    assert errors[0] > 4.0 * errors[1] > 16.0 * errors[2], errors
    residual = {tol: abs(runs[tol][-1, 1]) for tol in runs}
    assert residual[1e-9] > residual[1e-10] > residual[1e-11]
    dop853 = TetherModel(TetherParameters(segment_damping=DAMPING, integrator="dop853",
                                          rtol=1e-10, atol=1e-10))
    assert abs(windows(dop853, 0.0, 400.0)[-1, 1]) < 0.01 * residual[1e-10]


@pytest.mark.parametrize("n, window", [(10, 61), (30, 69)])
def test_the_hybrids_last_insertion_window_is_nearer_the_truth_than_rk4s(n, window):
    """The hybrid's first ROS34PW2 window, which holds the last insertion (n = 10: window
    61, 12 200-12 400 s, the insertion at 12 375.9 s; n = 30: window 69, the insertion at
    13 990.0 s), from RK4 at omega_max h = 2's state at the window's start (the hybrid's,
    bit for bit): the hybrid's tension window mean is within 1e-7 of RK4 at an eighth of
    that step everywhere (rk4_omega_h and max_substep / 8; measured 1.0e-8 and 1.9e-8
    from a sixteenth), RK4 at omega_max h = 2 more than 1e-6 off (3.2e-6, 9.8e-6), and RK4
    at a quarter of the step within 1e-7 (1.6e-8, 4.9e-8; an eighth 8.8e-10, 2.7e-9): the
    reference has converged."""
    start = WINDOW * window
    coarse = rk4(2.0, 0.02, n=n)
    coarse.advance(start)
    snap = coarse.snapshot()
    runs = {}
    for label, model in (("rk4:2", coarse),
                         ("hybrid", TetherModel(TetherParameters(
                             n_segments=n, segment_damping=DAMPING, integrator="ros34pw2",
                             rtol=1e-10, atol=1e-10))),
                         ("rk4/4", rk4(0.5, 0.005, n=n)), ("rk4/8", rk4(0.25, 0.0025, n=n))):
        model.restore(snap)
        runs[label] = windows(model, start, start + WINDOW)[0, 0]
    assert runs["hybrid"] != runs["rk4:2"]  # ROS34PW2 ran after the insertion
    off = {label: abs(value / runs["rk4/8"] - 1) for label, value in runs.items()}
    assert off["hybrid"] < 1e-7, off
    assert off["rk4:2"] > 1e-6, off
    assert off["rk4/4"] < 1e-7, off
