"""What the studies are checked against: the massless-tether equation's slack boundary in
alpha and the linear analysis's stability boundary in f_a / f_n.

Massless tether (TETHER.md; theta positive leading), in the exponential phase
dl/dt = alpha Omega l:

    theta'' + 2 alpha Omega (theta' - Omega) + 3 Omega^2 sin theta cos theta = 0
    T / (m l) = (Omega - theta')^2 + Omega^2 (3 cos^2 theta - 1) - alpha^2 Omega^2

from theta = theta' = 0. The equation holds until l reaches l1, at t1 = ln(l1 / l0) /
(alpha Omega). The deployment goes slack in it when T reaches 0 before t1; the boundary is
the alpha at which the first zero of T is t1 itself (a root of t_slack(alpha) - t1(alpha)).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from cosim.adcs import analysis
from cosim.adcs.drives import DRIVES


def first_slack_time(alpha: float, omega: float, t_end: float) -> float:
    """The first zero of the massless tether's tension (NaN if none before t_end)."""
    def rhs(t, x):
        theta, rate = x
        return [rate, -2 * alpha * omega * (rate - omega)
                - 3 * omega**2 * math.sin(theta) * math.cos(theta)]

    def tension(t, x):
        theta, rate = x
        return ((omega - rate) ** 2 + omega**2 * (3 * math.cos(theta) ** 2 - 1)
                - (alpha * omega) ** 2)
    tension.terminal = True
    solution = solve_ivp(rhs, (0.0, t_end), [0.0, 0.0], rtol=1e-11, atol=1e-13,
                         events=tension)
    return float(solution.t_events[0][0]) if solution.t_events[0].size else math.nan


def exponential_phase_end(alpha: float, omega: float, l0: float, l1: float) -> float:
    return math.log(l1 / l0) / (alpha * omega)


def massless_slack_boundary(omega: float, l0: float = 1.0, l1: float = 250.0,
                            low: float = 0.6, high: float = 0.9) -> float:
    """The alpha above which the massless tether goes slack before the phase ends."""
    def margin(alpha: float) -> float:
        t1 = exponential_phase_end(alpha, omega, l0, l1)
        slack = first_slack_time(alpha, omega, t1 * 1.5)
        return (slack if not math.isnan(slack) else 1.5 * t1) - t1
    return float(brentq(margin, low, high, xtol=1e-6))


def stability_boundary(drive_key: str, damping: float, ratios: np.ndarray) -> float:
    """The smallest f_a / f_n on `ratios` at which the linear analysis calls the loop of
    this drive, with this boom damping and a noise-free sensor, unstable (inf if none)."""
    drive = DRIVES[drive_key]
    for ratio in ratios:
        f_a = float(ratio) * drive.boom_frequency
        loop = analysis.Loop(drive.boom(damping=damping), drive.apm(f_a), drive.ape(f_a),
                             drive.sensor(noise_std=0.0))
        if not loop.stable():
            return float(ratio)
    return math.inf
