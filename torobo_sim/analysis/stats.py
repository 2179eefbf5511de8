"""Across-model statistics of docs/method.md, section 7: Student-t confidence intervals of a mean
and of a paired difference. Each model is one replicate (time steps are not)."""

from __future__ import annotations

import numpy as np
from scipy import stats as _st

LEVEL = 0.95


def t_quantile(n: int, level: float = LEVEL) -> float:
    """Two-sided Student-t quantile for ``n`` replicates: t_{(1 + level)/2, n - 1}.

    For n = 4 and level 0.95: t_{0.975, 3} = 3.1824...
    """
    return float(_st.t.ppf(0.5 + level / 2.0, n - 1))


def mean_of_present(values):
    """The mean of the values that are not None, elementwise where they are vectors (a float, or
    a list); None when none is."""
    present = [v for v in values if v is not None]
    return np.mean(present, axis=0).tolist() if present else None


def mean_ci(values, level: float = LEVEL) -> dict:
    """Mean and Student-t confidence interval of replicate values (NaNs dropped):

        m = (1/n) sum_i v_i,   s = sqrt( sum_i (v_i - m)^2 / (n - 1) ),
        CI = m -/+ t_{(1 + level)/2, n - 1} * s / sqrt(n)

    With n < 2 the interval is undefined (None)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        return {"mean": None, "ci_low": None, "ci_high": None, "sd": None, "n": 0}
    m = float(v.mean())
    if n < 2:
        return {"mean": m, "ci_low": None, "ci_high": None, "sd": None, "n": n}
    sd = float(v.std(ddof=1))
    half = t_quantile(n, level) * sd / np.sqrt(n)
    return {"mean": m, "ci_low": m - half, "ci_high": m + half, "sd": sd, "n": n}


def paired_difference(a, b, level: float = LEVEL) -> dict:
    """Paired difference a - b per replicate (model), its mean and Student-t CI:

        d_i = a_i - b_i,   CI = mean(d) -/+ t_{(1 + level)/2, n - 1} * sd(d) / sqrt(n)

    Replicates where either value is missing (NaN) are dropped from the pair."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    d = a - b
    out = mean_ci(d, level)
    out["per_model"] = [float(x) if np.isfinite(x) else None for x in d]
    return out


def ci_excludes_zero(summary: dict) -> bool:
    """True when a CI exists and lies entirely above or entirely below zero."""
    lo, hi = summary.get("ci_low"), summary.get("ci_high")
    return lo is not None and hi is not None and (lo > 0 or hi < 0)
