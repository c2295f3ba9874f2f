"""How many training runs a comparison needs: power from an estimate's own variance parts.

An `Estimate` keeps its variance in parts: per stratum of runs (n_k runs, variance V_k) and the
configurations' part V_c. With n runs per algorithm instead, a stratum's part becomes V_k * n_k / n (a mean
over runs) while V_c stays (the configurations do not change), and Satterthwaite's degrees of freedom follow.
The runs needed are the smallest n at which

- *difference*: the one-sided test at (1 - CONFIDENCE) / 2 that decides "holds" reaches POWER when the true
  difference is the margin (noncentral t);
- *equivalence*: the two one-sided tests at (1 - EQUIVALENCE_CONFIDENCE) / 2 each reach POWER when the true
  difference is zero (the shifted-t approximation 2 F_t(margin / se - t_crit) - 1).

Both are planning numbers: they take the variance parts as estimated, which at 3 runs are themselves uncertain.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from results.statistics import CONFIDENCE, EQUIVALENCE_CONFIDENCE, Estimate

POWER = 0.8
MAX_RUNS = 10_000  # beyond this a comparison is reported as needing more


def _se_df(estimate: Estimate, runs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Standard error and degrees of freedom at `runs` runs per algorithm (vectorised over `runs`)."""
    parts = [(v * n / runs, runs - 1.0) for n, v in estimate.parts if n > 1]
    blocks, v_configs = estimate.configs
    if blocks > 1:
        parts.append((np.full(runs.shape, v_configs), np.full(runs.shape, blocks - 1.0)))
    variance = sum(v for v, _ in parts)
    with np.errstate(invalid="ignore", divide="ignore"):
        df = variance**2 / sum(np.where(v > 0, v**2 / d, 0.0) for v, d in parts)
    return np.sqrt(variance), np.asarray(df)


def runs_needed(estimate: Estimate, margin: float, kind: str) -> float:
    """Runs per algorithm for POWER (module docstring); NaN without an interval or a margin, inf beyond
    MAX_RUNS or when the configurations' part alone is too large."""
    if kind not in ("difference", "equivalence"):
        raise ValueError(f"unknown power kind {kind!r}")
    if not estimate.has_interval or not np.isfinite(margin) or margin <= 0 or not estimate.parts:
        return float("nan")

    def power(runs: np.ndarray) -> np.ndarray:
        se, df = _se_df(estimate, runs)
        with np.errstate(invalid="ignore", divide="ignore"):
            if kind == "difference":
                found = stats.nct.sf(stats.t.ppf((1 + CONFIDENCE) / 2, df), df, margin / se)
            else:
                found = 2 * stats.t.cdf(margin / se - stats.t.ppf((1 + EQUIVALENCE_CONFIDENCE) / 2, df), df) - 1
        return np.where(se == 0, 1.0, found)

    # power rises with the runs: find the first coarse step that reaches POWER, then the exact count below it
    coarse = np.unique(np.geomspace(2, MAX_RUNS, 60).round())
    enough = np.flatnonzero(power(coarse) >= POWER)
    if not len(enough):
        return float("inf")
    start = coarse[enough[0] - 1] + 1 if enough[0] > 0 else 2.0
    fine = np.arange(start, coarse[enough[0]] + 1)
    return float(fine[np.flatnonzero(power(fine) >= POWER)[0]])


def per_run_variance(estimate: Estimate) -> float:
    """The runs' variance part scaled to one run per algorithm (sum of V_k * n_k): the between-run variance."""
    return float(sum(v * n for n, v in estimate.parts))
