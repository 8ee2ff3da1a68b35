"""The picture that fits each study, drawn from its table (results.csv) and study.json."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from cosim.studies import references, summaries


def draw(kind: str, rows: list[dict], info: dict, settings: dict, out: Path) -> list[Path]:
    drawers = {"slack-boundary": slack_boundary, "stability-map": stability_map,
               "monte-carlo": monte_carlo}
    if kind not in drawers or not summaries.ok_rows(rows):
        return []
    return drawers[kind](rows, info, settings, Path(out))


def slack_boundary(rows, info, settings, out: Path) -> list[Path]:
    from cosim.tether import TetherParameters

    params = TetherParameters()
    omega = params.orbit_rate
    boundaries = summaries.slack_boundaries(rows)
    massless = references.massless_slack_boundary(omega, params.initial_length, params.l1)
    alphas = np.linspace(0.6, 0.9, 31)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 7.5), sharex=True)
    top.plot(alphas, [references.exponential_phase_end(a, omega, params.initial_length,
                                                       params.l1) for a in alphas],
             "k:", label="exponential phase ends (l = l1)")
    top.plot(alphas, [references.first_slack_time(a, omega, 12000.0) for a in alphas],
             "k-", lw=1, label="massless-tether equation: first slack")
    top.axvline(massless, color="k", lw=0.8, ls="--")
    top.annotate(f"equation: {massless:.3f}", (massless, top.get_ylim()[1]), rotation=90,
                 va="top", ha="right", fontsize=8)
    for (offset, boundary), color in zip(boundaries.items(), ("C0", "C3"), strict=False):
        group = sorted((r for r in summaries.ok_rows(rows)
                        if r["tether.exit_offset_1"] == offset), key=lambda r: r["tether.alpha"])
        label = f"exit offset {abs(offset):g} m"
        a = [r["tether.alpha"] for r in group]
        top.plot(a, [r["first_slack_time"] for r in group], "o", color=color, ms=4,
                 label=f"{label}: first slack (co-simulated)")
        bottom.plot(a, [r["peak_in_plane_angle"] for r in group], "o-", color=color, ms=3,
                    label=label)
        if math.isfinite(boundary):
            for axis in (top, bottom):
                axis.axvline(boundary, color=color, lw=1.2, alpha=0.7)
            bottom.annotate(f"slack from {boundary:.2f}", (boundary, 0.02), color=color,
                            xycoords=("data", "axes fraction"), rotation=90, fontsize=8,
                            ha="right")
    top.set_ylabel("time [s]")
    top.set_ylim(0, 12000)
    top.legend(fontsize=8, loc="upper right")
    top.set_title("Where the deployment goes slack (in the exponential phase)")
    bottom.axhline(45, color="k", lw=0.6, ls=":")
    bottom.set_ylabel("peak in-plane angle [deg]")
    bottom.set_xlabel("deployment rate law gain alpha [-]")
    bottom.legend(fontsize=8)
    fig.tight_layout()
    return [save(fig, out / "slack-boundary.png")]


def stability_map(rows, info, settings, out: Path) -> list[Path]:
    cases = sorted({r["case"] for r in rows})
    boundaries = summaries.stability_boundaries(rows)
    fig, axes = plt.subplots(1, len(cases), figsize=(6 * len(cases), 4.5), squeeze=False)
    fine = np.round(np.linspace(0.01, 0.9, 891), 4)
    for axis, case in zip(axes[0], cases, strict=True):
        group = [r for r in summaries.ok_rows(rows) if r["case"] == case]
        dampings = sorted({r["boom.damping"] for r in group})
        level = {z: i for i, z in enumerate(dampings)}
        ratio = np.array([r["ratio"] for r in group])
        y = np.array([level[r["boom.damping"]] for r in group])
        diverged = np.array([bool(r["diverged"]) for r in group])
        axis.scatter(ratio[~diverged], y[~diverged], c="C2", marker="o", s=30,
                     label="co-simulated: settles on Eq. (1)")
        axis.scatter(ratio[diverged], y[diverged], c="C3", marker="x", s=40,
                     label="co-simulated: diverged")
        linear = [references.stability_boundary(case, z, fine) for z in dampings]
        axis.plot(linear, range(len(dampings)), "k-", lw=2, label="linear analysis boundary")
        axis.plot([boundaries.get((case, z), math.nan) for z in dampings],
                  range(len(dampings)), "C3--", lw=1, label="co-simulated boundary")
        axis.set_yticks(range(len(dampings)), [f"{z:g}" for z in dampings])
        axis.set_xlabel("f_a / f_n [-]")
        axis.set_ylabel("boom damping ratio [-]")
        axis.set_title(case.replace("_", " "))
        axis.set_ylim(-0.5, len(dampings) - 0.5 + 0.8)  # room for the legend
        axis.legend(fontsize=7, loc="upper left", ncol=2)
    # the study says how it was coupled (stability-map: T_s / 16; -adaptive: step control)
    fig.suptitle(f"Pointing loop stability, {info.get('study', 'stability map')}: "
                 "co-simulated against the linear analysis")
    fig.tight_layout()
    return [save(fig, out / "stability-map.png")]


def monte_carlo(rows, info, settings, out: Path) -> list[Path]:
    requirement = float(settings.get("requirement", 0.001))
    metrics = settings.get("metrics", [])
    fig, axes = plt.subplots(1, len(metrics), figsize=(6 * len(metrics), 4), squeeze=False)
    for axis, metric in zip(axes[0], metrics, strict=True):
        values = np.array([r[metric] for r in summaries.ok_rows(rows)], float)
        values = values[np.isfinite(values)]
        top = max(requirement, values.max() if values.size else 0) * 1.1
        axis.hist(values, bins=np.linspace(0, top, 56), color="C0", alpha=0.8)
        summary = summaries.summarize(rows, metric, requirement)
        for v in summary.stated.values():
            axis.axvline(v, color="k", lw=0.8, ls=":")
        axis.axvline(requirement, color="C3", lw=2, label=f"requirement {requirement:g} deg")
        text = [f"n = {summary.n}, {summary.exceedances} above {requirement:g} deg",
                f"max {summary.maximum:.2e} deg",
                f"95 % confidence: at least {100 * summary.coverage_of_maximum:.1f} %",
                "of the population below the max"]
        text += [f"p{p}: {v:.2e} deg" for p, v in summary.stated.items()]
        axis.text(0.97, 0.95, "\n".join(text),
                  transform=axis.transAxes, ha="right", va="top", fontsize=9,
                  bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "0.7"})
        axis.set_xlim(0, top)
        axis.set_xlabel(f"{metric.replace('_', ' ')} [deg]")
        axis.set_ylabel("runs [count]")
        axis.legend(fontsize=8, loc="center right")
    stop = rows[0].get("stop_time", math.nan)
    fig.suptitle(f"{info.get('study', 'Monte Carlo')}: {len(summaries.ok_rows(rows))} runs "
                 f"of {stop:g} s, the worst pointing error after each insertion")
    fig.tight_layout()
    return [save(fig, out / "monte-carlo.png")]


def save(fig, path: Path) -> Path:
    from cosim.results import atomic_path

    try:
        with atomic_path(path) as temporary:
            fig.savefig(temporary, dpi=110, format=path.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
    return path
