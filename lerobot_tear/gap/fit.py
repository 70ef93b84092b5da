"""Fitting a few bounded parameters when every evaluation is a batch.

`fit(evaluate, vector, start, log_rows=...)` minimises ½‖r(θ)‖², where `evaluate(Z)` returns the weighted residual
vectors of K candidate parameter vectors at once ([K, p] optimiser coordinates → [K, n]): a free-running replay
runs them as K environments of one batched twin, a teacher-forced one as K leading entries. So each stage is one
call, and values stay inside their bounds (a log-scaled parameter is fitted as its log,
`ParameterVector.to_optimizer`). `log_rows` [n] is the log row (the time) of each residual.

- **One parameter** (most effects): a grid across the bounds, then local grids that shrink around the best
  point and a parabola through its neighbours. The 95 % interval is the profile-likelihood one: the values
  whose cost stays within ½·q²·S/H of the best (q the 97.5 % Student-t quantile; S and H below), the crossing
  interpolated in √(cost − best), which is linear in the parameter near a minimum. It needs no derivative
  beyond the secant between the best point's evaluated neighbours, so it also holds for costs with steps (a
  delay that takes effect at the next physics step).
- **Several**: a grid along each parameter from the start, then Levenberg–Marquardt steps (finite-difference
  Jacobian of p + 1 points and three damped trial steps per iteration, each one batch); intervals from the
  sandwich covariance H⁻¹ S H⁻¹ with Student's t.

H = JᵀJ is the cost's Gauss–Newton curvature. S is the long-run variance of the score Σᵢ Jᵢ rᵢ: the score
contributions of every joint and channel at one log row are summed first (six servos read one bus voltage; their
residuals move together: Driscoll & Kraay 1998, Rev. Econ. Stat. 80:549), the row sums, in time order, are cut
into `BATCHES` contiguous batches, and S is the batches' spread, G/(G − 1)·Σ_g (B_g − B̄)(B_g − B̄)ᵀ — the batch-
means estimate of simulation output analysis (Schmeiser 1982, Oper. Res. 30:556), a non-overlapping version of
the block idea behind the moving-block bootstrap (Künsch 1989, Ann. Stat. 17:1217). Batches far longer than the
residuals' correlation are nearly independent, so the interval uses Student's t with G − 1 degrees of freedom
(Ibragimov & Müller 2010, J. Bus. Econ. Stat. 28:453), which keeps its coverage where a Newey–West estimate with
a plug-in bandwidth (tried first) fell short: 88.5 % against 92.5 % on the correlated test problem of
`tests/gap/test_fit.py`. With independent, equal-variance residuals S ≈ s²·H and the interval is the textbook
one; telemetry at 30 Hz is far from independent (a free-running position error lasts as long as the motion that
caused it), and counting its rows as independent samples made the intervals several times too narrow. The
sandwich also stays right when the weights (σ per joint and channel) are not the residuals' true scale.
n_eff = n·s²·tr(H⁻¹)/tr(H⁻¹SH⁻¹) reports what the residuals are worth in independent samples.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import stats

from lerobot_tear.servo.vector import ParameterVector

Evaluate = Callable[[np.ndarray], np.ndarray]
"""[K, p] optimiser coordinates → [K, n] weighted residuals (a row of NaN: that candidate failed, e.g. diverged)."""
LAMBDAS = (1e-3, 1e-1, 10.0)
"""Levenberg–Marquardt damping factors tried together in one batch."""
BOUND_MARGIN = 1e-6
"""Fraction of a bound's range kept clear, so finite differences never step outside."""
BATCHES = 12
"""Contiguous batches of log rows the score's variance is estimated from (fewer when there are under two rows per
batch); Ibragimov & Müller (2010) find 8–16 a good compromise between the batches' independence and the t's
degrees of freedom."""


@dataclass(frozen=True)
class Fit:
    values: np.ndarray
    """Fitted values in the parameters' own units."""
    intervals: np.ndarray
    """[p, 2] 95 % intervals in their own units (log-scaled ones are asymmetric)."""
    cost: float
    """½‖r‖² at the fitted values."""
    start_cost: float
    """½‖r‖² at the start values."""
    correlation: np.ndarray
    """[p, p] correlation of the estimates (|ρ| near 1: the data cannot tell the parameters apart)."""
    at_bound: tuple[bool, ...]
    n: int
    n_eff: float
    """What the residuals are worth in independent samples (module docstring)."""
    evaluations: int


class _Counter:
    def __init__(self, evaluate: Evaluate) -> None:
        self.evaluate, self.count = evaluate, 0

    def __call__(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.count += len(points)
        residuals = np.asarray(self.evaluate(np.asarray(points, dtype=float)), dtype=float)
        costs = 0.5 * np.sum(residuals**2, axis=1)
        return residuals, np.where(np.isfinite(costs), costs, np.inf)


def fit(evaluate: Evaluate, vector: ParameterVector, start: np.ndarray, *, log_rows: np.ndarray | None = None,
        grid: int = 7, iterations: int = 6, first_step: float | None = None, factors: tuple[float, ...] = ()) -> Fit:  # fmt: skip
    """Fit `vector`'s entries from `start` (their own units); see the module docstring. `log_rows` [n]: the log row
    of each residual (default: each its own row, in order); `grid` points per parameter across its bounds
    (0: none), and along each parameter `start` × each of `factors` (a nominal value refitted is off by a factor,
    not by a share of its bounds: a viscous friction three times BAM's 0.018 N·m·s/rad lies between the first two
    points, 0 and 0.33, of a four-point grid across 0 … 1), then `iterations` refinements; for one parameter, the
    first refinement's step is `first_step` of its range (default: the grid's spacing, 5 % without a grid)."""
    low, high = vector.optimizer_bounds()
    span = high - low
    low, high = low + BOUND_MARGIN * span, high - BOUND_MARGIN * span
    start = np.asarray(start, dtype=float)
    z = np.clip(vector.to_optimizer(start), low, high)
    run = _Counter(evaluate)
    scaled = [np.clip(vector.to_optimizer(start * f), low, high) for f in factors]
    if len(z) == 1:
        return _fit_one(run, vector, z, low, high, grid, iterations, first_step, log_rows, [float(p[0]) for p in scaled])
    return _fit_several(run, vector, z, low, high, grid, iterations, log_rows, scaled)


def _fit_one(run: _Counter, vector: ParameterVector, z0: np.ndarray, low, high, grid: int, iterations: int,
             first_step: float | None, log_rows: np.ndarray | None, scaled: list[float] = ()) -> Fit:  # fmt: skip
    points = [float(z0[0]), *scaled]
    if grid:
        points += np.linspace(low[0], high[0], grid).tolist()
    seen: dict[float, tuple[float, np.ndarray]] = {}

    def evaluate(values: list[float]) -> None:
        fresh = sorted({round(v, 12) for v in values if low[0] <= v <= high[0]} - seen.keys())
        if fresh:
            residuals, costs = run(np.array(fresh)[:, None])
            for v, c, r in zip(fresh, costs, residuals):
                seen[v] = (float(c), r)

    evaluate(points)
    start_cost = seen[round(points[0], 12)][0]
    if first_step is None:
        first_step = 1.0 / (grid - 1) if grid > 1 else 0.05
    width = first_step * (high[0] - low[0])
    for _ in range(iterations):
        best = min(seen, key=lambda v: seen[v][0])
        evaluate([best + f * width for f in (-1.0, -0.5, 0.5, 1.0)])
        best = min(seen, key=lambda v: seen[v][0])
        width /= 2.5
    ordered = sorted(seen)
    costs = np.array([seen[v][0] for v in ordered])
    k = int(np.argmin(costs))
    if iterations and 0 < k < len(ordered) - 1 and np.isfinite(costs[k - 1 : k + 2]).all():
        x, y = np.array(ordered[k - 1 : k + 2]), costs[k - 1 : k + 2]
        curvature = np.polyfit(x, y, 2)
        if curvature[0] > 0:
            evaluate([float(np.clip(-curvature[1] / (2 * curvature[0]), x[0], x[2]))])
            ordered = sorted(seen)
            costs = np.array([seen[v][0] for v in ordered])
            k = int(np.argmin(costs))
    best_z, best_cost = ordered[k], float(costs[k])
    r = seen[best_z][1]
    n = int(np.isfinite(r).sum())
    inference = Sandwich(_secant(ordered, seen, k), r, log_rows)
    # no curvature between the neighbours (a flat cost): the data do not identify it, its interval is the bounds
    curvature = float(inference.curvature[0, 0])
    rise = 0.5 * inference.quantile**2 * float(inference.covariance[0, 0]) * curvature
    threshold = best_cost + rise if curvature > 0 and np.isfinite(best_cost + rise) else np.inf
    interval_z = (_crossing(ordered, costs, k, threshold, -1, low[0]), _crossing(ordered, costs, k, threshold, +1, high[0]))
    values = vector.from_optimizer(np.array([best_z]))
    intervals = np.array([[vector.from_optimizer(np.array([interval_z[0]]))[0], vector.from_optimizer(np.array([interval_z[1]]))[0]]])
    at_bound = (bool(abs(best_z - low[0]) < 1e-3 * (high[0] - low[0]) or abs(best_z - high[0]) < 1e-3 * (high[0] - low[0])),)
    return Fit(values, intervals, best_cost, start_cost, np.ones((1, 1)), at_bound, n, inference.n_eff, run.count)


def _secant(ordered: list[float], seen: dict[float, tuple[float, np.ndarray]], k: int) -> np.ndarray:
    """[n, 1] slope of the residuals at the best point `k`, between the nearest evaluated points on either side
    whose residuals differ from its own (one-sided at an end): on a cost with steps (a delay acts from the next
    physics step) the nearest points can sit on the same step, and a finite secant across the step is the
    slope that matters. It costs no evaluation."""
    best = seen[ordered[k]][1]

    def nearest(direction: int) -> int:
        i = k + direction
        while 0 <= i < len(ordered) and np.array_equal(seen[ordered[i]][1], best, equal_nan=True):
            i += direction
        return i if 0 <= i < len(ordered) else k

    left, right = ordered[nearest(-1)], ordered[nearest(+1)]
    if left == right:
        return np.zeros((len(best), 1))
    return np.nan_to_num((seen[right][1] - seen[left][1]) / (right - left))[:, None]


def _crossing(ordered: list[float], costs: np.ndarray, k: int, threshold: float, direction: int, bound: float) -> float:
    """Where the profile cost, walked from the best point `k` in `direction`, first exceeds `threshold`,
    interpolated between evaluated points linearly in √(cost − best), exact for a parabola (linear in the cost
    itself puts the crossing at d²/D instead of d for a neighbour D away: far too near when the evaluated
    points are sparse); the bound if it never exceeds it."""
    rise = np.sqrt(np.maximum(costs - costs[k], 0.0))
    target = np.sqrt(max(threshold - costs[k], 0.0))
    i = k
    while 0 <= i + direction < len(ordered):
        j = i + direction
        if costs[j] > threshold:
            if not np.isfinite(costs[j]):
                return ordered[j]
            fraction = (target - rise[i]) / (rise[j] - rise[i]) if rise[j] != rise[i] else 0.0
            return ordered[i] + fraction * (ordered[j] - ordered[i])
        i = j
    return bound


def _fit_several(run: _Counter, vector: ParameterVector, z: np.ndarray, low, high, grid: int, iterations: int,
                 log_rows: np.ndarray | None, scaled: list[np.ndarray] = ()) -> Fit:  # fmt: skip
    p = len(z)
    span = high - low
    points = [z]
    for i in range(p):
        values = [s[i] for s in scaled] + (np.linspace(low[i], high[i], grid).tolist() if grid else [])
        for value in dict.fromkeys(float(v) for v in values if v != z[i]):
            point = z.copy()
            point[i] = value
            points.append(point)
    residuals, costs = run(np.array(points))
    start_cost = float(costs[0])
    best = int(np.argmin(costs))
    z, r, cost = np.array(points[best]), residuals[best], float(costs[best])
    jacobian = None
    for _ in range(iterations):
        base = _difference_points(z, span, high)
        rows, _ = run(base)
        if not np.isfinite(rows).all():
            break
        r = rows[0]
        jacobian = (rows[1:] - r).T / (base[1:] - z).diagonal()
        gradient, normal = jacobian.T @ r, jacobian.T @ jacobian
        trials = []
        for damping in LAMBDAS:
            try:
                step = -np.linalg.solve(normal + damping * np.diag(np.diag(normal) + 1e-12), gradient)
            except np.linalg.LinAlgError:
                continue
            trials.append(np.clip(z + step, low, high))
        if not trials:
            break
        trial_residuals, trial_costs = run(np.array(trials))
        k = int(np.argmin(trial_costs))
        if trial_costs[k] >= cost * (1 - 1e-6):
            break
        z, r, cost = trials[k], trial_residuals[k], float(trial_costs[k])
        jacobian = None
    if jacobian is None:
        base = _difference_points(z, span, high)
        rows, _ = run(base)
        finite = np.isfinite(rows).all()
        jacobian = (rows[1:] - rows[0]).T / (base[1:] - z).diagonal() if finite else np.zeros((len(r), p))
    n = int(np.isfinite(r).sum())
    inference = Sandwich(jacobian, r, log_rows)
    covariance = inference.covariance
    sd = np.sqrt(np.clip(np.diag(covariance), 0, None))
    t = inference.quantile
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = np.nan_to_num(covariance / np.outer(sd, sd))
    margin = BOUND_MARGIN * span
    bounds_z = np.stack([np.maximum(z - t * sd, low - margin), np.minimum(z + t * sd, high + margin)], axis=1)
    intervals = np.stack([vector.from_optimizer(bounds_z[:, 0]), vector.from_optimizer(bounds_z[:, 1])], axis=1)
    at_bound = tuple(bool(abs(z[i] - low[i]) < 1e-3 * span[i] or abs(z[i] - high[i]) < 1e-3 * span[i]) for i in range(p))
    return Fit(vector.from_optimizer(z), intervals, cost, start_cost, correlation, at_bound, n, inference.n_eff, run.count)


def _difference_points(z: np.ndarray, span: np.ndarray, high: np.ndarray) -> np.ndarray:
    """z and, per parameter, z stepped by 0.1 % of its range (backwards where that would leave the bounds)."""
    h = 1e-3 * span
    h = np.where(z + h > high, -h, h)
    return np.vstack([z, z + np.diag(h)])


class Sandwich:
    """The sandwich covariance H⁻¹ S H⁻¹ of a least-squares fit at its optimum (module docstring), in optimiser
    coordinates: `jacobian` [n, p] of the residuals `r` [n], `log_rows` [n] the log row of each (None: each its
    own, in order)."""

    def __init__(self, jacobian: np.ndarray, r: np.ndarray, log_rows: np.ndarray | None) -> None:
        r = np.asarray(r, dtype=float)
        ok = np.isfinite(r) & np.isfinite(jacobian).all(axis=1)
        jacobian, r = jacobian[ok], r[ok]
        rows = np.flatnonzero(ok) if log_rows is None else np.asarray(log_rows)[ok]
        n, p = jacobian.shape
        self.curvature = jacobian.T @ jacobian
        inverse = np.linalg.pinv(self.curvature)
        long_run, batches = score_long_run_covariance(jacobian * r[:, None], rows)
        self.covariance = inverse @ long_run @ inverse
        naive = float(r @ r) / max(1, n - p) * float(np.trace(inverse))
        robust = float(np.trace(self.covariance))
        self.n_eff = float(np.clip(n * naive / robust, 1.0, max(n, 1))) if robust > 0 else float(max(n, 1))
        self.quantile = float(stats.t.ppf(0.975, max(1, batches - 1)))


def score_long_run_covariance(scores: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, int]:
    """([p, p] variance of Σᵢ `scores`ᵢ ([n, p]) for samples at log `rows` [n], the number of batches G it rests
    on): the scores summed per row, the row sums in time order cut into G contiguous batches, G/(G − 1)·Σ_g
    (B_g − B̄)(B_g − B̄)ᵀ. Rows are counted as scored, so an evenly subsampled fit or the gap between two blocks
    does not matter."""
    p = scores.shape[1]
    _, position = np.unique(np.asarray(rows), return_inverse=True)
    count = int(position.max()) + 1 if len(position) else 0
    batches = min(BATCHES, count // 2)
    if batches < 2:
        return np.full((p, p), np.inf), 1
    series = np.zeros((count, p))
    np.add.at(series, position, scores)
    sums = np.array([batch.sum(axis=0) for batch in np.array_split(series, batches)])
    sums -= sums.mean(axis=0)
    return batches / (batches - 1) * (sums.T @ sums), batches


def effective_samples(residuals: np.ndarray) -> float:
    """n·(1 − ρ)/(1 + ρ) with ρ the lag-one autocorrelation of `residuals`, between 1 and n: the sample count a
    screen's BIC charges (a cheap ranking; the intervals use `Sandwich`)."""
    r = np.asarray(residuals, dtype=float)
    r = r[np.isfinite(r)]
    n = len(r)
    if n < 3:
        return float(max(n, 1))
    centred = r - r.mean()
    denominator = float(centred @ centred)
    rho = float(centred[1:] @ centred[:-1] / denominator) if denominator > 0 else 0.0
    rho = float(np.clip(rho, 0.0, 0.999))
    return float(np.clip(n * (1 - rho) / (1 + rho), 1.0, n))
