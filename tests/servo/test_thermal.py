"""The thermal network, against closed-form RC solutions: the physics step's Euler, the exact discretisation replay
uses, the steady state and the time to a limit the forecast uses (one implementation, three integrators)."""

import math

import numpy as np
import pytest
import scipy.optimize

from lerobot_tear.servo.model import ServoModel
from lerobot_tear.servo.thermal import Heat, ThermalNetwork, forecast, held_torque_current_per_k

CASE_ONLY = ThermalNetwork().with_case(45.0, 28.0)  # thermal_coupling off: the winding is lumped into the case
TWO_NODE = CASE_ONLY.with_winding(3.0, 5.0)


def lumped_case(t: float, start: float, heat_w: float, ambient: float = 25.0) -> float:
    """T(t) = T_amb + P·R + (T0 − T_amb − P·R)·e^(−t/RC) for one RC node."""
    return ambient + heat_w * 28.0 + (start - ambient - heat_w * 28.0) * math.exp(-t / (28.0 * 45.0))


def test_exact_discretisation_of_one_node_follows_the_rc_exponential():
    steps, dt = 400, 10.0
    inputs = np.zeros((steps, 1, 3))
    inputs[:, 0] = [1.0, 0.5, 25.0]  # 1 W in the winding, 0.5 W of electronics, 25 °C room
    states = CASE_ONLY.simulate(np.array([[30.0, 30.0]]), inputs, dt)
    expected = [lumped_case(k * dt, 30.0, 1.5) for k in range(steps)]
    np.testing.assert_allclose(states[:, 0, 1], expected, rtol=1e-10)
    np.testing.assert_allclose(states[:, 0, 0], states[:, 0, 1], rtol=1e-12)  # lumped: winding = case


def test_the_physics_steps_euler_agrees_with_the_exact_filter_on_two_nodes():
    heat = Heat(np.array([2.0]), np.array([0.2]))
    winding, case = np.array([25.0]), np.array([25.0])
    for _ in range(60_000):  # 10 minutes at the 10 ms thermal interval
        winding, case = TWO_NODE.euler_step(winding, case, heat, 25.0, 0.01)
    inputs = np.tile([2.0, 0.2, 25.0], (601, 1, 1)).reshape(601, 1, 3)
    exact = TWO_NODE.simulate(np.array([[25.0, 25.0]]), inputs, 1.0)[-1, 0]
    assert (winding[0], case[0]) == pytest.approx(tuple(exact), abs=2e-3)


def test_steady_state_is_ambient_plus_heat_times_resistances():
    heat = Heat(np.array([1.0]), np.array([0.25]))
    winding, case = TWO_NODE.steady_state(heat, 24.4)
    assert case[0] == pytest.approx(24.4 + 1.25 * 28.0)
    assert winding[0] == pytest.approx(case[0] + 1.0 * 5.0)


def test_copper_feedback_in_the_steady_state_solves_the_linear_heat_balance():
    # P_w = p + g·T_w with T_w = T_amb + (P_w + P_c)·R_ca + P_w·R_wc: solved by hand for P_w.
    p, g, pc, amb = 0.8, 0.004, 0.1, 25.0
    p_w = (p + g * (amb + pc * 28.0)) / (1 - g * (5.0 + 28.0))
    winding, case = TWO_NODE.steady_state(Heat(np.array([p]), np.array([pc])), amb, g)
    assert winding[0] == pytest.approx(amb + (p_w + pc) * 28.0 + p_w * 5.0)


def test_time_to_a_limit_on_one_node_is_the_logarithm_of_the_remaining_rise():
    start, heat_w, limit = 33.0, 1.5, 60.0
    seconds = CASE_ONLY.time_to_case_temperature(np.array([start]), np.array([start]), Heat(np.array([heat_w]), np.array([0.0])), 25.0, limit)
    tau, rise = 28.0 * 45.0, 25.0 + heat_w * 28.0 - start
    assert seconds[0] == pytest.approx(-tau * math.log(1 - (limit - start) / rise), rel=1e-6)


def test_a_limit_above_the_steady_state_is_never_reached_and_one_below_now_is_at_once():
    heat = Heat(np.array([0.5, 0.5]), np.array([0.0, 0.0]))
    seconds = CASE_ONLY.time_to_case_temperature(np.array([30.0, 75.0]), np.array([30.0, 75.0]), heat, 25.0, 70.0)
    assert seconds.tolist() == [math.inf, 0.0]


def test_the_forecast_is_one_call_over_servos_with_the_models_own_parameters():
    model = ServoModel("sts3215_c018", "-thermal_coupling")
    result = forecast(model, motor_current_a=np.array([0.0, 0.75]), voltage_v=12.0, case_c=np.array([33.0, 33.0]),
                      ambient_c=24.4, limit_c=65.0)  # fmt: skip
    idle, r_ca = 12.0 * 0.0295, 26.2  # motor.idle_current_a and R_case→ambient as refitted to the load sweep
    # Idle servo: the case settles at ambient + idle heat · R_ca.
    assert result.steady_case_c[0] == pytest.approx(24.4 + idle * r_ca)
    assert result.seconds_to_limit[0] == math.inf
    # Loaded servo, copper's R(T) included: P = i²·R25·(1 + α(T − 25)) + idle, T = T_amb + P·R_ca.
    i2r, alpha = 0.75**2 * 4.4, 0.00393
    steady = (24.4 + (i2r * (1 - 25 * alpha) + idle) * r_ca) / (1 - i2r * alpha * r_ca)
    assert result.steady_case_c[1] == pytest.approx(steady)
    assert 0 < result.seconds_to_limit[1] < math.inf


def test_the_closed_form_response_of_two_nodes_is_the_exact_discretisation_at_every_second():
    heat = Heat(np.array([2.0]), np.array([0.2]))
    response = TWO_NODE.case_response(np.array([50.0]), np.array([30.0]), heat, 25.0)  # winding starts hot
    inputs = np.tile([2.0, 0.2, 25.0], (3001, 1, 1)).reshape(3001, 1, 3)
    exact = TWO_NODE.simulate(np.array([[50.0, 30.0]]), inputs, 1.0)[:, 0, 1]
    np.testing.assert_allclose(response.at(np.arange(3001.0))[0], exact, rtol=1e-10)
    assert response.final_c[0] == pytest.approx(TWO_NODE.steady_state(heat, 25.0)[1][0])


def test_the_crossing_time_is_where_the_exact_response_reaches_the_limit():
    heat = Heat(np.array([1.0, 1.5, 3.0]), np.zeros(3))
    seconds = TWO_NODE.time_to_case_temperature(np.full(3, 35.0), np.full(3, 33.0), heat, 25.0, 60.0)
    assert seconds[0] == math.inf  # steady 25 + 28 = 53 °C
    steps = int(seconds[1:].max()) + 2
    inputs = np.zeros((steps, 3, 3))
    inputs[..., 0], inputs[..., 2] = heat.winding_w, 25.0
    exact = TWO_NODE.simulate(np.tile([35.0, 33.0], (3, 1)), inputs, 1.0)[:, :, 1]
    for s in (1, 2):
        below, above = exact[int(seconds[s]), s], exact[int(seconds[s]) + 1, s]
        assert below < 60.0 <= above


def test_a_crossing_before_the_response_turns_back_is_found():
    # A winding far hotter than its case heats the case past 40 °C and then both cool to 25 + 0.1·28.
    heat = Heat(np.array([0.1]), np.array([0.0]))
    response = TWO_NODE.case_response(np.array([300.0]), np.array([30.0]), heat, 25.0)
    peak = response.at(np.linspace(0.0, 600.0, 6001))[0].max()
    assert peak > 40.0 > response.final_c[0]
    seconds = response.first_time_at(40.0, 3600.0)[0]
    assert response.at(np.array([seconds]))[0, 0] == pytest.approx(40.0, abs=1e-6)
    assert response.first_time_at(peak + 1.0, 3600.0)[0] == math.inf


def test_copper_feedback_that_outgrows_the_cooling_has_no_steady_state_but_crosses_any_limit():
    g = 1.2 / (5.0 + 28.0)  # loop gain g·(R_wc + R_ca) = 1.2 > 1: thermal runaway
    heat = Heat(np.array([0.5]), np.array([0.0]))
    winding, case = TWO_NODE.steady_state(heat, 25.0, g)
    assert winding[0] == case[0] == math.inf
    seconds = TWO_NODE.time_to_case_temperature(np.array([30.0]), np.array([30.0]), heat, 25.0, 500.0, winding_heat_per_k=g)
    assert 0 < seconds[0] < math.inf


def test_an_unknown_state_has_no_crossing_time():
    heat = Heat(np.array([1.0]), np.array([0.0]))
    assert math.isnan(TWO_NODE.time_to_case_temperature(np.array([np.nan]), np.array([np.nan]), heat, 25.0, 60.0)[0])


def test_the_forecast_returns_the_case_path_it_crosses_the_limit_on():
    model = ServoModel("sts3215_c018")
    result = forecast(model, motor_current_a=np.array([0.9]), voltage_v=12.0, case_c=np.array([40.0]), ambient_c=24.4,
                      limit_c=65.0, path_s=np.array([0.0, 60.0]))  # fmt: skip
    assert result.case_path_c[0, 0] == pytest.approx(40.0) and result.case_path_c[0, 1] > 40.0
    at_crossing = forecast(model, motor_current_a=np.array([0.9]), voltage_v=12.0, case_c=np.array([40.0]), ambient_c=24.4,
                           limit_c=65.0, path_s=result.seconds_to_limit)  # fmt: skip
    assert at_crossing.case_path_c[0, 0] == pytest.approx(65.0, abs=1e-6)


def test_a_held_torque_needs_the_current_the_weakening_magnets_ask_for():
    model = ServoModel("sts3215_c018")  # kt_derating: kt = kt25·(1 + β·(T − 25)), β = −0.12 %/K
    beta = -0.0012
    for winding in (25.0, 60.0):
        expected = (1 + beta * (winding - 25)) / (1 + beta * (winding + 1 - 25)) - 1  # kt(T)/kt(T + 1) − 1
        assert held_torque_current_per_k(model, np.array([winding]))[0] == pytest.approx(expected)
    assert held_torque_current_per_k(ServoModel("sts3215_c018", "-kt_derating"), np.array([40.0]))[0] == 0.0


def test_a_current_that_rises_with_temperature_settles_where_heat_balances_cooling():
    # Lumped case: T = T_amb + R_ca·(P(T) + idle), P(T) = i²·(1 + s·(T − T0))²·R25·(1 + α(T − 25)).
    model = ServoModel("sts3215_c018", "-thermal_coupling")
    i, s, start, idle, r_ca, alpha = 0.45, 0.004, 33.0, 12.0 * 0.0295, 26.2, 0.00393

    def balance(t: float) -> float:
        heat = i**2 * (1 + s * (t - start)) ** 2 * 4.4 * (1 + alpha * (t - 25))
        return 24.4 + r_ca * (heat + idle) - t

    expected = scipy.optimize.brentq(balance, start, 120.0)  # the first (stable) balance: 69.8 °C
    result = forecast(model, motor_current_a=np.array([i, i]), voltage_v=12.0, case_c=np.array([start, start]),
                      ambient_c=24.4, limit_c=500.0, current_per_k=np.array([s, 0.0]))  # fmt: skip
    assert result.steady_case_c[0] == pytest.approx(expected, abs=1e-3)
    assert result.steady_case_c[0] > result.steady_case_c[1] + 5.0  # the constant current settles far cooler


def test_the_crossing_with_a_rising_current_is_where_the_integrated_network_reaches_the_limit():
    # An independent integration: the physics step's Euler at 0.1 s with P(T_w) re-evaluated every step.
    model = ServoModel("sts3215_c018")
    i, s, start, limit = 0.9, 0.004, 40.0, 65.0
    network = model.thermal_network()
    result = forecast(model, motor_current_a=np.array([i]), voltage_v=12.0, case_c=np.array([start]), ambient_c=24.4,
                      limit_c=limit, current_per_k=s)  # fmt: skip
    winding, case, t, dt = start, start, 0.0, 0.1
    while case < limit:
        resistance, _ = model.motor_constants(np.array([winding]))
        heat = Heat(np.array([(i * (1 + s * (winding - start))) ** 2 * float(resistance[0])]), np.array([12.0 * model.motor.idle_current_a]))
        winding, case = (float(x[0]) for x in network.euler_step(np.array([winding]), np.array([case]), heat, 24.4, dt))
        t += dt
    # The chord lies above the convex P(T_w) between its ends, so the crossing comes early, never late: by
    # 3 % on this steep 0.9 A heat-up.
    assert 0.95 * t <= result.seconds_to_limit[0] <= t
    constant = forecast(model, motor_current_a=np.array([i]), voltage_v=12.0, case_c=np.array([start]), ambient_c=24.4, limit_c=limit)
    assert constant.seconds_to_limit[0] > 1.1 * t  # the rise matters: a constant current crosses later
