"""Success statistics of paired episodes: rates per evaluation seed, bootstrap intervals, paired gains.

- A cell (world, condition, method) holds episodes grouped by evaluation seed; its success rate is reported
  as the mean over seeds ± their standard deviation (the paper's Table I reports Δ ± σ "across evaluation
  seeds") with a percentile-bootstrap 95 % interval over its episodes.
- Δ over the base pairs episode k of a method with episode k of the base (same seed, same world); its
  interval resamples the paired differences.
- The mismatch study's interval resamples whole curve triples (the paper's "curve-bootstrap", §RQ4).

Bootstraps use a fixed generator seed, so a report is reproducible.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Final

import numpy as np

BOOTSTRAP_RESAMPLES: Final[int] = 2000
BOOTSTRAP_SEED: Final[int] = 0


def percentile_interval(samples: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    low, high = np.percentile(samples, [50 * (1 - level), 50 * (1 + level)])
    return float(low), float(high)


def bootstrap_mean_interval(
    values: Sequence[float], resamples: int = BOOTSTRAP_RESAMPLES
) -> tuple[float, float]:
    """Percentile-bootstrap 95 % interval of the mean of `values` (resampled with replacement)."""
    data = np.asarray(values, dtype=float)
    if data.size == 0:
        return (float("nan"), float("nan"))
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    means = data[rng.integers(0, data.size, (resamples, data.size))].mean(axis=1)
    return percentile_interval(means)


def seed_rates(successes: Mapping[int, Sequence[bool]]) -> dict[str, object]:
    """Mean ± std over evaluation seeds of the per-seed success rate [%], and a bootstrap 95 % interval over
    all episodes; `successes` maps each evaluation seed to its episodes' outcomes."""
    rates = [100.0 * float(np.mean(outcomes)) for outcomes in successes.values() if len(outcomes)]
    flat = [100.0 * float(s) for outcomes in successes.values() for s in outcomes]
    return {
        "success_pct": float(np.mean(rates)) if rates else float("nan"),
        "std_over_seeds_pct": float(np.std(rates, ddof=1)) if len(rates) > 1 else 0.0,
        "ci95_pct": list(bootstrap_mean_interval(flat)),
        "episodes": len(flat),
        "successes": round(sum(flat) / 100.0),
    }


def paired_gain(method: Sequence[bool], base: Sequence[bool]) -> dict[str, object]:
    """Δ = method − base [percentage points] over paired episodes, with a bootstrap 95 % interval."""
    if len(method) != len(base):
        raise ValueError(f"paired episodes must match one to one, got {len(method)} and {len(base)}")
    differences = 100.0 * (np.asarray(method, dtype=float) - np.asarray(base, dtype=float))
    return {
        "delta_pp": float(differences.mean()) if differences.size else float("nan"),
        "ci95_pp": list(bootstrap_mean_interval(differences)),
    }


def curve_bootstrap(per_curve: Sequence[float], resamples: int = BOOTSTRAP_RESAMPLES) -> dict[str, object]:
    """Mean over curve triples of a per-curve difference [pp] with a 95 % interval that resamples whole curve
    triples (the paper's curve-bootstrap), and on how many curves the difference is positive."""
    values = np.asarray(per_curve, dtype=float)
    return {
        "mean_pp": float(values.mean()) if values.size else float("nan"),
        "ci95_pp": list(bootstrap_mean_interval(values, resamples)),
        "positive_curves": int((values > 0).sum()),
        "curves": int(values.size),
    }
