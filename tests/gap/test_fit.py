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
