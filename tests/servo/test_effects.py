"""The effect library: stable names, nominal defaults, and the --effects spec language."""

import numpy as np
import pytest

from lerobot_tear.servo.effects import EffectSet, EffectSpecError
from lerobot_tear.servo.effects.mechanical import backdriven_motor_torque
from lerobot_tear.servo.model import ServoModel

STABLE_NAMES = (
    "supply_sag", "copper_tempco", "kt_derating", "thermal_rc", "thermal_coupling", "ambient_drift",
    "current_limit", "overload_protection", "back_emf", "coulomb_friction", "viscous_friction",
    "thermal_friction", "backlash", "dead_zone", "latency", "controller_gain", "payload", "sensor_bias",
)  # fmt: skip


def test_the_library_has_exactly_the_stable_effect_names_listed_first():
    assert EffectSet.names()[: len(STABLE_NAMES)] == STABLE_NAMES


def test_nominal_effects_are_on_and_the_optional_ones_off():
    off = {"ambient_drift", "thermal_friction", "backlash", "latency", "controller_gain", "payload", "sensor_bias"}
    assert set(EffectSet().enabled()) & set(STABLE_NAMES) == set(STABLE_NAMES) - off


def test_every_effect_describes_itself_and_the_channels_it_shows_in():
    for effect in EffectSet():
        described = effect.describe()
        assert described["description"] and described["channels"], effect.name


def test_a_spec_switches_effects_and_sets_parameters():
    effects = EffectSet.from_spec("supply_sag:r_ohm=0.4,-kt_derating,+latency")
    assert effects.supply_sag.enabled and effects.supply_sag.r_ohm == 0.4
    assert not effects.kt_derating.enabled
    assert effects.latency.enabled and effects.latency.delay_s == 0.02


def test_bare_assignments_continue_the_previous_effect_and_enable_it():
    effects = EffectSet.from_spec("payload:mass_kg=0.8,lever_m=0.2,joint=elbow_flex")
    assert (effects.payload.enabled, effects.payload.mass_kg, effects.payload.lever_m) == (True, 0.8, 0.2)
    assert effects.payload.joint == "elbow_flex"


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("supply_sagg", r"unknown effect 'supply_sagg'; known effects: supply_sag, "),
        ("supply_sag:r_ohm=9", r"supply_sag\.r_ohm=9.0 is outside its bounds \[0, 3\] Ω"),
        ("supply_sag:r_ohm=lots", r"supply_sag\.r_ohm must be a number, got 'lots'"),
        ("supply_sag:ohms=1", r"supply_sag has no parameter 'ohms' \(its parameters: r_ohm\)"),
        ("r_ohm=0.4", r"names no effect; write it as effect:r_ohm=0.4"),
        ("-kt_derating,alpha=1", r"names no effect"),
        ("payload:joint=gripper", r"payload\.joint must be one of shoulder_lift, elbow_flex, wrist_flex"),
        ("supply_sag:r_ohm", r"expected param=value after supply_sag:, got 'r_ohm'"),
    ],
)
def test_bad_specs_say_what_to_fix(spec, message):
    with pytest.raises(EffectSpecError, match=message):
        EffectSet.from_spec(spec)


def test_spec_and_dict_forms_round_trip():
    effects = EffectSet.from_spec("supply_sag:r_ohm=0.4,-kt_derating,+backlash,payload:joint=wrist_flex")
    assert EffectSet.from_spec(effects.spec()).to_dict() == effects.to_dict()
    rebuilt = EffectSet()
    rebuilt.apply(effects.to_dict())
    assert rebuilt.to_dict() == effects.to_dict()


def test_the_backdriven_edge_holds_a_load_with_less_motor_torque_than_the_load():
    """|τ_m| = (|τ|·(1 − K_e) − K_c·(1 − K_m))/(1 + K_m), here by hand with K_c 0.05, K_m 0.4, K_e 0.1."""
    effects = EffectSet()
    effects.apply({"coulomb_friction": {"base_nm": 0.05}, "gear_efficiency": {"motor_coeff": 0.4, "external_coeff": 0.1}})
    held = backdriven_motor_torque(effects, np.array([1.0, -1.0, 0.02]))
    assert held == pytest.approx([(0.9 - 0.03) / 1.4, (0.9 - 0.03) / 1.4, 0.0])  # 0.621 N·m; friction alone holds 0.02
    effects.apply({"gear_efficiency": {"enabled": False}, "coulomb_friction": {"enabled": False}})
    assert backdriven_motor_torque(effects, np.array([1.0])) == pytest.approx([1.0])


def test_a_holds_duty_has_the_loads_sign_and_rises_as_the_winding_warms():
    """duty = τ_m·R(T)/(kt(T)·V) at the back-driven edge: at 25 °C the motor's own R25 and kt25; at 65 °C the
    copper's +0.393 %/K (IEC 60028) and the magnet's −0.12 %/K both raise it."""
    model = ServoModel("sts3215_c018")
    tau_m = backdriven_motor_torque(model.effects, np.array([1.0]))[0]
    by_hand = tau_m * model.motor.r25_ohm / (model.motor.kt25_nm_per_a * 12.0)
    assert model.backdriven_hold_duty(np.array([1.0, -1.0]), 25.0, 12.0) == pytest.approx([by_hand, -by_hand])
    warm = model.backdriven_hold_duty(np.array([1.0]), 65.0, 12.0)[0]
    assert warm / by_hand == pytest.approx((1 + 0.00393 * 40) / (1 - 0.0012 * 40))  # 22 % more duty
