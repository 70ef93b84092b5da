"""Thermal effects: the case and winding heat capacities, their coupling, and the room around them.

Present_Temperature is the case / board sensor; the winding, where the Joule heat is made and which sets
R and kt, runs hotter. Both effects shape the network of `lerobot_tear.servo.thermal.ThermalNetwork`.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from lerobot_tear.servo.effect import Effect
from lerobot_tear.servo.kernel import kernel
from lerobot_tear.servo.parameter import Parameter

if TYPE_CHECKING:
    from lerobot_tear.servo.model import ServoBank
    from lerobot_tear.servo.thermal import Heat, ThermalNetwork


@kernel(3)
def drifted_ambient(ambient_c: float, rate_k_per_h: float, time_s: float) -> float:
    """The room's temperature [°C] after `time_s` of a constant drift."""
    return ambient_c + rate_k_per_h * time_s / 3600.0


@Effect.register_subclass("thermal_rc")
class ThermalRC(Effect):
    """The servo case heats from its losses and cools to ambient through R_case→ambient (τ = R·C, tens of minutes).

    Off: the case stays at its initial temperature (no heating).
    """

    channels = ("temperature",)
    c_case_j_per_k = Parameter(
        33.9, 5.0, 500.0, "J/K",
        "fit to the public SO-101 load sweep (Minko82/xlerobot-pro-data; 12 V shoulder_lift 100 g, 800 g and the "
        "unloaded control arm; 500 g held out, RMSE 1.2 K): scripts/fit_thermal_load_sweep.py, 95 % 33.6–34.3; "
        "the same housing on both variants",
        "case heat capacity", log=True,
    )  # fmt: skip
    r_case_ambient_k_per_w = Parameter(
        26.2, 5.0, 150.0, "K/W",
        "fit to the public SO-101 load sweep with c_case_j_per_k and motor.idle_current_a "
        "(scripts/fit_thermal_load_sweep.py), 95 % 25.9–26.6; the servo mounted in its printed arm",
        "case to ambient thermal resistance", log=True,
    )  # fmt: skip

    def thermal_network(self, network: ThermalNetwork) -> ThermalNetwork:
        return network.with_case(self.c_case_j_per_k, self.r_case_ambient_k_per_w)


@Effect.register_subclass("thermal_coupling")
class ThermalCoupling(Effect):
    """The winding is its own fast thermal node coupled to the case through R_winding→case.

    Off: the winding is lumped with the case (Joule heat goes straight into the case node).
    """

    channels = ("temperature", "current")
    c_winding_j_per_k = Parameter(
        3.0, 0.5, 20.0, "J/K", "estimate: 2–5 J/K for the coreless winding of a 55 g servo", "winding heat capacity",
        log=True,
    )  # fmt: skip
    r_winding_case_k_per_w = Parameter(
        5.0, 0.5, 30.0, "K/W", "estimate: 3–8 K/W, a winding time constant of 10–40 s",
        "winding to case thermal resistance", log=True,
    )  # fmt: skip

    def thermal_network(self, network: ThermalNetwork) -> ThermalNetwork:
        return network.with_winding(self.c_winding_j_per_k, self.r_winding_case_k_per_w)


@kernel(2)
def added_friction_heat(case_w: float, friction_w: float) -> float:
    """Heat [W] into the case node with the gear train's friction loss."""
    return case_w + friction_w


@Effect.register_subclass("friction_heat")
class FrictionHeat(Effect):
    """The gear train's friction losses heat the case: the friction budget and viscous loss times the joint speed.

    A joint that moves a load through the gears dissipates |τ_f·ω| in the gear train besides the winding's
    Joule heat; a held joint dissipates nothing there.
    """

    channels = ("temperature",)

    def heat(self, heat: Heat, bank: ServoBank) -> Heat:
        return replace(heat, case_w=added_friction_heat(heat.case_w, bank.friction_w))


@Effect.register_subclass("ambient_drift")
class AmbientDrift(Effect):
    """The room warms or cools during a session at a constant rate."""

    channels = ("temperature",)
    neutral = {"rate_k_per_h": 0.0}
    enabled_by_default = False
    rate_k_per_h = Parameter(
        1.0, -20.0, 20.0, "K/h", "user setting", "ambient temperature change per hour", per_servo=False
    )

    def ambient(self, ambient_c: np.ndarray, bank: ServoBank) -> np.ndarray:
        return drifted_ambient(ambient_c, self.rate_k_per_h, bank.time_s)
