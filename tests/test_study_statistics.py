"""Statistics as the data supports (issue 16, item 3): n, failures (exceedances of the
requirement), the maximum, and the distribution-free statement that with n runs all below
X, at 95 % confidence at least 0.05^(1/n) of the population is below X. No p99 from fewer
than ~300 runs."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from cosim.studies import summaries


def rows_of(values, status="ok"):
    return [{"status": status, "m": float(v)} for v in values]


@pytest.mark.parametrize("n", [8, 64, 300])
def test_the_confidence_statement_is_the_binomial_one(n):
    c = summaries.coverage_bound(n)
    # with a fraction c below X, all n below X has probability c^n: 5 % at the bound
    assert stats.binom.pmf(n, n, c) == pytest.approx(0.05, rel=1e-9)
    assert c == pytest.approx(0.05 ** (1 / n), rel=1e-12)
    for k in (1, 3):  # k exceedances: P(at most k exceed | fraction c below) = 5 %
        ck = summaries.coverage_bound(n, k)
        assert stats.binom.cdf(k, n, 1 - ck) == pytest.approx(0.05, rel=1e-6)
        assert ck < c


def test_n_64_gives_95_4_percent_and_no_p99():
    values = np.linspace(1e-4, 5e-4, 64)
    settings = {"requirement": 0.001, "metrics": ["m"]}
    lines = summaries.report("monte-carlo", rows_of(values) + rows_of([0], "lost"), settings)
    text = "\n".join(lines)
    assert "n = 64" in text and "95.4 %" in text and "p99" not in text, text
    assert "1 run failed" in text and "0 exceed" in text
    assert "max 0.0005" in text
    assert summaries.supported_percentiles(64) == (50, 95)
    assert 99 not in summaries.percentiles(rows_of(values), "m")
    big = summaries.percentiles(rows_of(np.linspace(0, 1, 300)), "m")
    assert 99 in big


def test_exceedances_are_failures_of_the_requirement():
    values = [1e-4] * 60 + [2e-3] * 4
    summary = summaries.summarize(rows_of(values), "m", 0.001)
    assert summary.n == 64 and summary.exceedances == 4 and summary.maximum == 2e-3
    line = "\n".join(summaries.report("monte-carlo", rows_of(values),
                                      {"requirement": 0.001, "metrics": ["m"]}))
    assert "4 exceed" in line and "does NOT meet" in line
