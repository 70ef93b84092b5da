"""The eight evaluation conditions of the TeAR paper's Table I, in the two worlds `lerobot-tear eval` runs.

(a) `action`: the paper's protocol. Telemetry is drawn once per episode from the condition's reference band
    (`degradation.profiles.STRESS_PROFILES`, the reference code's `CONDITIONS`) and held fixed; the arm
    itself stays cool and the command is degraded by the action-level model a_exec = V(C(T(a)))
    (`degradation.action_model`). TeAR and the baselines read that fixed telemetry.
(b) `physical`: the servo model degrades the twin and telemetry evolves. Each condition becomes a setting of
    the twin, drawn per episode from the same band: the servos start pre-heated to the band's temperature,
    the supply sits at the band's voltage ratio of the nominal supply, and a current condition lowers the
    arm joints' Protection_Current so that the lift's peak current reads the band's current ratio. The
    rectifiers read the twin's own telemetry through the arm's normalisation (C against the lowered limit,
    as configured on the arm).

The mapping from a band to a twin setting is ours (the paper evaluates world (a) only).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Final

import numpy as np

from lerobot_tear.degradation.action_model import stable_seed
from lerobot_tear.degradation.profiles import STRESS_PROFILES, TelemetryBand
from lerobot_tear.servo.control_table import CURRENT_LSB_A
from lerobot_tear.so101 import JOINTS
from lerobot_tear.tear.normalization import TelemetryNormalization

CONDITIONS: Final = MappingProxyType(
    {
        "cool": "cool",
        "hot": "hot",
        "stall": "stall",
        "brown": "brownout",
        "T_mod": "T_mod",
        "TC_mod": "TC_mod",
        "TV_mod": "TV_mod",
        "TCV_mod": "TCV_mod",
    }
)
"""Table I's column names → the reference band in `STRESS_PROFILES`."""
STRESSED: Final[tuple[str, ...]] = tuple(name for name in CONDITIONS if name != "cool")
"""The seven stressed conditions Δ averages over (paper Table I caption)."""
NOMINAL_CONDITION: Final = "cool"

WORLDS: Final = MappingProxyType(
    {
        "action": "(a) the paper's protocol: action-level degradation, telemetry fixed per episode",
        "physical": "(b) physical: the servo model degrades the twin, telemetry evolves",
    }
)

LIFT_PEAK_CURRENT_A: Final[float] = 0.40
"""Peak current of the busiest arm joint (elbow_flex) in a cool expert lift on the 5 V twin, ~0.4-0.5 A
(measured by us on seed 0): a physical current condition sets Protection_Current = this / C."""
OVERHEAT_MARGIN_C: Final[float] = 2.0
"""Physical temperature draws stop this far below the servo's overheat cut (Max_Temperature_Limit, 70 °C):
past the cut the firmware unloads the motor and no rectifier can act."""


def band(condition: str) -> TelemetryBand:
    """The reference telemetry band of a Table I condition."""
    if condition not in CONDITIONS:
        raise ValueError(f"condition {condition!r} is not one of the paper's {list(CONDITIONS)}")
    return STRESS_PROFILES[CONDITIONS[condition]]


def episode_telemetry(condition: str, seed: int) -> np.ndarray:
    """World (a): the episode's fixed telemetry `[6, 3]` (T °C, C, V ratios per joint), the same for every
    method (its draws depend on condition and seed only)."""
    rng = np.random.default_rng(stable_seed(seed, condition, "telemetry"))
    return band(condition).sample(rng, len(JOINTS))


@dataclass(frozen=True)
class PhysicalSetting:
    """World (b): how one episode's twin is set up for a condition (None: the twin's nominal value)."""

    initial_temperature_c: float | None
    supply_ratio: float | None
    current_ratio: float | None

    def protection_current_count(self) -> int | None:
        """The arm joints' Protection_Current register (6.5 mA counts), or None to keep the default."""
        if self.current_ratio is None:
            return None
        return max(1, round(LIFT_PEAK_CURRENT_A / self.current_ratio / CURRENT_LSB_A))

    def normalization(self, base: TelemetryNormalization) -> TelemetryNormalization:
        """`base` with the arm joints' rated current at the lowered limit (C = 1 where the firmware cuts)."""
        count = self.protection_current_count()
        if count is None:
            return base
        rated = tuple(
            rated if joint == "gripper" else count * CURRENT_LSB_A
            for joint, rated in zip(base.joints, base.rated_current_a)
        )
        return replace(base, rated_current_a=rated)


NOMINAL_BAND: Final[TelemetryBand] = STRESS_PROFILES["cool"]


def physical_setting(condition: str, seed: int, max_temperature_c: float = 70.0) -> PhysicalSetting:
    """World (b): the twin setting of `condition` for episode `seed`: one value per channel for the whole arm,
    drawn from the condition's band; a value inside the cool band keeps that channel of the twin nominal."""
    rng = np.random.default_rng(stable_seed(seed, condition, "physical"))
    values: list[float | None] = []
    for (low, high), (cool_low, cool_high) in zip(band(condition).ranges, NOMINAL_BAND.ranges):
        draw = float(rng.uniform(low, high)) if low < high else float(low)
        values.append(None if cool_low <= draw <= cool_high else draw)
    temperature, current, voltage = values
    if temperature is not None:
        temperature = min(temperature, max_temperature_c - OVERHEAT_MARGIN_C)
    return PhysicalSetting(temperature, voltage, current)
