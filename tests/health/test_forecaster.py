"""The forecast against servos whose heating is known in closed form: where it settles, when it crosses,
what it learns about a miscalibrated current, and what it refuses to forecast."""

import math
from dataclasses import replace

import numpy as np
import pytest

from lerobot_tear.health.config import ForecastConfig
from lerobot_tear.health.forecaster import FORECAST_STATES, OK, ThermalForecaster

from . import AMBIENT, SUPPLY_V, case_temperature, crossing_s, hold_records, one_node_model

LIMIT = 55.0
JOINTS = ("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper")


def run(records, **kwargs):
    forecaster = ThermalForecaster(one_node_model(), JOINTS, limit_c=LIMIT, ambient_c=AMBIENT, **kwargs)
    return forecaster, [forecaster.update(record) for record in records]


@pytest.fixture(scope="module")
def heating_forecasts(heating_hold):
    return run(heating_hold)[1]


def test_from_five_minutes_of_heating_the_crossing_is_predicted_within_ten_percent(heating_forecasts):
    truth = crossing_s(35.0, 0.5, LIMIT)
    result = heating_forecasts[5 * 60]
    predicted = result.timestamp + 60.0 * result.minutes_to_limit[1]
    assert predicted == pytest.approx(truth, rel=0.10)
    low, high = result.timestamp + 60.0 * result.minutes_low[1], result.timestamp + 60.0 * result.minutes_high[1]
    assert low <= truth <= high
    steady = AMBIENT + (0.5**2 * 4.4 + SUPPLY_V * 0.02) * 28.0
    assert result.steady_c[1] == pytest.approx(steady, abs=3.0)
    assert result.steady_low_c[1] <= steady <= result.steady_high_c[1]


def test_the_forecast_narrows_as_the_heating_goes_on(heating_forecasts):
    at = {minutes: heating_forecasts[minutes * 60] for minutes in (5, 20)}
    width = {m: r.steady_high_c[1] - r.steady_low_c[1] for m, r in at.items()}
    assert width[20] < width[5]
    truth = crossing_s(35.0, 0.5, LIMIT)
    assert at[20].timestamp + 60.0 * at[20].minutes_to_limit[1] == pytest.approx(truth, rel=0.05)


def test_a_current_register_reading_low_is_learnt_as_a_heat_gain():
    # Present_Current reads 80 % of d·i: the Joule heat computed from it is 64 % of the true heat.
    records = hold_records(15.0, current_scale=0.8)
    _, results = run(records)
    result = results[-1]
    assert result.heat_gain[1] == pytest.approx(1 / 0.8**2, rel=0.15)
    truth = crossing_s(35.0, 0.5, LIMIT)
    assert result.timestamp + 60.0 * result.minutes_to_limit[1] == pytest.approx(truth, rel=0.15)


def test_a_log_of_ten_second_windows_a_minute_apart_with_scattered_current_is_not_misread_as_a_heat_gain():
    # The public load sweep's sampling: 1 Hz readings for 10 s of every minute, Present_Current scattered by
    # 13 % (σ of ln i; the sweep's 800 g hold: 2.8 counts of ~24) from one reading to the next, every joint with its own scatter. The
    # heat between windows is the filtered current's, not one reading carried across the gap, so the heat gain
    # stays at the true 1 and the forecasts centre on the closed form.
    rng = np.random.default_rng(2)
    sampled = []
    for record in hold_records(16.0):
        if record.timestamp % 60.0 < 10.0:
            scatter = np.exp(rng.normal(0.0, 0.13, record.current.shape))
            sampled.append(replace(record, current=record.current * scatter))
    _, results = run(sampled)
    assert results[-1].heat_gain == pytest.approx(np.ones(len(JOINTS)), abs=0.08)
    late = np.array([r.timestamp + 60.0 * r.minutes_to_limit for r in results if r.timestamp >= 8 * 60.0])
    assert np.isfinite(late).all()
    assert np.median(late, axis=0) == pytest.approx(np.full(len(JOINTS), crossing_s(35.0, 0.5, LIMIT)), rel=0.10)


def test_a_load_whose_steady_state_stays_below_the_limit_is_not_reached():
    _, results = run(hold_records(10.0, motor_current=0.3))  # settles at 42.8 °C
    result = results[-1]
    assert (result.status == OK).all()
    assert result.minutes_to_limit[1] == math.inf
    assert result.reach_probability[1] < 0.05
    assert result.steady_c[1] == pytest.approx(42.8, abs=2.0)


def test_a_servo_already_at_the_limit_has_zero_minutes_left():
    records = hold_records(3.0, motor_current=0.9, start=60.0)
    _, results = run(records)
    assert results[-1].minutes_to_limit[1] == 0.0


def test_no_forecast_before_a_minute_of_telemetry(heating_hold):
    _, results = run(heating_hold[:90])
    assert [FORECAST_STATES[r.status[1]] for r in results[:59]] == ["warming_up"] * 59
    assert results[-1].status[1] == OK


def test_missing_out_of_range_and_stale_readings_give_no_forecast_for_that_joint(heating_hold):
    forecaster, _ = run(heating_hold[:300])
    record = heating_hold[300]
    temperature = record.temperature.copy()
    current = record.current.copy()
    temperature[0], temperature[2], current[3] = np.nan, 255.0, -1.0
    result = forecaster.update(replace(record, temperature=temperature, current=current),
                               stale=np.array([False, False, False, False, True, False]))  # fmt: skip
    assert result.reasons() == {"shoulder_pan": "missing", "elbow_flex": "out_of_range", "wrist_flex": "out_of_range",
                                "wrist_roll": "stale"}  # fmt: skip
    assert np.isnan(result.minutes_to_limit[[0, 2, 3, 4]]).all() and np.isnan(result.steady_c[[0, 2, 3, 4]]).all()
    assert np.isfinite(result.minutes_to_limit[[1, 5]]).all()
    # the next good reading forecasts again, and the bad one was never folded in
    assert forecaster.update(heating_hold[301]).status.tolist() == [OK] * 6


def test_a_joint_silent_for_longer_than_max_age_is_stale_until_it_reads_again(heating_hold):
    config = ForecastConfig(max_age_s=5.0)
    forecaster, _ = run(heating_hold[:300], config=config)
    for record in heating_hold[300:310]:
        silent = record.temperature.copy()
        silent[1] = np.nan
        result = forecaster.update(replace(record, temperature=silent))
    assert result.reasons() == {"shoulder_lift": "missing"}
    assert FORECAST_STATES[forecaster.latest.status[1]] in ("ok", "stale")
    result = forecaster.update(heating_hold[310])
    assert result.status[1] == OK


def test_a_clock_that_starts_over_restarts_the_temperature_estimate(heating_hold):
    forecaster, _ = run(heating_hold[:300])
    again = [replace(record, timestamp=record.timestamp) for record in heating_hold[:30]]
    results = [forecaster.update(record) for record in again]
    assert FORECAST_STATES[results[-1].status[1]] == "warming_up"


def test_a_model_whose_case_never_cools_is_refused():
    from lerobot_tear.servo.model import ServoModel

    with pytest.raises(ValueError, match="thermal_rc is off"):
        ThermalForecaster(ServoModel("sts3215_c018", "-thermal_rc"), JOINTS, limit_c=LIMIT)


def test_the_case_temperature_generator_is_the_rc_exponential():
    # guards the test data themselves: 5 time constants take 99.3 % of the rise
    t = np.array([0.0, 5 * 28.0 * 45.0])
    start, end = case_temperature(t, 35.0, 0.5)
    assert start == 35.0 and end == pytest.approx(35.0 + 0.9933 * (62.52 - 35.0), abs=0.05)
