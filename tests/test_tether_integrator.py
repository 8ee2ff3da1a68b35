"""The adaptive integrators (docs/tether-model.md, Integrator) against today's fixed-step
RK4: window means, convergence as rtol tightens, exact events, the physics tests' identities
under the adaptive method, and clear refusals of bad tolerances."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest
import test_tether_physics as physics

from cosim.tether import Mode, TetherModel, TetherParameters, deployment
from cosim.tether.parameters import Integrator

ADAPTIVE = ("dopri5", "dop853")
WINDOW = 200.0  # s, the window of the means compared (TETHER.md: means, not samples)
SAMPLE = 0.5  # s, as the FMU's default experiment


def window_means(params: TetherParameters, t_end: float) -> tuple[np.ndarray, np.ndarray]:
    """200 s window means of the exit tension and the in-plane angle, sampled every 0.5 s."""
    model = TetherModel(params)
    times = np.arange(SAMPLE, t_end + 1e-9, SAMPLE)
    tension, angle = np.empty(times.size), np.empty(times.size)
    for i, t in enumerate(times):
        model.advance(float(t))
        out = model.outputs()
        tension[i], angle[i] = out.tension, out.in_plane_angle
    per = round(WINDOW / SAMPLE)
    return tension.reshape(-1, per).mean(axis=1), angle.reshape(-1, per).mean(axis=1)


def worst(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a / b - 1.0)))


@pytest.fixture(scope="module")
def rk4_to_third_insertion():
    """Today's RK4 over the note's run up to 11 200 s: three insertions, the joins at l1
    and l2, and the chain ringing after each insertion."""
    return window_means(TetherParameters(), 11200.0)


@pytest.mark.parametrize("method", ADAPTIVE)
def test_adaptive_window_means_agree_with_rk4(method, rk4_to_third_insertion):
    """At the default tolerance every 200 s window mean of tension and in-plane angle is
    within 0.01 % of RK4's (the note's run; benchmarks/tether_cost.py does all 6 h)."""
    tension, angle = window_means(TetherParameters(integrator=method), 11200.0)
    rk4_tension, rk4_angle = rk4_to_third_insertion
    assert worst(tension, rk4_tension) < 1e-4
    assert worst(angle, rk4_angle) < 1e-4


@pytest.fixture(scope="module")
def rk4_at_half_step():
    """RK4 at half of today's step everywhere (omega_max h = 0.05, the benchmark's tight
    reference) over the same run: today's RK4 is 1.47e-5 from it (tension, window 53)."""
    return window_means(TetherParameters(rk4_omega_h=0.05, max_substep=1.0), 11200.0)


def test_adaptive_converges_as_rtol_tightens(rk4_to_third_insertion, rk4_at_half_step):
    """DOP853's distance from RK4 falls as rtol tightens, and the runs at 1e-10 and 1e-11
    differ less than 1e-8 and 1e-9 do: the answer converges, and towards RK4's refined
    answer, closer to it than today's RK4 is. Measured (tension; 0.7, 1 and 1.4 times each
    tolerance, PI and H211b controllers): from today's RK4 1.3e-4 to 4.7e-4 at 1e-8, 9.3e-6
    to 2.9e-5 at 1e-9, 1.3e-5 to 1.6e-5 at 1e-10 and 1e-11; from RK4 at half the step
    1.2e-4 to 4.6e-4, 1.0e-5 to 1.9e-5, and 1.3e-6 to 2.5e-6 at 1e-11 (the bound: 2x
    margin). From 1e-10 on the distance from today's RK4 is RK4's own error, so which of
    1e-10 and 1e-11 is nearer it is a draw (PI: 1.61e-5 and 1.58e-5, but 1.45e-5 and
    1.56e-5 at 1.4 times both; H211b 1.44e-5 and 1.65e-5): not asserted."""
    rk4_tension, tight_tension = rk4_to_third_insertion[0], rk4_at_half_step[0]
    runs = {tol: window_means(TetherParameters(integrator="dop853", rtol=tol, atol=tol),
                              11200.0)[0] for tol in (1e-8, 1e-9, 1e-10, 1e-11)}
    distance = {tol: worst(t, rk4_tension) for tol, t in runs.items()}
    refined = {tol: worst(t, tight_tension) for tol, t in runs.items()}
    assert distance[1e-8] > distance[1e-10]
    assert refined[1e-8] > refined[1e-9] > refined[1e-11]
    assert refined[1e-11] < worst(rk4_tension, tight_tension) / 3
    assert worst(runs[1e-10], runs[1e-11]) < worst(runs[1e-8], runs[1e-9])
    assert distance[1e-11] < 1e-4


def insertion_times(params: TetherParameters, t_end: float) -> tuple[list, TetherModel]:
    model = TetherModel(params)
    times = []
    insert = model._insert_particle

    def capture_then_insert(piece):
        times.append(model.time)
        insert(piece)
        assert model._step[0] == 0.0  # the next step is chosen afresh: a restart

    model._insert_particle = capture_then_insert
    for t in np.arange(100.0, t_end + 1e-9, 100.0):
        model.advance(float(t))
    return times, model


def law_insertion_times(params: TetherParameters) -> list[float]:
    pieces = deployment.rate_law(0.0, params.initial_length, params.alpha, params.orbit_rate,
                                 params.l1, params.l2, params.tether_length)
    out = []
    for n in range(1, params.n_segments):
        target = n * params.segment_length + params.insertion_offset
        out.append(min(piece.time_of(target) for piece in pieces))
    return out


@pytest.mark.parametrize("method, tol", [("rk4", 1e-11), ("dopri5", 1e-6), ("dopri5", 1e-11),
                                         ("dop853", 1e-6), ("dop853", 1e-12)])
def test_every_insertion_is_where_the_length_law_puts_it(method, tol):
    params = TetherParameters(integrator=method, rtol=tol, atol=tol)
    times, model = insertion_times(params, 12000.0)
    assert model.n == params.n_segments
    assert times == law_insertion_times(params)  # the same instants, not found by steps
    for t, n in zip(times, range(1, params.n_segments), strict=True):
        target = n * params.segment_length + params.insertion_offset
        piece = deployment.piece_at(model.pieces, t)
        assert abs(piece.length(t) - target) / piece.rate(t) < 1e-9  # s


def test_the_length_laws_joins_are_located_to_a_nanosecond():
    """l(t) reaches l1, l2 and (when the law would overshoot) L at the pieces' ends, to
    1e-9 s, and each end is where the next piece starts."""
    for l1, l2, length in ((250.0, 750.0, 1000.0), (400.0, 700.0, 1000.0)):
        p = TetherParameters(l1=l1, l2=l2, tether_length=length)
        pieces = deployment.rate_law(0.0, p.initial_length, p.alpha, p.orbit_rate, l1, l2,
                                     length)
        targets = [l1, l2] + ([length] if l1 + l2 > length else [])
        assert len(pieces) == len(targets) + 1
        for piece, after, target in zip(pieces, pieces[1:], targets, strict=False):
            assert after.t0 == piece.t_end
            assert abs(piece.length(piece.t_end) - target) / piece.rate(piece.t_end) < 1e-9


class Adaptive(TetherModel):
    """TetherModel with DOP853 at the default tolerances, for the physics tests."""

    def __init__(self, params: TetherParameters | None = None, **kwargs):
        params = dataclasses.replace(params or TetherParameters(), integrator="dop853")
        super().__init__(params, **kwargs)


@pytest.mark.parametrize("test", [
    *physics.ANY_INTEGRATOR,
    physics.test_dominant_tension_frequency_is_the_chains_eigenfrequency,
], ids=lambda test: test.__name__.removeprefix("test_"))
def test_physics_holds_under_the_adaptive_method(test, monkeypatch):
    monkeypatch.setattr(physics, "TetherModel", Adaptive)
    test()


def energy_drift(tol: float) -> float:
    params = TetherParameters(mode=Mode.STATIONKEEPING, integrator="dop853", rtol=tol,
                              atol=tol)
    model = TetherModel(params, initial_stretch=0.2)
    return physics.energy_drift(model, 1000.0)


PER_DECADE = 32  # tolerances a decade: the drift at one tolerance is a draw (median_drift)
OSCILLATION_ENERGY = 3 * 0.5 * TetherParameters().spring_stiffness * 0.2**2  # J, 22 J


@functools.cache
def median_drift(decade: float) -> float:
    """The median of energy_drift over PER_DECADE tolerances log-spaced across the decade
    from decade / sqrt(10). One tolerance's drift is the largest error of the many slack
    kinks crossed and moves several-fold with the last bit of the arithmetic: the same
    tolerance with the springs' stretch moved by one ulp of the positions, or rtol by one
    ulp, or the step controller changed, gives a new draw (at 1e-8 PI's 1.3e-4 J became
    6.8e-4 and 9.5e-4 J with last-place changes of the norm). What converges is the level
    over nearby tolerances: over five such draws for each of two controllers (PI, H211b)
    its median moved by at most 3.2x around 1e-5 and 1.8x around 1e-6 to 1e-11, where one
    tolerance's drift spans 10-1000x (docs/tether-model.md, The drift tests reviewed)."""
    return float(np.median([energy_drift(decade * 10.0 ** (i / PER_DECADE - 0.5))
                            for i in range(PER_DECADE)]))


def test_energy_drift_falls_as_rtol_tightens():
    """Undamped stationkeeping, springs going slack once a cycle (the physics test's case,
    over 1000 s): the drift falls as rtol tightens until it meets a floor of some 1e-4 J,
    not the kinks' (it is the same without them located, around 1e-8), presumably the
    roundoff of a total energy of -8.9e9 J (ulp 2e-6 J) over thousands of steps. Medians
    over 32 tolerances a decade, five draws each (PI and H211b controllers, measured 18 Dec
    2026): around 1e-5 1.1e-2 to 3.8e-2 J, around 1e-9 1.8e-4 to 3.0e-4 J (the bound
    below: 3.7x margin), around 1e-11 1.5e-4 to 2.1e-4 J (2.1x under 2e-5 of the 22 J of
    oscillation; single tolerances there reached 4.9e-4 J, over it). RK4 at its default
    step: 5.5e-3 J over 2000 s."""
    assert median_drift(1e-9) < median_drift(1e-5) / 10
    assert median_drift(1e-11) < 2e-5 * OSCILLATION_ENERGY


def test_slack_kinks_are_located_and_the_drift_converges():
    """The same case, where every spring goes slack and taut once a cycle: the force bends
    there, and a step across the bend loses the pair's order. The step that crosses one is
    tried again to end on it (kernel.c, first_kink). The medians (median_drift; ranges over
    five draws, PI and H211b) fall decade to decade down to the floor: around 1e-5, 1e-6,
    1e-7, 1e-8 1.1e-2 to 3.8e-2, 2.1e-3 to 4.2e-3, 7.5e-4 to 1.2e-3, 3.0e-4 to 4.4e-4 J
    (the smallest fall between two draws: 1.7x). With the kink test off (a copy of the
    kernel, both controllers) they are 1.7e-1 to 2.8e-1 and 1.3e-2 to 3.9e-2 J around 1e-5
    and 1e-6, with 21-27 % more evaluations, and this test fails: the bounds sit between,
    2.1x from either side around 1e-5, 1.8x and 1.7x around 1e-6. (Around 1e-7 they are
    2.1e-3 to 5.3e-3 J without, too close to tell apart; from 1e-8 on the floor hides the
    kinks.)"""
    medians = [median_drift(decade) for decade in (1e-5, 1e-6, 1e-7, 1e-8)]
    assert medians == sorted(medians, reverse=True) and len(set(medians)) == 4, medians
    assert medians[0] < 8e-2
    assert medians[1] < 7.5e-3


@pytest.mark.parametrize("change, says", [
    ({"rtol": 0.0}, "rtol = 0.0 must be > 0"),
    ({"rtol": -1e-6}, "rtol = -1e-06 must be > 0"),
    ({"rtol": 1e-15}, "rtol = 1e-15 must be >= 1e-13"),
    ({"atol": math.nan}, "atol = nan is not finite"),
    ({"atol": 0.0}, "atol = 0.0 must be > 0"),
    ({"max_step": math.inf}, "max_step = inf is not finite"),
    ({"integrator": "euler"}, "integrator = 'euler' must be one of rk4 (0), dopri5 (1), "
                              "dop853 (2)"),
    ({"integrator": 7}, "integrator = 7 must be one of"),
])
def test_bad_tolerances_are_clear_errors(change, says):
    params = TetherParameters(**change)
    assert any(problem.startswith(says) for problem in params.problems()), params.problems()
    with pytest.raises(ValueError, match=says.split(" must")[0].replace("(", r"\(")):
        TetherModel(params)


def test_integrator_names_and_numbers():
    assert [Integrator.of(x) for x in ("rk4", "DOPRI5", " dop853", 0, 1, 2, 2.0)] == [
        Integrator.RK4, Integrator.DOPRI5, Integrator.DOP853, Integrator.RK4,
        Integrator.DOPRI5, Integrator.DOP853, Integrator.DOP853]


def test_adaptive_run_counts_its_steps_and_a_rollback_repeats_it():
    model = TetherModel(TetherParameters(integrator="dop853", mode=Mode.STATIONKEEPING),
                        initial_stretch=0.01)
    model.advance(10.0)
    saved = model.snapshot()
    model.advance(20.0)
    after, counts = model.y.copy(), model.step_counts.copy()
    accepted, rejected, evaluations = counts[:3]
    assert accepted > 0 and evaluations >= 12 * (accepted + rejected)
    model.restore(saved)
    model.advance(20.0)
    assert np.array_equal(model.y, after)  # the carried step is part of the state


def rk4_positions(omega_h: float, t_end: float = 20.0, every: float = 0.5):
    """Stationkeeping at 1 km, n = 4, springs taut and ringing (stretched 0.2 mm against
    the gravity gradient's 0.34-0.4 mm, so none goes slack: the motion is smooth), RK4 at
    `omega_h`: the particles' positions every `every` s, the nominal and the actual step."""
    params = TetherParameters(mode=Mode.STATIONKEEPING, rk4_omega_h=omega_h, max_substep=1.0)
    model = TetherModel(params, initial_stretch=2e-4)
    positions = []
    for t in np.arange(every, t_end + 1e-9, every):
        model.advance(float(t))
        assert min(model.spring_tensions()) > 0  # smooth all along
        positions.append(model.y[13:].copy())
    nominal = model.substep()
    return np.array(positions), nominal, every / math.ceil(every / nominal - 1e-9)


def test_rk4_step_rule_sets_the_step_and_converges_at_fourth_order():
    """rk4_omega_h is omega_max h: the step is rk4_omega_h / (2 sqrt(ks/ms)), and the
    largest position error over 20 s (against omega h = 0.05) falls as h^4 from omega h =
    0.8 to 0.4 to 0.2 (measured orders 4.0 and 4.1; from 1.6 to 0.8 it is 2.7: there the
    top mode is outside RK4's asymptotic range, docs: Integrator)."""
    reference = rk4_positions(0.05)[0]
    p = TetherParameters()
    omega_max = 2 * math.sqrt(p.spring_stiffness / p.segment_mass)
    errors, steps = [], []
    for omega_h in (0.8, 0.4, 0.2):
        positions, nominal, actual = rk4_positions(omega_h)
        assert nominal == pytest.approx(omega_h / omega_max, rel=1e-12)
        errors.append(float(np.max(np.abs(positions - reference))))
        steps.append(actual)
    orders = np.log(np.array(errors[:-1]) / errors[1:]) / np.log(np.array(steps[:-1]) / steps[1:])
    assert np.all((orders > 3.6) & (orders < 4.4)), (errors, orders)
def test_rk4_step_rule_default_is_todays_step():
    model = TetherModel(TetherParameters(mode=Mode.STATIONKEEPING))
    p = model.params
    assert p.rk4_omega_h == 0.1
    assert model.substep() == 0.1 / (2 * math.sqrt(p.spring_stiffness / p.segment_mass))


@pytest.mark.parametrize("value", [0.0, -0.1, 2.9, math.inf, math.nan])
def test_rk4_step_rule_out_of_range_is_refused_in_one_line(value):
    params = TetherParameters(rk4_omega_h=value)
    with pytest.raises(ValueError, match=r"^rk4_omega_h = \S+ (must be in \(0, 2.8\]|is not "
                                         r"finite)") as refused:
        TetherModel(params)
    assert "\n" not in str(refused.value)
