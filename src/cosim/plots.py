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
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
