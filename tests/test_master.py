"""The master against an analytic answer: the two-mass, three-spring oscillator split at
the middle spring into two FMUs. Jacobi and Gauss-Seidel converge at their orders;
iterative coupling reaches the monolithic solution; bad systems are refused by name."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import fmu_path
from scipy.linalg import expm

from cosim.fmi.build import FmuSpec, build
from cosim.master import AlgebraicLoopError, Connection, FmuInstance, Master, MasterSettings
from cosim.master.instance import FmuCallError
from cosim.master.master import RunFailedError
from cosim.master.system import System

M1, M2, K1, K2, K3 = 1.0, 2.0, 4.0, 3.0, 1.5  # kg, N/m
X1_0, X2_0 = 0.1, -0.05
STOP = 4.0
CONNECTIONS = [Connection("m1", "x", "m2", "x_other"), Connection("m2", "x", "m1", "x_other")]


@pytest.fixture(scope="module")
def mass_fmu(tmp_path_factory):
    from pathlib import Path

    return build("CoupledMass", tmp_path_factory.mktemp("fmus"),
                 spec=FmuSpec("coupled_mass.py", (), ("numpy", "scipy")),
                 script_dir=Path(__file__).parent / "fmus")


def monolithic(t: np.ndarray) -> np.ndarray:
    """x1(t) of the coupled oscillator, exactly."""
    A = np.array([[0, 1, 0, 0], [-(K1 + K2) / M1, 0, K2 / M1, 0],
                  [0, 0, 0, 1], [K2 / M2, 0, -(K2 + K3) / M2, 0]])
    x0 = np.array([X1_0, 0.0, X2_0, 0.0])
    return np.array([(expm(A * ti) @ x0)[0] for ti in t])


def oscillator(fmu) -> System:
    instances = {"m1": FmuInstance(fmu, "m1"), "m2": FmuInstance(fmu, "m2")}
    system = System(instances, CONNECTIONS)
    system.initialize({"m1": {"mass": M1, "k_wall": K1, "k_coupling": K2, "x0": X1_0},
                       "m2": {"mass": M2, "k_wall": K3, "k_coupling": K2, "x0": X2_0}})
    return system


def oscillator_run(fmu, stop: float = STOP, record=(("m1", "x"),), **settings,
                   ) -> tuple[dict, dict]:
    """The split oscillator run by the master with `settings` (MasterSettings' fields)."""
    system = oscillator(fmu)
    try:
        return Master(system, MasterSettings(**settings)).run(stop, list(record))
    finally:
        system.free()


def coupled_error(fmu, step: float, **settings) -> tuple[float, dict]:
    columns, meta = oscillator_run(fmu, macro_step=step, **settings)
    return float(np.max(np.abs(columns["m1.x"] - monolithic(columns["time"])))), meta


def to_two_digits(value: float):
    """Equal to `value` as written with two significant digits: within half a unit of the
    second."""
    return pytest.approx(value, abs=0.05 * 10 ** math.floor(math.log10(abs(value))))


def measured_order(fmu, **settings) -> tuple[float, float]:
    """The slope of log error against log H over H = 0.04, 0.02, 0.01 s, and the error at
    0.01 s."""
    steps = [0.04, 0.02, 0.01]
    errors = [coupled_error(fmu, h, **settings)[0] for h in steps]
    return float(np.polyfit(np.log(steps), np.log(errors), 1)[0]), errors[-1]


@pytest.mark.parametrize(("algorithm", "extrapolation", "expected", "error_at_0_01"), [
    ("jacobi", "zoh", 1, 1.6e-3), ("gauss-seidel", "zoh", 1, 7.0e-4),
    ("jacobi", "linear", 2, 3.0e-5), ("gauss-seidel", "linear", 2, 9.6e-6),
])
def test_coupling_converges_at_its_order(mass_fmu, algorithm, extrapolation, expected,
                                         error_at_0_01):
    """docs/scenarios.md's table: each scheme's order, and its error at H = 0.01 s to the digits
    given (measured orders 1.007, 0.996, 1.999, 1.983)."""
    order, error = measured_order(mass_fmu, algorithm=algorithm, extrapolation=extrapolation)
    assert order == pytest.approx(expected, abs=0.05)
    assert error == to_two_digits(error_at_0_01)


def test_gauss_seidel_is_more_accurate_than_jacobi(mass_fmu):
    jacobi, _ = coupled_error(mass_fmu, 0.02, algorithm="jacobi")
    seidel, _ = coupled_error(mass_fmu, 0.02, algorithm="gauss-seidel")
    assert seidel < jacobi


def test_iterative_coupling_reaches_the_monolithic_solution(mass_fmu):
    """Every macro step is iterated until the coupled values change by less than 1e-10.
    The converged solution still holds each input at its linear interpolation's midpoint
    over the step: its distance to the monolithic solution is O(H^2), 1.5e-4 of the
    amplitude at H = 0.01 s, and it vanishes as H shrinks."""
    error, meta = coupled_error(mass_fmu, 0.01, iterative=True, extrapolation="linear",
                                tolerance=1e-10)
    finer, _ = coupled_error(mass_fmu, 0.005, iterative=True, extrapolation="linear",
                             tolerance=1e-10)
    jacobi, _ = coupled_error(mass_fmu, 0.01, algorithm="jacobi")
    assert meta["unconverged_steps"] == 0
    assert meta["iterations"] > 2 * 400  # it iterated: several passes per macro step
    assert error == to_two_digits(1.5e-5)  # docs/scenarios.md's table
    assert error < jacobi / 100
    assert math.log(error / finer, 2) == pytest.approx(2.0, abs=0.05)


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
@pytest.mark.parametrize("extrapolation", ["zoh", "linear"])
def test_multirate_at_one_common_rate_is_the_single_rate_run_at_that_step(
        mass_fmu, algorithm, extrapolation):
    """Both instances at 2 substeps of H = 0.02 s: the same run as H = 0.01 s, at the
    macro points, bit for bit with zoh (roundoff, 1e-16 m, with linear). Ignoring the
    substeps would give the H = 0.02 s run: twice (zoh) or four times (linear) the error."""
    settings = {"algorithm": algorithm, "extrapolation": extrapolation}
    both = (("m1", "x"), ("m2", "x"))
    multirate, _ = oscillator_run(mass_fmu, record=both, macro_step=0.02,
                                  substeps={"m1": 2, "m2": 2}, **settings)
    single, _ = oscillator_run(mass_fmu, record=both, macro_step=0.01, **settings)
    coarse, _ = oscillator_run(mass_fmu, record=both, macro_step=0.02, **settings)
    assert np.array_equal(multirate["time"], single["time"][::2])
    for name in ("m1.x", "m2.x"):
        difference = np.max(np.abs(multirate[name] - single[name][::2]))
        assert difference == 0.0 if extrapolation == "zoh" else difference < 1e-14, name
        assert np.max(np.abs(coarse[name] - single[name][::2])) > 1e-6, name


def test_multirate_jacobi_is_coupled_at_the_slower_instances_rate(mass_fmu):
    """m1 at H / 4, m2 at H / 2, H = 0.02 s: every value m1 sees is m2's, held over m2's
    0.01 s step, so the coupling error is that of the single-rate run at H / 2 (measured
    0.9999 of it with zoh, 0.5 of the H run's; with linear 0.23 of the H run's: second
    order at H / 2)."""
    substeps = {"m1": 4, "m2": 2}
    coarse, _ = coupled_error(mass_fmu, 0.02, algorithm="jacobi")
    half, _ = coupled_error(mass_fmu, 0.01, algorithm="jacobi")
    sub, meta = coupled_error(mass_fmu, 0.02, algorithm="jacobi", substeps=substeps)
    assert meta["settings"]["substeps"] == substeps
    assert sub == pytest.approx(half, rel=0.01)
    assert sub / coarse == pytest.approx(0.5, abs=0.02)
    coarse_linear, _ = coupled_error(mass_fmu, 0.02, algorithm="jacobi", extrapolation="linear")
    sub_linear, _ = coupled_error(mass_fmu, 0.02, algorithm="jacobi", extrapolation="linear",
                                  substeps=substeps)
    assert sub_linear / coarse_linear == pytest.approx(0.25, abs=0.05)


def test_multirate_gauss_seidel_linear_keeps_second_order(mass_fmu):
    """Found: order 1.01 (errors 3.1e-4, 1.5e-4, 7.6e-5 m at H = 0.04, 0.02, 0.01 s): the
    fresh value was taken at the midpoint of the source's step, not the target's. Now
    order 2.00 (8.6e-5, 2.2e-5, 5.4e-6 m)."""
    order, _ = measured_order(mass_fmu, algorithm="gauss-seidel", extrapolation="linear",
                              substeps={"m1": 4, "m2": 2})
    assert order == pytest.approx(2, abs=0.25)


@pytest.mark.parametrize("settings", [
    {"macro_step": 0.02, "algorithm": "jacobi", "extrapolation": "zoh"},
    {"macro_step": 0.02, "algorithm": "gauss-seidel", "extrapolation": "linear"},
    {"macro_step": 0.04, "algorithm": "jacobi", "extrapolation": "linear",
     "substeps": {"m1": 4, "m2": 2}},
    {"macro_step": 0.04, "algorithm": "gauss-seidel", "extrapolation": "zoh",
     "substeps": {"m2": 4}},
    {"macro_step": 0.04, "algorithm": "gauss-seidel", "extrapolation": "linear",
     "substeps": {"m1": 4, "m2": 2}},
], ids=["jacobi-zoh", "seidel-linear", "jacobi-linear-multirate", "seidel-zoh-multirate",
        "seidel-linear-multirate"])
def test_c_executor_gives_the_python_loops_numbers(mass_fmu, settings):
    """The macro steps run in C (executor.c) by default; the Python loop is the reference.
    Same arithmetic in the same order: the results are identical, not merely close."""
    record = (("m1", "x"), ("m2", "x"), ("m2", "v"))
    c_columns, c_meta = oscillator_run(mass_fmu, 1.0, record, native=True, **settings)
    py_columns, py_meta = oscillator_run(mass_fmu, 1.0, record, native=False, **settings)
    assert (c_meta["executor"], py_meta["executor"]) == ("C", "Python")
    for name, values in py_columns.items():
        assert np.array_equal(c_columns[name], values), name
    assert np.ptp(c_columns["m1.x"]) > 0.1 * abs(X1_0)  # it moved


@pytest.mark.parametrize("control", ["none", "indicator"])
@pytest.mark.parametrize("native", [True, False], ids=["C", "Python"])
def test_an_fmu_failing_mid_run_is_named_with_its_message(native, control, crasher_fmu):
    """The Crasher with value = fail_value fails its doStep from t = 0.5 s on (the APE,
    which this test stepped before, now takes every step this master gives it: the
    master lands on its announced samples). Under step control (its steps held at 0.1 s
    and landing on the 0.1 s rows) too."""
    instances = {"x": FmuInstance(crasher_fmu, "x")}
    system = System(instances, [])
    try:
        system.initialize({"x": {"value": -2.0, "fail_value": -2.0}})
        master = Master(system, MasterSettings(0.1, native=native, step_control=control,
                                               hmax=0.1))
        with pytest.raises(RunFailedError, match=r"x: doStep at t = 0\.5 s: diverged") as info:
            master.run(1.0, [("x", "y")], 0.1)
        assert master.executor is not None if native else master.executor is None
        assert isinstance(info.value.error, FmuCallError)
        assert info.value.columns["time"][-1] == pytest.approx(0.5)  # what ran is kept
    finally:
        system.free()


def test_bad_systems_are_refused_by_name(mass_fmu):
    instances = {"m1": FmuInstance(mass_fmu, "m1"), "m2": FmuInstance(mass_fmu, "m2")}
    try:
        with pytest.raises(KeyError, match="no variable 'nope'"):
            System(instances, [Connection("m1", "nope", "m2", "x_other")])
        with pytest.raises(ValueError, match="is not an input"):
            System(instances, [Connection("m1", "x", "m2", "v")])
        with pytest.raises(KeyError, match="no instance 'm3'"):
            System(instances, [Connection("m3", "x", "m2", "x_other")])
        system = System(instances, CONNECTIONS)
        with pytest.raises(ValueError, match="whole number"):
            Master(system, MasterSettings(0.01, substeps={"m1": 1.5}))
        with pytest.raises(ValueError, match="does not divide"):
            Master(system, MasterSettings(0.03)).run(1.0, [])
    finally:
        for inst in instances.values():
            inst.free()


def test_algebraic_loop_is_reported_by_name():
    from cosim.master.system import feedthrough_order

    class Fake:
        def __init__(self, through):
            self.through = through

    loop = [Connection("a", "y", "b", "u"), Connection("b", "y", "a", "u")]
    through = lambda inst: inst.through  # noqa: E731
    with pytest.raises(AlgebraicLoopError, match="a -> b -> a"):
        feedthrough_order({"a": Fake({"u"}), "b": Fake({"u"})}, loop, through)
    assert feedthrough_order({"a": Fake({"u"}), "b": Fake(set())}, loop, through) == ["b", "a"]


def test_an_unconnected_output_that_depends_on_an_input_makes_no_loop():
    """The tether's next_event_time depends on its rate command (mode 2: the announced
    insertion follows the command). A controller with direct feedthrough from the length
    to that command is no algebraic loop: nothing reads next_event_time through a
    connection. (RfSensor stands in for the controller: all its outputs depend on all its
    inputs.) Connected, the same dependency is a loop, reported by name."""
    from cosim.master.system import feedthrough_order

    tether = FmuInstance(fmu_path("TetherSpacecraft"), "tether")
    sensor = FmuInstance(fmu_path("RfSensor"), "controller")
    instances = {"tether": tether, "controller": sensor}
    try:
        announced = next(u for u in tether.description.outputs
                         if u.variable.name == "next_event_time")
        assert "length_rate_command" in {d.name for d in announced.dependencies}
        loop = [Connection("tether", "length", "controller", "attitude"),
                Connection("controller", "pointing_error", "tether", "length_rate_command")]
        assert feedthrough_order(instances, loop) == ["tether", "controller"]
        closed = [Connection("tether", "next_event_time", "controller", "attitude"),
                  loop[1]]
        with pytest.raises(AlgebraicLoopError, match="tether -> controller -> tether"):
            feedthrough_order(instances, closed)
    finally:
        for inst in instances.values():
            inst.free()
