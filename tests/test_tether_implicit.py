"""The linearly implicit methods of benchmarks/tether_implicit.py (benchmarks/tether_ros2.c:
the ROS2 prototype, and the kernel's ROS34PW2 with its reuse settings as arguments; issue
18; docs/tether-model.md, "ROS2 with the artefact modes damped"). These tests keep them
honest: they converge to RK4 under the same damping, ROS2's step does not depend on n,
events stay hard stops at the length law's instants, a rollback repeats a step, the
damping is what keeps ROS2's error test off the ringing, ROS34PW2 with its factorisation
kept (ros34pw2w, and ros34pw2h: RK4 until the last insertion) keeps the accuracy and the
steps of a fresh W every step, and after an insertion its step is set by the chain's
ringing."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import benchmark_module

from cosim.tether import Mode, deployment

DAMPING = 4.51  # N s/m, zeta_top = 0.1 at every n


@pytest.fixture(scope="module")
def bench():
    return benchmark_module("tether_implicit")


def stationkeeping_tension(bench, config: str, n: int, t_end: float = 10.0) -> np.ndarray:
    """Exit tension every 0.05 s, the damped chain laid out at natural length (it rings)."""
    model = bench.make(config, n, DAMPING, mode=Mode.STATIONKEEPING)
    out = []
    for t in np.arange(0.05, t_end + 1e-9, 0.05):
        model.advance(float(t))
        out.append(model.outputs().tension)
    return np.array(out)


def test_ros2_converges_to_rk4_under_the_same_damping(bench):
    """n = 10, 10 s: the run's mean tension against RK4 at omega_max h = 0.05 falls about
    100x for each 100x tighter tolerance (order 2, step ~ tol^(1/2); measured 3.3e-3, 5.0e-5,
    5.1e-7 at 1e-6, 1e-8, 1e-10)."""
    reference = stationkeeping_tension(bench, "rk4:0.05", 10).mean()
    diffs = [abs(stationkeeping_tension(bench, f"ros2:{tol}", 10).mean() / reference - 1)
             for tol in ("1e-6", "1e-8", "1e-10")]
    assert diffs[0] > 20 * diffs[1] > 400 * diffs[2]
    assert diffs[2] < 5e-6


def test_ros34pw2_is_third_order_and_needs_far_fewer_steps(bench):
    """The same case: ROS34PW2 (a third-order W-method on the same J and solve) at 1e-10 is
    within 1e-6 of RK4 (measured 8.2e-8) in a tenth of ROS2's steps (1 053 against
    25 502)."""
    reference = stationkeeping_tension(bench, "rk4:0.05", 10).mean()
    steps = {}
    for method in ("ros2", "ros34pw2"):
        model = bench.make(f"{method}:1e-10", 10, DAMPING, mode=Mode.STATIONKEEPING)
        tension = []
        for t in np.arange(0.05, 10.0 + 1e-9, 0.05):
            model.advance(float(t))
            tension.append(model.outputs().tension)
        steps[method] = model.step_counts[0]
        if method == "ros34pw2":
            assert abs(np.mean(tension) / reference - 1) < 1e-6
    assert steps["ros34pw2"] < 0.1 * steps["ros2"]


def test_ros2_step_does_not_depend_on_n(bench):
    """Fully deployed and damped, ROS2's steps over 10-20 s are the same at n = 10 and
    n = 100 (measured 241 and 247 at 1e-6), where RK4's fixed step falls as 1/n: the cost
    of a simulated second grows as n, not n^2."""
    steps = {}
    for config in ("ros2:1e-6", "rk4:2"):
        for n in (10, 100):
            model = bench.make(config, n, DAMPING, mode=Mode.STATIONKEEPING)
            model.advance(10.0)
            before = model.step_counts[0]
            model.advance(20.0)
            steps[config, n] = model.step_counts[0] - before
    assert 0.85 < steps["ros2:1e-6", 100] / steps["ros2:1e-6", 10] < 1.15
    assert steps["rk4:2", 100] > 3 * steps["rk4:2", 10]


@pytest.mark.parametrize("config", ["ros2:1e-6", "ros2:1e-7", "ros34pw2:1e-6",
                                    "ros34pw2:1e-9"])
def test_every_insertion_is_at_the_length_laws_instant(bench, config):
    """The note's deployment (n = 4) to 12 000 s: the three insertions happen at the
    instants the length law gives (the same floats), l there within 1e-9 s of its target,
    and the step after each is chosen afresh."""
    model = bench.make(config, 4, DAMPING)
    p, times, insert = model.params, [], model._insert_particle

    def capture_then_insert(piece):
        times.append(model.time)
        insert(piece)
        assert model._step[0] == 0.0

    model._insert_particle = capture_then_insert
    for t in np.arange(100.0, 12_000.0 + 1e-9, 100.0):
        model.advance(float(t))
    assert model.n == p.n_segments and model.step_counts[0] > 0
    pieces = deployment.rate_law(0.0, p.initial_length, p.alpha, p.orbit_rate, p.l1, p.l2,
                                 p.tether_length)
    for t, n in zip(times, range(1, p.n_segments), strict=True):
        target = n * p.segment_length + p.insertion_offset
        assert t == min(piece.time_of(target) for piece in pieces)
        piece = deployment.piece_at(model.pieces, t)
        assert abs(piece.length(t) - target) / piece.rate(t) < 1e-9  # s


@pytest.mark.parametrize("method", ["ros2", "ros34pw2", "ros34pw2w"])
def test_a_rollback_repeats_the_step_bit_for_bit(bench, method):
    model = bench.make(f"{method}:1e-8", 10, DAMPING, mode=Mode.STATIONKEEPING)
    model.advance(5.0)
    saved, at_save = model.snapshot(), model.step_counts[0]
    assert saved["step"][0] > 0.0  # the carried step is in the state
    model.advance(7.5)
    after, at_end = model.y.copy(), model.step_counts[0]
    model.restore(saved)
    model.advance(7.5)
    assert np.array_equal(model.y, after)
    assert model.step_counts[0] - at_end == at_end - at_save  # the same steps again


def test_the_damping_keeps_the_error_test_off_the_ringing(bench):
    """n = 30, the 5 s after insertion 10 at 1e-8: undamped, ROS2's error test resolves the
    artefact modes' ringing (measured 27 578 steps on 18 Dec; 55 467 when written: the
    count depends on the state DOPRI5 reaches at the insertion, 27 745 and 30 000 at nearby
    tolerances); with c_s = 4.51 it damps away (5 103): the modelling decision the
    prototype rests on."""
    steps = {}
    for c_s in (DAMPING, 0.0):
        model = bench.make("ros2:1e-8", 30, c_s)
        model.restore(bench.insertion_start(30, c_s))
        model._step[:] = 0.0
        t0 = model.time
        for i in range(1, 101):
            model.advance(t0 + 0.05 * i)
        steps[c_s] = model.step_counts[0]
    assert steps[0.0] > 5 * steps[DAMPING]


def ros34_run(bench, config: str, n: int = 10, t_end: float = 10.0) -> tuple:
    """(tension every 0.05 s, model, factorisations) of the ringing chain of
    stationkeeping_tension."""
    model = bench.make(config, n, DAMPING, mode=Mode.STATIONKEEPING)
    out = []
    for t in np.arange(0.05, t_end + 1e-9, 0.05):
        model.advance(float(t))
        out.append(model.outputs().tension)
    return np.array(out), model, model.factorisations


def test_kept_factorisation_keeps_accuracy_steps_and_rejections(bench):
    """n = 10, 10 s of ringing at 1e-10: a fresh W every step (ros34pw2) factors once an
    attempt; with W kept (REUSE) a factorisation serves several steps (measured 1 in ~5
    here with the 0.05 s calls, each starting afresh), while the steps stay within 5 % of
    the fresh W's, the rejections within 5 % of the attempts, and the mean tension within
    1e-6 of RK4 at omega_max h = 0.05 as the fresh W's."""
    reference = stationkeeping_tension(bench, "rk4:0.05", 10).mean()
    fresh_tension, fresh, fresh_factored = ros34_run(bench, "ros34pw2:1e-10")
    tension, kept, factored = ros34_run(bench, "ros34pw2w:1e-10")
    steps, rejected = kept.step_counts[0], kept.step_counts[1]
    assert fresh_factored == fresh.step_counts[0] + fresh.step_counts[1]
    assert abs(fresh_tension.mean() / reference - 1) < 1e-6
    assert factored < 0.4 * (steps + rejected)
    assert steps < 1.05 * fresh.step_counts[0]
    assert rejected < 0.05 * (steps + rejected)
    assert abs(tension.mean() / reference - 1) < 1e-6
    assert abs(tension.mean() / fresh_tension.mean() - 1) < 1e-7


def test_a_spring_going_slack_forces_a_new_factorisation(bench):
    """n = 100 laid out at natural length: its ringing takes springs slack near 4.23-4.27 s
    (and none at 2-2.5 s). In one call over 4.0-4.5 s the kept-W run refactors more often
    with the slack-pattern test than without it; over 2.0-2.5 s the test never fires (the
    two runs are the same bits)."""
    settled = bench.make("rk4:2", 100, DAMPING, mode=Mode.STATIONKEEPING)
    runs = {}
    for start in (2.0, 4.0):
        settled.advance(start)
        snap = settled.snapshot()
        for pattern in (1, 0):
            model = bench.make("ros34pw2w:1e-10", 100, DAMPING, mode=Mode.STATIONKEEPING)
            model.reuse = (*bench.REUSE[:3], pattern)
            model.restore(snap)
            model._step[:] = 0.0
            model.advance(start + 0.5)
            runs[start, pattern] = (model.y.copy(), model.factorisations)
    assert runs[4.0, 1][1] > runs[4.0, 0][1]
    assert np.array_equal(runs[2.0, 1][0], runs[2.0, 0][0])
    assert runs[2.0, 1][1] == runs[2.0, 0][1]


def test_the_hybrid_is_rk4_until_the_last_insertion_then_ros34pw2(bench):
    """ros34pw2h on the note's deployment (n = 4) to 14 000 s: until the third and last
    insertion it is RK4 at omega_max h = 2 bit for bit (the same kernel call and substep);
    from then on ROS34PW2 with W kept (factorisations counted), on RK4's in-plane angle to
    1e-8 rad and tension to 1e-6 at 14 000 s."""
    rk4, hybrid = bench.make("rk4:2", 4, DAMPING), bench.make("ros34pw2h:1e-10", 4, DAMPING)
    equal_before = []
    for t in np.arange(100.0, 14_000.0 + 1e-9, 100.0):
        rk4.advance(float(t))
        hybrid.advance(float(t))
        if hybrid.n < 4:
            equal_before.append(np.array_equal(rk4.y, hybrid.y))
            assert hybrid.factorisations == 0
    assert equal_before and all(equal_before) and hybrid.n == 4
    assert hybrid.factorisations > 0
    assert abs(hybrid.outputs().in_plane_angle - rk4.outputs().in_plane_angle) < 1e-8
    assert abs(hybrid.outputs().tension / rk4.outputs().tension - 1) < 1e-6


def test_after_an_insertion_ros34pw2s_step_is_set_by_the_ringing(bench):
    """n = 10, the 20 s after insertion 5 (benchmark part `ringing`), ROS34PW2 without the
    hybrid's RK4: the step is short at first and grows as the chain rings down (measured
    1.3 ms in the first second, 10.5 ms over 5-20 s); it is not W's age (a fresh W every
    step takes the same steps, 3 381 against 3 408), it follows the tolerance as an order-2
    estimate on a resolved motion does (10x tighter: 10^(1/3) = 2.15 times the steps,
    measured 2.12), and four times the damping (the ringing dies sooner) halves the steps
    (measured 1 513). docs/tether-model.md, "Why ROS34PW2's steps stay short"."""
    configs = ["ros34pw2w:1e-10", "ros34pw2:1e-10", "ros34pw2w:1e-9"]
    case = bench.ringing_case(10, 5, DAMPING, configs, 20.0)
    rows = {r["config"]: r for r in case["rows"]}
    kept, fresh, loose = (rows[c] for c in configs)
    assert case["bins_s"] == [0.0, 1.0, 5.0, 20.0]
    first, *_, last = kept["mean_step_ms_by_bin"]
    assert last > 4 * first
    assert abs(kept["steps"] / fresh["steps"] - 1) < 0.05
    assert fresh["factorisations"] == fresh["steps"] + fresh["rejected"]
    assert 1.8 < kept["steps"] / loose["steps"] < 2.6
    damped = bench.ringing_case(10, 5, 4 * DAMPING, configs[:1], 20.0)["rows"][0]
    assert damped["steps"] < 0.6 * kept["steps"]
