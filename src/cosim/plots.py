"""Pictures of results."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def deployment_figure(columns: dict[str, np.ndarray], path: Path, title: str) -> Path:
    """The note's Fig. 2: exit tension, in-plane angle and deployed length against time."""
    t = columns["time"] / 3600.0
    fig, axes = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    axes[0].plot(t, columns["tension"], lw=0.3, color="k")
    axes[0].set_ylabel("tether tension at exit [N]")
    axes[0].axhline(0.0, color="r", lw=0.6, ls=":")
    axes[1].plot(t, np.degrees(columns["in_plane_angle"]), color="C0")
    axes[1].set_ylabel("in-plane angle [deg]\n(positive leading)")
    axes[2].plot(t, columns["length"], color="C2")
    axes[2].set_ylabel("deployed length [m]")
    axes[2].set_xlabel("time [h]")
    if "n_particles" in columns:
        n = columns["n_particles"]
        for i in np.nonzero(np.diff(n) > 0)[0]:
            for ax in axes:
                ax.axvline(t[i + 1], color="0.6", lw=0.6, ls="--")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def eq1_figure(points: list[dict], path: Path) -> Path:
    """The fragment's Fig. 2: pointing error against control frequency for three attitude
    rates; lines Eq. (1), markers the simulated loop."""
    fig, ax = plt.subplots(figsize=(7, 5))
    f = np.logspace(np.log10(0.04), np.log10(2.5), 100)
    for i, rate in enumerate(sorted({p["rate_deg"] for p in points})):
        ax.loglog(f, rate / (2 * np.pi * f), color=f"C{i}", label=f"Eq. (1), {rate:g} deg/s")
        sim = [p for p in points if p["rate_deg"] == rate]
        ax.loglog([p["f_a"] for p in sim], [p["simulated_deg"] for p in sim], "o",
                  color=f"C{i}", mfc="none", ms=8, label=f"simulated loop, {rate:g} deg/s")
    ax.axhline(0.001, color="k", ls=":", lw=0.8)
    ax.text(0.045, 0.00105, "0.001 deg target", fontsize=8)
    ax.set_xlabel("antenna drive control frequency f_a [Hz]")
    ax.set_ylabel("pointing control error [deg]")
    ax.set_title("Pointing error for an attitude ramp (the fragment's Fig. 2)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def sweep_figure(sweeps: dict[str, list], limits: dict[str, float], path: Path) -> Path:
    """The 1/10 rule: peak pointing error under a ramp, and the linear analysis's spectral
    radius, against f_a / f_n for each drive."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 7), sharex=True)
    for i, (name, points) in enumerate(sweeps.items()):
        ratios = [p.ratio for p in points]
        top.semilogy(ratios, [p.peak_deg for p in points], "o-", color=f"C{i}", label=name)
        bottom.plot(ratios, [p.spectral_radius for p in points], "s-", color=f"C{i}",
                    label=f"{name} (linear analysis)")
        for ax in (top, bottom):
            ax.axvline(limits[name], color=f"C{i}", ls="--", lw=0.8)
    top.axhline(0.001, color="k", ls=":", lw=0.8)
    top.set_ylabel("peak pointing error under a\n0.001 deg/s ramp [deg]")
    bottom.axhline(1.0, color="k", lw=0.8)
    bottom.set_ylabel("closed-loop spectral radius\n(> 1: unstable)")
    bottom.set_xlabel("control frequency / boom eigenfrequency, f_a / f_n")
    for ax in (top, bottom):
        ax.axvline(0.1, color="0.5", ls=":", lw=1.0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    top.set_title("The 1/10 rule: where each drive loses stability (dashed)")
    fig.tight_layout()
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def time_histories(columns: dict[str, np.ndarray], path: Path, title: str) -> Path:
    """Every recorded variable against time, one panel each (angles in deg)."""
    names = [n for n in columns if n != "time"]
    fig, axes = plt.subplots(len(names), 1, figsize=(8, 1.6 * len(names) + 1), sharex=True,
                             squeeze=False)
    t = columns["time"]
    for ax, name in zip(axes[:, 0], names, strict=True):
        values = columns[name]
        ax.plot(t, values, lw=0.6)
        ax.set_ylabel(name, fontsize=7, rotation=0, ha="right")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def insertion_times(columns: dict[str, np.ndarray]) -> np.ndarray:
    for key in columns:
        if key.endswith("n_particles"):
            n = columns[key]
            return columns["time"][1:][np.diff(n) > 0]
    return np.array([])


def pointing_figures(columns: dict[str, np.ndarray], out: Path, name: str) -> list[Path]:
    """Pointing error per axis over the whole run, insertions marked, and a zoom around
    the first insertion."""
    errors = [k for k in columns if k.endswith("pointing_error")]
    if not errors:
        return []
    t = columns["time"]
    inserts = insertion_times(columns)
    paths = []
    fig, axes = plt.subplots(len(errors) + 1, 1, figsize=(9, 2.4 * (len(errors) + 1)),
                             sharex=True)
    for ax, key in zip(axes, errors, strict=False):
        ax.plot(t / 3600, np.degrees(columns[key]) * 1e3, lw=0.4)
        ax.set_ylabel(f"{key.split('.')[0]}\npointing error [mdeg]")
    tension = next((k for k in columns if k.endswith("tension")), None)
    if tension:
        axes[-1].plot(t / 3600, columns[tension], lw=0.3, color="k")
        axes[-1].set_ylabel("tether tension [N]")
    for ax in axes:
        for ti in inserts:
            ax.axvline(ti / 3600, color="r", lw=0.7, ls="--")
        ax.grid(alpha=0.3)
    axes[0].set_title(f"{name}: pointing error over the deployment (red: particle insertions)")
    axes[-1].set_xlabel("time [h]")
    fig.tight_layout()
    paths.append(_save(fig, out / f"{name}_pointing_error.png"))
    if len(inserts):
        t0 = inserts[0]
        window = (t > t0 - 20) & (t < t0 + 60)
        fig, axes = plt.subplots(len(errors) + 1, 1, figsize=(9, 2.4 * (len(errors) + 1)),
                                 sharex=True)
        for ax, key in zip(axes, errors, strict=False):
            ax.plot(t[window] - t0, np.degrees(columns[key][window]) * 1e3, lw=0.8)
            ax.set_ylabel(f"{key.split('.')[0]}\npointing error [mdeg]")
        if tension:
            axes[-1].plot(t[window] - t0, columns[tension][window], lw=0.8, color="k")
            axes[-1].set_ylabel("tether tension [N]")
        for ax in axes:
            ax.axvline(0.0, color="r", lw=0.7, ls="--")
            ax.grid(alpha=0.3)
        axes[0].set_title(f"{name}: around the first insertion (t = {t0:.1f} s)")
        axes[-1].set_xlabel("time from the insertion [s]")
        fig.tight_layout()
        paths.append(_save(fig, out / f"{name}_first_insertion.png"))
    return paths
