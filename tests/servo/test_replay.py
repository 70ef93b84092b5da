"""Teacher-forced replay: each channel predicted from the others' measurements, checked by hand on synthetic
inputs, and at noise level on a log the same model recorded."""

from dataclasses import replace

import numpy as np
import pytest

from lerobot_tear.servo.effects import LIBRARY_ORDER
from lerobot_tear.servo.model import OperatingConditions, ServoModel
from lerobot_tear.servo.replay import THERMAL_CHANNEL_HOOKS, ReplayInputs, teacher_forced, winding_above_case
from lerobot_tear.servo.vector import ParameterVector

ROWS, N = 300, 6
# thermal_rc C, R and motor.idle_current_a as refitted to the public SO-101 load sweep (scripts/fit_thermal_load_sweep.py)
C_CASE_J_PER_K, R_CASE_K_PER_W, IDLE_A = 33.9, 26.2, 0.0295


def inputs(duty=0.5, speed=1.0, current=0.3, voltage=5.0, temperature=25.0, dt=1 / 30) -> ReplayInputs:
    full = lambda v: np.full((ROWS, N), float(v))  # noqa: E731
    return ReplayInputs(np.arange(ROWS) * dt, np.zeros(ROWS, dtype=int), full(duty), full(speed), full(current),
                        full(voltage), full(temperature))  # fmt: skip


COLD = "-copper_tempco,-kt_derating"


def test_the_electrical_channel_is_duty_times_the_motor_law():
    prediction = teacher_forced(inputs(), ServoModel("sts3215_c001", COLD), ["current"])
    hand = 0.5 * (0.5 * 5.0 - 1.2116 * 1.0) / 2.676  # d·(d·V − ke·ω)/R
    np.testing.assert_allclose(prediction["current"], hand, rtol=1e-12)


def test_the_supply_channel_sags_by_the_source_resistance_times_the_measured_total():
    model = ServoModel("sts3215_c001", "supply_sag:r_ohm=0.4")
    prediction = teacher_forced(inputs(current=0.3), model, ["voltage"], conditions=OperatingConditions(supply_v=5.2))
    np.testing.assert_allclose(prediction["voltage"], 5.2 - 0.4 * (6 * 0.3 + 6 * IDLE_A), rtol=1e-12)


def test_the_thermal_channel_follows_the_rc_exponential_of_the_measured_joule_heat():
    model = ServoModel("sts3215_c001", f"{COLD},-thermal_coupling")  # one node per servo
    measured = inputs(duty=0.5, current=0.25, voltage=5.0, temperature=30.0, dt=1.0)  # i = 0.25 / 0.5 = 0.5 A
    prediction = teacher_forced(measured, model, ["temperature"], conditions=OperatingConditions(ambient_c=25.0))
    heat = 0.5**2 * 2.676 + 5.0 * IDLE_A
    t = np.arange(ROWS)
    hand = 25.0 + heat * R_CASE_K_PER_W + (30.0 - 25.0 - heat * R_CASE_K_PER_W) * np.exp(-t / (R_CASE_K_PER_W * C_CASE_J_PER_K))
    np.testing.assert_allclose(prediction["temperature"][:, 0], hand, rtol=1e-9)


def test_many_candidate_parameter_vectors_are_predicted_in_one_call():
    model = ServoModel("sts3215_c001", COLD)
    vector = ParameterVector.select(model, ["supply_sag", "motor"], parameters=["supply_sag.r_ohm", "motor.r25_ohm"])
    candidates = np.array([[0.0, 2.0], [0.2, 2.5], [0.4, 3.0]])
    vector.set_batch(candidates, layout="replay")
    prediction = teacher_forced(inputs(), model, ["current", "voltage", "temperature"], conditions=OperatingConditions(supply_v=5.0))
    assert prediction["current"].shape == prediction["voltage"].shape == (3, ROWS, N)
    for k, (r_source, r25) in enumerate(candidates):
        np.testing.assert_allclose(prediction["voltage"][k], 5.0 - r_source * (6 * 0.3 + 6 * IDLE_A), rtol=1e-12)
        np.testing.assert_allclose(prediction["current"][k], 0.5 * (2.5 - 1.2116) / r25, rtol=1e-12)
    assert prediction["temperature"].shape == (3, ROWS, N)


@pytest.mark.parametrize("effects, parameter, values, heats", [
    (COLD, "supply_sag.r_ohm", [0.0, 0.2, 0.4], False),  # the supply sags; the heat comes from the measured current
    (COLD, "motor.r25_ohm", [2.0, 2.5, 3.0], True),  # the same current heats a higher resistance more
    # copper's R(T_w) feeds each candidate's own winding temperature back into its heat (the fixed-point passes)
    ("-kt_derating", "copper_tempco.alpha_per_k", [0.0, 0.004, 0.008], True),
])  # fmt: skip
def test_each_candidates_temperature_is_what_it_predicts_alone(effects, parameter, values, heats):
    measured = inputs(duty=0.5, current=0.25, temperature=30.0, dt=1.0)
    conditions = OperatingConditions(supply_v=5.0, ambient_c=25.0)
    model = ServoModel("sts3215_c001", effects)
    ParameterVector.from_names(model, [parameter]).set_batch(np.array(values)[:, None], layout="replay")
    batch = teacher_forced(measured, model, ["temperature"], conditions=conditions)["temperature"]
    for k, value in enumerate(values):
        alone = ServoModel("sts3215_c001", effects)
        ParameterVector.from_names(alone, [parameter]).set([value])
        np.testing.assert_array_equal(batch[k], teacher_forced(measured, alone, ["temperature"], conditions=conditions)["temperature"])
    assert (np.ptp(batch[:, -1], axis=0) > 0.1).all() == heats


def test_an_episodes_prediction_does_not_depend_on_the_other_episodes_of_the_log():
    # two episodes of different heat: each one's thermal replay starts from its own first reading
    first, second = inputs(current=0.25, temperature=30.0, dt=1.0), inputs(duty=0.3, current=0.1, temperature=40.0, dt=1.0)
    second = replace(second, time_s=second.time_s + ROWS, episode=np.ones(ROWS, dtype=int))
    both = ReplayInputs(**{f: np.concatenate([getattr(first, f), getattr(second, f)]) for f in ReplayInputs.__dataclass_fields__})
    model = ServoModel("sts3215_c001")
    conditions = OperatingConditions(supply_v=5.0, ambient_c=25.0)
    together = teacher_forced(both, model, conditions=conditions)
    alone = teacher_forced(second, model, conditions=conditions)
    for channel in ("current", "voltage", "temperature"):
        np.testing.assert_array_equal(together[channel][ROWS:], alone[channel])


@pytest.fixture(scope="module")
def own_log(tmp_path_factory):
    from lerobot_tear.sim.scenarios import MixScenario
    from lerobot_tear.sim.session import SessionConfig, record_session
    from lerobot_tear.telemetry.log import read_telemetry_log

    out = tmp_path_factory.mktemp("replay") / "mix.parquet"
    record_session(SessionConfig(duration=40, seed=3, out=out, scenario=MixScenario(multisine_s=10)), progress=False)
    return read_telemetry_log(out)


def test_replayed_on_its_own_recording_the_model_leaves_register_noise_only(own_log):
    prediction = teacher_forced(own_log, ServoModel("sts3215_c001"))
    residual = {ch: own_log.channel(ch) - prediction[ch] for ch in ("current", "voltage", "temperature")}
    rms = {ch: float(np.sqrt(np.mean(r**2))) for ch, r in residual.items()}
    assert rms["current"] < 2 * 0.0065  # within two Present_Current counts
    assert rms["voltage"] < 0.1  # within one Present_Voltage count
    assert rms["temperature"] < 1.0  # within one degree (the start is a whole-degree reading)


def test_the_motor_current_is_the_sensed_current_over_the_duty_where_the_duty_resolves_it():
    from lerobot_tear.servo.replay import motor_current_a

    duty = np.array([0.5, -0.2, 0.04, 0.0, np.nan])
    sensed = np.array([0.25, 0.05, 0.0, 0.0, 0.1])
    predicted = np.array([9.0, 9.0, 0.002, 0.0, 0.0])  # used only below MIN_DUTY_FOR_CURRENT
    current = motor_current_a(duty, sensed, predicted)
    np.testing.assert_allclose(current[:4], [0.5, 0.25, 0.05, 0.0])
    assert np.isnan(current[4])


def test_a_winding_runs_above_its_case_by_its_joule_heat_times_the_resistance_between_them():
    """What a free-running restart adds to the case's reading (`winding_above_case`): nothing at an episode's first
    row, where the network starts from the reading, and P·R_winding→case once case and winding have settled."""
    model = ServoModel("sts3215_c001", COLD)
    r_winding_case = float(model.effects["thermal_coupling"].parameters()["r_winding_case_k_per_w"])
    excess = winding_above_case(inputs(duty=0.5, current=0.25, temperature=30.0, dt=30.0), model)  # 2.5 h, i = 0.5 A
    assert excess.shape == (ROWS, N)
    np.testing.assert_allclose(excess[0], 0.0, atol=1e-9)
    np.testing.assert_allclose(excess[-1], 0.5**2 * 2.676 * r_winding_case, rtol=1e-3)  # 3.35 K


def busy_inputs() -> ReplayInputs:
    """Five minutes of 1 Hz rows with duty, speed, current and voltage varying on every joint."""
    rng = np.random.default_rng(7)
    rows = lambda low, high: rng.uniform(low, high, (ROWS, N))  # noqa: E731
    return ReplayInputs(np.arange(ROWS, dtype=float), np.zeros(ROWS, dtype=int), rows(-0.8, 0.8), rows(-3.0, 3.0),
                        rows(0.0, 0.6), rows(4.6, 5.1), np.full((ROWS, N), 30.0))  # fmt: skip


@pytest.mark.parametrize("effect", LIBRARY_ORDER)
def test_an_effect_that_implements_no_thermal_channel_hook_leaves_the_windings_as_they_are(effect):
    """`THERMAL_CHANNEL_HOOKS` are the hooks the thermal channel calls; the gap workflow reuses a restart's winding
    estimate across models that differ only in effects implementing none of them. Switching such an effect on or
    off must leave every winding's excess over its case unchanged, bit for bit; switching a thermal one must not
    leave all of them unchanged (at the library's values every thermal effect moves a winding on this data)."""
    nominal = ServoModel("sts3215_c001")
    toggled = ServoModel("sts3215_c001", f"{'-' if nominal.effects[effect].enabled else '+'}{effect}")
    before, after = (winding_above_case(busy_inputs(), m, conditions=OperatingConditions(ambient_c=25.0))
                     for m in (nominal, toggled))  # fmt: skip
    if nominal.effects[effect].hooks & THERMAL_CHANNEL_HOOKS:
        assert not np.array_equal(before, after)
    else:
        np.testing.assert_array_equal(before, after)
