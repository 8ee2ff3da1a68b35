"""Convergence of the tether model in the number of segments (issue 18), fixed-step RK4.

For n_segments = 4, 10, 30, 100, EA and the mass per length kept (TetherParameters derives
ks = EA / Ls and ms = m_tether / n), four cases through the core (TetherModel):

- `deploy`: the note's 6 h deployment (alpha = 0.7, defaults), every output sampled each
  0.05 s (20 Hz: resolves the 1-2 Hz tension band). From the samples: the 200 s window
  means of tension and in-plane angle, the peak in-plane angle, and the dominant tension
  frequency in 20 000-21 000 s (fully deployed for every n here; Hann window, the peak
  above 0.1 Hz refined by a parabola through the log spectrum, as the physics test does).
- `ring`: stationkeeping at 1 km, laid out at natural length, 1000 s: the tension's
  spectrum, which every n can afford fully deployed.
- `spectrum`: the deployment again, the tension in 20 000-21 000 s sampled each 0.01 s
  (Nyquist 50 Hz: the larger chains' modes reach past the 20 Hz samples' 10 Hz).
- `slack`: alpha = 0.8 with a negligible exit offset (1e-6 m), sampled each 0.05 s over
  6000 s: the first sample with a negative exit tension, the first time its 10 s running
  mean is negative (an insertion's ringing can touch zero before the mean does), and the
  first time the line (exit or any spring) is unloaded for more than half of 10 s.

Each case is one process writing benchmarks/results/tether_convergence_<case>_n<n>.json,
rewritten every 1000 s simulated so a long run loses nothing (`complete` says whether it
ended). `--substep-factor 0.5` runs at half the stable RK4 step, to tell the step's share
of a difference from n's. `--table` reads the files and prints the Markdown tables.

    python benchmarks/tether_convergence.py --case deploy --n 100 [--horizon 7200]
    python benchmarks/tether_convergence.py --table
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path

import numpy as np

from cosim.tether import Mode, TetherModel, TetherParameters
from cosim.tether.modes import chain_frequencies, continuum_frequencies, spectral_peak

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
SEGMENTS = [4, 10, 30, 100]
SAMPLE = 0.05  # s
FINE_SAMPLE = 0.01  # s, for the spectrum case
WINDOW = 200.0  # s, the window of the means
SPECTRUM = (20000.0, 21000.0)  # s, fully deployed for n <= 100 (last insertion ~15 800 s)
BAND = (0.8, 2.0)  # Hz, where the chains' second longitudinal mode lies for n = 4..100
DEPLOY_END = 21600.0
SLACK_END = 6000.0
RING_END = 1000.0  # s of stationkeeping at 1 km, laid out at natural length
MEAN_SPAN = 10.0  # s, running mean of tension for the slack time (about 14 periods of 1.36 Hz)
SAVE_EVERY = 1000.0  # s simulated between rewrites of the JSON


def result_path(case: str, n: int, substep_factor: float) -> Path:
    tail = "" if substep_factor == 1.0 else f"_h{substep_factor:g}"
    return RESULTS / f"tether_convergence_{case}_n{n}{tail}.json"


def parameters(case: str, n: int) -> TetherParameters:
    if case == "deploy":
        return TetherParameters(alpha=0.7, n_segments=n)
    if case == "ring":
        return TetherParameters(mode=Mode.STATIONKEEPING, n_segments=n)
    return TetherParameters(alpha=0.8, n_segments=n, exit_offset_1=-1e-6)


def make_model(case: str, n: int, substep_factor: float) -> TetherModel:
    params = parameters(case, n)
    if substep_factor != 1.0:  # caps every step, the one before the first insertion too
        params.max_substep = substep_factor * _deployed_substep(params)
    return TetherModel(params)


def _deployed_substep(params: TetherParameters) -> float:
    """The RK4 step once springs are out (what the kernel uses after the first insertion)."""
    omega_fast = max(params.kv, math.sqrt(params.kp),
                     2.0 * math.sqrt(params.spring_stiffness / params.segment_mass))
    return min(params.max_substep, params.rk4_omega_h / omega_fast)


class Recorder:
    """Samples of one run, reduced to what the JSON keeps."""

    def __init__(self, case: str, n: int, substep_factor: float, horizon: float):
        self.case, self.n, self.factor, self.horizon = case, n, substep_factor, horizon
        self.model = make_model(case, n, substep_factor)
        self.tension: list[float] = []
        self.angle: list[float] = []
        self.slack_segments: list[int] = []
        self.particles: list[int] = []
        self.weakest: list[float] = []  # slack case: the least tension along the line
        self.start = time.perf_counter()

    def step(self, t: float) -> None:
        self.model.advance(t)
        out = self.model.outputs()
        self.tension.append(out.tension)
        self.angle.append(out.in_plane_angle)
        self.slack_segments.append(out.slack_segments)
        self.particles.append(out.n_particles)
        if self.case == "slack":  # springs cannot push: the line is slack where one is unloaded
            self.weakest.append(min(out.tension, *self.model.spring_tensions(), math.inf))

    def summary(self, t_now: float, complete: bool) -> dict:
        p = self.model.params
        tension, angle = np.asarray(self.tension), np.asarray(self.angle)
        per_window = round(WINDOW / SAMPLE)
        whole = tension.size // per_window
        out = {
            "case": self.case, "n_segments": self.n, "substep_factor": self.factor,
            "substep_s": _deployed_substep(p), "simulated_s": t_now, "horizon_s": self.horizon,
            "complete": complete, "wall_s": time.perf_counter() - self.start,
            "sample_s": SAMPLE, "window_s": WINDOW, "alpha": p.alpha,
            "exit_offset_1": p.exit_offset_1, "spring_stiffness": p.spring_stiffness,
            "segment_mass": p.segment_mass, "axial_stiffness": p.axial_stiffness,
            "chain_modes_hz": chain_frequencies(p), "machine": platform.machine(),
            "python": platform.python_version(),
        }
        if self.case == "slack":
            return out | self.slack_summary(tension, p.orbit_rate)
        if self.case == "ring":
            out["dominant_frequency_hz"] = spectral_peak(tension, SAMPLE)[0]
            out["tension_mean_n"] = float(tension.mean())
            out["spectrum_tension_n"] = tension.tolist()
            return out
        blocks = slice(0, whole * per_window)
        shaped = (whole, per_window)
        out["window_start_s"] = [WINDOW * i for i in range(whole)]
        out["window_tension_n"] = tension[blocks].reshape(shaped).mean(axis=1).tolist()
        out["window_angle_deg"] = np.degrees(angle[blocks].reshape(shaped).mean(axis=1)).tolist()
        # the same means from every 10th sample (0.5 s): how much the sampling itself moves them
        coarse = tension[blocks].reshape(whole, per_window)[:, 9::10]
        out["window_tension_0p5s_n"] = coarse.mean(axis=1).tolist()
        peak = int(np.argmax(angle))
        out["peak_angle_deg"] = float(np.degrees(angle[peak]))
        out["peak_angle_time_s"] = SAMPLE * (peak + 1)
        out["slack_samples"] = int(np.sum(tension < 0))
        out["max_slack_segments"] = int(max(self.slack_segments, default=0))
        i0, i1 = (round(t / SAMPLE) for t in SPECTRUM)
        if tension.size >= i1:
            out["spectrum_window_s"] = list(SPECTRUM)
            out["dominant_frequency_hz"] = spectral_peak(tension[i0:i1], SAMPLE)[0]
            out["tension_mean_spectrum_window_n"] = float(tension[i0:i1].mean())
            out["spectrum_tension_n"] = tension[i0:i1].tolist()  # for other spectral reads
        return out


    def slack_summary(self, tension: np.ndarray, omega: float) -> dict:
        """The first sample with T < 0, and the first time T's 10 s running mean is below
        zero: an insertion's ringing can reach zero long before the mean tension does."""
        times = SAMPLE * np.arange(1, tension.size + 1)
        inserted = times[1:][np.diff(self.particles) > 0]
        span = round(MEAN_SPAN / SAMPLE)
        running = np.convolve(tension, np.ones(span) / span, mode="valid")
        below = np.flatnonzero(running < 0)
        # the running mean over [t - 10 s, t] is attributed to its end time t
        first_mean = None if below.size == 0 else float(times[below[0] + span - 1])
        raw = np.flatnonzero(tension < 0)
        first_raw = None if raw.size == 0 else float(times[raw[0]])
        before = 0 if first_mean is None else int(np.sum(times[raw] < first_mean - MEAN_SPAN))
        # the whole line: slack for more than half of a 10 s window (unloaded springs too)
        line_slack = np.convolve(np.asarray(self.weakest) <= 0, np.ones(span) / span, "valid")
        over = np.flatnonzero(line_slack > 0.5)
        first_line = None if over.size == 0 else float(times[over[0] + span - 1])
        per_second = round(1.0 / SAMPLE)
        whole = tension.size // per_second

        def seconds(x) -> list[float]:
            return np.asarray(x)[:whole * per_second].reshape(whole, per_second).mean(
                axis=1).tolist()
        return {
            "first_slack_s": first_raw,
            "first_slack_omega_t": None if first_raw is None else first_raw * omega,
            "first_mean_slack_s": first_mean, "mean_span_s": MEAN_SPAN,
            "first_mean_slack_omega_t": None if first_mean is None else first_mean * omega,
            "slack_samples_before_mean_slack": before,
            "insertion_times_s": inserted.tolist(), "particles_at_end": self.model.n,
            "first_line_slack_s": first_line,
            "first_line_slack_omega_t": None if first_line is None else first_line * omega,
            "tension_1s_means_n": seconds(tension), "weakest_1s_means_n": seconds(self.weakest),
            "angle_1s_means_deg": np.degrees(seconds(self.angle)).tolist(),
        }


def run_case(case: str, n: int, substep_factor: float, horizon: float | None) -> dict:
    end = horizon or {"deploy": DEPLOY_END, "slack": SLACK_END, "ring": RING_END}[case]
    rec = Recorder(case, n, substep_factor, end)
    path = result_path(case, n, substep_factor)
    path.parent.mkdir(parents=True, exist_ok=True)
    steps = round(end / SAMPLE)
    per_save = round(SAVE_EVERY / SAMPLE)
    for i in range(1, steps + 1):
        t = i * SAMPLE
        rec.step(t)
        if i % per_save == 0:
            path.write_text(json.dumps(rec.summary(t, complete=False), indent=1))
            print(f"{case} n={n}: {t:.0f} s simulated, {time.perf_counter() - rec.start:.0f} s"
                  " wall", flush=True)
    summary = rec.summary(rec.model.time, complete=True)
    path.write_text(json.dumps(summary, indent=1))
    return summary


def run_spectrum(n: int) -> dict:
    """The deployment's tension spectrum in SPECTRUM, sampled at FINE_SAMPLE (Nyquist 50 Hz,
    above n = 30's highest mode): is the 20 Hz sampling's peak aliased?"""
    model = make_model("deploy", n, 1.0)
    start = time.perf_counter()
    for t in np.arange(10.0, SPECTRUM[0] + 1e-9, 10.0):
        model.advance(float(t))
    tension = []
    for t in SPECTRUM[0] + FINE_SAMPLE * np.arange(1, round(np.diff(SPECTRUM)[0] / FINE_SAMPLE)
                                                   + 1):
        model.advance(float(t))
        tension.append(model.outputs().tension)
    top_f, top_a = spectral_peak(tension, FINE_SAMPLE)
    band_f, band_a = spectral_peak(tension, FINE_SAMPLE, BAND)
    low_f, low_a = spectral_peak(tension, FINE_SAMPLE, (0.1, 10.0))
    out = {"case": "spectrum", "n_segments": n, "sample_s": FINE_SAMPLE,
           "spectrum_window_s": list(SPECTRUM), "wall_s": time.perf_counter() - start,
           "dominant_frequency_hz": top_f, "band_frequency_hz": band_f,
           "band_over_dominant": band_a / top_a, "below_10hz_frequency_hz": low_f,
           "below_10hz_over_dominant": low_a / top_a,
           "chain_modes_hz": chain_frequencies(model.params),
           "mode_peaks": mode_peaks(tension, FINE_SAMPLE, chain_frequencies(model.params)),
           "spectrum_tension_n": tension}
    path = RESULTS / f"tether_convergence_spectrum_n{n}.json"
    path.write_text(json.dumps(out, indent=1))
    return out


def mode_peaks(tension, dt: float, modes: list[float]) -> list[list[float]]:
    """[frequency, amplitude / the dominant's] of the highest peak within 5 % of each mode."""
    top = spectral_peak(tension, dt)[1]
    peaks = [spectral_peak(tension, dt, (0.95 * f, 1.05 * f)) for f in modes]
    return [[f, a / top] for f, a in peaks]


def spectrum_table() -> None:
    rows = [load("spectrum", n) for n in SEGMENTS]
    rows = [r for r in rows if r is not None]
    if not rows:
        return
    print(f"\nDeployment, tension in {SPECTRUM[0]:.0f}-{SPECTRUM[1]:.0f} s sampled every "
          f"{FINE_SAMPLE} s:\n")
    print("| n | dominant f [Hz] | highest below 10 Hz [Hz] (amplitude / dominant's) | "
          "near chain modes 1-4 [Hz] (amplitude / dominant's) |")
    print("|---:|---:|---:|---|")
    for r in rows:
        modes = ", ".join(f"{f:.4f} ({a:.2f})" for f, a in r.get("mode_peaks", []))
        print(f"| {r['n_segments']} | {r['dominant_frequency_hz']:.4f} | "
              f"{r['below_10hz_frequency_hz']:.4f} ({r['below_10hz_over_dominant']:.2f}) | "
              f"{modes or '–'} |")


def load(case: str, n: int, substep_factor: float = 1.0) -> dict | None:
    path = result_path(case, n, substep_factor)
    return json.loads(path.read_text()) if path.exists() else None


def window_differences(run: dict, ref: dict) -> dict:
    """|Differences| of the 200 s window means from the reference, over the windows both
    have (and over the fully deployed ones, t >= 16 000 s)."""
    count = min(len(run["window_tension_n"]), len(ref["window_tension_n"]))
    starts = np.asarray(ref["window_start_s"][:count])
    dt = np.abs(np.subtract(run["window_tension_n"][:count], ref["window_tension_n"][:count]))
    da = np.abs(np.subtract(run["window_angle_deg"][:count], ref["window_angle_deg"][:count]))
    rel = dt / np.abs(ref["window_tension_n"][:count])
    late = starts >= 16000.0
    return {"windows": count, "tension_n": float(dt.max()), "tension_rel": float(rel.max()),
            "tension_rel_median": float(np.median(rel)), "angle_deg": float(da.max()),
            "angle_median_deg": float(np.median(da)),
            "tension_late_rel": float(rel[late].max()) if late.any() else math.nan,
            "angle_late_deg": float(da[late].max()) if late.any() else math.nan,
            "worst_tension_window_s": float(starts[int(np.argmax(rel))]),
            "worst_angle_window_s": float(starts[int(np.argmax(da))])}


def sampling_uncertainty(run: dict) -> np.ndarray:
    """Relative uncertainty of each 20 Hz window mean of tension from the sampling alone:
    a third (1/sqrt 10) of its difference from the mean of every 10th sample."""
    fine, coarse = np.asarray(run["window_tension_n"]), np.asarray(run["window_tension_0p5s_n"])
    return np.abs(coarse - fine) / np.abs(fine) / math.sqrt(10.0)


def band_cell(run: dict) -> str:
    """The tension's highest peak in the 0.8-2 Hz band (the n = 4 chain's 1.36 Hz mode and
    the larger chains' second mode), against the dominant peak's amplitude."""
    if "spectrum_tension_n" not in run:
        return "–"
    band_f, band_a = spectral_peak(run["spectrum_tension_n"], SAMPLE, BAND)
    top = spectral_peak(run["spectrum_tension_n"], SAMPLE)[1]
    return f"{band_f:.4f} ({band_a / top:.2f})"


def slack_cell(run: dict, key: str) -> str:
    if run[f"{key}_s"] is None:
        return f"none in {run['simulated_s']:.0f} s"
    return f"{run[f'{key}_s']:.2f} ({run[f'{key}_omega_t']:.3f})"


def fmt(x, spec: str) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def table() -> None:
    deploy = {n: load("deploy", n) for n in SEGMENTS}
    if not any(deploy.values()):
        print("no results yet")
        return
    continuum = continuum_frequencies(TetherParameters(), 3)
    print("alpha = 0.7, the note's defaults, outputs every 0.05 s. Continuous tether (same EA "
          f"and mass per length): modes {', '.join(f'{f:.4f}' for f in continuum)} Hz.\n")
    print("| n | RK4 step [ms] | wall [s] | dominant f, 20 000-21 000 s [Hz] | peak in 0.8-2 Hz "
          "[Hz] (amplitude / dominant's) | chain modes 1-3 [Hz] | peak θ [deg] at [s] | "
          "samples T < 0 | most springs slack at once |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n in SEGMENTS:
        run = deploy[n]
        if run is None:
            continue
        modes = ", ".join(f"{f:.4f}" for f in run["chain_modes_hz"][:3])
        wall = f"{run['wall_s']:.0f}" + ("" if run["complete"] else
                                         f" ({run['simulated_s']:.0f} s simulated)")
        print(f"| {n} | {1e3 * run['substep_s']:.3f} | {wall} | "
              f"{fmt(run.get('dominant_frequency_hz'), '.4f')} | {band_cell(run)} | {modes} | "
              f"{run['peak_angle_deg']:.3f} at {run['peak_angle_time_s']:.0f} | "
              f"{run['slack_samples']} | {run['max_slack_segments']} |")
    for ref_n in (100, 30):
        ref = deploy[ref_n]
        if ref is None:
            continue
        print(f"\n200 s window means against n = {ref_n} (over its "
              f"{ref['simulated_s']:.0f} s):\n")
        print("| n | windows | max rel. \\|ΔT\\| (window start [s]) | median rel. \\|ΔT\\| | "
              "sampling uncertainty, median / max | max \\|Δθ\\| [deg] (window start [s]) | "
              "median \\|Δθ\\| [deg] | t ≥ 16 000 s: max rel. \\|ΔT\\|, max \\|Δθ\\| [deg] |")
        print("|---:|---:|---:|---:|---:|---:|---:|---:|")
        for n in SEGMENTS:
            run = deploy[n]
            if run is None or n >= ref_n:
                continue
            d = window_differences(run, ref)
            count = d["windows"]
            noise = np.maximum(sampling_uncertainty(run)[:count],
                               sampling_uncertainty(ref)[:count])
            print(f"| {n} | {count} | {100 * d['tension_rel']:.2f} % "
                  f"({d['worst_tension_window_s']:.0f}) | {100 * d['tension_rel_median']:.2f} % | "
                  f"{100 * np.median(noise):.3f} % / {100 * noise.max():.2f} % | "
                  f"{d['angle_deg']:.3f} ({d['worst_angle_window_s']:.0f}) | "
                  f"{d['angle_median_deg']:.4f} | {fmt(100 * d['tension_late_rel'], '.3f')} %, "
                  f"{fmt(d['angle_late_deg'], '.4f')} |")
    spectrum_table()
    ring_table()
    slack_table()
    print("\nSelected 200 s window means, tension [N] / in-plane angle [deg]:\n")
    picks = [0.0, 2000.0, 6000.0, 8000.0, 8200.0, 11000.0, 14000.0, 21400.0]
    print("| window start [s] | " + " | ".join(f"n = {n}" for n in SEGMENTS if deploy[n])
          + " |")
    print("|---:|" + "---:|" * sum(1 for n in SEGMENTS if deploy[n]))
    for start in picks:
        cells = []
        for n in SEGMENTS:
            run = deploy[n]
            if run is None:
                continue
            k = round(start / WINDOW)
            cells.append("–" if k >= len(run["window_tension_n"]) else
                         f"{run['window_tension_n'][k]:.5f} / {run['window_angle_deg'][k]:.3f}")
        print(f"| {start:.0f} | " + " | ".join(cells) + " |")
    step_table(deploy)


def ring_table() -> None:
    rows = [(n, load("ring", n)) for n in SEGMENTS]
    rows = [(n, r) for n, r in rows if r is not None]
    if not rows:
        return
    print("\nStationkeeping at 1 km, laid out at natural length, 1000 s of tension at 20 Hz:\n")
    print("| n | dominant f [Hz] | peak in 0.8-2 Hz [Hz] (amplitude / dominant's) | "
          "chain modes 1-2 [Hz] | mean T [N] |")
    print("|---:|---:|---:|---:|---:|")
    for n, run in rows:
        modes = ", ".join(f"{f:.4f}" for f in run["chain_modes_hz"][:2])
        print(f"| {n} | {run['dominant_frequency_hz']:.4f} | {band_cell(run)} | {modes} | "
              f"{run['tension_mean_n']:.5f} |")


def slack_table() -> None:
    print("\nalpha = 0.8, exit offset 1e-6 m, 6000 s (the massless-tether equation: slack at "
          "4644.9 s, Ωt = 4.525):\n")
    print("| n | insertions [s] | first T < 0 [s] (Ωt) | first 10 s mean T < 0 [s] (Ωt) | "
          "line slack > half of 10 s [s] (Ωt) | 10 s mean T to 4645 s [N] | θ at 4645 s [deg] |")
    print("|---:|---|---:|---:|---:|---:|---:|")
    for n in SEGMENTS:
        run = load("slack", n)
        if run is None or "first_line_slack_s" not in run:
            continue
        means = run["tension_1s_means_n"]
        at = f"{np.mean(means[4635:4645]):.2e}" if len(means) >= 4645 else "–"
        angle = f"{run['angle_1s_means_deg'][4644]:.3f}" if len(means) >= 4645 else "–"
        inserted = ", ".join(f"{t:.0f}" for t in run["insertion_times_s"]) or "none"
        print(f"| {n} | {inserted} | {slack_cell(run, 'first_slack')} | "
              f"{slack_cell(run, 'first_mean_slack')} | {slack_cell(run, 'first_line_slack')} | "
              f"{at} | {angle} |")


def step_table(deploy: dict) -> None:
    """The step's share: the same n at half the stable step, against the stable step."""
    rows = []
    for n in SEGMENTS:
        half = load("deploy", n, 0.5)
        if half is None or deploy[n] is None:
            continue
        d = window_differences(half, deploy[n])
        rows.append(f"| {n} | {d['tension_n']:.2e} ({100 * d['tension_rel']:.3f} %) | "
                    f"{100 * d['tension_rel_median']:.4f} % | {d['angle_deg']:.2e} | "
                    f"{fmt(half.get('dominant_frequency_hz'), '.4f')} |")
    if rows:
        print("\nHalf the stable step against the stable step (same n):\n")
        print("| n | max \\|ΔT\\| [N] (rel.) | median rel. \\|ΔT\\| | max \\|Δθ\\| [deg] | "
              "dominant f at half step [Hz] |")
        print("|---:|---:|---:|---:|---:|")
        print("\n".join(rows))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", choices=("deploy", "slack", "ring", "spectrum"))
    parser.add_argument("--n", type=int, choices=SEGMENTS)
    parser.add_argument("--substep-factor", type=float, default=1.0,
                        help="RK4 step as a fraction of the stable one (1: today's)")
    parser.add_argument("--horizon", type=float, help="simulated seconds (default: the case's)")
    parser.add_argument("--table", action="store_true", help="print the tables from the files")
    args = parser.parse_args()
    if args.table:
        table()
        return
    if args.case is None or args.n is None:
        parser.error("give --case and --n, or --table")
    if args.case == "spectrum":
        print(json.dumps({k: v for k, v in run_spectrum(args.n).items()
                          if k != "spectrum_tension_n"}))
        return
    summary = run_case(args.case, args.n, args.substep_factor, args.horizon)
    keys = ("first_slack_s", "first_slack_omega_t", "peak_angle_deg", "dominant_frequency_hz")
    print(json.dumps({k: summary[k] for k in ("n_segments", "wall_s", "substep_s", *keys)
                      if k in summary}))


if __name__ == "__main__":
    main()
