"""Electrical effects: back-EMF, temperature-dependent resistance and torque constant, current limit, supply sag.

Every hook works on arrays shaped `[n_envs, n_servos]` (the supply on `[n_envs, 1]`). Torques, speeds and
constants are referred to the output shaft (gear ratio 1:345 included), as in Rhoban/bam's STS3215
identification.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from lerobot_tear.servo.effect import REFERENCE_TEMPERATURE_C, Effect
from lerobot_tear.servo.kernel import kernel
from lerobot_tear.servo.parameter import Parameter

if TYPE_CHECKING:
    from lerobot_tear.servo.model import ServoBank

MIN_SUPPLY_V = 1e-6
"""A supply that sagged to nothing: the current limit's arithmetic stays finite (no current flows anyway)."""


@kernel(3)
def back_emf_voltage(emf: float, ke: float, motor_speed: float) -> float:
    """Back-EMF [V] added to `emf`: ke·ω."""
    return emf + ke * motor_speed


@kernel(3)
def copper_resistance(r_ohm: float, alpha_per_k: float, winding_c: float) -> float:
    """Winding resistance [Ω] at `winding_c`: R·(1 + α·(T − 25 °C))."""
    return r_ohm * (1.0 + alpha_per_k * (winding_c - REFERENCE_TEMPERATURE_C))


@kernel(3)
def flux_derated(k: float, beta_per_k: float, winding_c: float) -> float:
    """A flux-proportional motor constant (kt or ke) at `winding_c`: k·(1 + β·(T − 25 °C))."""
    return k * (1.0 + beta_per_k * (winding_c - REFERENCE_TEMPERATURE_C))


@kernel(5)
def current_limited_duty(duty: float, v_bus: float, emf: float, resistance: float, limit_a: float) -> float:
    """Duty after the current limit: within the roots of V·d² − e·d − R·I_max = 0 (sensed current d·i ≤ I_max)."""
    v = np.maximum(v_bus, MIN_SUPPLY_V)
    root = np.sqrt(emf * emf + 4.0 * v * resistance * limit_a)
    two_v = 2.0 * v
    return np.minimum((emf + root) / two_v, np.maximum((emf - root) / two_v, duty))


@kernel(5)
def sagged_bus_voltage(v_source: float, r_ohm: float, supply_current_a: float, conductance: float, v_bus: float) -> float:
    """Bus voltage [V] behind the supply's resistance: the last step's current taken at the new voltage
    through the conductance dI/dV."""
    return (v_source - r_ohm * (supply_current_a - conductance * v_bus)) / (1.0 + r_ohm * conductance)


@Effect.register_subclass("back_emf")
class BackEmf(Effect):
    """Back-EMF: the turning motor opposes the drive voltage by ke·ω (the motor's `ke25_v_s_per_rad`).

    This is what caps speed at a given supply and makes a position servo damped; without it the
    current would depend on duty alone.
    """

    channels = ("velocity", "load", "current")

    def back_emf(self, emf: np.ndarray, bank: ServoBank) -> np.ndarray:
        return back_emf_voltage(emf, bank.back_emf_constant, bank.motor_speed)


@Effect.register_subclass("copper_tempco")
class CopperTempco(Effect):
    """Winding resistance rises with temperature: R = R25·(1 + α·(T_winding − 25 °C)).

    At fixed PWM a hot servo draws less current and makes less torque; at fixed current it heats more.
    """

    channels = ("current", "load", "temperature")
    neutral = {"alpha_per_k": 0.0}
    alpha_per_k = Parameter(
        0.00393, 0.0, 0.01, "1/K", "IEC 60028: annealed copper, 0.393 %/K", "temperature coefficient of resistance"
    )

    def resistance(self, r_ohm: np.ndarray, bank: ServoBank) -> np.ndarray:
        return copper_resistance(r_ohm, self.alpha_per_k, bank.winding_c)


@Effect.register_subclass("kt_derating")
class KtDerating(Effect):
    """Magnet flux falls as the motor heats, so torque per amp and back-EMF per speed fall: k = k25·(1 + β·ΔT).

    A hot servo needs more current to hold the same load.
    """

    channels = ("current", "load", "position")
    neutral = {"beta_per_k": 0.0}
    beta_per_k = Parameter(
        -0.0012,
        -0.003,
        0.0,
        "1/K",
        "NdFeB remanence −0.09…−0.128 %/K (magnet grade unpublished; ferrite ≈ −0.2 %/K)",
        "temperature coefficient of the torque constant",
    )

    def torque_constant(self, kt: np.ndarray, bank: ServoBank) -> np.ndarray:
        return flux_derated(kt, self.beta_per_k, bank.winding_c)

    def back_emf_constant(self, ke: np.ndarray, bank: ServoBank) -> np.ndarray:
        return flux_derated(ke, self.beta_per_k, bank.winding_c)  # the same flux


@Effect.register_subclass("current_limit")
class CurrentLimit(Effect):
    """Firmware current limit: PWM duty is cut so the sensed current stays within Protection_Current.

    The servo senses its supply-side current, duty·i (see `docs/servo-model.md`), so the limit is the
    duty d at which d·(d·V − e)/R reaches the limit: the roots of V·d² − e·d − R·I_max = 0. It is a soft
    limit: the firmware can only lower duty, never force current.
    """

    channels = ("current", "load", "position", "status")

    def limit_duty(self, duty: np.ndarray, bank: ServoBank) -> np.ndarray:
        return current_limited_duty(duty, bank.v_bus, bank.emf, bank.resistance, bank.config.current_limit_a)


@Effect.register_subclass("supply_sag")
class SupplySag(Effect):
    """The shared supply's internal resistance: V_bus = V_source − R_source·I_total, seen by every servo.

    Heavy current in one joint lowers the voltage, hence the available torque, of all the others. In a
    stepped bank I_total is the last step's, taken at the bus voltage it will have now through the
    supply's conductance dI/dV = Σ d²/R (`bank.supply_conductance`): exact at a steady state, and stable
    where the plain lagged form oscillates (six stalled servos on 0.5 Ω: R·Σd²/R > 1).
    """

    channels = ("voltage", "current", "load")
    neutral = {"r_ohm": 0.0}
    r_ohm = Parameter(
        0.15,
        0.0,
        3.0,
        "Ω",
        "estimate: wall adapter plus ~1 m of bus cable (no SO-101 supply measurement is published)",
        "source plus wiring resistance",
        per_servo=False,
    )

    def bus_voltage(self, v_bus: np.ndarray, bank: ServoBank) -> np.ndarray:
        conductance = bank.supply_conductance
        if isinstance(conductance, (float, int)) and conductance == 0.0:  # a probe outside a running bank
            return sagged_bus_voltage(v_bus, self.r_ohm, bank.supply_current_a, 0.0, 0.0)
        return sagged_bus_voltage(v_bus, self.r_ohm, bank.supply_current_a, conductance, bank.v_bus)
