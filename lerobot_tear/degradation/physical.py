"""A capacity model derived from the servo model instead of assumed: ρ_T, ρ_C, ρ_V of an STS3215.

Capacity is the fraction of the nominal torque a commanded step produces (the step is what TeAR rectifies,
see `lerobot_tear.tear.action_space`): below duty saturation τ ≈ (kt/R)·V·d with d ∝ step, so

- ρ_T(T) = [kt(T)/R(T)] / [kt25/R25] from the servo's `copper_tempco` (R rises) and `kt_derating` (kt
  falls) effects, capped at 1 below 25 °C, floored, and at the floor from Max_Temperature_Limit on, where
  the firmware unloads the motor (when Unloading_Condition arms the overheat protection). Evaluated at
  the reported case temperature; the winding runs a few kelvin hotter under load, so this is optimistic.
- ρ_V(V) = clip(V, floor, 1) with V = bus voltage / the variant's nominal supply: torque per unit duty is
  proportional to the supply voltage (at low speed; at speed the back-EMF takes a larger share).
- ρ_C(C) = 1 up to a knee, then linearly to the floor at C = 1, with C = sensed current / protection
  current. Below the limit, current costs no torque; at C = 1 the firmware cuts duty so the current cannot
  grow, and a larger command buys nothing. How much a demand exceeds the limit is invisible in a reading
  that saturates at 1, so the drop is a ramp rather than a step. Its knee is the firmware's own overload
  rule, Overload_Torque (80 % of full output): beyond it the servo treats the output as overloaded and a
  sustained demand trips the protection. On a C001 at 5 V the stalled motor draws at most
  duty_max²·V/R ≈ 1.76 A = 0.54 of Protection_Current, so the knee is never reached there.

Each function is tabulated into the `Kinky` piecewise-linear family (exact at every whole-degree reading,
the sensor's resolution), so the result is an ordinary `CapacityModel`: it serialises with `to_dict` and
plugs into `supervision_capacity`, `compensation_target` and `GroupedActionDegradation` unchanged.
"""

from __future__ import annotations

from typing import Final

import numpy as np

from lerobot_tear.degradation.curves import CapacityModel, Kinky
from lerobot_tear.servo.control_table import BY_NAME, UnloadBit
from lerobot_tear.servo.effect import REFERENCE_TEMPERATURE_C
from lerobot_tear.servo.effects import EffectSet
from lerobot_tear.servo.model import ServoModel
from lerobot_tear.servo.variant import ServoVariant

PHYSICAL_FLOOR: Final[float] = 0.05
"""Smallest capacity (the paper's ρ_min): a servo at its limit still holds, it just cannot do more."""
UNPROTECTED_MAX_C: Final[float] = 120.0
"""Top of the ρ_T table when the overheat protection is disarmed: far above any servo that still works."""


def torque_per_duty_ratio(model: ServoModel, temperature_c: np.ndarray) -> np.ndarray:
    """[kt(T)/R(T)] / [kt25/R25]: torque per unit duty at `temperature_c` relative to 25 °C, from the servo
    model's own resistance and torque-constant hooks (its copper_tempco and kt_derating effects)."""
    resistance, kt = model.motor_constants(temperature_c)
    reference_r, reference_kt = model.motor_constants(REFERENCE_TEMPERATURE_C)
    ratio = (kt / resistance) / (reference_kt / reference_r)
    if np.ndim(ratio) > np.ndim(temperature_c):
        raise ValueError(
            "the model's temperature coefficients differ per servo; a capacity model is one curve for every joint: "
            "use a model with shared copper_tempco.alpha_per_k and kt_derating.beta_per_k"
        )
    return np.broadcast_to(ratio, np.shape(temperature_c))


def physical_capacity_model(
    variant: ServoVariant | ServoModel, effects: EffectSet | None = None, floor: float = PHYSICAL_FLOOR
) -> CapacityModel:
    """ρ_T, ρ_C, ρ_V of a servo model (a variant with `effects`, default its nominal set, or a whole
    `ServoModel` such as a calibrated-model file), as a CapacityModel.

    Registers are the variant's arm-joint values (LeRobot reconfigures only the gripper, which TeAR
    passes through).
    """
    model, registers = _model_and_registers(variant, effects, floor)
    return CapacityModel(
        T=_temperature_curve(model, registers, floor),
        C=_current_curve(registers, floor),
        V=_voltage_curve(floor),
    )


def motion_capacity_model(
    variant: ServoVariant | ServoModel, effects: EffectSet | None = None, floor: float = PHYSICAL_FLOOR
) -> CapacityModel:
    """`physical_capacity_model` with heat costing nothing below the overheat cut: ρ_T = 1 up to
    Max_Temperature_Limit − 1 and the floor from the limit on (from `UNPROTECTED_MAX_C` when the cut is
    disarmed); ρ_C and ρ_V unchanged.

    What a step's motion loses on light loads: the position loop is far from duty saturation there, so the
    motion is set by the position error and the firmware's profile, not by the torque per unit duty heat
    lowers (ours, measured on the twin by `scripts/probe_step_capacity.py`: a step sent to a servo at 55-61 °C
    moves the joint 0.91-1.14× as far as on the cool arm; docs/results.md "Why TeAR harms in world (b)"),
    while a sagging supply lowers the voltage the duty applies, and so the motion itself.
    """
    _, registers = _model_and_registers(variant, effects, floor)
    top = _top_of_temperature_table(registers)
    return CapacityModel(
        T=Kinky(breakpoints=(top - 1.0, top), values=(1.0, floor), min_cap=floor),
        C=_current_curve(registers, floor),
        V=_voltage_curve(floor),
    )


def _model_and_registers(
    variant: ServoVariant | ServoModel, effects: EffectSet | None, floor: float
) -> tuple[ServoModel, dict[str, int]]:
    if not 0.0 < floor < 1.0:
        raise ValueError(f"floor must be in (0, 1), got {floor!r}")
    model = variant if isinstance(variant, ServoModel) else ServoModel(variant, effects)
    return model, {name: register.default for name, register in BY_NAME.items()} | model.variant.register_values


def _cuts_torque(registers: dict[str, int]) -> bool:
    """Unloading_Condition arms the overheat protection: the firmware unloads at Max_Temperature_Limit."""
    return bool(registers["Unloading_Condition"] & UnloadBit.OVERHEAT)


def _top_of_temperature_table(registers: dict[str, int]) -> float:
    """Max_Temperature_Limit where the overheat cut is armed, else `UNPROTECTED_MAX_C`."""
    return float(registers["Max_Temperature_Limit"]) if _cuts_torque(registers) else UNPROTECTED_MAX_C


def _temperature_curve(model: ServoModel, registers: dict[str, int], floor: float) -> Kinky:
    top = _top_of_temperature_table(registers)
    temperatures = np.arange(REFERENCE_TEMPERATURE_C, top + 1.0)
    capacity = np.clip(torque_per_duty_ratio(model, temperatures), floor, 1.0)
    if _cuts_torque(registers):
        capacity[-1] = floor  # Present_Temperature reads whole degrees: the last reading below is limit − 1
    return Kinky(breakpoints=tuple(temperatures), values=tuple(capacity), min_cap=floor)


def _voltage_curve(floor: float) -> Kinky:
    return Kinky(breakpoints=(floor, 1.0), values=(floor, 1.0), min_cap=floor)


def _current_curve(registers: dict[str, int], floor: float) -> Kinky:
    knee = registers["Overload_Torque"] / 100.0
    if not 0.0 < knee < 1.0:
        raise ValueError(
            f"Overload_Torque {registers['Overload_Torque']} % must lie strictly between 0 and 100"
        )
    return Kinky(breakpoints=(0.0, knee, 1.0), values=(1.0, 1.0, floor), min_cap=floor)
