"""The kernel's ROS34PW2 (integrator "ros34pw2", 3; docs/tether-model.md, Integrator): W
kept as accurate as a fresh W every step and as damped RK4, RK4 at omega_max h = 2 while
insertions are ahead, the insertions at the length law's instants, rollback through the
FMU, the refusals, and the physics tests that apply to a damped chain."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import test_tether_physics as physics
from conftest import benchmark_module, fmu_path
from fmpy.fmi1 import FMICallException

from cosim.master import FmuInstance
from cosim.tether import Mode, TetherModel, TetherParameters, deployment
from cosim.tether.model import ROS34_RK4_OMEGA_H
from cosim.tether.parameters import Integrator

DAMPING = 4.51  # N s/m, zeta_top = 0.1 at every n (the measured runs' damping)
TOL = 1e-10  # rtol = atol of the measured runs


def ros34(n: int = 4, **changes) -> TetherModel:
    return TetherModel(TetherParameters(n_segments=n, segment_damping=DAMPING,
                                        integrator="ros34pw2", rtol=TOL, atol=TOL, **changes))


@pytest.fixture(scope="module")
def bench():
    return benchmark_module("tether_implicit")


@pytest.mark.parametrize("n", [10, 30])
def test_stationkeeping_with_w_kept_keeps_the_fresh_ws_steps_and_rk4s_tension(bench, n):
    """Fully deployed and ringing (laid out at natural length), 10 s in 0.5 s calls: the
    kernel's tether_rosenbrock (W kept) against the same code with a fresh W every step
    (benchmarks/tether_ros2.c's tether_ros34pw2: max_age 1, no hold) and damped RK4 at
    omega_max h = 0.05. W kept factors for under 0.4 of its attempts (the fresh W: all),
    its steps within 5 % of the fresh W's (measured 3.7 % and 2.5 % more), the mean of its
    exit tension at the 20 outputs within 1e-6 of RK4's (1.2e-7, 4.8e-7) and 1e-7 of the
    fresh W's (2e-8, 4e-8), and its worst output no further from RK4 than 1.1 times the
    fresh W's (1.45e-6 against 1.54e-6 of the peak tension at n = 10)."""
    fresh = bench.make(f"ros34pw2:{TOL}", n, DAMPING, mode=Mode.STATIONKEEPING)
    rk4 = bench.make("rk4:0.05", n, DAMPING, mode=Mode.STATIONKEEPING)
    model = ros34(n, mode=Mode.STATIONKEEPING)
    tension = {id(m): [] for m in (fresh, rk4, model)}
    for t in np.arange(0.5, 10.0 + 1e-9, 0.5):
        for m in (fresh, rk4, model):
            m.advance(float(t))
            tension[id(m)].append(m.outputs().tension)
    kept, new, reference = (np.array(tension[id(m)]) for m in (model, fresh, rk4))
    attempts = model.step_counts[0] + model.step_counts[1]
    assert 0 < model.factorisations < 0.4 * attempts
    assert fresh.factorisations == fresh.step_counts[0] + fresh.step_counts[1]
    assert abs(model.step_counts[0] / fresh.step_counts[0] - 1) < 0.05
    assert abs(kept.mean() / reference.mean() - 1) < 1e-6
    assert abs(kept.mean() / new.mean() - 1) < 1e-7
    assert np.max(np.abs(kept - reference)) <= 1.1 * np.max(np.abs(new - reference))


def test_deployment_is_rk4_until_the_last_insertion_then_ros34pw2():
    """The note's deployment (n = 4) to 14 000 s in 100 s calls: until the last insertion
    the model is RK4 at omega_max h = 2 bit for bit (no factorisation); after it ROS34PW2
    factors W, and at 14 000 s is on that RK4's in-plane angle to 1e-8 rad and tension to
    1e-6."""
    assert ROS34_RK4_OMEGA_H == 2.0
    rk4 = TetherModel(TetherParameters(segment_damping=DAMPING, rk4_omega_h=2.0))
    model = ros34()
    before = []
    for t in np.arange(100.0, 14_000.0 + 1e-9, 100.0):
        for m in (rk4, model):
            m.advance(float(t))
        if model.insertions_ahead():
            before.append(np.array_equal(model.y, rk4.y) and model.factorisations == 0)
    assert before and all(before) and model.n == 4 and not model.insertions_ahead()
    assert model.factorisations > 0
    assert abs(model.outputs().in_plane_angle - rk4.outputs().in_plane_angle) < 1e-8
    assert abs(model.outputs().tension / rk4.outputs().tension - 1) < 1e-6


def test_insertions_and_joins_are_at_the_laws_instants():
    """n = 10 over the whole 6 h: every insertion at the instant l = n Ls + delta of the
    closed-form law, to 1e-9 s, the joins at l1 and l2 reached exactly, and ROS34PW2 on
    after the last insertion."""
    model = ros34(10)
    p = model.params
    pieces = deployment.rate_law(0.0, p.initial_length, p.alpha, p.orbit_rate, p.l1, p.l2,
                                 p.tether_length)
    times = []
    insert = model._insert_particle

    def record_then_insert(piece):
        times.append((model.n, model.time))
        insert(piece)

    model._insert_particle = record_then_insert
    for join in pieces[1:]:
        model.advance(join.t0)
        assert model.time == join.t0
    assert model.factorisations == 0
    model.advance(21_600.0)
    assert model.factorisations > 0
    assert [n for n, _ in times] == list(range(1, 10))
    for n, t in times:
        target = n * p.segment_length + p.insertion_offset
        piece = deployment.piece_at(pieces, t - 1e-6)
        assert abs(t - piece.time_of(target)) < 1e-9, (n, t)


def test_damped_stationkeeping_keeps_angular_momentum_and_loses_energy():
    """n = 10 ringing, 100 s under ROS34PW2: the springs' damping is along each segment (a
    central internal force), so the angular momentum about the Earth stays to roundoff
    (as the physics test asks between insertions) while the energy falls."""
    model = ros34(10, mode=Mode.STATIONKEEPING)
    model.advance(1.0)
    h0, e0 = model.angular_momentum(), model.energy()
    worst = 0.0
    for t in np.arange(5.0, 100.0 + 1e-9, 5.0):
        model.advance(float(t))
        worst = max(worst, float(np.linalg.norm(model.angular_momentum() - h0)))
    assert worst < 1e-12 * np.linalg.norm(h0)
    assert worst < 1e-3 * physics.relative_angular_momentum(model)
    assert model.energy() < e0 and model.factorisations > 0


@pytest.mark.parametrize("change, says", [
    ({"integrator": "ros34pw2"}, "integrator ros34pw2 needs segment_damping > 0 (undamped"),
    ({"integrator": 3, "segment_damping": 0.0}, "integrator ros34pw2 needs segment_damping"),
    ({"integrator": 3, "segment_damping": DAMPING, "n_segments": 3},
     "integrator ros34pw2 needs n_segments >= 4, not 3 (with 1-3 segments"),
    ({"integrator": 4, "segment_damping": DAMPING}, "integrator = 4 must be one of rk4 (0), "
                                                    "dopri5 (1), dop853 (2), ros34pw2 (3)"),
])
def test_bad_combinations_are_refused_in_one_line(change, says):
    params = TetherParameters(**change)
    assert any(problem.startswith(says) for problem in params.problems()), params.problems()
    with pytest.raises(ValueError, match=r"^integrator") as refused:
        TetherModel(params)
    assert "\n" not in str(refused.value)


def test_names_numbers_and_the_numpy_reference():
    assert Integrator.of("ros34pw2") == Integrator.of(" ROS34PW2") == Integrator.of(3) == 3
    params = TetherParameters(integrator="ros34pw2", segment_damping=DAMPING)
    with pytest.raises(ValueError, match="runs in the compiled kernel only"):
        TetherModel(params, use_kernel=False)


def test_a_rollback_in_the_core_repeats_the_step():
    model = ros34(10, mode=Mode.STATIONKEEPING)
    model.advance(5.0)
    saved = model.snapshot()
    model.advance(7.5)
    after = model.y.copy()
    model.restore(saved)
    model.advance(7.5)
    assert np.array_equal(model.y, after)


# ---- the FMU ------------------------------------------------------------------------------
FMU_PARAMS = {"integrator": 3, "segment_damping": DAMPING, "n_segments": 10, "mode": 1,
              "rtol": TOL, "atol": TOL}
OUTPUTS = ["tension", "in_plane_angle", "constraint_error", "omega_3"]


def test_fmu_takes_integrator_3_and_is_the_core():
    with FmuInstance(fmu_path("TetherSpacecraft"), "ros34") as inst:
        inst.initialize(FMU_PARAMS)
        for k in range(20):
            inst.step(0.5 * k, 0.5)
        got = inst.get(["tension"])[0]
    model = ros34(10, mode=Mode.STATIONKEEPING)
    for k in range(20):
        model.advance(0.5 * (k + 1))
    assert got == model.outputs().tension


def test_fmu_rollback_repeats_the_step_bit_for_bit():
    """fmi2GetFMUstate / SetFMUstate mid-run: the repeated step (its first step refactors W,
    as every call's does) gives the same outputs to the bit."""
    with FmuInstance(fmu_path("TetherSpacecraft"), "roll") as inst:
        inst.initialize(FMU_PARAMS)
        for k in range(10):
            inst.step(0.5 * k, 0.5)
        state = inst.slave.getFMUstate()
        inst.step(5.0, 0.5)
        inst.step(5.5, 0.5)
        first = inst.get(OUTPUTS)
        inst.slave.setFMUstate(state)
        inst.step(5.0, 0.5)
        inst.step(5.5, 0.5)
        assert inst.get(OUTPUTS) == first
        inst.slave.freeFMUstate(state)


def test_fmu_refuses_bad_values_with_a_message():
    with FmuInstance(fmu_path("TetherSpacecraft"), "bad") as inst:
        with pytest.raises(FMICallException) as info:
            inst.set({"integrator": 4})
        assert info.value.status == 3
        assert any("integrator = 4 must be one of" in m for m in inst.errors()), inst.errors()
    with FmuInstance(fmu_path("TetherSpacecraft"), "undamped") as inst:
        inst.slave.setupExperiment(startTime=0.0)
        inst.set({"integrator": 3})
        inst.slave.enterInitializationMode()
        with pytest.raises(FMICallException) as info:
            inst.slave.exitInitializationMode()
        assert info.value.status == 3
        assert any("needs segment_damping > 0" in m for m in inst.errors()), inst.errors()
    with FmuInstance(fmu_path("TetherSpacecraft"), "short") as inst:
        inst.slave.setupExperiment(startTime=0.0)
        inst.set({"integrator": 3, "segment_damping": DAMPING, "n_segments": 3})
        inst.slave.enterInitializationMode()
        with pytest.raises(FMICallException) as info:
            inst.slave.exitInitializationMode()
        assert info.value.status == 3
        assert any("needs n_segments >= 4, not 3" in m for m in inst.errors()), inst.errors()


# ---- the physics tests that apply to a damped chain -----------------------------------------
class Ros34(TetherModel):
    """TetherModel with "ros34pw2" at 1e-10 on the damped chain (c_s = 4.51 N s/m where the
    test has none), for the physics tests."""

    def __init__(self, params: TetherParameters | None = None, **kwargs):
        params = params or TetherParameters()
        params = dataclasses.replace(params, integrator="ros34pw2", rtol=TOL, atol=TOL,
                                     segment_damping=params.segment_damping or DAMPING)
        super().__init__(params, **kwargs)


@pytest.mark.parametrize("test", physics.ANY_INTEGRATOR,
                         ids=lambda test: test.__name__.removeprefix("test_"))
def test_physics_holds_under_ros34pw2(test, monkeypatch):
    """Not here: energy conservation (undamped only), and the tests of the note's undamped
    numbers (the dominant tension frequency, the slack times, the 34 deg lead)."""
    monkeypatch.setattr(physics, "TetherModel", Ros34)
    test()

