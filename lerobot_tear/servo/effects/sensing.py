"""Sensing effects: what the servo reports differs from the physical truth."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from lerobot_tear.servo.control_table import STEPS_PER_REV
from lerobot_tear.servo.effect import Effect
from lerobot_tear.servo.kernel import kernel
from lerobot_tear.servo.parameter import Parameter

if TYPE_CHECKING:
    from lerobot_tear.servo.model import Readings, ServoBank


@kernel(2)
def biased_encoder(steps: float, position_deg: float) -> float:
    """The encoder reading [steps] shifted by a constant offset [deg]."""
    return steps + position_deg * STEPS_PER_REV / 360.0


@Effect.register_subclass("sensor_bias")
class SensorBias(Effect):
    """Constant offsets in reported telemetry; a position offset also shifts where the loop holds the joint."""

    channels = ("position", "current", "voltage", "temperature")
    neutral = {"position_deg": 0.0, "current_a": 0.0, "voltage_v": 0.0, "temperature_c": 0.0}
    enabled_by_default = False
    position_deg = Parameter(0.0, -5.0, 5.0, "deg", "user setting", "encoder offset")
    current_a = Parameter(0.0, -0.5, 0.5, "A", "user setting", "current reading offset")
    voltage_v = Parameter(0.0, -1.0, 1.0, "V", "user setting", "voltage reading offset")
    temperature_c = Parameter(0.0, -10.0, 10.0, "°C", "user setting", "temperature reading offset")

    def encoder(self, steps: np.ndarray, bank: ServoBank) -> np.ndarray:
        return biased_encoder(steps, self.position_deg)

    def sensed(self, readings: Readings, bank: ServoBank) -> Readings:
        return readings.offset(
            current_a=self.current_a, voltage_v=self.voltage_v, temperature_c=self.temperature_c
        )
