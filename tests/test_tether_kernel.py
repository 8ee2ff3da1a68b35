"""The compiled kernel computes the numpy reference's numbers; the closed-form tension
equals the dense mass-matrix solve; the library is found by the hash of its source and
flags, never by file times, and loaded once per process (tests/test_kernel_loading.py runs
the FMU's copy)."""

import hashlib
import os
import shutil

import numpy as np
import pytest

from cosim import native
from cosim.tether import Mode, TetherModel, TetherParameters, dynamics, kernel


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


def test_library_is_named_by_the_hash_of_source_and_flags(tmp_path):
    source = tmp_path / "kernel.c"
    shutil.copy(kernel.SOURCE, source)
    digest = kernel.source_hash(source)
    assert len(digest) == 64 and digest == kernel.source_hash(kernel.SOURCE)
    assert kernel.build(tmp_path) == tmp_path / f"_kernel-{digest}.so"
    os.utime(source, (1e9, 1e9))  # times do not count
    assert kernel.source_hash(source) == digest
    assert native.content_hash(source, ("-O3",)) != digest  # the flags do
    assert native.content_hash(source, kernel.FLAGS, kernel.LIBRARIES) == digest
    source.write_bytes(source.read_bytes() + b"\n")  # and every byte
    assert kernel.source_hash(source) != digest
    expected = hashlib.sha256(
        "\0".join(["flags", *native.CFLAGS, *kernel.FLAGS, "libraries", *kernel.LIBRARIES])
        .encode() + b"\0source\0" + source.read_bytes()).hexdigest()
    assert kernel.source_hash(source) == expected


def failing_compiler(tmp_path, monkeypatch):
    """CC is a compiler that records its calls and fails."""
    calls = tmp_path / "cc-calls"
    fake = tmp_path / "cc"
    fake.write_text(f'#!/bin/sh\necho "$@" >> {calls}\nexit 1\n')
    fake.chmod(0o755)
    monkeypatch.setenv("CC", str(fake))
    return calls


def test_source_tree_rebuilds_when_the_content_changes_not_the_time(tmp_path, monkeypatch):
    source = tmp_path / "kernel.c"
    shutil.copy(kernel.SOURCE, source)
    (tmp_path / "_kernel.so").write_bytes(b"a library of the old naming")
    kernel.open_library(source, may_build=True)  # builds (with cc)
    built = kernel.library_path(source)
    assert sorted(p.name for p in tmp_path.glob("*.so")) == [built.name]  # old one gone
    first = built.stat()
    later = source.stat().st_mtime + 3600
    os.utime(source, (later, later))
    calls = failing_compiler(tmp_path, monkeypatch)
    kernel.open_library(source, may_build=True)  # newer source, same bytes: no rebuild
    assert not calls.exists()
    assert (built.stat().st_ino, built.stat().st_mtime_ns) == (first.st_ino, first.st_mtime_ns)
    monkeypatch.delenv("CC")
    source.write_bytes(source.read_bytes() + b"/* changed */\n")
    kernel.open_library(source, may_build=True)  # new content: rebuilt, the old one removed
    assert sorted(p.name for p in tmp_path.glob("*.so")) == [kernel.library_path(source).name]


def test_an_installed_copy_never_calls_a_compiler(tmp_path, monkeypatch):
    source = tmp_path / "kernel.c"
    shutil.copy(kernel.SOURCE, source)
    kernel.build(tmp_path)
    shipped = kernel.library_path(source)
    kernel.open_library(source, may_build=False)  # the shipped library, as it is
    calls = failing_compiler(tmp_path, monkeypatch)
    source.write_bytes(source.read_bytes() + b"/* changed */\n")
    with pytest.raises(kernel.KernelUnavailableError, match="no compiled kernel for") as refused:
        kernel.open_library(source, may_build=False)
    assert shipped.name in str(refused.value) and "COSIM_TETHER_KERNEL" in str(refused.value)
    assert not calls.exists()
    damaged = tmp_path / "damaged"  # a folder never loaded (a loaded file is not rewritten)
    damaged.mkdir()
    shutil.copy(kernel.SOURCE, damaged / "kernel.c")
    kernel.library_path(damaged / "kernel.c").write_bytes(b"garbage")
    with pytest.raises(kernel.KernelUnavailableError, match=r"cannot load .* file too short"):
        kernel.open_library(damaged / "kernel.c", may_build=False)


def test_the_numpy_reference_is_an_explicit_choice(monkeypatch):
    assert kernel.load() is not None and kernel.status().startswith("compiled ")
    monkeypatch.setenv("COSIM_TETHER_KERNEL", "numpy")
    assert kernel.load() is None and kernel.status().startswith("numpy")
    model = TetherModel()
    model.advance(1.0)
    monkeypatch.setenv("COSIM_TETHER_KERNEL", "fast")
    with pytest.raises(kernel.KernelUnavailableError, match="COSIM_TETHER_KERNEL"):
        TetherModel()


def test_one_library_per_content_per_process():
    opened = []

    def open_library():
        opened.append(1)
        return kernel.load()

    key = f"test {os.getpid()} {kernel.source_hash()}"
    first = native.load_once(key, open_library)
    assert native.load_once(key, open_library) is first and len(opened) == 1
    assert native.load_once(f"tether kernel {kernel.source_hash()}", open_library) is (
        kernel.load())
