"""The fragment's design analysis, by simulation of the assembled FMUs and by the linear
analysis of the same equations: Eq. (1) and its Fig. 2, the 1/10 rule, the conclusion."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cosim.adcs import analysis
from cosim.adcs.drives import DRIVES, Drive
from cosim.scenarios import pointing

FIG2_RATES_DEG = (0.0005, 0.001, 0.002)
FIG2_FREQUENCIES = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0)
SWEEP_RATE_DEG = 0.001
TARGET_DEG = 0.001


def _run(drive: Drive, f_a: float | None, rate: float, duration: float, step: float,
         **options) -> dict[str, np.ndarray]:
    system = pointing.pointing_loop(drive, f_a, rate=rate, **options)
    return pointing.run_loop(system, step, duration, [("sensor", "pointing_error")])


def eq1_points(progress: Callable[[], None] = lambda: None) -> list[dict]:
    """Rigid boom, ideal sensor, the subreflector's APE and APM: the steady error."""
    drive = DRIVES["subreflector"]
    points = []
    for rate_deg in FIG2_RATES_DEG:
        for f_a in FIG2_FREQUENCIES:
            run = _run(drive, f_a, math.radians(rate_deg), 10.0 + 10.0 / f_a,
                       drive.sample_period, rigid=True, ideal_sensor=True)
            points.append({"rate_deg": rate_deg, "f_a": f_a,
                           "simulated_deg": math.degrees(run["sensor.pointing_error"][-1]),
                           "eq1_deg": rate_deg / (2 * math.pi * f_a)})
            progress()
    return points


@dataclass
class SweepPoint:
    drive: str
    ratio: float
    peak_deg: float  # peak |true pointing error| under the ramp, from rest
    eq1_deg: float
    spectral_radius: float  # of the linear analysis


def stability_sweep(drive: Drive, ratios, progress: Callable[[], None] = lambda: None,
                    sub: int = 8) -> list[SweepPoint]:
    """Flexible boom, lagged noise-free sensor, coupled at T_s / sub; the ramp from rest."""
    rate = math.radians(SWEEP_RATE_DEG)
    out = []
    for ratio in ratios:
        f_a = ratio * drive.boom_frequency
        run = _run(drive, f_a, rate, 60.0 / drive.boom_frequency + 6.0 / f_a,
                   drive.sample_period / sub, overrides={"sensor": {"noise_std": 0.0}})
        loop = analysis.Loop(drive.boom(), drive.apm(f_a), drive.ape(f_a),
                             drive.sensor(noise_std=0.0))
        out.append(SweepPoint(drive.name, float(ratio),
                              math.degrees(float(np.max(np.abs(run["sensor.pointing_error"])))),
                              SWEEP_RATE_DEG / (2 * math.pi * f_a), loop.spectral_radius()))
        progress()
    return out


def conclusion(drive: Drive) -> dict:
    """The drive at its own f_a = f_n / 10, flexible boom, the real sensor (lag, noise)."""
    rate = math.radians(SWEEP_RATE_DEG)
    duration = 20.0 + 12.0 / drive.control_frequency
    run = _run(drive, None, rate, duration, drive.sample_period / 4)
    error = np.degrees(run["sensor.pointing_error"][run["time"] > duration / 2])
    peak = float(np.max(np.abs(error)))
    return {"drive": drive.name, "f_n": drive.boom_frequency,
            "f_a": drive.control_frequency,
            "eq1_deg": SWEEP_RATE_DEG / (2 * math.pi * drive.control_frequency),
            "peak_deg": peak, "rms_deg": float(np.sqrt(np.mean(error**2))),
            "margin": TARGET_DEG / peak,
            "limit_ratio": analysis.stability_limit(drive, np.linspace(0.01, 0.9, 890))}
