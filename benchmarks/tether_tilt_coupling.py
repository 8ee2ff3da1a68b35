"""In-plane/out-of-plane coupling of the tether's libration at larger tilts (issue 18).

Stationkeeping at 1 km (the note's chain, n = 4, today's RK4), the core alone. For each
tilt A (5, 20, 40 deg) three runs: the in-plane swing alone (initial_in_plane_angle = A),
the out-of-plane swing alone (initial_out_of_plane_rate = 2 Omega A, the small-angle
amplitude A), and both together. 3.2 out-of-plane half-periods (pi / Omega each), the
angles sampled every 5 s. Prints the periods (from every zero crossing, against the
dumbbell's small-angle 2 pi / (sqrt 3 Omega) and pi / Omega) and the swings, writes
benchmarks/results/tether_tilt_coupling.json and the figure docs/tether-tilt-coupling.png.

    python benchmarks/tether_tilt_coupling.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from cosim.tether import Mode, TetherModel, TetherParameters

ROOT = Path(__file__).resolve().parents[1]
FIGURE = ROOT / "docs" / "tether-tilt-coupling.png"
TILTS = (5.0, 20.0, 40.0)  # deg
SAMPLE = 5.0  # s
OMEGA = TetherParameters().orbit_rate
IN_PLANE_PERIOD = 2 * math.pi / (math.sqrt(3) * OMEGA)  # 3724.0 s
OUT_OF_PLANE_PERIOD = math.pi / OMEGA  # 3225.1 s
CASES = ("in-plane alone", "out-of-plane alone", "both")


def run(tilt: float, case: str, span: float) -> dict:
    """The angles every SAMPLE s of one case at tilt (rad)."""
    params = TetherParameters(
        mode=Mode.STATIONKEEPING,
        initial_in_plane_angle=tilt if case != "out-of-plane alone" else 0.0,
        initial_out_of_plane_rate=2 * OMEGA * tilt if case != "in-plane alone" else 0.0)
    model = TetherModel(params)
    times = np.arange(SAMPLE, span + 1e-9, SAMPLE)
    angles = np.empty((times.size, 2))
    for i, t in enumerate(times):
        model.advance(float(t))
        out = model.outputs()
        angles[i] = out.in_plane_angle, out.out_of_plane_angle
    return {"times": times, "in_plane": angles[:, 0], "out_of_plane": angles[:, 1]}


def crossing_period(times: np.ndarray, x: np.ndarray) -> float:
    """The period from every zero crossing (interpolated; a line through crossing time
    against crossing number), nan with fewer than three crossings."""
    idx = np.where(np.sign(x[:-1]) != np.sign(x[1:]))[0]
    if idx.size < 3:
        return math.nan
    crossings = times[idx] + (times[1] - times[0]) * x[idx] / (x[idx] - x[idx + 1])
    return 2.0 * float(np.polyfit(np.arange(crossings.size), crossings, 1)[0])


def summary(r: dict) -> dict:
    def swing(x):
        return math.degrees(0.5 * (x.max() - x.min()))
    return {"in_plane_swing_deg": swing(r["in_plane"]),
            "out_of_plane_swing_deg": swing(r["out_of_plane"]),
            "in_plane_period_rel": crossing_period(r["times"], r["in_plane"]) / IN_PLANE_PERIOD - 1,
            "out_of_plane_period_rel": crossing_period(r["times"], r["out_of_plane"])
            / OUT_OF_PLANE_PERIOD - 1}


def plot(runs: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(TILTS), 2, figsize=(10, 2.6 * len(TILTS)), sharex=True)
    styles = {"in-plane alone": ("C0", "--"), "out-of-plane alone": ("C1", ":"),
              "both": ("k", "-")}
    for row, tilt in zip(axes, TILTS, strict=True):
        for case in CASES:
            r = runs[tilt][case]
            colour, line = styles[case]
            hours = r["times"] / 3600
            row[0].plot(hours, np.degrees(r["in_plane"]), color=colour, ls=line, lw=1,
                        label=case)
            row[1].plot(hours, np.degrees(r["out_of_plane"]), color=colour, ls=line, lw=1,
                        label=case)
        row[0].set_ylabel(f"A = {tilt:g} deg\nin-plane angle [deg]")
        row[1].set_ylabel("out-of-plane angle [deg]")
        for ax in row:
            ax.grid(True, alpha=0.3)
    axes[0][0].legend(fontsize=8, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("time [h]")
    fig.suptitle("Tether libration at 1 km: in-plane swing A, out-of-plane swing from "
                 "phi' = 2 Omega A, alone and together", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one out-of-plane half-period")
    args = parser.parse_args()
    span = (1.0 if args.quick else 3.2) * OUT_OF_PLANE_PERIOD
    start = time.perf_counter()
    runs = {tilt: {case: run(math.radians(tilt), case, span) for case in CASES}
            for tilt in TILTS}
    wall = time.perf_counter() - start
    table = {f"{tilt:g}": {case: summary(runs[tilt][case]) for case in CASES} for tilt in TILTS}
    out = ROOT / "benchmarks" / "results" / "tether_tilt_coupling.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"span_s": span, "sample_s": SAMPLE, "wall_s": wall,
                               "cases": table}, indent=2))
    print(f"stationkeeping at 1 km, {span:.0f} s, RK4 at today's step ({wall:.0f} s of "
          "computing)\n")
    print("| A [deg] | case | in-plane swing [deg] | out-of-plane swing [deg] | in-plane period "
          "/ 3724.0 s - 1 | out-of-plane period / 3225.1 s - 1 |")
    print("|---:|---|---:|---:|---:|---:|")
    for tilt, cases in table.items():
        for case, s in cases.items():
            print(f"| {tilt} | {case} | {s['in_plane_swing_deg']:.2f} | "
                  f"{s['out_of_plane_swing_deg']:.2f} | {s['in_plane_period_rel']:+.4f} | "
                  f"{s['out_of_plane_period_rel']:+.4f} |")
    if not args.quick:
        plot(runs, FIGURE)
        print(f"\nfigure: {FIGURE.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
