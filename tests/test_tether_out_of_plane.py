"""Out-of-plane motion of the tether (issue 18): the initial out-of-plane angle and the
in-plane and out-of-plane rates of the laid-out line. The start has what was asked for,
the defaults lay out today's state bit for bit, small librations have the dumbbell's
frequencies (sqrt 3 Omega in the plane, 2 Omega out of it), and energy and angular
momentum are conserved in 3-D as they are in the plane."""

from __future__ import annotations

import math

import fmu_checks
import numpy as np
import pytest
from conftest import fmu_path
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException

from cosim.master import FmuInstance
from cosim.tether import Mode, TetherModel, TetherParameters, dynamics

OMEGA = TetherParameters().orbit_rate
NEGLIGIBLE_OFFSET = {"exit_offset_1": -1e-6}  # C -> payload is then the tether line
SAMPLE = 5.0  # s, libration sampling


def line_angles(payload_lvlh: np.ndarray, exit_offset) -> tuple[float, float]:
    """In-plane and out-of-plane angles of the tether line P0 -> payload, in LVLH."""
    q = payload_lvlh - np.asarray(exit_offset)
    return math.atan2(q[1], -q[0]), math.atan2(q[2], math.hypot(q[0], q[1]))


def todays_layout(p: TetherParameters, stretch: float) -> np.ndarray:
    """The state `_lay_out` made before issue 18 (in-plane tilt only), written out again."""
    model = TetherModel(p, initial_stretch=stretch)  # for the length law and constants
    radius, omega = p.orbit_radius, p.orbit_rate
    length0 = p.stationkeeping_length if p.mode == Mode.STATIONKEEPING else p.initial_length
    rate0 = model.pieces[0].rate(0.0)
    ls, n = p.segment_length, model.n
    theta = p.initial_in_plane_angle
    direction = np.array([-math.cos(theta), math.sin(theta), 0.0])
    distances = length0 - (n - 1) * ls + np.arange(n) * (ls + stretch)
    w = np.array([0.0, 0.0, omega])
    vC = np.array([0.0, radius * omega, 0.0])
    Q = distances[:, None] * direction
    V = vC + np.cross(w, model.constants.exit_offset + Q) + rate0 * direction
    return np.concatenate([w, vC, [radius, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0],
                           np.hstack([V, Q]).ravel()])


@pytest.mark.parametrize("params, stretch", [
    (TetherParameters(), 0.0),
    (TetherParameters(initial_in_plane_angle=0.3), 0.0),
    (TetherParameters(mode=Mode.STATIONKEEPING, initial_in_plane_angle=-0.2), 0.01),
    (TetherParameters(mode=Mode.EXTERNAL_RATE, initial_length=300.0), 0.0),
])
def test_the_defaults_lay_out_todays_state_bit_for_bit(params, stretch):
    model = TetherModel(params, initial_stretch=stretch)
    assert model.y.tobytes() == todays_layout(params, stretch).tobytes()


def test_the_start_has_the_requested_angles_and_rates():
    """Read back through the outputs: the angles at t = 0 exactly (from payload_lvlh, the
    exit offset taken off; and from the angle outputs when the offset is negligible), the
    rates from a quadratic fitted to 2 s of the angle outputs (measured within 6.3e-7
    relative: the libration's angular acceleration is 1e-6 rad/s^2, its jerk negligible
    over 2 s)."""
    theta, phi, theta_rate, phi_rate = 0.3, -0.2, 0.4 * OMEGA, 0.7 * OMEGA
    asked = {"initial_in_plane_angle": theta, "initial_out_of_plane_angle": phi,
             "initial_in_plane_rate": theta_rate, "initial_out_of_plane_rate": phi_rate}
    note = TetherParameters(mode=Mode.STATIONKEEPING, **asked)  # the note's 1 m offset
    out = TetherModel(note).outputs()
    assert line_angles(out.payload_lvlh, note.exit_offset) == pytest.approx((theta, phi),
                                                                            abs=1e-12)
    model = TetherModel(TetherParameters(mode=Mode.STATIONKEEPING, **asked,
                                         **NEGLIGIBLE_OFFSET))
    times = np.arange(0.0, 2.01, 0.25)
    angles = []
    for t in times:
        if t > 0:
            model.advance(t)
        out = model.outputs()
        angles.append((out.in_plane_angle, out.out_of_plane_angle))
    angles = np.array(angles)
    assert angles[0] == pytest.approx((theta, phi), abs=1e-9)  # 1e-6 m offset over 1 km
    assert np.polyfit(times, angles[:, 0], 2)[1] == pytest.approx(theta_rate, rel=1e-5)
    assert np.polyfit(times, angles[:, 1], 2)[1] == pytest.approx(phi_rate, rel=1e-5)


def test_an_out_of_plane_angle_past_the_normal_is_refused():
    with pytest.raises(ValueError, match="initial_out_of_plane_angle"):
        TetherModel(TetherParameters(initial_out_of_plane_angle=1.6))


# ---- small libration: the dumbbell's frequencies ----------------------------------------
def crossing_period(times: np.ndarray, x: np.ndarray) -> tuple[float, int]:
    """The period from every zero crossing (up and down, interpolated), by a straight line
    through crossing time against crossing number: an offset or a slow modulation that
    moves up- and down-crossings apart cancels. Returns (period, crossings)."""
    idx = np.where(np.sign(x[:-1]) != np.sign(x[1:]))[0]
    crossings = times[idx] + (times[1] - times[0]) * x[idx] / (x[idx] - x[idx + 1])
    return 2.0 * float(np.polyfit(np.arange(crossings.size), crossings, 1)[0]), crossings.size


def test_small_libration_in_3d_has_the_dumbbells_frequencies():
    """Stationkeeping at 1 km, 2 deg in the plane (from the angle) and 2 deg out of it (from
    the rate, phi' = 2 Omega A), for 3.2 out-of-plane half-periods. The dumbbell's
    small-angle frequencies are sqrt(3) Omega (3724.0 s) and 2 Omega (pi / Omega = 3225.1 s).
    The default tether is stiff for this: 0.13 N stretches it by 1.4 mm per km, and its
    slowest axial mode (0.27 Hz) is 900 times the libration's. Departures from the dumbbell
    expected: the amplitude, A^2 / 4 = 3.0e-4 longer for both (the sin 2 theta of the
    equations); the in-plane/out-of-plane coupling, first order in theta' / 2 Omega in
    the out-of-plane stiffness but cancelling over whole cycles; C, not the centre of mass,
    on the circular orbit, and B's inertia, both of order 1e-5. Measured: 2.4e-4 and
    1.9e-4 longer. Tolerance 1e-3: four times that, and 1/150 of the 15 % between the
    two frequencies. The out-of-plane amplitude is phi' / (2 Omega) to 1 % (measured
    0.5 % above: the coupling modulates it)."""
    amplitude = math.radians(2.0)
    params = TetherParameters(mode=Mode.STATIONKEEPING, initial_in_plane_angle=amplitude,
                              initial_out_of_plane_rate=2.0 * OMEGA * amplitude)
    model = TetherModel(params)
    times = np.arange(SAMPLE, 3.2 * math.pi / OMEGA, SAMPLE)
    angles = []
    for t in times:
        model.advance(float(t))
        out = model.outputs()
        angles.append((out.in_plane_angle, out.out_of_plane_angle))
    in_plane, out_of_plane = np.array(angles).T
    period_in, count_in = crossing_period(times, in_plane)
    period_out, count_out = crossing_period(times, out_of_plane)
    assert count_in >= 5 and count_out >= 6
    assert period_in == pytest.approx(2 * math.pi / (math.sqrt(3) * OMEGA), rel=1e-3)
    assert period_out == pytest.approx(math.pi / OMEGA, rel=1e-3)
    swing = 0.5 * (out_of_plane.max() - out_of_plane.min())
    assert swing == pytest.approx(amplitude, rel=0.01)
    assert 0.5 * (in_plane.max() - in_plane.min()) == pytest.approx(amplitude, rel=0.01)


# ---- conservation in 3-D ----------------------------------------------------------------
EQUILIBRIUM_STRETCH = 3.5e-4  # m per spring: 0.13 N / 373 N/m, so the springs stay taut


def tether_kinetic_energy_relative_to_lvlh(model: TetherModel) -> float:
    """At t = 0 (B's axes are LVLH's): 1/2 sum m |q'|^2, the libration's kinetic energy."""
    w, vC, _, _, V, Q = dynamics.split(model.y, model.n)
    relative = V - vC - np.cross(w, model.constants.exit_offset + Q)
    return 0.5 * float(np.sum(model.masses * np.square(relative).sum(axis=1)))


def drifts(params: TetherParameters, t_end: float = 2000.0) -> dict[str, float]:
    model = TetherModel(params, initial_stretch=EQUILIBRIUM_STRETCH)
    scale = tether_kinetic_energy_relative_to_lvlh(model)
    e0, h0 = model.energy(), model.angular_momentum()
    energy = momentum = 0.0
    least_tension = math.inf
    for t in np.arange(20.0, t_end + 0.01, 20.0):
        model.advance(float(t))
        energy = max(energy, abs(model.energy() - e0))
        momentum = max(momentum, float(np.linalg.norm(model.angular_momentum() - h0)))
        least_tension = min(least_tension, float(model.spring_tensions().min()))
    _, vC, _, _, V, Q = dynamics.split(model.y, model.n)
    own = float(np.linalg.norm((model.masses[:, None] * np.cross(Q, V - vC)).sum(axis=0)))
    return {"energy": energy, "momentum": momentum, "scale": scale, "E": abs(e0),
            "H": float(np.linalg.norm(h0)),
            "own momentum": own, "least tension": least_tension,
            "out of plane": model.outputs().out_of_plane_angle}


def test_energy_and_angular_momentum_are_conserved_in_3d_as_in_the_plane():
    """Stationkeeping, undamped, springs near their equilibrium stretch (taut throughout:
    RK4 keeps its order), 2000 s. The same start in the plane and in 3-D (0.1 rad out of
    the plane, -0.8 Omega out of it). Measured: energy within 5.9e-4 J (plane) and 4.0e-4 J
    (3-D) of its start: 6.6e-14 and 4.5e-14 of |E| (8.9e9 J), the roundoff of a sum of
    such terms, and 9.4e-5 and 1.8e-5 of the libration's kinetic energy (6.2 and 22 J).
    Angular momentum about E within 0.6 and 10.8 kg m^2/s: 8e-6 and 1.4e-4 of the tether's
    own angular momentum about B, 3e-14 and 6e-13 of |H|. The 3-D figure is the attitude
    quaternion's roundoff (5.6e-13 rad turns |H| = 1.8e13 by that much; in the plane B
    turns about H itself): the bounds are the ones the deployment's test uses."""
    plane = {"initial_in_plane_angle": 0.2, "initial_in_plane_rate": 0.5 * OMEGA}
    three_d = plane | {"initial_out_of_plane_angle": 0.1,
                       "initial_out_of_plane_rate": -0.8 * OMEGA}
    for name, asked in (("plane", plane), ("3-D", three_d)):
        d = drifts(TetherParameters(mode=Mode.STATIONKEEPING, **asked))
        assert d["least tension"] > 0.0, (name, d)  # the premise: no slack kinks
        assert d["energy"] < 1e-12 * d["E"], (name, d)
        assert d["energy"] < 1e-3 * d["scale"], (name, d)
        assert d["momentum"] < 1e-3 * d["own momentum"], (name, d)
        assert d["momentum"] < 1e-12 * d["H"], (name, d)
        if name == "3-D":
            assert abs(d["out of plane"]) > 0.05  # it did move out of the plane


def test_out_of_plane_energy_conservation_can_fail():
    """The 3-D start with segment damping (5 N s/m) and springs 1 cm stretched loses
    0.052 J in 200 s: 5.8 times the 1e-12 |E| bound above."""
    params = TetherParameters(mode=Mode.STATIONKEEPING, segment_damping=5.0,
                              initial_out_of_plane_angle=0.1,
                              initial_out_of_plane_rate=-0.8 * OMEGA)
    model = TetherModel(params, initial_stretch=0.01)
    e0 = model.energy()
    model.advance(200.0)
    assert model.energy() - e0 < -3e-12 * abs(e0)


# ---- the FMU face -----------------------------------------------------------------------
NEW_PARAMETERS = {"initial_out_of_plane_angle": ("rad", "deg"),
                  "initial_in_plane_rate": ("rad/s", "deg/s"),
                  "initial_out_of_plane_rate": ("rad/s", "deg/s")}


def test_the_fmu_declares_the_new_parameters_and_lays_them_out():
    path = fmu_path("TetherSpacecraft")
    variables = {v.name: v for v in read_model_description(str(path)).modelVariables}
    for name, (unit, display) in NEW_PARAMETERS.items():
        v = variables[name]
        assert (v.causality, v.variability, v.unit, v.displayUnit) == (
            "parameter", "fixed", unit, display), name
        assert v.description
    fmu_checks.assert_units(path, fmu_checks.DIMENSIONLESS_OK)
    asked = {"mode": 1, "initial_in_plane_angle": 0.25, "initial_out_of_plane_angle": -0.15,
             "initial_in_plane_rate": 2e-4, "initial_out_of_plane_rate": -3e-4}
    with FmuInstance(path, "tilted") as fmu:
        fmu.initialize(asked)
        got = fmu.get(["payload_lvlh_1", "payload_lvlh_2", "payload_lvlh_3"])
        fmu.step(0.0, 0.5)
        after = fmu.get(["in_plane_angle", "out_of_plane_angle"])
    core = TetherModel(TetherParameters(mode=Mode.STATIONKEEPING, **{
        k: v for k, v in asked.items() if k != "mode"}))
    assert got == pytest.approx(list(core.outputs().payload_lvlh), rel=1e-15)
    assert line_angles(np.array(got), core.params.exit_offset) == pytest.approx(
        (0.25, -0.15), abs=1e-12)
    core.advance(0.5)
    assert after == pytest.approx([core.outputs().in_plane_angle,
                                   core.outputs().out_of_plane_angle], rel=1e-12)
    with FmuInstance(path, "refused") as fmu:
        with pytest.raises(FMICallException):
            fmu.initialize({"initial_out_of_plane_angle": 2.0})
        assert any("initial_out_of_plane_angle" in m.message for m in fmu.log)
