"""Named arm poses for the twin's scripted scenarios, in MJCF joint angles [rad].

`tests/sim/test_poses.py` keeps them honest against the MJCF (e.g. that `straight_out` really is
horizontal). The gripper angles come from the MJCF's jaw geometry (sim_assets/so101/so101.xml).
"""

from __future__ import annotations

from typing import Final

import numpy as np

from lerobot_tear.servo.model import ENCODER_ZERO, STEPS_PER_RAD
from lerobot_tear.so101 import JOINTS

GRIPPER_CLOSED: Final = -0.174533
"""Jaw pads touch (LeRobot gripper 0)."""
GRIPPER_CUBE: Final = 0.1346
"""Pads parallel 25 mm apart: just closed on the scene's cube."""
GRIPPER_OPEN: Final = 1.0
"""Wide enough to pass around the cube with margin."""

LOAD_SWEEP_LOGGED: Final = (np.array([1974, 2049, 2097, 1976, 2114, ENCODER_ZERO]) - ENCODER_ZERO) / STEPS_PER_RAD
"""The loaded arm's Goal_Position in the public SO-101 load sweep (Minko82/xlerobot-pro-data, A2/actuator_load),
relative to the calibration's middle (the MJCF zero); the gripper at its zero. The sweep does not publish the
arm's calibration, so these are the joint angles only up to how well the arm was put in the middle of its range."""
LOAD_SWEEP_FITTED_DEG: Final = {"shoulder_lift": 8.9, "elbow_flex": 52.3, "wrist_flex": -69.1}
"""The `load_sweep` pose [deg] where it departs from the logged goals, by `python scripts/fit_load_sweep_pose.py`:
shoulder_lift and elbow_flex fitted to the 100 g and 800 g runs' shoulder_lift and elbow_flex Present_Load (a
regression guard on those runs; the 500 g run validates them); wrist_flex set so the thread is tied at the height
of the shoulder's axis, where the loaded arm's measured sag (8° at 800 g) leaves the lever unchanged. The upper arm
leans 23° forward, the forearm points down and forward, the gripper is level, 12 cm above the table."""


def _load_sweep_pose() -> np.ndarray:
    q = LOAD_SWEEP_LOGGED.copy()
    for joint, degrees in LOAD_SWEEP_FITTED_DEG.items():
        q[JOINTS.index(joint)] = np.radians(degrees)
    return q


POSES: Final[dict[str, np.ndarray]] = {
    # The scene's `home` keyframe: folded rest pose.
    "home": np.array([0.0, -1.57, 1.45, 0.2, 0.0, GRIPPER_CLOSED]),
    # Every joint at its zero (the middle of its range): upper arm leaning 14° forward, forearm level.
    "upright": np.zeros(len(JOINTS)),
    # Upper arm, forearm and gripper level and pointing forward: the largest gravity load on the shoulder.
    "straight_out": np.radians([0.0, 76.03, -73.31, -5.73, 0.0, 0.0]),
    # A raised working pose, TCP 17 cm over the table: the centre of the multisine motion.
    "ready": np.radians([0.0, -30.0, 20.0, 40.0, 0.0, 20.0]),
    # The public SO-101 load sweep's hold: the loaded arm's logged goals, shoulder_lift, elbow_flex and wrist_flex fitted.
    "load_sweep": _load_sweep_pose(),
}


def pose(name: str) -> np.ndarray:
    """A copy of a named pose; unknown names raise with the list of known ones."""
    try:
        return POSES[name].copy()
    except KeyError:
        raise ValueError(f"unknown pose {name!r}; known poses: {', '.join(POSES)}") from None
