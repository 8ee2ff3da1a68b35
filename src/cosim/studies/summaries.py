"""What a study's table says, reduced for its picture and its tests: the slack boundary in
alpha per exit offset, the stability boundary in f_a / f_n per drive and damping, the
Monte Carlo's distribution-free statement against the requirement.

Every summary states n and the failed runs. The Monte Carlo states, per metric, the number
of runs, the exceedances of the requirement (failures of it), the maximum and what n runs
support: with n runs all below X, at 95 % confidence at least 0.05^(1/n) of the population
is below X (n = 64: 95.4 %); with k exceedances, the Clopper-Pearson bound. A percentile is
stated only where n supports it (p^n <= 0.05: p95 from 59 runs, p99 from 299): the largest
of n bounds only about the 1 - 3/n quantile at 95 % confidence.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field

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


CONFIDENCE = 0.95


def coverage_bound(n: int, exceedances: int = 0, confidence: float = CONFIDENCE) -> float:
    """The fraction of the population below the limit at `confidence`, distribution-free,
    from n runs of which `exceedances` were above it: the one-sided Clopper-Pearson lower
    bound, (1 - confidence)^(1/n) when none exceeds."""
    if n <= 0 or exceedances >= n:
        return 0.0
    if exceedances == 0:
        return (1 - confidence) ** (1 / n)
    from scipy.stats import beta

    return float(beta.ppf(1 - confidence, n - exceedances, exceedances + 1))


def supported_percentiles(n: int, confidence: float = CONFIDENCE) -> tuple[int, ...]:
    """The percentiles n runs support: p^n <= 1 - confidence, so that some run is likely
    above the p quantile (p95 needs 59 runs, p99 needs 299)."""
    return tuple(p for p in PERCENTILES if n > 0 and (p / 100) ** n <= 1 - confidence)


def finite_values(rows: list[dict], metric: str) -> np.ndarray:
    values = np.array([r[metric] for r in ok_rows(rows)], float)
    return values[np.isfinite(values)]


def percentiles(rows: list[dict], metric: str) -> dict[int, float]:
    """The percentiles the number of runs supports (none of p99 from fewer than 299)."""
    values = finite_values(rows, metric)
    return {p: float(np.percentile(values, p)) for p in supported_percentiles(values.size)}


@dataclass
class Summary:
    metric: str
    n: int  # runs with a value of the metric
    failed_runs: int  # runs without one (model-failed, lost, metric-failed)
    exceedances: int  # runs above the requirement
    maximum: float
    limit: float
    coverage: float  # at 95 % confidence, at least this fraction is below the limit
    coverage_of_maximum: float  # ... and below the largest value seen
    stated: dict[int, float] = field(default_factory=dict)  # the supported percentiles

    def line(self) -> str:
        failed = (f"{self.failed_runs} run{'s' if self.failed_runs != 1 else ''} failed")
        head = (f"{self.metric}: n = {self.n} ({failed}), {self.exceedances} exceed "
                f"{self.limit:g}, max {self.maximum:.3g}")
        if self.n == 0:
            return head + ": no runs to state anything from"
        supported = percentiles_text(self)
        if self.exceedances == 0:
            verdict = (f"all {self.n} below {self.maximum:.3g}: at 95 % confidence at least "
                       f"{100 * self.coverage_of_maximum:.1f} % of the population is below "
                       f"it, so meets {self.limit:g} for at least that fraction")
        else:
            verdict = (f"does NOT meet {self.limit:g} in {self.exceedances} of {self.n} runs:"
                       f" at 95 % confidence at least {100 * self.coverage:.1f} % of the "
                       "population is below it")
        return f"{head}; {verdict}; {supported}"


def percentiles_text(summary: Summary) -> str:
    supported = supported_percentiles(summary.n)
    bound = f"{n_runs_supports(summary.n)}"
    if not supported:
        return f"{summary.n} runs support no percentile above the {bound} quantile"
    missing = [p for p in PERCENTILES if p not in supported]
    text = ", ".join(f"p{p} {v:.3g}" for p, v in summary.stated.items())
    if missing:
        text += (f" (a {missing[0]}th percentile needs {runs_needed(missing[0])} runs; "
                 f"{summary.n} support the {bound} quantile)")
    return text


def n_runs_supports(n: int) -> str:
    return f"{100 * coverage_bound(n):.1f} %"


def runs_needed(percentile: int, confidence: float = CONFIDENCE) -> int:
    return math.ceil(math.log(1 - confidence) / math.log(percentile / 100))


def summarize(rows: list[dict], metric: str, limit: float) -> Summary:
    values = finite_values(rows, metric)
    n = int(values.size)
    exceed = int(np.sum(values > limit))
    summary = Summary(metric, n, len(rows) - n, exceed,
                      float(values.max()) if n else math.nan, limit,
                      coverage_bound(n, exceed), coverage_bound(n, 0), percentiles(rows, metric))
    return summary


def failure_line(rows: list[dict]) -> str:
    counts = defaultdict(int)
    for r in rows:
        counts[r["status"]] += 1
    classes = ", ".join(f"{k} {counts[k]}" for k in ("model-failed", "lost", "metric-failed"))
    return f"n = {len(rows)} runs: {counts['ok']} ok, {len(rows) - counts['ok']} failed ({classes})"


def report(kind: str, rows: list[dict], settings: dict) -> list[str]:
    """A few lines that say what the study found."""
    from cosim.studies import references

    lines = [failure_line(rows)]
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
            lines.append(summarize(rows, metric, requirement).line())
    return lines
