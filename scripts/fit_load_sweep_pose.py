"""Fit the shoulder_lift angle of the public SO-101 load sweep's hold pose to its measured hold duty.

    python scripts/fit_load_sweep_pose.py                  # fit on the 100 g run, check 500 g and 800 g
    python scripts/fit_load_sweep_pose.py --fit-on=100,800  # or fit on other runs

Why a fit: the sweep (Minko82/xlerobot-pro-data, A2/actuator_load) logs Goal_Position in raw steps but does not
publish the arms' calibration (homing offsets), so its hold pose is known only to within how well each arm was
put "in the middle of its range" when it was calibrated. The two arms, said to hold the same pose, log goals 30°
(shoulder_lift) and 41° (elbow_flex) apart, so that uncertainty is tens of degrees. At the logged goals (the
MJCF zero, `upright`) the twin's own arm puts 0.54 N·m on shoulder_lift and the twin holds every payload about
0.02 duty above the measured arm, while the rise per payload (set by the gears' back-driven efficiency, derived
from the datasheet) is right: that is the shoulder's angle. One number, fitted to one run.

Fitted: shoulder_lift of the `load_sweep` pose (the other joints keep their logged goals), to the 100 g run's
shoulder_lift Present_Load (a regression guard there); the other runs and elbow_flex are validations. The
prediction is the hold at the back-driven edge of the gears' friction, where the sweep's loaded joints sit (they
creep down as they warm) and where the twin settles (`gear_efficiency`):
|τ_m| = (|τ_load| − K_c·(1 − K_m))/(1 + K_m), duty = τ_m·R(T)/(kt(T)·V), with the 12 V model's own K_c, K_m,
R(T), kt(T) and the twin's own gravity and payload torques. `tests/sim/test_twin_physics.py` checks the whole
twin holding the sweep in this pose.
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.optimize import least_squares

from lerobot_tear.servo.effects.mechanical import backdriven_motor_torque
from lerobot_tear.servo.model import ServoModel
from lerobot_tear.sim.poses import LOAD_SWEEP_LOGGED, pose
from lerobot_tear.sim.twin import So101Twin, TwinConfig
from lerobot_tear.so101 import JOINTS

SUPPLY_V = 12.0
LEVER_M = 0.186
FITTED_JOINT = "shoulder_lift"
REPORTED_JOINTS = ("shoulder_lift", "elbow_flex")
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
        twin = self.twin
        twin.effects.payload.mass_kg = payload_kg
        twin.set_joint_state(0, q)
        twin.attach_payload()
        gravity = -twin.data.qfrc_bias[: len(JOINTS)]
        return gravity + twin.servos.external_torque()[0]

    def duty(self, torque_nm: np.ndarray, temperature_c: np.ndarray) -> np.ndarray:
        """Duty holding `torque_nm` at the back-driven edge (`backdriven_motor_torque`), with the load's sign:
        positive where the load pushes toward higher positions (Present_Load then reads positive, as every loaded
        joint of the sweep does)."""
        motor_nm = np.sign(torque_nm) * backdriven_motor_torque(self.model.effects, torque_nm)
        resistance, kt = self.model.motor_constants(temperature_c)
        return motor_nm * resistance / (kt * SUPPLY_V)

    def predict(self, shoulder_deg: float, payload_kg: float) -> np.ndarray:
        """Hold duty of `REPORTED_JOINTS` in the load-sweep pose with shoulder_lift at `shoulder_deg`."""
        q = pose("load_sweep")
        q[JOINTS.index(FITTED_JOINT)] = np.radians(shoulder_deg)
        torque = self.load_torque(q, payload_kg)
        joints = [JOINTS.index(joint) for joint in REPORTED_JOINTS]
        temperatures = np.array([MEASURED[payload_kg][joint][1] for joint in REPORTED_JOINTS])
        return self.duty(torque[joints], temperatures)


def measured(payload_kg: float) -> np.ndarray:
    return np.array([MEASURED[payload_kg][joint][0] for joint in REPORTED_JOINTS])


def fit(predictor: HoldPredictor, loads: list[float]) -> float:
    """shoulder_lift [deg] that reproduces its hold duty in `loads` (least squares)."""
    column = REPORTED_JOINTS.index(FITTED_JOINT)

    def residuals(angle: np.ndarray) -> np.ndarray:
        return np.array([predictor.predict(float(angle[0]), kg)[column] - measured(kg)[column] for kg in loads])

    return float(least_squares(residuals, [0.0], bounds=([-40.0], [40.0])).x[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fit-on", default="100", help="loaded runs [g] to fit on, comma-separated (100, 500, 800)")
    args = parser.parse_args()
    used = [int(grams) / 1000 for grams in args.fit_on.split(",")]
    unknown = [kg for kg in used if kg not in MEASURED]
    if unknown:
        parser.error(f"--fit-on: no run with {unknown[0] * 1000:.0f} g; the runs are 100, 500 and 800 g")
    predictor = HoldPredictor()
    angle = fit(predictor, used)
    print(f"fitted on the {' + '.join(f'{kg * 1000:.0f} g' for kg in used)} shoulder_lift duty: shoulder_lift {angle:+.1f}°")
    print(f"logged goals relative to the calibration's middle: {np.round(np.degrees(LOAD_SWEEP_LOGGED), 1).tolist()}°")
    print(f"{'run':>6}  {'shoulder_lift':<24}  {'meas / model':>14}  {'elbow_flex':<24}  {'meas / model':>14}")
    for kg in MEASURED:
        predicted = predictor.predict(angle, kg)
        cells = []
        for joint, m, p in zip(REPORTED_JOINTS, measured(kg), predicted):
            role = "fit (regression guard)" if joint == FITTED_JOINT and kg in used else "validation"
            cells.append(f"{role:<24}  {m:>6.3f} / {p:.3f}")
        print(f"{kg * 1000:>4.0f} g  " + "  ".join(cells))


if __name__ == "__main__":
    main()
