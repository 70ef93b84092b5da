"""The one-parameter fit on a stepped cost, as a free-running refit sees it (a backlash or a gain held by friction
changes the replay only when it crosses a physics step)."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_tear.gap.fit import fit
from lerobot_tear.servo.calibrated import build_servo_model
from lerobot_tear.servo.vector import ParameterVector

TRUTH_DEG = 1.5
STEP_DEG = 0.05


def stepped_residuals(z: np.ndarray) -> np.ndarray:
    """[K, 20] residuals whose cost is a staircase (0.05° steps) with its floor at 1.5°."""
    quantised = np.round(z[:, :1] / STEP_DEG) * STEP_DEG
    return np.repeat(quantised - TRUTH_DEG, 20, axis=1) + np.linspace(-0.01, 0.01, 20)


@pytest.fixture
def backlash_gap() -> ParameterVector:
    return ParameterVector.from_names(build_servo_model("sts3215_c001", "+backlash", None), ["backlash.gap_deg"])


def test_a_refit_from_a_coarse_grid_point_reaches_a_minimum_between_grid_points(backlash_gap):
    # the free-running screen's grid over 0..3° is 0, 1, 2, 3°: it hands the refit 1.0°
    fitted = fit(stepped_residuals, backlash_gap, np.array([1.0]), grid=0, iterations=4, first_step=1 / 3)
    assert fitted.values[0] == pytest.approx(TRUTH_DEG, abs=STEP_DEG)
    assert fitted.intervals[0, 0] <= fitted.values[0] <= fitted.intervals[0, 1]


def test_small_first_steps_stay_near_the_grid_point(backlash_gap):
    """Why the refit's first step spans the grid: 5 % steps from 1.0° never leave its neighbourhood."""
    fitted = fit(stepped_residuals, backlash_gap, np.array([1.0]), grid=0, iterations=2, first_step=0.05)
    assert fitted.values[0] < 1.2


VISCOUS_TRUTH = 0.06
"""N·m·s/rad: about three times the STS3215's nominal 0.018 (Rhoban/bam m1.json's 7.4 V value is 0.059)."""


def test_a_screen_of_a_nominal_value_tries_factors_of_it_not_only_a_grid_across_the_bounds():
    """A four-point grid across 0 … 1 N·m·s/rad has nothing between 0 and 0.33; the factors put 0.072 there."""
    vector = ParameterVector.from_names(build_servo_model("sts3215_c001", "", None), ["viscous_friction.b_nm_s_per_rad"])

    def smooth(z: np.ndarray) -> np.ndarray:
        return np.repeat((z[:, :1] - VISCOUS_TRUTH) / 0.01, 20, axis=1)

    nominal = np.array([0.018])
    assert fit(smooth, vector, nominal, grid=4, iterations=0).values[0] == pytest.approx(0.018)
    scaled = fit(smooth, vector, nominal, grid=4, iterations=0, factors=(0.25, 0.5, 2.0, 4.0))
    assert scaled.values[0] == pytest.approx(4 * 0.018)


# --- 95 % intervals on residuals correlated in time and across joints ------------------------------------------------
# A linear problem with a known slope whose noise, like telemetry's, is autocorrelated (AR(1), ρ = 0.9 at the row
# rate) and shared by the joints (six servos read one bus voltage): y[j, t] = θ·x[j, t] + e[j, t]. The truth is
# the slope the data were generated with, not a value the fit computed.

TRUE_SLOPE = 0.15
ROWS, JOINTS, RHO = 600, 6, 0.9
REPLICATIONS = 200


def _ar1(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """Unit-variance AR(1) series along the last axis."""
    shocks = rng.standard_normal(shape) * np.sqrt(1 - RHO**2)
    out = np.empty(shape)
    out[:, 0] = rng.standard_normal(shape[0])
    for t in range(1, shape[1]):
        out[:, t] = RHO * out[:, t - 1] + shocks[:, t]
    return out


def correlated_problem(seed: int, vector: ParameterVector):
    """(evaluate, rows): residuals joint by joint, each joint's series contiguous, as the analysis builds them."""
    rng = np.random.default_rng(seed)
    t = np.arange(ROWS)
    x = 1.0 + np.sin(2 * np.pi * t[None] / 200 + np.arange(JOINTS)[:, None])
    noise = 0.1 * _ar1(rng, (1, ROWS)) + 0.05 * _ar1(rng, (JOINTS, ROWS)) + 0.02 * rng.standard_normal((JOINTS, ROWS))
    y = (TRUE_SLOPE * x + noise).ravel()

    def evaluate(z: np.ndarray) -> np.ndarray:
        return vector.from_optimizer(z.T).T * x.ravel()[None] - y[None]

    return evaluate, np.tile(t, JOINTS)


@pytest.fixture
def source_resistance() -> ParameterVector:
    return ParameterVector.from_names(build_servo_model("sts3215_c001", "", None), ["supply_sag.r_ohm"])


def coverage(vector: ParameterVector, with_rows: bool) -> tuple[float, float]:
    """(share of the replications whose interval holds the truth, median half-width relative to the truth)."""
    hits, widths = 0, []
    for seed in range(REPLICATIONS):
        evaluate, rows = correlated_problem(seed, vector)
        low, high = fit(evaluate, vector, np.array([0.3]), log_rows=rows if with_rows else None).intervals[0]
        hits += low <= TRUE_SLOPE <= high
        widths.append((high - low) / 2 / TRUE_SLOPE)
    return hits / REPLICATIONS, float(np.median(widths))


def test_the_interval_holds_the_truth_about_95_percent_of_the_time_on_correlated_residuals(source_resistance):
    covered, half_width = coverage(source_resistance, with_rows=True)
    assert 0.90 <= covered <= 0.99  # 200 draws: 92.5 % (±3 % is two binomial standard errors around 95 %)
    assert half_width < 0.25  # and stays useful: ±15 % of the value on this noise


def test_residuals_of_one_row_are_summed_before_their_correlation_is_estimated(source_resistance):
    """Without the rows, the joints' shared noise counts six times: the intervals are about half as wide as they
    should be and hold the truth far less often (this is what made the workflow's intervals miss)."""
    covered, _ = coverage(source_resistance, with_rows=False)
    assert covered < 0.75


def test_the_interval_does_not_depend_on_how_densely_the_cost_was_sampled(source_resistance):
    """From the same best point, a coarse grid (its neighbours 0.15 Ω and 0.6 Ω away, the interval ±0.02 Ω) and a
    dense refinement give the same interval: the crossing is interpolated in √(cost rise), linear in the parameter
    on this quadratic cost (interpolated in the cost itself, it came out several times too narrow)."""
    evaluate, rows = correlated_problem(0, source_resistance)
    dense = fit(evaluate, source_resistance, np.array([0.3]), log_rows=rows)
    coarse = fit(evaluate, source_resistance, dense.values, log_rows=rows, grid=5, iterations=0)
    assert coarse.values[0] == dense.values[0]
    assert coarse.intervals[0] == pytest.approx(dense.intervals[0], rel=0.02)


def test_two_parameters_get_intervals_that_hold_the_truth_on_correlated_residuals():
    """The Levenberg–Marquardt path: y = a·x₁ + b·x₂ + e with the same correlated noise; each parameter's
    interval holds its truth about 95 % of the time (100 draws)."""
    vector = ParameterVector.from_names(build_servo_model("sts3215_c001", "+latency", None),
                                        ["supply_sag.r_ohm", "latency.delay_s"])  # fmt: skip
    truth = np.array([0.15, 0.06])
    t = np.arange(ROWS)
    x1 = 1.0 + np.sin(2 * np.pi * t[None] / 200 + np.arange(JOINTS)[:, None])
    x2 = np.cos(2 * np.pi * t[None] / 90 + 2 * np.arange(JOINTS)[:, None])
    hits = np.zeros(2)
    for seed in range(100):
        rng = np.random.default_rng(seed)
        noise = 0.1 * _ar1(rng, (1, ROWS)) + 0.05 * _ar1(rng, (JOINTS, ROWS))
        y = (truth[0] * x1 + truth[1] * x2 + noise).ravel()

        def evaluate(z: np.ndarray, y: np.ndarray = y) -> np.ndarray:
            values = np.array([vector.from_optimizer(point) for point in z])
            return values[:, :1] * x1.ravel()[None] + values[:, 1:] * x2.ravel()[None] - y[None]

        fitted = fit(evaluate, vector, np.array([0.3, 0.02]), log_rows=np.tile(t, JOINTS))
        hits += (fitted.intervals[:, 0] <= truth) & (truth <= fitted.intervals[:, 1])
    assert (hits / 100 >= 0.88).all(), hits  # 90 % and 96 %, each ±15 % of its value
