"""Feasibility study (issue 18): can the adaptive step grow past the chain's artefact modes?

A Python DOPRI5 (the kernel's tableau and PI controller) on the compiled kernel's
derivatives, with a choice of error norm:
- "full": the kernel's norm (every state component, particle velocities relative to C's);
- "modal K": the particle part of the error projected onto the chain's K lowest
  longitudinal modes (mass-weighted), the rest left out of the error test.
and of the model: `segment_damping` c_s (stiffness-proportional, Rayleigh beta = c_s / k_s).

Case: stationkeeping at 1000 m, the chain laid out at natural length at t = 0 (gravity
gradient then stretches it: every chain mode rings, as after an insertion). Compared with
the kernel's RK4 at its fixed step: in-plane angle and tension, mean over the run.

    python benchmarks/tether_modal.py --n 30 --duration 20
Prints a table and writes benchmarks/results/tether_modal_<n>.json.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import time
from pathlib import Path

import numpy as np

from cosim.tether import dynamics
from cosim.tether.model import TetherModel
from cosim.tether.parameters import Mode, TetherParameters

C = np.array([0.0, 0.2, 0.3, 0.8, 8 / 9, 1.0, 1.0])
A = [[], [0.2], [3 / 40, 9 / 40], [44 / 45, -56 / 15, 32 / 9],
     [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729],
     [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
     [35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84]]
E = np.array([71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40])
BETA = 0.04
REFERENCE_PER_RADIAN = TetherParameters().rk4_omega_h


INSERTION = 0  # > 0: start right after this particle insertion of the note's deployment
_STARTS: dict = {}


def params_for(n: int, damping: float = 0.0, integrator: str = "rk4") -> TetherParameters:
    if INSERTION:
        return TetherParameters(n_segments=n, segment_damping=damping, integrator=integrator)
    return TetherParameters(n_segments=n, mode=Mode.STATIONKEEPING, segment_damping=damping,
                            integrator=integrator)


def start(n: int, damping: float) -> TetherModel:
    """The case's model at its start: stationkeeping at t = 0, or the deployment right
    after insertion INSERTION (reached with the kernel's DOPRI5 at 1e-8; only the start
    state, the runs compared all begin from it)."""
    if not INSERTION:
        return TetherModel(params_for(n, damping))
    key = (n, damping)
    if key not in _STARTS:
        model = TetherModel(params_for(n, damping, "dopri5"))
        model.params.rtol = model.params.atol = 1e-8
        model._tolerances[:2] = 1e-8
        while model.n < INSERTION + 1:
            model.advance(model.next_event_time())
        _STARTS[key] = model.snapshot()
    model = TetherModel(params_for(n, damping))
    snap = dict(_STARTS[key])
    model.restore(snap)
    return model


def window(model: TetherModel, duration: float) -> float:
    """The run's length: `duration`, cut short before the next insertion."""
    if not INSERTION:
        return duration
    return min(duration, 0.999 * (model.next_event_time() - model.time))


def chain_modes(model: TetherModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mass-weighted longitudinal modes of the laid-out chain (P1 carried by B, as in
    cosim.tether.modes): omega (rad/s), Phi (columns), sqrt of the masses."""
    p, n = model.params, model.n
    masses = model.masses.copy()
    masses[0] += p.spacecraft_mass
    k = p.spring_stiffness
    stiffness = np.zeros((n, n))
    for i in range(n - 1):
        stiffness[i:i + 2, i:i + 2] += k * np.array([[1, -1], [-1, 1]])
    root = np.sqrt(masses)
    omega2, phi = np.linalg.eigh(stiffness / np.outer(root, root))
    return np.sqrt(np.clip(omega2, 0, None)), phi, root


class Norm:
    """The kernel's weighted RMS; with `keep`, the particles' error filtered to the lowest
    `keep` chain modes first (for each of the 3 axes, for velocities and positions)."""

    def __init__(self, model: TetherModel, rtol: float, atol: float, keep: int | None,
                 body: bool = True):
        """body False: B's states (w, vC, rC, quat) left out of the test as well (the top
        modes reach them through the exit tension)."""
        self.rtol, self.atol, self.n, self.body = rtol, atol, model.n, body
        self.projector = None
        if keep is not None:
            _, phi, root = chain_modes(model)
            low = phi[:, :keep]
            # e -> M^-1/2 Phi_K Phi_K^T M^1/2 e, mass-orthogonal projection on the low modes
            self.projector = (low / root[:, None]) @ (low.T * root[None, :])

    def __call__(self, e: np.ndarray, y: np.ndarray, z: np.ndarray) -> float:
        n, b = self.n, dynamics.BODY_STATES
        e, ya, za = e.copy(), np.abs(y), np.abs(z)
        pe = e[b:].reshape(n, 6)
        pe[:, 0:3] -= e[3:6]
        py, pz = y[b:].reshape(n, 6), z[b:].reshape(n, 6)
        ya[b:].reshape(n, 6)[:, 0:3] = np.abs(py[:, 0:3] - y[3:6])
        za[b:].reshape(n, 6)[:, 0:3] = np.abs(pz[:, 0:3] - z[3:6])
        if self.projector is not None:
            pe[:] = self.projector @ pe
        r = e / (self.atol + self.rtol * np.maximum(ya, za))
        if not self.body:
            r = r[b:]
        return math.sqrt(np.mean(r * r))


def dopri5(model: TetherModel, t1: float, norm: Norm, h0: float, hmax: float = 5.0):
    """DOPRI5 with the kernel's PI controller from model.time to t1, trying h0 first;
    returns the step log (t, h) of accepted steps, the counts, and the step to try next
    (carried from call to call, as the kernel carries it)."""
    f = model.kernel_derivatives
    t, y = model.time, model.y.copy()
    k = [None] * 7
    k[0] = f(t, y)[0]
    h, err_old, rejected_last = h0, 1e-4, False
    accepted = rejected = 0
    steps = []
    while t < t1:
        wanted = min(h, hmax)
        used = t1 - t if t + 1.01 * wanted >= t1 else wanted
        for s in range(1, 7):
            ys = y + used * sum(a * kj for a, kj in zip(A[s], k[:s], strict=False) if a != 0.0)
            k[s] = f(t + C[s] * used, ys)[0]
        z = ys
        e = used * sum(c * kj for c, kj in zip(E, k, strict=True))
        err = norm(e, y, z)
        if not math.isfinite(err) or not np.all(np.isfinite(z)):
            rejected += 1
            h = 0.2 * used
            rejected_last = True
            if h < 1e-12:
                raise RuntimeError(f"step underflow at t = {t}")
            continue
        fac = err ** (0.2 - 0.75 * BETA)
        if err <= 1.0:
            h = used / max(0.1, min(5.0, fac / err_old**BETA / 0.9))
            if used < wanted:  # the last step was cut to land on t1: keep the wanted one
                h = max(h, wanted) if err < 0.5 else h
            if rejected_last:
                h = min(h, used)
            err_old, rejected_last = max(err, 1e-4), False
            z[9:13] /= np.linalg.norm(z[9:13])
            t, y = t + used, z
            k[0] = k[6]
            accepted += 1
            steps.append((t, used))
        else:
            rejected += 1
            h = used / min(5.0, fac / 0.9)
            rejected_last = True
        if not np.all(np.abs(y[dynamics.BODY_STATES + 3::6]) < 1e7):
            raise RuntimeError(f"diverged at t = {t}")
    model.y, model.time, model._outputs = y, t1, None
    return np.array(steps), accepted, rejected, h


def observe(model: TetherModel) -> tuple[float, float]:
    out = model.outputs()
    return out.in_plane_angle, out.tension


def run_reference(n: int, duration: float, damping: float, dt: float,
                  per_radian: float = REFERENCE_PER_RADIAN):
    """Kernel RK4 at its fixed step (omega_max h = per_radian), outputs every dt."""
    model = start(n, damping)
    model.params.rk4_omega_h = per_radian
    t0 = model.time
    samples = []
    for i in range(1, round(duration / dt) + 1):
        model.advance(t0 + i * dt)
        samples.append(observe(model))
    h = model.substep()
    return np.array(samples), h


def run_python(n: int, duration: float, damping: float, dt: float, keep: int | str | None,
               rtol: float):
    """keep: None (the kernel's norm), K (the particles' error on the K lowest modes), or
    "K-" (that, and B's states left out too)."""
    model = start(n, damping)
    t0 = model.time
    body = not (isinstance(keep, str) and keep.endswith("-"))
    norm = Norm(model, rtol, rtol, None if keep is None else int(str(keep).rstrip("-")), body)
    samples, logs, acc, rej, h = [], [], 0, 0, 1e-4
    for i in range(1, round(duration / dt) + 1):
        log, a, r, h = dopri5(model, t0 + i * dt, norm, h)
        logs.append(log)
        acc, rej = acc + a, rej + r
        samples.append(observe(model))
    return np.array(samples), np.concatenate(logs), acc, rej


def modal_amplitudes(n: int, duration: float, damping: float, dt: float):
    """Kernel RK4; the chain's axial displacement from its start, in mass-weighted modal
    coordinates, sampled every dt: the envelope of each mode over time."""
    model = start(n, damping)
    t0 = model.time
    omega, phi, root = chain_modes(model)
    b = dynamics.BODY_STATES
    last = model.y[b:].reshape(model.n, 6)[-1, 3:6]
    axis = last / np.linalg.norm(last)  # along the tether (exit to payload), body axes

    def coords(y):
        Q = y[b:].reshape(model.n, 6)[:, 3:6]
        V = y[b:].reshape(model.n, 6)[:, 0:3]
        qdot = dynamics.relative_velocities(y[0:3], y[3:6], V, Q,
                                            model.constants.exit_offset)
        u, ud = Q @ axis, qdot @ axis
        return phi.T @ (root * u), phi.T @ (root * ud)

    xds = []
    for i in range(1, round(duration / dt) + 1):
        model.advance(t0 + i * dt)
        xds.append(coords(model.y)[1])
    # per mode its modal velocity about a quadratic trend in time (the equilibrium drifts as
    # the tether pays out and swings; its positions would weigh that drift by omega): RMS
    # over a stretch of samples is the mode's amplitude sqrt(E_k)
    return omega, detrend(np.array(xds))


def detrend(rows: np.ndarray) -> np.ndarray:
    t = np.linspace(-1.0, 1.0, len(rows))
    basis = np.vstack([np.ones_like(t), t, t * t]).T
    coef, *_ = np.linalg.lstsq(basis, rows, rcond=None)
    return rows - basis @ coef


def kernel_profile(n: int, damping: float, rtol: float, duration: float) -> dict:
    """The kernel's DOPRI5 from the case's start, one advance per stretch of time: the mean
    step and the share rejected in each (how fast the step recovers after the start)."""
    snap = start(n, damping).snapshot()
    model = TetherModel(params_for(n, damping, "dopri5"))
    model._tolerances[:2] = rtol
    model.restore(snap)
    model._step[:] = 0.0
    t0 = model.time
    edges = [e for e in (0.0, 1.0, 5.0, 20.0, 60.0) if e < duration] + [duration]
    rows, wall = [], time.perf_counter()
    for a, b in itertools.pairwise(edges):
        before = model.step_counts.copy()
        model.advance(t0 + b)
        d = model.step_counts - before
        rows.append({"from": a, "to": b, "h_mean": (b - a) / d[0],
                     "rejected_share": d[1] / (d[0] + d[1])})
    return {"c_s": damping, "rtol": rtol, "kernel": rows, "wall": time.perf_counter() - wall}


def full_deployment(n: int, damping: float, span: float = 21_600.0) -> dict:
    """The note's deployment with the kernel's DOPRI5 at its default tolerances, in 200 s
    calls (tether_cost.py's deployment row, with segment damping)."""
    model = TetherModel(TetherParameters(n_segments=n, segment_damping=damping,
                                         integrator="dopri5"))
    wall = time.perf_counter()
    for i in range(1, round(span / 200.0) + 1):
        model.advance(200.0 * i)
    wall = time.perf_counter() - wall
    acc, rej, evals, _ = model.step_counts
    return {"n": n, "c_s": damping, "wall": wall, "steps": acc, "rejected": rej,
            "evaluations": evals, "ms_per_simulated_s": 1e3 * wall / span}


def damping_effect(n: int, damping: float, span: float = 21_600.0) -> dict:
    """200 s window means of tension and in-plane angle (outputs every 0.5 s) of the note's
    deployment with c_s = damping against c_s = 0, both with the kernel's DOPRI5 at its
    defaults: the model change over the whole run."""
    means = []
    for c in (0.0, damping):
        model = TetherModel(TetherParameters(n_segments=n, segment_damping=c,
                                             integrator="dopri5"))
        times = np.arange(0.5, span + 1e-9, 0.5)
        rows = np.empty((times.size, 2))
        for i, t in enumerate(times):
            model.advance(float(t))
            rows[i] = observe(model)
        means.append(rows.reshape(-1, 400, 2).mean(axis=1))
    undamped, damped = means
    d_tension = np.abs(damped[:, 1] / undamped[:, 1] - 1)
    d_angle = np.abs(damped[:, 0] - undamped[:, 0])
    return {"n": n, "c_s": damping, "tension_max": float(d_tension.max()),
            "tension_median": float(np.median(d_tension)),
            "tension_worst_window_start": float(200.0 * np.argmax(d_tension)),
            "angle_max": float(d_angle.max()), "angle_median": float(np.median(d_angle)),
            "late_tension_max": float(d_tension[80:].max()),
            "late_angle_max": float(d_angle[80:].max())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=30)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--dt", type=float, default=0.5, help="output interval [s]")
    ap.add_argument("--rtol", type=float, default=1e-8)
    ap.add_argument("--keep", nargs="*", default=["4", "8"],
                    help='modes kept in the error test; "K-": and B left out')
    ap.add_argument("--damping", type=float, nargs="*", default=[0.0],
                    help="segment_damping values c_s [N s/m]")
    ap.add_argument("--modes", action="store_true", help="modal envelopes only")
    ap.add_argument("--rk4", type=float, nargs="*", default=[],
                    help="also fixed-step RK4 at these omega_max h (the reference: 0.1)")
    ap.add_argument("--effect", action="store_true",
                    help="the damping's effect on the deployment's 200 s window means")
    ap.add_argument("--full", action="store_true",
                    help="the whole 6 h deployment with the kernel's DOPRI5 (cost only)")
    ap.add_argument("--kernel", action="store_true",
                    help="the kernel's DOPRI5 step profile only (rtol 1e-11 and 1e-8)")
    ap.add_argument("--insertion", type=int, default=0,
                    help="start after this insertion of the deployment (0: stationkeeping)")
    args = ap.parse_args()
    global INSERTION
    INSERTION = args.insertion
    n, dt = args.n, args.dt
    T = args.duration
    if INSERTION:
        probe = start(n, args.damping[0])
        T = dt * math.floor(window(probe, T) / dt)
        print(f"start after insertion {INSERTION} at t = {probe.time:.3f} s, {probe.n} "
              f"particles, l = {probe.length():.2f} m; run {T} s")
    if args.effect:
        for c in args.damping:
            row = damping_effect(n, c)
            print(f"deployment, n = {n}: 200 s window means with c_s = {c} against c_s = 0: "
                  f"tension max {row['tension_max']:.2e} (window at "
                  f"{row['tension_worst_window_start']:.0f} s), median "
                  f"{row['tension_median']:.2e}; angle max {row['angle_max']:.2e} rad, median "
                  f"{row['angle_median']:.2e}; t >= 16 000 s: {row['late_tension_max']:.2e}, "
                  f"{row['late_angle_max']:.2e} rad")
            write(row, f"tether_modal_effect_{n}_{c:g}.json")
        return
    if args.full:
        for c in args.damping:
            row = full_deployment(n, c)
            print(f"deployment, n = {n}, c_s = {c}, DOPRI5 at the defaults: {row['wall']:.1f} s,"
                  f" {row['steps']:.0f} steps, {row['rejected']:.0f} rejected, "
                  f"{row['evaluations']:.0f} evaluations")
            write(row, f"tether_modal_full_{n}_{c:g}.json")
        return
    if args.kernel:
        out = {"n": n, "insertion": INSERTION, "rows": []}
        for c in args.damping:
            for rtol in (1e-11, 1e-8):
                row = kernel_profile(n, c, rtol, T)
                out["rows"].append(row)
                print(f"kernel DOPRI5, n = {n}, c_s = {c}, rtol = atol = {rtol}: " + "; ".join(
                    f"{r['from']:.0f}-{r['to']:.0f} s {r['h_mean'] * 1e3:.2f} ms "
                    f"({r['rejected_share']:.0%} rejected)" for r in row["kernel"])
                    + f"; {row['wall']:.1f} s")
        write(out, f"tether_modal_kernel_{n}.json")
        return
    results = {"n": n, "duration": T, "dt": dt, "rtol": args.rtol, "insertion": INSERTION,
               "rows": []}
    if args.modes:
        for c in args.damping:
            omega, amp = modal_amplitudes(n, T, c, dt)
            k_s = params_for(n).spring_stiffness
            size = amp.shape[1]
            picks = [1, 2, 3, 4, size // 2, size - 2, size - 1]
            print(f"n = {n}, c_s = {c}: modal velocity RMS over the first and last quarter,"
                  " measured decay rate, and Rayleigh's c_s omega^2 / (2 k_s)")
            head, tail = amp[:len(amp) // 4], amp[-len(amp) // 4:]
            for m in picks:  # RMS of the first and last quarter of the run
                a0, a1 = np.sqrt(np.mean(head[:, m]**2)), np.sqrt(np.mean(tail[:, m]**2))
                rate = -math.log(max(a1, 1e-300) / a0) / (0.75 * T)
                print(f"  mode {m:3d}  {omega[m] / (2 * math.pi):8.3f} Hz  {a0:10.3e}  "
                      f"{a1:10.3e}  {rate:9.3e} 1/s  predicted {c * omega[m]**2 / (2 * k_s):9.3e}")
                results["rows"].append({"c_s": c, "mode": m, "f": omega[m] / (2 * math.pi),
                                        "a0": a0, "a1": a1, "rate": rate})
        write(results, f"tether_modal_modes_{n}.json")
        return
    undamped = None
    for c in args.damping:
        t0 = time.perf_counter()
        ref, h_rk4 = run_reference(n, T, c, dt)
        wall_ref = time.perf_counter() - t0
        noise = np.std(ref[:, 1]) / math.sqrt(len(ref)) / abs(np.mean(ref[:, 1]))
        print(f"n = {n}, c_s = {c}: RK4 step {h_rk4 * 1e3:.3f} ms, {T / h_rk4:.0f} steps, "
              f"{wall_ref:.1f} s; mean theta {np.mean(ref[:, 0]):.6e} rad, "
              f"mean T {np.mean(ref[:, 1]):.6e} N (std / sqrt(samples): {noise:.1e})")
        results["rows"].append({"c_s": c, "reference": True, "h": h_rk4, "wall": wall_ref,
                                "mean_theta": float(np.mean(ref[:, 0])),
                                "mean_tension": float(np.mean(ref[:, 1])),
                                "tension_sampling_noise": float(noise)})
        undamped = ref if undamped is None else undamped
        if c != args.damping[0]:  # the damping's effect on the physics: RK4 against RK4
            change = compare(undamped, ref)
            results["rows"][-1]["against_first_c_s"] = change
            print(f"  the model change, RK4 against c_s = {args.damping[0]}: {describe(change)}")
        for wh in args.rk4:
            t0 = time.perf_counter()
            out, h = run_reference(n, T, c, dt, wh)
            wall = time.perf_counter() - t0
            row = compare(ref, out)
            row.update({"c_s": c, "rk4_omega_h": wh, "h": h, "steps": T / h, "wall": wall})
            results["rows"].append(row)
            print(f"  RK4 omega h {wh:4.2f}: step {h * 1e3:.3f} ms; {describe(row)}; {wall:.1f} s")
        for keep in [None, *args.keep]:
            t0 = time.perf_counter()
            try:
                out, log, acc, rej = run_python(n, T, c, dt, keep, args.rtol)
            except RuntimeError as exc:
                print(f"  keep {keep}: {exc}")
                results["rows"].append({"c_s": c, "keep": keep, "failed": str(exc)})
                continue
            wall = time.perf_counter() - t0
            h = log[:, 1]
            late = h[log[:, 0] > log[0, 0] + T / 2]
            row = compare(ref, out)
            row.update({"c_s": c, "keep": keep, "accepted": acc, "rejected": rej,
                        "evaluations": 6 * (acc + rej) + 1, "h_median": float(np.median(h)),
                        "h_mean": T / acc,
                        "h_median_late": float(np.median(late)), "h_max": float(h.max()),
                        "wall": wall})
            results["rows"].append(row)
            print(f"  keep {keep!s:>4}: {acc:6d} steps, {rej:5d} rejected, h median "
                  f"{row['h_median'] * 1e3:.3f} ms, mean {row['h_mean'] * 1e3:.3f} (2nd half "
                  f"{row['h_median_late'] * 1e3:.3f}, max {row['h_max'] * 1e3:.3f}); "
                  f"{describe(row)}; {wall:.1f} s")
    write(results, f"tether_modal_{n}.json")


def compare(ref: np.ndarray, out: np.ndarray) -> dict:
    """The run's means of angle and tension (its samples) against the reference's."""
    return {"mean_theta_diff": float(abs(np.mean(out[:, 0]) - np.mean(ref[:, 0]))),
            "mean_tension_rel_diff": float(abs(np.mean(out[:, 1]) / np.mean(ref[:, 1]) - 1)),
            "max_theta_sample_diff": float(np.max(np.abs(out[:, 0] - ref[:, 0])))}


def describe(row: dict) -> str:
    return (f"mean theta diff {row['mean_theta_diff']:.2e} rad, mean T rel diff "
            f"{row['mean_tension_rel_diff']:.2e}, worst sample theta "
            f"{row['max_theta_sample_diff']:.2e}")


def write(results: dict, name: str) -> None:
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / name).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
