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


def coupled_error(fmu, step: float, **settings) -> tuple[float, dict]:
    system = oscillator(fmu)
    try:
        columns, meta = Master(system, MasterSettings(macro_step=step, **settings)).run(
            STOP, [("m1", "x")])
    finally:
        system.free()
    return float(np.max(np.abs(columns["m1.x"] - monolithic(columns["time"])))), meta


def measured_order(fmu, **settings) -> float:
    steps = [0.04, 0.02, 0.01]
    errors = [coupled_error(fmu, h, **settings)[0] for h in steps]
    return float(np.polyfit(np.log(steps), np.log(errors), 1)[0])


@pytest.mark.parametrize(("algorithm", "extrapolation", "expected"), [
    ("jacobi", "zoh", 1), ("gauss-seidel", "zoh", 1),
    ("jacobi", "linear", 2), ("gauss-seidel", "linear", 2),
])
def test_coupling_converges_at_its_order(mass_fmu, algorithm, extrapolation, expected):
    order = measured_order(mass_fmu, algorithm=algorithm, extrapolation=extrapolation)
    assert order == pytest.approx(expected, abs=0.25)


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
    assert error < 2e-4 * abs(X1_0)
    assert error < jacobi / 100
    assert math.log(error / finer, 2) == pytest.approx(2.0, abs=0.25)


def test_multirate_substeps(mass_fmu):
    coarse, _ = coupled_error(mass_fmu, 0.02, algorithm="jacobi")
    sub, meta = coupled_error(mass_fmu, 0.02, algorithm="jacobi", substeps={"m1": 4, "m2": 2})
    assert meta["settings"]["substeps"] == {"m1": 4, "m2": 2}
    assert math.isfinite(sub) and sub < 2 * coarse  # same coupling order, no harm done


def oscillator_run(fmu, native: bool, **settings) -> tuple[dict, dict]:
    system = oscillator(fmu)
    try:
        return Master(system, MasterSettings(native=native, **settings)).run(
            1.0, [("m1", "x"), ("m2", "x"), ("m2", "v")])
    finally:
        system.free()


@pytest.mark.parametrize("settings", [
    {"macro_step": 0.02, "algorithm": "jacobi", "extrapolation": "zoh"},
    {"macro_step": 0.02, "algorithm": "gauss-seidel", "extrapolation": "linear"},
    {"macro_step": 0.04, "algorithm": "jacobi", "extrapolation": "linear",
     "substeps": {"m1": 4, "m2": 2}},
    {"macro_step": 0.04, "algorithm": "gauss-seidel", "extrapolation": "zoh",
     "substeps": {"m2": 4}},
], ids=["jacobi-zoh", "seidel-linear", "jacobi-linear-multirate", "seidel-zoh-multirate"])
def test_c_executor_gives_the_python_loops_numbers(mass_fmu, settings):
    """The macro steps run in C (executor.c) by default; the Python loop is the reference.
    Same arithmetic in the same order: the results are identical, not merely close."""
    c_columns, c_meta = oscillator_run(mass_fmu, True, **settings)
    py_columns, py_meta = oscillator_run(mass_fmu, False, **settings)
    assert (c_meta["executor"], py_meta["executor"]) == ("C", "Python")
    for name, values in py_columns.items():
        assert np.array_equal(c_columns[name], values), name
    assert np.ptp(c_columns["m1.x"]) > 0.1 * abs(X1_0)  # it moved


@pytest.mark.parametrize("native", [True, False], ids=["C", "Python"])
def test_an_fmu_failing_mid_run_is_named_with_its_message(native):
    """A step of 0.03 s does not divide the APE's 0.02 s sample period: its doStep fails."""
    instances = {"ape": FmuInstance(fmu_path("PointingElectronics"), "ape")}
    system = System(instances, [])
    try:
        system.initialize()
        master = Master(system, MasterSettings(0.03, native=native))
        with pytest.raises(FmuCallError, match=r"ape: .*must divide the sample period"):
            master.run(0.3, [("ape", "drive_command")])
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
    import cosim.master.system as system_module
    original = system_module.feedthrough_inputs
    system_module.feedthrough_inputs = lambda inst: inst.through
    try:
        with pytest.raises(AlgebraicLoopError, match="a -> b -> a"):
            feedthrough_order({"a": Fake({"u"}), "b": Fake({"u"})}, loop)
        assert feedthrough_order({"a": Fake({"u"}), "b": Fake(set())}, loop) == ["b", "a"]
    finally:
        system_module.feedthrough_inputs = original
