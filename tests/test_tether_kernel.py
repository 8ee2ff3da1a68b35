"""The compiled kernel computes the numpy reference's numbers; the closed-form tension
equals the dense mass-matrix solve."""

import numpy as np
import pytest

from cosim.tether import Mode, TetherModel, TetherParameters, dynamics


def scrambled_model(n_segments: int, damping: float, seed: int) -> TetherModel:
    """A fully laid-out chain with every state perturbed: springs taut and slack, B turning."""
    params = TetherParameters(mode=Mode.STATIONKEEPING, n_segments=n_segments,
                              segment_damping=damping, exit_offset_2=0.3, exit_offset_3=-0.2)
    model = TetherModel(params, initial_stretch=0.02)
    rng = np.random.default_rng(seed)
    w, _vC, _, _, V, Q = dynamics.split(model.y, model.n)
    w += rng.normal(0, 1e-3, 3)
    V += rng.normal(0, 0.05, V.shape)
    Q += rng.normal(0, 0.5, Q.shape)
    model.set_torque(rng.normal(0, 0.01, 3))
    return model


@pytest.mark.parametrize(("n_segments", "damping"), [(1, 0.0), (4, 0.0), (4, 2.0), (10, 0.5)])
def test_kernel_matches_reference(n_segments, damping):
    model = scrambled_model(n_segments, damping, seed=n_segments)
    ydot_c, tau_c = model.kernel_derivatives(0.0)
    ydot_py = model.reference_derivatives(0.0, model.y)
    scale = np.maximum(np.abs(ydot_py), 1e-12)
    assert np.max(np.abs(ydot_c - ydot_py) / scale) < 1e-9
    _, tau_py = dynamics.derivatives(model.y, model.n, model.masses, model.constants,
                                     dynamics.LengthNow(model.length(), 0.0, 0.0), model.torque)
    assert tau_c == pytest.approx(tau_py, rel=1e-10)


@pytest.mark.parametrize("n_segments", [1, 4, 10])
def test_closed_form_equals_dense_solve(n_segments):
    model = scrambled_model(n_segments, 0.3, seed=7)
    dense = TetherModel(model.params, dense=True)
    dense.y, dense.n, dense.masses = model.y.copy(), model.n, model.masses.copy()
    dense.set_torque(model.torque)
    for a, b in [(model.kernel_derivatives(0.0), dense.kernel_derivatives(0.0)),
                 ((model.reference_derivatives(0.0, model.y), None),
                  (dense.reference_derivatives(0.0, dense.y), None))]:
        assert np.allclose(a[0], b[0], rtol=1e-8, atol=1e-12)
        if a[1] is not None:
            assert a[1] == pytest.approx(b[1], rel=1e-8)


def test_kernel_and_reference_integrate_alike():
    fast = TetherModel(TetherParameters(alpha=0.7))
    slow = TetherModel(TetherParameters(alpha=0.7), use_kernel=False)
    fast.advance(20.0)
    slow.advance(20.0)
    assert np.allclose(fast.y, slow.y, rtol=1e-11, atol=1e-10)


def test_kernel_outputs_match_reference_outputs():
    model = TetherModel()
    model.advance(9000.0)  # two particles, mid-deployment, B pitching
    model.set_torque([0.01, -0.02, 0.005])
    fast = model.outputs()
    slow = model._observe()
    for name in ("tension", "in_plane_angle", "out_of_plane_angle", "constraint_error",
                 "slack_segments", "length", "length_rate", "n_particles"):
        assert getattr(fast, name) == pytest.approx(getattr(slow, name), rel=1e-9, abs=1e-15)
    for name in ("roll", "pitch", "yaw", "rate_roll", "rate_pitch", "rate_yaw"):
        assert getattr(fast.attitude, name) == pytest.approx(getattr(slow.attitude, name),
                                                             rel=1e-9, abs=1e-15), name
    assert np.allclose(fast.payload_lvlh, slow.payload_lvlh, rtol=1e-12)
    assert abs(fast.attitude.pitch) > 0.01  # the comparison is not of zeros
