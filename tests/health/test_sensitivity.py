"""The current-rise filter: what a heating hold teaches about how its current grows with temperature, and what a
change of load must not teach."""

import math

import numpy as np
import pytest

from lerobot_tear.health.forecaster import ThermalForecaster
from lerobot_tear.health.sensitivity import CurrentSensitivity
from lerobot_tear.telemetry.record import TelemetryRecord

from . import AMBIENT, C_CASE, IDLE_A, R25, R_CASE, SUPPLY_V, one_node_model

PRIOR_SD = 0.0025
JOINTS = ("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper")


def started(prior: float = 0.0012) -> CurrentSensitivity:
    filter_ = CurrentSensitivity(1)
    filter_.start(np.array([True]), np.array([35.0]), np.array([prior]), PRIOR_SD)
    return filter_


def test_a_heating_hold_teaches_the_rise_of_its_current_per_kelvin():
    rng = np.random.default_rng(0)
    filter_ = started()
    for winding in np.linspace(35.0, 65.0, 600):  # 20 minutes of 2 s intervals
        current = 0.7 * math.exp(0.004 * (winding - 35.0) + rng.normal(0.0, 0.1))  # 10 % scatter per interval
        filter_.update(2.0, np.array([True]), np.array([winding]), np.array([current]))
    assert filter_.per_k[0] == pytest.approx(0.004, abs=0.001)
    assert filter_.per_k_sd[0] < PRIOR_SD / 3


def test_a_change_of_load_at_one_temperature_is_not_read_as_a_temperature_effect():
    filter_ = started()
    for current in [0.4] * 50 + [0.8] * 50 + [0.5] * 50:  # the arm picks up a heavier object, then a lighter one
        filter_.update(2.0, np.array([True]), np.array([40.0]), np.array([current]))
    assert filter_.per_k[0] == pytest.approx(0.0012, abs=0.0002)  # still the prior
    assert math.exp(filter_.mean[0, 0] + filter_.per_k[0] * 5.0) == pytest.approx(0.5, rel=0.02)  # the new level


def test_an_idle_servo_teaches_nothing():
    filter_ = started()
    filter_.update(2.0, np.array([True]), np.array([50.0]), np.array([0.001]))
    assert filter_.per_k[0] == 0.0012 and filter_.per_k_sd[0] == PRIOR_SD


def test_the_forecast_expects_the_heat_of_a_current_that_rises_as_the_servo_heats():
    # The specification world's one-node servo, whose current rises 0.5 %/K: T' = (T_amb + R·P(T) − T)/(R·C),
    # integrated here at 0.1 s; the limit is crossed after 21 minutes.
    rise, duty, limit = 0.005, 0.3, 55.0
    current = lambda t_c: 0.5 * (1 + rise * (t_c - 35.0))
    temperature, records = 35.0, []
    for second in range(15 * 60 + 1):
        records.append(TelemetryRecord(
            timestamp=float(second), position=np.zeros(6), velocity=np.zeros(6), load=np.full(6, duty),
            current=np.full(6, duty * current(temperature)), voltage=np.full(6, SUPPLY_V),
            temperature=np.full(6, float(np.rint(temperature))), status=np.zeros(6, dtype=np.uint8),
        ))  # fmt: skip
        for _ in range(10):
            heat = current(temperature) ** 2 * R25 + SUPPLY_V * IDLE_A
            temperature += 0.1 * (AMBIENT + R_CASE * heat - temperature) / (R_CASE * C_CASE)
    crossing, later = float(second), temperature
    while later < limit:
        heat = current(later) ** 2 * R25 + SUPPLY_V * IDLE_A
        later += 0.1 * (AMBIENT + R_CASE * heat - later) / (R_CASE * C_CASE)
        crossing += 0.1
    forecaster = ThermalForecaster(one_node_model(), JOINTS, limit_c=limit, ambient_c=AMBIENT)
    result = [forecaster.update(record) for record in records][-1]
    assert result.current_per_k[1] == pytest.approx(rise, abs=0.002)
    assert result.timestamp + 60.0 * result.minutes_to_limit[1] == pytest.approx(crossing, rel=0.05)


def test_the_present_current_of_a_steady_hold_is_the_mean_of_many_scattered_readings():
    rng = np.random.default_rng(1)
    filter_ = started()
    for _ in range(150):  # 5 minutes of 2 s intervals at one temperature, 10 % scatter each
        filter_.update(2.0, np.array([True]), np.array([40.0]), np.array([0.7 * math.exp(rng.normal(0.0, 0.1))]))
    current, log_sd = filter_.present(np.array([40.0]))
    assert current[0] == pytest.approx(0.7, rel=0.03)
    assert log_sd[0] < 0.1 / 3  # far tighter than one interval's reading
    warmer, _ = filter_.present(np.array([50.0]))
    assert warmer[0] == pytest.approx(current[0] * math.exp(10 * filter_.per_k[0]))  # it rises as learnt


def test_an_idle_servo_or_one_not_read_since_a_gap_has_no_present_current():
    filter_ = started()
    filter_.update(2.0, np.array([True]), np.array([40.0]), np.array([0.7]))
    assert np.isfinite(filter_.present(np.array([40.0]))[0]).all()
    filter_.update(2.0, np.array([True]), np.array([40.0]), np.array([0.001]))  # the arm put its load down
    assert np.isnan(filter_.present(np.array([40.0]))[0]).all()
    filter_.update(2.0, np.array([True]), np.array([40.0]), np.array([0.7]))
    filter_.new_level(np.array([True]))  # a gap: the load is unknown
    assert np.isnan(filter_.present(np.array([40.0]))[0]).all()
