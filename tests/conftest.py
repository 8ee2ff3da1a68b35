"""Shared fixtures: built FMUs and a recorded default deployment."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
FMU_DIR = ROOT / "build" / "fmus"


def fmu_path(name: str) -> Path:
    path = FMU_DIR / f"{name}.fmu"
    if not path.exists():
        pytest.fail(f"{path} is missing: run `make fmus` (make test does)")
    return path


def record(model, times, fields=("tension", "in_plane_angle", "length", "n_particles",
                                 "slack")) -> dict[str, np.ndarray]:
    """Advance `model` through `times`, recording output fields."""
    rows = {name: [] for name in fields}
    for t in times:
        model.advance(float(t))
        out = model.outputs()
        for name in fields:
            rows[name].append(getattr(out, name))
    return {"time": np.asarray(times, float)} | {k: np.asarray(v, float)
                                                 for k, v in rows.items()}


@pytest.fixture(scope="session")
def default_run():
    """The note's run (alpha = 0.7, defaults) through the core, sampled every 0.5 s."""
    from cosim.tether import TetherModel

    return record(TetherModel(), np.arange(0.5, 21600.01, 0.5))
