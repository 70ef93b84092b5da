"""The physical capacity model: ρ_T from the servo's R(T) and kt(T), ρ_V ∝ supply, ρ_C from its limits."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from lerobot_tear.degradation import CapacityModel, Kinky, compensation_target, supervision_capacity
from lerobot_tear.degradation.physical import PHYSICAL_FLOOR, motion_capacity_model, physical_capacity_model
from lerobot_tear.servo.control_table import BY_NAME, CURRENT_LSB_A
from lerobot_tear.servo.effects import EffectSet
from lerobot_tear.servo.variant import load_variant
from lerobot_tear.so101 import JOINTS
from lerobot_tear.tear.baselines import so101_gate
from lerobot_tear.tear.normalization import TelemetryNormalization

C001 = load_variant("sts3215_c001")
MODEL = physical_capacity_model(C001)


# --- temperature ------------------------------------------------------------------------------------------


def test_temperature_capacity_is_1_at_25_c_and_for_a_cold_servo():
    assert MODEL.T([25.0, 10.0, -5.0]).tolist() == [1.0, 1.0, 1.0]


def test_temperature_capacity_at_65_c_is_the_torque_per_duty_ratio_kt_over_r_of_the_servo_effects():
    effects = C001.make_effects()
    alpha, beta = effects.copper_tempco.alpha_per_k, effects.kt_derating.beta_per_k
    hand = (1.0 + beta * (65 - 25)) / (1.0 + alpha * (65 - 25))  # kt(65)/kt25 over R(65)/R25
    assert hand == pytest.approx(0.8227, abs=1e-4)
    assert MODEL.T(65.0) == pytest.approx(hand, rel=1e-12)


def test_temperature_capacity_drops_to_the_floor_at_the_max_temperature_limit_where_torque_is_cut():
    limit = BY_NAME["Max_Temperature_Limit"].default
    assert limit == 70
    assert MODEL.T(limit - 1) > 0.8
    assert MODEL.T([limit, limit + 10]).tolist() == [PHYSICAL_FLOOR, PHYSICAL_FLOOR]


def test_without_overheat_unloading_a_hot_servo_keeps_its_kt_over_r_torque():
    effects = C001.make_effects()
    disarmed = dataclasses.replace(C001, register_values={**C001.register_values, "Unloading_Condition": 0})
    hand = (1.0 + effects.kt_derating.beta_per_k * 55) / (1.0 + effects.copper_tempco.alpha_per_k * 55)
    assert physical_capacity_model(disarmed).T(80.0) == pytest.approx(hand, rel=1e-12)


def test_switching_off_copper_tempco_leaves_only_the_magnet_derating():
    effects = EffectSet.from_spec("-copper_tempco")
    model = physical_capacity_model(C001, effects)
    assert model.T(65.0) == pytest.approx(1.0 + effects.kt_derating.beta_per_k * 40, rel=1e-12)


# --- voltage and current ----------------------------------------------------------------------------------


def test_voltage_capacity_is_the_normalised_supply_voltage():
    assert MODEL.V([1.0, 0.6, 1.2]).tolist() == pytest.approx([1.0, 0.6, 1.0])
    assert MODEL.V(0.01) == PHYSICAL_FLOOR


def test_current_capacity_is_1_up_to_the_overload_knee_and_the_floor_at_the_protection_current():
    knee = BY_NAME["Overload_Torque"].default / 100
    assert knee == 0.8
    assert MODEL.C([0.0, 0.5, knee]).tolist() == [1.0, 1.0, 1.0]
    assert MODEL.C(0.9) == pytest.approx((1.0 + PHYSICAL_FLOOR) / 2)
    assert MODEL.C([1.0, 1.3]).tolist() == [PHYSICAL_FLOOR, PHYSICAL_FLOOR]


def test_a_stalled_c001_on_5_v_cannot_reach_the_current_knee():
    motor = C001.make_motor()
    stall_sensed_a = motor.duty_max**2 * C001.nominal_supply_v / motor.r25_ohm  # duty · (duty·V / R)
    ratio = stall_sensed_a / (C001.register_values["Protection_Current"] * CURRENT_LSB_A)
    assert ratio == pytest.approx(0.54, abs=0.01)
    assert MODEL.C(ratio) == 1.0


# --- as a capacity model ----------------------------------------------------------------------------------


def test_it_is_a_piecewise_linear_capacity_model_that_round_trips_through_json():
    assert all(isinstance(curve, Kinky) for curve in MODEL.curves)
    restored = CapacityModel.from_dict(json.loads(json.dumps(MODEL.to_dict())))
    assert restored == MODEL
    telemetry = np.random.default_rng(0).uniform([20, 0, 0.4], [80, 1.2, 1.1], (100, 6, 3))
    np.testing.assert_array_equal(restored.capacity(telemetry), MODEL.capacity(telemetry))


def test_it_plugs_into_the_sft_target_unchanged():
    telemetry = np.array([[65.0, 0.9, 0.6]] * 6)
    capacity = supervision_capacity(telemetry, MODEL, passthrough_indices=(5,))
    target = compensation_target(np.full(6, 0.1), capacity)
    expected = 0.1 / (MODEL.T(65.0) * MODEL.C(0.9) * 0.6)
    np.testing.assert_allclose(target, [expected] * 5 + [0.1])


def test_the_normalised_curves_do_not_depend_on_the_winding():
    c018 = physical_capacity_model(load_variant("sts3215_c018"))
    telemetry = np.random.default_rng(0).uniform([20, 0, 0.4], [80, 1.2, 1.1], (100, 3))
    np.testing.assert_allclose(
        c018.channel_capacities(telemetry), MODEL.channel_capacities(telemetry), rtol=1e-12
    )


def test_a_12_v_arm_at_11_8_v_is_nominal_and_the_gate_stays_closed():
    normalization = TelemetryNormalization.load("sts3215_c018")
    tcv = normalization.normalize(np.full(6, 30.0), np.full(6, 0.2), np.full(6, 11.8))
    assert tcv[0, 2] == pytest.approx(0.98, abs=0.005)
    c018 = physical_capacity_model(load_variant("sts3215_c018"))
    assert c018.V(tcv[0, 2]) == pytest.approx(0.983, abs=1e-3)
    assert so101_gate()(torch.as_tensor(tcv)).tolist() == [0.0] * 6


def test_normalised_by_the_references_fixed_7_4_v_a_sagging_12_v_arm_would_never_open_the_gate():
    reference = TelemetryNormalization.from_dict(  # reference code `so101/tam_deploy/dynamixel_telemetry.py`: 7.4 V "2S LiPo" for every arm
        {
            "format_version": 1,
            "name": "reference_7v4",
            "nominal_voltage_v": {"value": 7.4, "source": "dynamixel_telemetry.py rated_voltage_v"},
            "rated_current_a": {joint: {"value": 3.0, "source": "made up"} for joint in JOINTS},
        }
    )
    ours = TelemetryNormalization.load("sts3215_c018")
    sagged = (np.full(6, 30.0), np.full(6, 0.2), np.full(6, 8.0))  # a 12 V bus sagging by a third
    gate = so101_gate()
    assert reference.normalize(*sagged)[0, 2] == pytest.approx(1.08, abs=0.01)
    assert gate(torch.as_tensor(reference.normalize(*sagged))).max() == 0.0
    assert gate(torch.as_tensor(ours.normalize(*sagged)))[0] > 0.5


# --- pinned to the servo model itself -----------------------------------------------------------------------------


def _held_torque(model_spec: str, temperature_c: float, supply_v: float, error_steps: int, protection_current: int = 500):
    """Torque [N·m] servo 0 of a ServoBank applies at standstill with a held position error (no rigid body)."""
    from lerobot_tear.servo.model import OperatingConditions, ServoBank, ServoModel

    model = ServoModel("sts3215_c001", model_spec)
    bank = ServoBank(model, conditions=OperatingConditions(supply_v=supply_v, initial_temperature_c=temperature_c))
    for registers in bank.registers:
        registers.write(28, protection_current.to_bytes(2, "little"))
        registers.write(40, b"\x01")
        registers.write(42, (2048 + error_steps).to_bytes(2, "little"))
    zeros = np.zeros(bank.shape)
    for _ in range(20):
        drive = bank.step(0.002, zeros, zeros, zeros)
    return float(drive.torque_nm[0, 0])


FROZEN_BANK = "-thermal_rc,-thermal_coupling,-supply_sag,-overload_protection,-dead_zone"


@pytest.mark.parametrize("temperature_c", [25.0, 40.0, 55.0, 69.0])
@pytest.mark.parametrize("supply_ratio", [0.6, 0.8, 1.0])
def test_rho_t_times_rho_v_is_the_torque_per_command_the_servo_model_delivers(temperature_c, supply_ratio):
    # A 60-step error at P 32 asks for a 0.49 duty, below saturation and far below the current limit.
    torque = _held_torque(FROZEN_BANK, temperature_c, 5.0 * supply_ratio, 60)
    nominal = _held_torque(FROZEN_BANK, 25.0, 5.0, 60)
    assert torque / nominal == pytest.approx(MODEL.T(temperature_c) * MODEL.V(supply_ratio), rel=1e-9)


@pytest.mark.parametrize("current_ratio", [0.3, 0.6, 0.79])
def test_below_the_current_knee_the_limit_costs_no_torque_in_the_servo_model(current_ratio):
    # Protection current set so that the stall current sits at `current_ratio` of it: rho_C = 1 there.
    stall_sensed = 0.97 * 0.97 * 5.0 / 2.676
    register = round(stall_sensed / current_ratio / CURRENT_LSB_A)
    limited = _held_torque("-thermal_rc,-thermal_coupling,-supply_sag,-overload_protection", 25.0, 5.0, 1000, register)
    free = _held_torque("-thermal_rc,-thermal_coupling,-supply_sag,-overload_protection,-current_limit", 25.0, 5.0, 1000)
    assert MODEL.C(current_ratio) == 1.0
    assert limited == pytest.approx(free, rel=1e-12)


def test_at_the_protection_current_a_larger_command_buys_no_torque_in_the_servo_model():
    spec = "-thermal_rc,-thermal_coupling,-supply_sag,-overload_protection"
    register = 150  # 0.975 A: well below the 1.76 A stall current
    small, large = (_held_torque(spec, 25.0, 5.0, error, register) for error in (300, 1000))
    assert large == pytest.approx(small, rel=1e-9)
    assert MODEL.C(1.0) == PHYSICAL_FLOOR


# --- the motion capacity model ----------------------------------------------------------------------------


def test_the_motion_model_loses_nothing_to_heat_below_the_cut_and_keeps_the_supply_and_current_curves():
    motion = motion_capacity_model(C001)
    assert motion.T([25.0, 62.0, 69.0]).tolist() == [1.0, 1.0, 1.0]
    assert motion.T([70.0, 80.0]).tolist() == [PHYSICAL_FLOOR, PHYSICAL_FLOOR]  # the overheat cut
    readings = np.array([0.0, 0.5, 0.8, 0.9, 1.0])
    np.testing.assert_array_equal(motion.C(readings), MODEL.C(readings))
    np.testing.assert_array_equal(motion.V(readings), MODEL.V(readings))


def test_with_the_overheat_cut_disarmed_the_motion_model_keeps_full_capacity_when_hot():
    disarmed = dataclasses.replace(C001, register_values={**C001.register_values, "Unloading_Condition": 0})
    assert motion_capacity_model(disarmed).T([62.0, 80.0, 110.0]).tolist() == [1.0, 1.0, 1.0]
