"""What a study's table says, reduced for its picture and its tests: the slack boundary in
alpha per exit offset, the stability boundary in f_a / f_n per drive and damping, the
Monte Carlo percentiles against the requirement."""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

PERCENTILES = (50, 95, 99)


def ok_rows(rows: list[dict]) -> list[dict]:
    return [r for r in rows if r["status"] == "ok"]


def lowest_from_which_all(xs: list[float], flags: list[bool]) -> float:
    """The smallest x from which every larger x on the grid is flagged (inf if the largest
    is not): a boundary that one stray point below it does not move."""
    boundary = math.inf
    for x, flag in sorted(zip(xs, flags, strict=True), reverse=True):
        if not flag:
            break
        boundary = x
    return boundary


def slack_boundaries(rows: list[dict]) -> dict[float, float]:
    """Exit offset -> the lowest alpha from which the deployment goes slack within the
    exponential phase."""
    by_offset = defaultdict(list)
    for r in ok_rows(rows):
        by_offset[r["tether.exit_offset_1"]].append(r)
    return {offset: lowest_from_which_all([r["tether.alpha"] for r in group],
                                          [bool(r["slack_in_exponential_phase"])
                                           for r in group])
            for offset, group in sorted(by_offset.items())}


def stability_boundaries(rows: list[dict]) -> dict[tuple[str, float], float]:
    """(drive, boom damping) -> the lowest f_a / f_n from which the loop diverges."""
    groups = defaultdict(list)
    for r in ok_rows(rows):
        groups[(r["case"], r["boom.damping"])].append(r)
    return {key: lowest_from_which_all([r["ratio"] for r in group],
                                       [bool(r["diverged"]) for r in group])
            for key, group in sorted(groups.items())}


def percentiles(rows: list[dict], metric: str) -> dict[int, float]:
    values = np.array([r[metric] for r in ok_rows(rows)], float)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return {p: math.nan for p in PERCENTILES}
    return {p: float(np.percentile(values, p)) for p in PERCENTILES}


def report(kind: str, rows: list[dict], settings: dict) -> list[str]:
    """A few lines that say what the study found."""
    from cosim.studies import references

    lines = []
    if kind == "slack-boundary":
        from cosim.tether import TetherParameters

        params = TetherParameters()
        equation = references.massless_slack_boundary(params.orbit_rate,
                                                      params.initial_length, params.l1)
        for offset, boundary in slack_boundaries(rows).items():
            lines.append(f"exit offset {abs(offset):g} m: slack in the exponential phase from "
                         f"alpha = {boundary:g}" if math.isfinite(boundary) else
                         f"exit offset {abs(offset):g} m: no slack in the exponential phase "
                         "on this grid")
        lines.append(f"massless-tether equation: alpha = {equation:.4f}")
    elif kind == "stability-map":
        fine = np.round(np.linspace(0.01, 0.9, 891), 4)
        for (case, damping), boundary in stability_boundaries(rows).items():
            linear = references.stability_boundary(case, damping, fine)
            lines.append(f"{case:15} damping {damping:<6g} diverges from f_a/f_n = "
                         f"{boundary:g} (linear analysis: {linear:g})")
    elif kind == "monte-carlo":
        requirement = float(settings.get("requirement", 0.001))
        for metric in settings.get("metrics", []):
            p = percentiles(rows, metric)
            verdict = "meets" if p[99] <= requirement else "does NOT meet"
            lines.append(f"{metric}: p50 {p[50]:.3g}, p95 {p[95]:.3g}, p99 {p[99]:.3g} deg: "
                         f"{verdict} {requirement:g} deg at p99")
    return lines
