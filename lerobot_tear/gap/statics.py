"""The static torque balance of held rows: a hold's load and current predicted from its measured pose.

A joint at rest under a weight does not show the weight in its motion: the gears' friction holds it where it
sagged, so a free-running replay restarted from the measured (already sagged) position predicts the same duty
with or without the weight in the model, and a hung payload cannot be fitted that way. What the weight does
show is the torque the servo needs to hold it, in Present_Load and Present_Current. This module predicts both
teacher-forced from the measured pose, row by row on the rows where the whole arm is at rest:

    τ_load = gravity of the arm at the measured joint angles + the effects' external torques (a payload)
    |τ_m|  = (|τ_load|·(1 − K_e) − K_c·(1 − K_m)) / (1 + K_m)       (the back-driven edge of the gear train)
    duty   = τ_m · R(T_w) / (kt(T_w) · V),   Present_Current = |duty · duty·V / R(T_w)|

The edge is where a load that sagged the joint comes to rest: the friction budget of `gear_efficiency`
(Rhoban/bam's directional model, Duclusaud et al. ICRA 2025) solved for the motor torque at which the load
starts to back-drive the motor, with `coulomb_friction`'s K_c. The public SO-101 load sweep's loaded joints sit
there (they creep down as they warm), and so does the twin when a weight is hung on it. A joint that was driven
up into its hold sits at the other edge; such holds need motion before them and are not told apart here.
Neither `thermal_friction`'s grease scaling nor the firmware's loop enters: the balance is the physics of the
hold, not of how it was reached.

A hold rests a little above the edge, not on it: the position loop raises the duty one encoder step at a time
as the joint creeps, and the joint slips only once the load passes the edge by a margin. In the twin's 20 min
hold of 0.8 kg at 12 V (`tests/gap/test_hold.py`) shoulder_lift and elbow_flex slip at 0.005–0.007 duty above
the edge and rest 0.007–0.0095 above it, the same 0.040 N·m of motor torque at both joints, so the duty above
the edge grows with R(T_w)/kt(T_w) as the servo warms. A payload's torque is fitted at the edge (a constant
torque of rest would alias with it). An effect that changes the held duty as the servo warms (`kt_derating`)
is fitted with that torque of rest left free (`rest_fitted_on`): a constant motor torque per joint, fitted by
least squares to the measured duty of the training holds for each model and candidate, so that only how the
held duty changes with temperature identifies the effect (left as a constant duty, the offset's growth made a
fit of the torque constant's coefficient 19 % high; as a torque, 8 %).

Gravity comes from the twin's own MJCF (MuJoCo's bias force at zero speed) and a payload's torque from the
`payload` effect's own attachment (`Payload.attach`), both by `resting_load_torque`, computed once per distinct
pose and per unit mass, since the torque is linear in the mass. The duty is `ServoModel.backdriven_hold_duty`;
`scripts/fit_load_sweep_pose.py` fits the load sweep's pose with the same two functions.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from lerobot_tear.drivers.codec import So101Codec, make_follower
from lerobot_tear.drivers.twin import TWIN_ROBOT_ID
from lerobot_tear.gap.data import GapData
from lerobot_tear.gap.replay import clone
from lerobot_tear.gap.score import PROTECTION_BITS
from lerobot_tear.paths import CALIBRATION
from lerobot_tear.servo.control_table import PRESENT_LOAD_SIGN
from lerobot_tear.servo.effects.mechanical import PayloadOutOfReach
from lerobot_tear.servo.model import OperatingConditions, ServoModel
from lerobot_tear.servo.replay import predicted_sensed_current_a, teacher_forced
from lerobot_tear.servo.vector import ParameterVector
from lerobot_tear.sim.replay import joint_angles
from lerobot_tear.sim.twin import So101Twin, TwinConfig

STATIC_CHANNELS = ("load", "current")
REST_SPEED_DEG_S = 2.0
"""A joint moving slower than this (and its goal too) is at rest."""
SETTLE_S = 10.0
"""The whole arm must have been at rest this long before a row is a hold. The balance assumes the back-driven
edge, where a loaded hold comes to rest as it sags; a pause within a motion session can rest anywhere in the
friction band (after the identification session's 8 s gravity hold, a payload absorbed that offset and was
named in data with only a hidden latency), so pauses shorter than this are not holds."""
POSE_RESOLUTION_RAD = 1e-3
"""Poses closer than this share one gravity computation."""


def resting_load_torque(twin: So101Twin, q: np.ndarray) -> np.ndarray:
    """[joints] torque [N·m] on each joint of `twin`'s arm at rest at joint angles `q` [rad]: gravity (MuJoCo's
    bias force at zero speed) plus the external torques of its effects, an enabled payload tied where this pose
    gives it its lever (`PayloadOutOfReach` where the pose offers none)."""
    twin.set_joint_state(0, q)
    gravity = -twin.data.qfrc_bias[: len(q)]
    if twin.effects.payload.enabled:
        twin.attach_payload()
    return gravity + twin.servos.external_torque()[0]


def held_rows(data: GapData) -> np.ndarray:
    """[rows] bool: every joint at rest with a still goal for the last `SETTLE_S`, and no protection acting."""
    t = data.time_s
    speed = np.abs(np.nan_to_num(data.channel("vel"), nan=np.inf))
    goal_speed = np.abs(np.gradient(data.channel("goal_pos"), t, axis=0)) if len(t) > 1 else np.zeros_like(speed)
    still = ((speed < REST_SPEED_DEG_S) & (goal_speed < REST_SPEED_DEG_S)).all(axis=1)
    status = np.nan_to_num(data.channel("status")).astype(np.int64)
    still &= ~((status & PROTECTION_BITS) != 0).any(axis=1)
    episode = data.episode_index
    rested_s = np.zeros(len(t))
    # a rest that began at the episode's first row counts as settled: a log that starts in a hold (the load
    # sweep) shows no motion before it
    from_start = np.zeros(len(t), dtype=bool)
    for i in range(len(t)):
        continues = i > 0 and episode[i] == episode[i - 1] and still[i - 1]
        if still[i] and continues:
            rested_s[i] = rested_s[i - 1] + t[i] - t[i - 1]
            from_start[i] = from_start[i - 1]
        else:
            from_start[i] = still[i] and (i == 0 or episode[i] != episode[i - 1])
    return still & ((rested_s >= SETTLE_S) | from_start)


class HoldBalance:
    """Teacher-forced load and current of the held rows of one `GapData` (module docstring)."""

    def __init__(self, data: GapData, twin: TwinConfig, rest_fitted_on: np.ndarray | None = None) -> None:
        """`rest_fitted_on`: [rows] bool, the rows (held ones among them) whose measured duty fits each joint's
        torque of rest above the edge (module docstring); None: every hold at the edge."""
        self.data = data
        self.twin_config = twin
        self.rows = held_rows(data)
        self.rest_fitted_on = None if rest_fitted_on is None else (np.asarray(rest_fitted_on, dtype=bool) & self.rows)[self.rows]
        codec = So101Codec(make_follower("replay", TWIN_ROBOT_ID, CALIBRATION).bus)
        q = joint_angles(data.channel("pos")[self.rows], codec) if self.rows.any() else np.zeros((0, len(data.joints)))
        keys = np.round(q / POSE_RESOLUTION_RAD).astype(np.int64)
        _, first, self._pose_of_row = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        self._poses = q[first]
        self._twin: So101Twin | None = None
        self._gravity: np.ndarray | None = None
        self._unit_payload: dict[tuple[str, float], np.ndarray] = {}
        voltage = data.channel("voltage")
        usable = np.array([data.is_usable(j, "voltage") for j in data.joints])
        self._voltage = np.where(usable[None] & np.isfinite(voltage), voltage, data.conditions.supply_v)

    # --- torques per distinct pose -------------------------------------------------------------------------------
    def _arm(self) -> So101Twin:
        if self._twin is None:
            self._twin = So101Twin(replace(self.twin_config, effects="", model=None))
        return self._twin

    def gravity(self) -> np.ndarray:
        """[poses, joints] torque [N·m] gravity puts on each joint of the bare arm at rest."""
        if self._gravity is None:
            twin = self._arm()
            self._gravity = np.array([resting_load_torque(twin, q) for q in self._poses]).reshape(self._poses.shape)
        return self._gravity

    def unit_payload(self, joint: str, lever_m: float) -> np.ndarray:
        """[poses, joints] torque [N·m] of 1 kg hung `lever_m` from `joint` (NaN where the pose offers no such lever)."""
        key = (joint, round(float(lever_m), 6))
        if key not in self._unit_payload:
            model = clone(self._arm().servos.model)
            payload = model.effects["payload"]
            payload.enabled = True
            payload.choose("joint", joint)
            payload.mass_kg, payload.lever_m = 1.0, float(lever_m)
            twin = So101Twin(replace(self.twin_config, effects="", model=None), servo_model=model)
            out = np.full((len(self._poses), len(self.data.joints)), np.nan)
            for k, (q, gravity) in enumerate(zip(self._poses, self.gravity())):
                try:
                    out[k] = resting_load_torque(twin, q) - gravity
                except PayloadOutOfReach:
                    continue
            self._unit_payload[key] = out
        return self._unit_payload[key]

    def reachable(self, model: ServoModel) -> np.ndarray:
        """[rows] bool: the held rows whose pose offers `model`'s payload its lever (all held rows without one)."""
        out = self.rows.copy()
        payload = model.effects["payload"]
        if payload.enabled and self.rows.any():
            unit = self.unit_payload(payload.joint, float(np.mean(payload.lever_m)))
            out[self.rows] = np.isfinite(unit).all(axis=1)[self._pose_of_row]
        return out

    def load_torque(self, model: ServoModel) -> np.ndarray:
        """[held rows, joints] gravity plus the enabled payload's torque under `model`."""
        torque = self.gravity()
        payload = model.effects["payload"]
        if payload.enabled:
            mass = float(np.mean(payload.mass_kg))
            if mass != 0.0:
                torque = torque + mass * self.unit_payload(payload.joint, float(np.mean(payload.lever_m)))
        return torque[self._pose_of_row]

    # --- predictions -----------------------------------------------------------------------------------------------
    def predict(self, model: ServoModel, vector: ParameterVector | None = None,
                candidates: np.ndarray | None = None) -> dict[str, np.ndarray]:  # fmt: skip
        """Load and current [K, rows, joints] of every row (NaN off the held rows), for `model` or K candidates of
        `vector`'s entries."""
        models = [model] if candidates is None else [self._with(model, vector.names, values) for values in candidates]
        n_rows, n_joints = len(self.data.log), len(self.data.joints)
        out = {c: np.full((len(models), n_rows, n_joints), np.nan) for c in STATIC_CHANNELS}
        if not self.rows.any():
            return out
        conditions = OperatingConditions(self.data.conditions.supply_v, self.data.conditions.ambient_c)
        for k, m in enumerate(models):
            winding = teacher_forced(self.data.log, m, ("temperature",), conditions=conditions).winding_c
            winding = np.asarray(winding)[self.rows]
            torque = self.load_torque(m)
            voltage = self._voltage[self.rows]
            # the motor's duty opposes the load: Present_Load = PRESENT_LOAD_SIGN · duty reads with the load's sign
            motor_duty = -m.backdriven_hold_duty(torque, winding, voltage)
            if self.rest_fitted_on is not None:
                resistance, kt = m.motor_constants(winding)
                duty_per_nm = resistance / (kt * voltage)
                motor_duty = motor_duty + np.sign(motor_duty) * self._rest_torque(motor_duty, duty_per_nm) * duty_per_nm
            out["load"][k, self.rows] = PRESENT_LOAD_SIGN * motor_duty
            current = predicted_sensed_current_a(m, motor_duty, voltage, 0.0, winding)
            out["current"][k, self.rows] = np.abs(current)
        return out

    def _rest_torque(self, motor_duty: np.ndarray, duty_per_nm: np.ndarray) -> np.ndarray:
        """[joints] the motor torque [N·m] above the edge that best fits the measured |duty| of the `rest_fitted_on`
        holds (least squares; 0 for a joint with none)."""
        fit = self.rest_fitted_on
        measured = np.abs(self.data.channel("load")[self.rows][fit])
        excess, per_nm = measured - np.abs(motor_duty[fit]), np.broadcast_to(duty_per_nm, motor_duty.shape)[fit]
        ok = np.isfinite(excess) & np.isfinite(per_nm)
        numerator = np.where(ok, excess * per_nm, 0.0).sum(axis=0)
        denominator = np.where(ok, per_nm**2, 0.0).sum(axis=0)
        return np.divide(numerator, denominator, out=np.zeros_like(numerator), where=denominator > 0)

    @staticmethod
    def _with(model: ServoModel, names: list[str], values: np.ndarray) -> ServoModel:
        copy = clone(model)
        ParameterVector.from_names(copy, names).set(np.asarray(values, dtype=float))
        return copy
