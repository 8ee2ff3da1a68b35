"""Feasibility study (issue 18): an exponential integrator that steps over the artefact modes.

ETD2RK (Cox and Matthews 2002) in deviation form with a frozen linear part: about the state
y_r at the last refresh, A = df/dy (y_r) is the whole system's Jacobian by central
differences of the compiled kernel's derivative. In the particles' rows it is -M^-1 K, the
springs' block-tridiagonal stiffness along the current segment directions, together with
the constraint's elimination (tau reacts at once to the spring P1-P2, so P1's row carries
the top modes too) and the frame terms (w x). With r(y) = f(y) - f(y_n) - A (y - y_n),

    U       = y_n + h phi1(hA) f(y_n)
    y_(n+1) = U + h phi2(hA) r(U)

exact for a linear f, second order for any fixed A (the remainder r is smooth while the
chain is taut: along a segment the spring force is linear, only the slow transverse terms
and the directions change). h phi1(hA) and h phi2(hA) come from one expm of a 3 d x 3 d block
matrix (d = 13 + 6 n), recomputed every `refresh` seconds of simulated time; a step is then
two derivatives and two dense mat-vecs.

Case: stationkeeping at 1000 m, undamped, the chain laid out stretched by `--stretch` m
per spring (0: at natural length, the chain then goes slack in the ringing). Reference: the
kernel's RK4 at rk4_omega_h = 0.1 (and 0.05), outputs every 0.01 s; the method's outputs
are its step points, a subset of that grid, so both are compared on the same samples.

    python benchmarks/tether_trig.py --n 10 30 --duration 200 --omega-h 1 3 10 30
Prints a table and writes benchmarks/results/tether_trig_<n>.json.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.linalg import expm

sys.path.insert(0, str(Path(__file__).parent))
import tether_modal
from tether_modal import chain_modes, write

from cosim.tether import dynamics
from cosim.tether.model import TetherModel
from cosim.tether.parameters import Mode, TetherParameters

GRID = 0.01  # s, the reference's output interval; every step size is a multiple or divisor
INSERTION = 0  # > 0: start right after this insertion of the note's deployment instead


def start(n: int, stretch: float, rk4_omega_h: float = 0.1) -> TetherModel:
    """Stationkeeping laid out with `stretch`, or (INSERTION > 0) the note's deployment
    right after that insertion (tether_modal.py's start state, the rate law running)."""
    if INSERTION:
        tether_modal.INSERTION = INSERTION
        model = tether_modal.start(n, 0.0)
        model.params.rk4_omega_h = rk4_omega_h
        return model
    params = TetherParameters(n_segments=n, mode=Mode.STATIONKEEPING, rk4_omega_h=rk4_omega_h)
    return TetherModel(params, initial_stretch=stretch)


def omega_max(model: TetherModel) -> float:
    p = model.params
    return 2.0 * math.sqrt(p.spring_stiffness / p.segment_mass)


def on_grid(h: float) -> float:
    """The step nearest h that is a multiple or a divisor of GRID."""
    if h >= GRID:
        return GRID * max(1, round(h / GRID))
    return GRID / max(1, round(GRID / h))


def jacobian(f, y: np.ndarray) -> np.ndarray:
    """Central differences, each component perturbed relative to its own size, except the
    particles' positions: by 1e-7 m, far inside the springs' stretch (tens of um; a step
    relative to their 1 km would unload a spring on one side and halve its stiffness)."""
    d = y.size
    out = np.empty((d, d))
    positions = np.zeros(d, bool)
    positions[dynamics.BODY_STATES + 3::6] = positions[dynamics.BODY_STATES + 4::6] = True
    positions[dynamics.BODY_STATES + 5::6] = True
    for i in range(d):
        delta = 1e-7 if positions[i] else 1e-8 * max(abs(y[i]), 1e-3)
        yp, ym = y.copy(), y.copy()
        yp[i] += delta
        ym[i] -= delta
        out[:, i] = (f(yp) - f(ym)) / (2.0 * delta)
    return out


def phi_matrices(a: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """h phi1(hA), h phi2(hA): the top row of expm([[hA, I, 0], [0, 0, I], [0, 0, 0]]) is
    [e^hA, phi1(hA), phi2(hA)]."""
    d = a.shape[0]
    big = np.zeros((3 * d, 3 * d))
    big[:d, :d] = h * a
    big[:d, d:2 * d] = np.eye(d)
    big[d:2 * d, 2 * d:] = np.eye(d)
    top = expm(big)[:d]
    return h * top[:, d:2 * d], h * top[:, 2 * d:]


def etd2_step(f, y: np.ndarray, a: np.ndarray, p1: np.ndarray, p2: np.ndarray,
              f_end=None) -> np.ndarray:
    """One ETD2RK step of y' = f(y) with the frozen linear part a (p1, p2 = h phi1(ha),
    h phi2(ha) from phi_matrices): exact when f is affine with df/dy = a. f_end: f at the
    step's end time, for a time-dependent f (its change goes to the remainder)."""
    fn = f(y)
    u = y + p1 @ fn
    return u + p2 @ ((f_end or f)(u) - fn - a @ (u - y))


class Etd2:
    """The stepper on a TetherModel's kernel derivative, from the model's time (the length
    law's l(t) enters through the derivative's time)."""

    def __init__(self, model: TetherModel, h: float, refresh: float):
        self.model, self.h, self.refresh = model, h, refresh
        self.every = max(1, round(refresh / h))
        self.steps = self.evaluations = self.refreshes = 0
        self.refresh_wall = 0.0

    def f(self, t: float, y: np.ndarray) -> np.ndarray:
        self.evaluations += 1
        return self.model.kernel_derivatives(t, y)[0]

    def run(self, steps: int, each) -> None:
        y, start_time, h = self.model.y.copy(), self.model.time, self.h
        for s in range(steps):
            t = start_time + s * h
            if s % self.every == 0:
                t0 = time.perf_counter()
                a = jacobian(lambda z, t=t: self.f(t, z), y)
                p1, p2 = phi_matrices(a, self.h)
                self.refreshes += 1
                self.refresh_wall += time.perf_counter() - t0
            y = etd2_step(lambda z, t=t: self.f(t, z), y, a, p1, p2,
                          lambda z, t=t: self.f(t + h, z))
            y[9:13] /= np.linalg.norm(y[9:13])
            if not np.all(np.isfinite(y)) or np.max(np.abs(y[dynamics.BODY_STATES + 3::6])) > 1e7:
                raise RuntimeError(f"diverged at step {s + 1}")
            self.steps += 1
            each(s + 1, y)


class Recorder:
    """Angle, tension, the smallest spring stretch, and the chain's axial modal velocities
    (mass-weighted, the laid-out chain's modes, as tether_modal.py) at each sample."""

    def __init__(self, model: TetherModel):
        self.model = model
        _, self.phi, self.root = chain_modes(model)
        b = dynamics.BODY_STATES
        last = model.y[b:].reshape(model.n, 6)[-1, 3:6]
        self.axis = last / np.linalg.norm(last)
        self.rows, self.modal = [], []

    def __call__(self, t: float, y: np.ndarray) -> None:
        m = self.model
        m.y, m.time, m._outputs = y, t, None
        out = m.outputs()
        self.rows.append((t, out.in_plane_angle, out.tension, float(np.min(
            m.spring_tensions()))))
        b = dynamics.BODY_STATES
        parts = y[b:].reshape(m.n, 6)
        qdot = dynamics.relative_velocities(y[0:3], y[3:6], parts[:, 0:3], parts[:, 3:6],
                                            m.constants.exit_offset)
        coords = self.phi.T @ (self.root[:, None] * np.stack([parts[:, 3:6] @ self.axis,
                                                     qdot @ self.axis], axis=1))
        self.modal.append(coords.T)  # (2, modes): displacement, velocity

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.rows), np.array(self.modal)


def fifth(rows: np.ndarray, part: int) -> np.ndarray:
    size = len(rows) // 5
    return rows[:size] if part == 0 else rows[-size:]


def modal_energy(modal: np.ndarray, omega: np.ndarray, part: int,
                 centre: np.ndarray) -> np.ndarray:
    """Each mode's mean energy per unit modal mass, 0.5 ((v - v0)^2 + omega^2 (x - x0)^2),
    over the first (part 0) or last (1) fifth of the samples, about the centre (x0, v0): the
    reference's mean over that fifth on its fine grid. Phase-free, so the samples may fall at
    any phase of a mode (steps at omega h = 2 k pi see one phase only)."""
    seg = fifth(modal, part)
    x, v = seg[:, 0] - centre[0], seg[:, 1] - centre[1]
    return 0.5 * np.mean(v**2 + (omega * x) ** 2, axis=0)


def run_rk4(n: int, stretch: float, duration: float, per_radian: float):
    model = start(n, stretch, per_radian)
    t0 = model.time
    rec = Recorder(model)
    samples = round(duration / GRID)
    wall = time.perf_counter()
    for i in range(1, samples + 1):
        model.advance(t0 + i * GRID)
        y, t = model.y, model.time
        rec(t, y.copy())
        model.y, model.time = y, t
    wall = time.perf_counter() - wall
    return rec.arrays(), duration / model.substep(), wall


def run_etd(n: int, stretch: float, duration: float, h: float, refresh: float):
    model = start(n, stretch)
    rec = Recorder(model)
    stepper = Etd2(model, h, refresh)
    wall = time.perf_counter()
    t0 = model.time
    stepper.run(math.floor(duration / h + 1e-9), lambda s, y: rec(t0 + s * h, y.copy()))
    wall = time.perf_counter() - wall
    return rec.arrays(), stepper, wall


def band(t: np.ndarray, x: np.ndarray, lo: float = 1.0, hi: float = 2.0) -> tuple[float, float]:
    """Frequency [Hz] and amplitude of the strongest sinusoid in [lo, hi] Hz, by least squares
    (with mean and trend) over a fine frequency scan."""
    basis0 = np.vstack([np.ones_like(t), t - t.mean()]).T
    best = (0.0, 0.0)
    for f in np.linspace(lo, hi, 2001):
        w = 2 * math.pi * f
        basis = np.hstack([basis0, np.cos(w * t)[:, None], np.sin(w * t)[:, None]])
        coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
        amp = math.hypot(coef[2], coef[3])
        if amp > best[1]:
            best = (f, amp)
    return best


def refine(t: np.ndarray, x: np.ndarray, f0: float, width: float) -> tuple[float, float]:
    return band(t, x, f0 - width, f0 + width)


def windows(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """1 s window means (samples in (k, k + 1] s after the first whole second before t[0])."""
    k = np.ceil(t - math.floor(t[0]) - 1e-9).astype(int) - 1
    return np.bincount(k, x) / np.bincount(k)


def compare(ref: np.ndarray, out: np.ndarray, stride: int | None, f_band: float,
            modal_ref: np.ndarray, modal_out: np.ndarray, omega: np.ndarray) -> dict:
    """out's samples against ref's at the same times (ref every GRID, out every stride-th,
    or for steps shorter than GRID, out subsampled to GRID)."""
    modal_fine = modal_ref
    if stride is None:  # out is finer than the grid
        step = round(len(out) / len(ref))
        out, modal_out = out[step - 1::step], modal_out[step - 1::step]
        stride = 1
    r = ref[stride - 1::stride][:len(out)]  # out stops at its last whole step
    mr = modal_ref[stride - 1::stride][:len(out)]
    assert np.allclose(r[:, 0], out[:, 0]), "sample times differ"
    t = r[:, 0]
    mean_t = np.mean(r[:, 2])
    wr, wo = windows(t, r[:, 2]), windows(t, out[:, 2])
    ar, ao = windows(t, r[:, 1]), windows(t, out[:, 1])
    row = {"mean_tension_rel": float(abs(np.mean(out[:, 2]) / mean_t - 1)),
           "mean_theta": float(abs(np.mean(out[:, 1]) - np.mean(r[:, 1]))),
           "window_tension_rel_max": float(np.max(np.abs(wo - wr)) / abs(mean_t)),
           "window_theta_max": float(np.max(np.abs(ao - ar))),
           "sample_theta_max": float(np.max(np.abs(out[:, 1] - r[:, 1]))),
           "min_spring_tension": float(out[:, 3].min())}
    # the band, where the samples resolve it (Nyquist, with a margin)
    h = t[1] - t[0]
    if h < 0.3 / f_band:
        fr, a_r = refine(t, r[:, 2], f_band, 0.05)
        fo, a_o = refine(t, out[:, 2], f_band, 0.05)
        row.update({"band_f_ref": fr, "band_f": fo, "band_amp_ref": a_r, "band_amp": a_o,
                    "band_amp_rel": abs(a_o / a_r - 1), "band_f_rel": abs(fo / fr - 1)})
    # the artefact modes (top half of the chain's axial modes): their energy over the first
    # and the last fifth of the run
    top = slice(len(omega) // 2, None)

    centres = [fifth(modal_fine, i).mean(axis=0) for i in (0, 1)]
    e_ref = [modal_energy(mr, omega, i, centres[i])[top].sum() for i in (0, 1)]
    e_out = [modal_energy(modal_out, omega, i, centres[i])[top].sum() for i in (0, 1)]
    per_mode = (modal_energy(modal_out, omega, 1, centres[1])
                / np.maximum(modal_energy(mr, omega, 1, centres[1]), 1e-300))
    worst = int(np.argmax(per_mode))
    row.update({"artefact_energy_ref": e_ref, "artefact_energy": e_out,
                "worst_mode": worst, "worst_mode_omega_h": float(omega[worst] * h),
                "worst_mode_ratio": float(per_mode[worst])})
    return row


def measure(n: int, stretch: float, duration: float, omega_hs: list[float],
            refresh: float) -> dict:
    model = start(n, stretch)
    wmax = omega_max(model)
    omega = chain_modes(model)[0]
    (ref, modal_ref), rk4_steps, rk4_wall = run_rk4(n, stretch, duration, 0.1)
    t = ref[:, 0]
    f_band, a_band = band(t, ref[:, 2])
    f_band, a_band = refine(t, ref[:, 2], f_band, 0.01)
    out = {"n": n, "stretch": stretch, "duration": duration, "omega_max": wmax,
           "refresh": refresh, "rk4": {"steps": rk4_steps, "wall": rk4_wall,
                                       "mean_tension": float(ref[:, 2].mean()),
                                       "mean_theta": float(ref[:, 1].mean()),
                                       "min_spring_tension": float(ref[:, 3].min()),
                                       "band_f": f_band, "band_amp": a_band},
           "rows": []}
    print(f"n = {n}, stretch {stretch:g} m: omega_max {wmax:.1f} rad/s; RK4 (omega h 0.1) "
          f"{rk4_steps:.0f} steps, {rk4_wall:.1f} s; mean T {ref[:, 2].mean():.6e} N, mean "
          f"theta {ref[:, 1].mean():.3e} rad, min spring tension {ref[:, 3].min():.3e} N; "
          f"band {f_band:.4f} Hz, {a_band:.3e} N")
    (half, modal_half), half_steps, wall = run_rk4(n, stretch, duration, 0.05)
    row = compare(ref, half, 1, f_band, modal_ref, modal_half, omega)
    row.update({"method": "rk4", "omega_h": 0.05, "steps": half_steps, "wall": wall})
    out["rows"].append(row)
    print(line(row))
    for wh in omega_hs:
        h = on_grid(wh / wmax)
        try:
            (res, modal), stepper, wall = run_etd(n, stretch, duration, h, refresh)
        except RuntimeError as exc:
            print(f"  ETD2 omega h {wh}: {exc}")
            out["rows"].append({"method": "etd2", "omega_h": wmax * h, "failed": str(exc)})
            continue
        stride = round(h / GRID) if h >= GRID else None
        row = compare(ref, res, stride, f_band, modal_ref, modal, omega)
        row.update({"method": "etd2", "omega_h": wmax * h, "h": h, "steps": stepper.steps,
                    "evaluations": stepper.evaluations, "refreshes": stepper.refreshes,
                    "refresh_wall": stepper.refresh_wall, "wall": wall})
        out["rows"].append(row)
        print(line(row))
    return out


def resonance_scan(n: int, stretch: float, duration: float, multiples: list[float],
                   refresh: float) -> dict:
    """Steps with omega_top h = k pi (omega_top: the largest |Im| eigenvalue of the start's
    Jacobian, the constrained chain's top mode): the chain's axial modal kinetic energy,
    the top half of the modes and each mode, first fifth of the run against the last."""
    model = start(n, stretch)
    a = jacobian(lambda y: model.kernel_derivatives(model.time, y)[0], model.y)
    top = float(np.max(np.abs(np.linalg.eigvals(a).imag)))
    omega = chain_modes(model)[0]
    out = {"n": n, "stretch": stretch, "duration": duration, "omega_top": top, "rows": []}
    print(f"n = {n}: top mode of the Jacobian {top:.2f} rad/s (chain_modes: {omega[-1]:.2f})")
    (_, modal_ref), _, _ = run_rk4(n, stretch, duration, 0.1)
    centres = [fifth(modal_ref, i).mean(axis=0) for i in (0, 1)]
    e_ref = [modal_energy(modal_ref, omega, i, centres[i]) for i in (0, 1)]
    half = slice(len(omega) // 2, None)
    print(f"  RK4 (omega h 0.1): top-half axial modal energy last/first fifth "
          f"{e_ref[1][half].sum() / e_ref[0][half].sum():.3f}")
    for k in multiples:
        h = k * math.pi / top
        try:
            (res, modal), stepper, wall = run_etd(n, stretch, duration, h, refresh)
        except RuntimeError as exc:
            print(f"  omega_top h = {k:g} pi: {exc}")
            out["rows"].append({"k": k, "h": h, "failed": str(exc)})
            continue
        first, last = (modal_energy(modal, omega, i, centres[i]) for i in (0, 1))
        ratio = last / np.maximum(e_ref[1], 1e-300)  # each mode's, last fifth, against RK4
        row = {"k": k, "h": h, "steps": stepper.steps, "top_half_ratio": float(
            last[half].sum() / first[half].sum()), "mode_ratio_max": float(ratio.max()),
            "mode_ratio_min": float(ratio.min()), "worst_mode": int(np.argmax(ratio)),
            "tension_std": float(np.std(res[:, 2])), "min_spring_tension": float(
                res[:, 3].min()), "wall": wall}
        out["rows"].append(row)
        print(f"  omega_top h = {k:4.2f} pi (h {h * 1e3:7.2f} ms, {stepper.steps} steps): "
              f"top-half axial modal energy last/first fifth {row['top_half_ratio']:.3f}, "
              f"each mode's last fifth against RK4's "
              f"{row['mode_ratio_min']:.3f}..{row['mode_ratio_max']:.3f} (mode "
              f"{row['worst_mode']}), tension std {row['tension_std']:.2e} N, min spring "
              f"tension {row['min_spring_tension']:.2e} N; {wall:.1f} s")
    return out


def line(row: dict) -> str:
    band_text = (f"band {row['band_amp_rel']:.1e} amp, {row['band_f_rel']:.1e} f"
                 if "band_amp_rel" in row else "band n/a")
    return (f"  {row['method']} omega h {row['omega_h']:5.2f}: {row['steps']:8.0f} steps; mean T "
            f"{row['mean_tension_rel']:.1e}, 1 s windows T {row['window_tension_rel_max']:.1e},"
            f" theta {row['mean_theta']:.1e} / {row['window_theta_max']:.1e} rad; "
            f"{band_text}; min T_s {row['min_spring_tension']:.2e} N; artefact energy "
            f"{row['artefact_energy'][0]:.2e}->{row['artefact_energy'][1]:.2e} (RK4 "
            f"{row['artefact_energy_ref'][0]:.2e}->{row['artefact_energy_ref'][1]:.2e}), "
            "worst mode "
            f"{row['worst_mode']} (omega h {row['worst_mode_omega_h']:.2f}) x"
            f"{row['worst_mode_ratio']:.2f}; {row['wall']:.1f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="*", default=[10, 30])
    ap.add_argument("--duration", type=float, default=200.0)
    ap.add_argument("--stretch", type=float, default=None,
                    help="m per spring at t = 0 (default: the mean static stretch)")
    ap.add_argument("--omega-h", type=float, nargs="*", default=[1.0, 3.0, 10.0, 30.0])
    ap.add_argument("--refresh", type=float, default=2.0,
                    help="s of simulated time between Jacobian and phi refreshes")
    ap.add_argument("--scan", type=float, nargs="*", default=None,
                    help="resonance scan only: omega_top h = these multiples of pi")
    ap.add_argument("--insertion", type=int, default=0,
                    help="start after this insertion of the deployment (0: stationkeeping)")
    args = ap.parse_args()
    global INSERTION
    INSERTION = args.insertion
    for n in args.n:
        stretch = args.stretch
        duration = args.duration
        if INSERTION:
            stretch = 0.0
            probe = start(n, 0.0)
            duration = math.floor(tether_modal.window(probe, duration))
            print(f"start after insertion {INSERTION} at t = {probe.time:.3f} s, {probe.n} "
                  f"particles; run {duration} s")
        elif stretch is None:
            stretch = static_stretch(n)
        if args.scan is not None:
            out = resonance_scan(n, stretch, duration, args.scan, args.refresh)
            write(out, f"tether_trig_scan_{n}_{stretch:g}.json")
            continue
        out = measure(n, stretch, duration, args.omega_h, args.refresh)
        write(out, f"tether_trig_{n}_{stretch:g}_{INSERTION}.json")


def static_stretch(n: int) -> float:
    """The mean spring stretch of the chain at rest in the gravity gradient, estimated from
    the laid-out chain's exit tension (a short RK4 run's mean, 5 s)."""
    model = start(n, 0.0)
    tensions = []
    for i in range(1, 501):
        model.advance(i * GRID)
        tensions.append(np.mean(model.spring_tensions()))
    return float(np.mean(tensions)) / model.params.spring_stiffness


if __name__ == "__main__":
    main()
