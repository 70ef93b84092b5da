"""`--scenario hold`: hold a fixed pose with a weight hung from the arm, for heat-up experiments."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from lerobot_tear.servo.effects import EffectSet
from lerobot_tear.servo.effects.mechanical import Payload
from lerobot_tear.sim.poses import pose
from lerobot_tear.sim.scenarios.base import Scenario, check_payload
from lerobot_tear.sim.scenarios.segments import HangPayload, Hold, Move, ScriptContext, Segment
from lerobot_tear.sim.twin import So101Twin
from lerobot_tear.so101 import JOINTS, PITCH_JOINTS
from lerobot_tear.validation import check_number

SETTLE_RAD = np.radians(8.0)
"""The pose is reached by lowering each loaded joint its last few degrees with gravity, as a held arm
settles under a weight: the gear train's friction then helps carry the load (see coulomb_friction)."""
LOADED_JOINTS = np.array([j in PITCH_JOINTS for j in JOINTS], dtype=float)


@Scenario.register_subclass("hold")
@dataclass
class HoldScenario(Scenario):
    """Move to `pose`, hang `payload_kg` on a thread `lever_m` (horizontal moment arm) from
    `payload_joint`'s axis, and hold until the session ends.

    Reproduces the public SO-101 load sweep (12 V supply, 24.4 °C, 0.1/0.5/0.8 kg at 0.186 m from
    shoulder_lift, in its `load_sweep` pose), e.g.:
        lerobot-tear sim-record --scenario.type=hold --scenario.pose=load_sweep --scenario.payload_kg=0.8 --variant=sts3215_c018
            --ambient_c=24.4 --initial_temperature_c=33 --duration=1800 --out=hold_800g.parquet
    """

    # Named pose to hold: upright, straight_out, ready, home or load_sweep (see lerobot_tear/sim/poses.py).
    pose: str = "upright"
    # Mass hung on the thread [kg]; 0 holds the bare arm.
    payload_kg: float = 0.0
    # Horizontal distance from the payload joint's axis to the thread [m].
    lever_m: float = 0.186
    # Joint the moment arm is measured from: shoulder_lift, elbow_flex or wrist_flex.
    payload_joint: str = "shoulder_lift"
    # Seconds to reach the pose, and to lower the weight onto the arm.
    move_s: float = 3.0
    hang_s: float = 2.0

    def __post_init__(self) -> None:
        pose(self.pose)  # an unknown pose name fails here, listing the known ones
        check_payload(self.payload_kg, self.lever_m)
        Payload(joint=self.payload_joint)  # an unknown joint fails here, listing the pitch joints
        check_number("scenario.move_s", self.move_s, 0.0, unit="s", above_low=True)
        check_number("scenario.hang_s", self.hang_s, 0.0, unit="s")

    def configure(self, effects: EffectSet) -> None:
        if self.payload_kg > 0:
            effects.apply({"payload": {"enabled": True, "mass_kg": self.payload_kg, "lever_m": self.lever_m, "joint": self.payload_joint}})

    def start(self, twin: So101Twin) -> None:
        twin.payload_fraction = 0.0  # hung by a HangPayload segment, not from the first tick

    def episodes(self, rng: np.random.Generator) -> Iterator[list[Segment]]:
        target = pose(self.pose)

        def above(context: ScriptContext) -> np.ndarray:
            return target - SETTLE_RAD * np.sign(context.gravity_torque(target)) * LOADED_JOINTS

        segments: list[Segment] = [Move(above, self.move_s), Move(target, 1.0)]
        if self.payload_kg > 0:
            segments.append(HangPayload(duration_s=self.hang_s + 1.0, ramp_s=self.hang_s))
        segments.append(Hold(duration_s=float("inf")))
        yield segments
