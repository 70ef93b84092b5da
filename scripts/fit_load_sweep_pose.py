"""Fit the public SO-101 load sweep's hold pose (shoulder_lift, elbow_flex) to its measured hold duty.

    python scripts/fit_load_sweep_pose.py                  # fit on the 100 g and 800 g runs, check 500 g
    python scripts/fit_load_sweep_pose.py --fit-on=100,500  # or fit on other runs (at least two)

Why a fit: the sweep (Minko82/xlerobot-pro-data, A2/actuator_load) logs Goal_Position in raw steps but does not
publish the arms' calibration (homing offsets), so its hold pose is known only to within how well each arm was
put "in the middle of its range" when it was calibrated. The two arms, said to hold the same pose, log goals 30°
(shoulder_lift) and 41° (elbow_flex) apart, so that uncertainty is tens of degrees. At the logged goals (the MJCF
zero) the twin holds every payload about 0.02 duty too high on shoulder_lift, and its elbow_flex carries the
payload as fully as the shoulder does, while the measured elbow's duty rises only 0.64× as fast: the payload's
lever about the elbow is ≈ 0.12 m, so the real elbow sat ≈ 0.06 m ahead of the shoulder's axis.

Fitted: shoulder_lift and elbow_flex of the `load_sweep` pose, to the shoulder_lift and elbow_flex Present_Load of
the `--fit-on` runs (regression guards there); the held-out run validates them. Two loads are needed: one run
cannot tell the payload's lever about the elbow from the arm's own weight. The prediction is the hold at the
back-driven edge of the gears' friction, where the sweep's loaded joints sit (they creep down as they warm) and
where the twin settles (`gear_efficiency`): |τ_m| = (|τ_load| − K_c·(1 − K_m))/(1 + K_m),
duty = τ_m·R(T)/(kt(T)·V), with the 12 V model's own K_c, K_m, R(T), kt(T) and the twin's own gravity and payload
torques: the static balance the model-gap workflow fits a payload with (`lerobot_tear.gap.statics`:
`resting_load_torque`, `ServoModel.backdriven_hold_duty`).

Not fitted to the duty: wrist_flex. The duties hardly depend on it (the fit moves elbow_flex to keep the forearm's
and gripper's weight where the duties need it), so it is set by the one more thing the sweep shows: at 800 g the
loaded shoulder_lift sits 91 steps (8°) past its goal and still holds the duty the edge formula gives in the
unsagged pose. That puts the thread at the height of the shoulder's axis, where the arm's sag barely changes the
lever (tied 0.27 m above it, with the forearm raised, 8° of sag would lengthen the lever by ≈ 20 %). The fit
makes the tie point's height equal the axis's (`TIE_HEIGHT_WEIGHT`). `tests/sim/test_twin_physics.py` checks the
whole twin holding the sweep in this pose; `tests/sim/test_poses.py` that the pose keeps the arm off the table.
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np
from scipy.optimize import least_squares

from lerobot_tear.gap.statics import resting_load_torque
from lerobot_tear.servo.model import ServoModel
from lerobot_tear.sim.poses import LOAD_SWEEP_LOGGED
from lerobot_tear.sim.twin import So101Twin, TwinConfig
from lerobot_tear.so101 import JOINTS

SUPPLY_V = 12.0
LEVER_M = 0.186
FITTED_JOINTS = ("shoulder_lift", "elbow_flex")
"""Joints whose angles are fitted to the duty; also the joints whose duty is fitted (the sweep logs both)."""
TIED_JOINT = "wrist_flex"
"""Set so the thread is tied at the height of the shoulder's axis."""
TIE_HEIGHT_WEIGHT = 10.0
"""Residual per metre of tie-point height above the shoulder_lift axis: 1 mm weighs as much as 0.01 duty."""
START_DEG = (0.0, 50.0, -70.0)
"""Where the fit starts: the forearm pointing down and forward, the gripper level (the branch with the forearm
raised ties the thread 0.27 m above the shoulder's axis; see the module docstring)."""
MEASURED: dict[float, dict[str, tuple[float, float]]] = {
    0.1: {"shoulder_lift": (0.050, 37.0), "elbow_flex": (0.044, 37.0)},
    0.5: {"shoulder_lift": (0.118, 33.0), "elbow_flex": (0.086, 36.0)},
    0.8: {"shoulder_lift": (0.196, 33.0), "elbow_flex": (0.137, 34.0)},
}
"""Payload [kg] → joint → (Present_Load as duty, Present_Temperature [°C]) of the loaded (right) arm over the first
10 s of each hold: Minko82/xlerobot-pro-data `A2/actuator_load/load_{100,500,800}g/servo_telemetry.csv`
(`right_shoulder_lift`, `right_elbow_flex`; commit 6a7483ec)."""


class HoldPredictor:
    """The hold duty the 12 V twin needs at the back-driven edge of its gears, for a pose and a payload."""

    def __init__(self) -> None:
        self.twin = So101Twin(TwinConfig(variant="sts3215_c018", supply_v=SUPPLY_V, effects=f"payload:lever_m={LEVER_M}"))
        self.model: ServoModel = self.twin.servos.model

    def load_torque(self, q: np.ndarray, payload_kg: float) -> np.ndarray:
        """Gravity plus payload torque [N·m] on each joint with the arm at rest at `q`, the thread tied where
        its moment arm about shoulder_lift is `LEVER_M`, as the twin's `payload` effect ties it."""
        self.twin.effects.payload.mass_kg = payload_kg
        return resting_load_torque(self.twin, q)

    def tie_height(self, q: np.ndarray) -> float:
        """Height [m] of the thread's tie point above the shoulder_lift axis, the arm at rest at `q`."""
        self.load_torque(q, 0.1)
        twin, data = self.twin, self.twin.data
        tie = twin.servos.state(twin.effects.payload).attached[0]
        world = data.xpos[tie.body] + data.xmat[tie.body].reshape(3, 3) @ tie.local
        axis = mujoco.mj_name2id(twin.model, mujoco.mjtObj.mjOBJ_JOINT, "shoulder_lift")
        return float(world[2] - data.xanchor[axis][2])

    def predict(self, q: np.ndarray, payload_kg: float) -> np.ndarray:
        """Hold duty of `FITTED_JOINTS` in pose `q` with `payload_kg` on the thread, with the load's sign: positive
        where the load pushes toward higher positions (Present_Load then reads positive, as every loaded joint of
        the sweep does)."""
        torque = self.load_torque(q, payload_kg)
        joints = [JOINTS.index(joint) for joint in FITTED_JOINTS]
        temperatures = np.array([MEASURED[payload_kg][joint][1] for joint in FITTED_JOINTS])
        return self.model.backdriven_hold_duty(torque[joints], temperatures, SUPPLY_V)


def measured(payload_kg: float) -> np.ndarray:
    return np.array([MEASURED[payload_kg][joint][0] for joint in FITTED_JOINTS])


def pose_with(degrees: np.ndarray) -> np.ndarray:
    """The logged load-sweep goals with `FITTED_JOINTS` and `TIED_JOINT` at `degrees`."""
    q = LOAD_SWEEP_LOGGED.copy()
    for joint, angle in zip((*FITTED_JOINTS, TIED_JOINT), degrees):
        q[JOINTS.index(joint)] = np.radians(angle)
    return q


def fit(predictor: HoldPredictor, loads: list[float]) -> np.ndarray:
    """Angles [deg] of `FITTED_JOINTS` and `TIED_JOINT` reproducing the hold duty of `loads` (least squares)."""

    def residuals(degrees: np.ndarray) -> np.ndarray:
        q = pose_with(degrees)
        duty = [predictor.predict(q, kg) - measured(kg) for kg in loads]
        return np.concatenate([*duty, [TIE_HEIGHT_WEIGHT * predictor.tie_height(q)]])

    return least_squares(residuals, START_DEG, bounds=([-60.0, 0.0, -95.0], [60.0, 95.0, 0.0]), diff_step=1e-3).x


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fit-on", default="100,800", help="loaded runs [g] to fit on, comma-separated (at least two of 100, 500, 800)")
    args = parser.parse_args()
    used = [int(grams) / 1000 for grams in args.fit_on.split(",")]
    unknown = [kg for kg in used if kg not in MEASURED]
    if unknown:
        parser.error(f"--fit-on: no run with {unknown[0] * 1000:.0f} g; the runs are 100, 500 and 800 g")
    if len(set(used)) < 2:
        parser.error("--fit-on: name at least two runs; one cannot tell the payload's lever about the elbow from the arm's weight")
    predictor = HoldPredictor()
    degrees = fit(predictor, used)
    q = pose_with(degrees)
    fitted = ", ".join(f"{joint} {angle:+.1f}°" for joint, angle in zip((*FITTED_JOINTS, TIED_JOINT), degrees))
    print(f"fitted on the {' + '.join(f'{kg * 1000:.0f} g' for kg in used)} shoulder_lift and elbow_flex duty: {fitted}")
    print(f"thread tied {1000 * predictor.tie_height(q):+.1f} mm above the shoulder_lift axis")
    print(f"logged goals relative to the calibration's middle: {np.round(np.degrees(LOAD_SWEEP_LOGGED), 1).tolist()}°")
    print(f"{'run':>6}  {'role':<22}  " + "  ".join(f"{joint + ' meas / model':>26}" for joint in FITTED_JOINTS))
    for kg in MEASURED:
        role = "fit (regression guard)" if kg in used else "validation"
        cells = [f"{m:>16.3f} / {p:.3f}" for m, p in zip(measured(kg), predictor.predict(q, kg))]
        print(f"{kg * 1000:>4.0f} g  {role:<22}  " + "  ".join(f"{cell:>26}" for cell in cells))


if __name__ == "__main__":
    main()
