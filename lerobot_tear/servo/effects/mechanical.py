"""Mechanical effects of the gear train and the arm: friction, backlash and a hung payload."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from lerobot_tear.servo.effect import REFERENCE_TEMPERATURE_C, Effect
from lerobot_tear.servo.kernel import kernel
from lerobot_tear.servo.parameter import Parameter
from lerobot_tear.so101 import PITCH_JOINTS

if TYPE_CHECKING:
    from lerobot_tear.servo.effects import EffectSet
    from lerobot_tear.servo.model import ServoBank

GRAVITY_M_S2 = 9.81


@kernel(2)
def added_friction(value: float, extra: float) -> float:
    """A friction (or damping) term added to the budget so far: constant Coulomb or viscous friction."""
    return value + extra


@kernel(7)
def gear_mesh_friction(
    limit: float, motor_torque: float, viscous: float, qd: float, motor_coeff: float, external_coeff: float, load: float
) -> float:  # fmt: skip
    """BAM's load-dependent friction budget on top of the no-load losses `limit` + `viscous`·|ω|: the mesh loss
    K_m·τ_t of the transmitted motor torque and K_e·τ_e of the external torque (see `GearEfficiency`)."""
    no_load = limit + viscous * np.abs(qd)
    transmitted = math.copysign(np.maximum(np.abs(motor_torque) - no_load, 0.0), motor_torque)
    return limit + np.abs(motor_coeff * transmitted + external_coeff * load)


@kernel(3)
def grease_scaled(value: float, beta_per_k: float, case_c: float) -> float:
    """A friction term as the grease thins: scaled by max(0, 1 + β·(T_case − 25 °C))."""
    return value * np.maximum(0.0, 1.0 + beta_per_k * (case_c - REFERENCE_TEMPERATURE_C))


@Effect.register_subclass("coulomb_friction")
class CoulombFriction(Effect):
    """Constant (Coulomb) friction of the motor and gear train, whatever they carry: BAM's K_c.

    With `viscous_friction` it is the no-load loss the motor pays to turn the unloaded output; the loss that
    grows with the torque the gears carry is `gear_efficiency`.
    """

    channels = ("position", "load", "current")
    neutral = {"base_nm": 0.0}
    base_nm = Parameter(0.052, 0.0, 0.5, "N·m", "Rhoban/bam m1.json friction_base (STS3215 7.4 V)", "unloaded friction")

    def friction(self, limit: np.ndarray, bank: ServoBank) -> np.ndarray:
        return added_friction(limit, self.base_nm)


@Effect.register_subclass("gear_efficiency")
class GearEfficiency(Effect):
    """Gear-train efficiency: mesh friction in proportion to the torque the gears transmit, larger when the
    motor drives the load than when the load back-drives the motor.

    The friction budget of Rhoban/bam's directional load-dependent model M5 (Duclusaud et al., "Extended
    Friction Models for the Physics Simulation of Servo Actuators", ICRA 2025, and `bam/model.py`
    `compute_frictions`, without its Stribeck terms), on the torque the gears transmit:

        τ_f ≤ K_c + K_v·|ω| + |K_m·τ_t − K_e·τ_e|,   τ_t = sign(τ_m)·max(0, |τ_m| − K_c − K_v·|ω|)

    τ_m is the motor torque, τ_t the part of it left after the no-load losses (`coulomb_friction`,
    `viscous_friction`), τ_e the external torque on the joint (gravity, payload, contacts; −`bank.load_nm`).
    The simulator clips the stopping torque to this budget, so whoever drives, the other side sees

        forward (motor drives):        τ_out = η_f·τ_t,   η_f = (1 − K_m)/(1 + K_e)
        back-driven (load drives):     τ_m  = η_b·τ_load, η_b = (1 − K_e)/(1 + K_m)

    and a load between the two edges is held by the gears. Unlike a friction proportional to gravity alone,
    it loses torque against contacts, stops and inertia too. BAM's directional fits of comparable servos put
    nearly all of it on the motor side (MX-64 M5/M6: K_m 0.31–0.38, K_e ≈ 0; XL330: K_m 0.27–0.29, K_e ≈ 0;
    MX-106: K_m 0.2, K_e 0.02, `bam/params/*/m5.json`, `m6.json`), as do these defaults.
    """

    channels = ("position", "velocity", "load", "current")
    neutral = {"motor_coeff": 0.0, "external_coeff": 0.0}
    motor_coeff = Parameter(
        0.40, 0.0, 0.9, "",
        "derived: the STS3215 C001 datasheet stall torque, 19.5 kg·cm at 7.4 V (DFRobot / TheRobotStudio "
        "SO-ARM100 README), against BAM's kt·duty_max·V/R = 3.25 N·m: η_f = 0.60",
        "K_m: mesh friction per N·m of transmitted motor torque (BAM load_friction_motor)",
    )  # fmt: skip
    external_coeff = Parameter(
        0.0, 0.0, 0.9, "",
        "BAM's directional fits of comparable servos (MX-64, XL330: ≈ 0); the public SO-101 load sweep's "
        "hold duty is reproduced with 0",
        "K_e: mesh friction per N·m of external torque (BAM load_friction_external)",
    )  # fmt: skip

    @property
    def forward_efficiency(self) -> np.ndarray | float:
        """η_f: output torque per transmitted motor torque while the motor drives."""
        return (1.0 - self.motor_coeff) / (1.0 + self.external_coeff)

    @property
    def backdriven_efficiency(self) -> np.ndarray | float:
        """η_b: motor torque per load torque at the edge where the load starts to back-drive the motor."""
        return (1.0 - self.external_coeff) / (1.0 + self.motor_coeff)

    def friction(self, limit: np.ndarray, bank: ServoBank) -> np.ndarray:
        return gear_mesh_friction(
            limit, bank.motor_torque_nm, bank.viscous_nm_s_per_rad, bank.qd, self.motor_coeff, self.external_coeff,
            bank.load_nm,
        )  # fmt: skip


@Effect.register_subclass("viscous_friction")
class ViscousFriction(Effect):
    """Viscous friction of the gear train: −b·ω."""

    channels = ("velocity", "load", "current")
    neutral = {"b_nm_s_per_rad": 0.0}
    b_nm_s_per_rad = Parameter(
        0.059, 0.0, 1.0, "N·m·s/rad", "Rhoban/bam m1.json friction_viscous (STS3215 7.4 V)", "viscous coefficient"
    )

    def damping(self, b: np.ndarray, bank: ServoBank) -> np.ndarray:
        return added_friction(b, self.b_nm_s_per_rad)


@Effect.register_subclass("thermal_friction")
class ThermalFriction(Effect):
    """Gear grease thins as the servo warms: friction scales by (1 + β·(T_case − 25 °C)), floored at 0."""

    channels = ("velocity", "load", "current")
    neutral = {"beta_per_k": 0.0}
    enabled_by_default = False
    beta_per_k = Parameter(
        -0.004, -0.02, 0.02, "1/K", "estimate: grease viscosity falls a few %/K (no STS3215 data)", "friction tempco"
    )

    def friction(self, limit: np.ndarray, bank: ServoBank) -> np.ndarray:
        return grease_scaled(limit, self.beta_per_k, bank.case_c)

    def damping(self, b: np.ndarray, bank: ServoBank) -> np.ndarray:
        return grease_scaled(b, self.beta_per_k, bank.case_c)


@kernel(2)
def backlash_side(offset_rad: float, half_gap_rad: float) -> float:
    """+1 / −1 where the gear teeth touch on that side, 0 inside the gap (the motor-side offset within ±half)."""
    if offset_rad >= half_gap_rad:
        return 1.0
    return -1.0 if offset_rad <= -half_gap_rad else 0.0


@kernel(4)
def backlash_free_speed(rotor_speed: float, dt: float, torque_nm: float, armature_kg_m2: float) -> float:
    """The rotor's speed [rad/s] after `dt` turning freely under the motor torque (the teeth apart)."""
    return rotor_speed + dt * torque_nm / armature_kg_m2


@kernel(5)
def backlash_offset(offset_rad: float, half_gap_rad: float, dt: float, rotor_speed: float, joint_speed: float) -> float:
    """The motor-side offset [rad] after `dt` of the rotor turning against the joint, bounded by the gap."""
    return np.minimum(half_gap_rad, np.maximum(-half_gap_rad, offset_rad + dt * (rotor_speed - joint_speed)))


CONTACT_DUTY = 0.01
"""|duty| from which its sign tells a restarted replay which side of the backlash the teeth touch (ten counts of
Present_Load; below it the reset's side is kept)."""


@Effect.register_subclass("backlash")
class Backlash(Effect):
    """Gear backlash: when the motor torque reverses, the motor crosses a gap before it drives the output.

    Modelled with a motor-side angle offset φ ∈ [−gap/2, gap/2]; while φ is inside the gap no torque
    reaches the output and the rotor (armature inertia) accelerates on its own. The output keeps its
    reflected armature inertia throughout (a small approximation while the gap is open).
    """

    channels = ("position", "load", "current")
    neutral = {"gap_deg": 0.0}
    enabled_by_default = False
    gap_deg = Parameter(0.9, 0.0, 3.0, "deg", "spec ≤ 0.5°; 0.87–1° measured (SO-ARM100#134)", "total play")

    def reset(self, bank: ServoBank) -> None:
        state = bank.state(self)
        state.offset_rad = np.broadcast_to(np.radians(self.gap_deg) / 2.0, bank.shape).copy()
        state.rotor_speed = np.zeros(bank.shape)

    def reset_env(self, bank: ServoBank, env: int) -> None:
        state = bank.state(self)
        state.offset_rad[env] = np.broadcast_to(np.radians(self.gap_deg) / 2.0, bank.shape)[env]
        state.rotor_speed[env] = 0.0

    def restore_env(self, bank: ServoBank, env: int, logged: dict[str, np.ndarray]) -> None:
        """The teeth touch on the side the motor drives, the sign of the logged duty (where it is clear of the
        reading's noise): restarted on the other side, a gravity-loaded joint falls through the whole play first,
        and its friction then holds it there (a 1.5° play on shoulder_lift, the model that recorded a log replaying it:
        0.65° RMS position residual restarted on the reset's side, 0.07° on the logged duty's)."""
        duty = logged.get("duty")
        if duty is None:
            return
        duty = np.nan_to_num(np.asarray(duty, dtype=float))
        side = np.where(np.abs(duty) >= CONTACT_DUTY, np.sign(duty), 1.0)
        bank.state(self).offset_rad[env] = side * np.broadcast_to(self.half_gap_rad, bank.shape)[env]

    @property
    def half_gap_rad(self) -> float | np.ndarray:
        """Half the play [rad]: the motor-side offset's bound either way."""
        return np.radians(self.gap_deg) / 2.0

    def motor_speed(self, speed: np.ndarray, bank: ServoBank) -> np.ndarray:
        state = bank.state(self)
        return np.where(backlash_side(state.offset_rad, self.half_gap_rad) != 0.0, speed, state.rotor_speed)

    def transmit(self, torque: np.ndarray, bank: ServoBank) -> np.ndarray:
        state, half = bank.state(self), self.half_gap_rad
        # teeth in contact and pushing (with no play, always): the gears transmit
        pushing = (backlash_side(state.offset_rad, half) * torque > 0.0) | (np.asarray(half) <= 0.0)
        free_speed = backlash_free_speed(state.rotor_speed, bank.dt, torque, bank.motor.armature_kg_m2)
        offset = backlash_offset(state.offset_rad, half, bank.dt, free_speed, bank.qd)
        state.rotor_speed = np.where(pushing, bank.qd, free_speed)
        state.offset_rad = np.where(pushing, state.offset_rad, offset)
        return np.where(pushing, torque, 0.0)


class PayloadOutOfReach(ValueError):
    """No point of the arm has the payload's moment arm in the current pose."""


class ArmKinematics(Protocol):
    """What an effect that pushes on the arm needs from the rigid-body simulator (the twin provides it)."""

    def chain_points(self, env: int, joint: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[int]]:
        """(anchor [3], axis [3], points [k, 3], bodies [k − 1]): the joint's axis and the points along the arm
        from it to the tool frame (joint anchors, then the TCP); segment i belongs to body `bodies[i]`."""

    def to_local(self, env: int, body: int, world: np.ndarray) -> np.ndarray:
        """A world point in the frame of `body`."""

    def point_force_torque(self, env: int, body: int, local: np.ndarray, force: np.ndarray) -> np.ndarray:
        """Joint torques [N·m, one per servo] of a world-frame force [N] acting at a point fixed in `body`."""


@dataclass
class _Attachment:
    body: int
    local: np.ndarray
    weight_n: np.ndarray


@Effect.register_subclass("payload")
class Payload(Effect):
    """A weight hung on a thread from the arm, `lever_m` (horizontal moment arm) from a joint's axis.

    As in the public SO-101 load sweep (0.1 / 0.5 / 0.8 kg on a thread 0.186 m from shoulder_lift). Its
    weight acts at the attachment point; the thread's swing and the mass's inertia are neglected. Its
    parameters, where it is tied and the torque it puts on every joint live here; the simulator only
    supplies the arm's kinematics (`ArmKinematics`). The bank's `state(payload).share` (per arm) is how much of the weight
    hangs on the arm, which scenarios ramp to hang it gently; `joint` picks the joint the moment arm is
    measured from.
    """

    channels = ("load", "current", "temperature", "position")
    neutral = {"mass_kg": 0.0}
    enabled_by_default = False
    mass_kg = Parameter(0.5, 0.0, 3.0, "kg", "user setting", "payload mass", per_servo=False)
    lever_m = Parameter(
        0.186, 0.0, 0.45, "m", "user setting; 0.186 m in the public load sweep", "horizontal distance from the joint axis",
        per_servo=False,
    )  # fmt: skip
    choices = {"joint": PITCH_JOINTS}
    defaults = {"joint": "shoulder_lift"}
    retry_s = 0.05
    """Simulated time between tries to tie the thread while the pose keeps the lever out of reach."""

    def reset(self, bank: ServoBank) -> None:
        state, n_envs = bank.state(self), bank.shape[0]
        state.share = np.ones(n_envs)
        """How much of the weight hangs on each environment's arm (scenarios ramp it)."""
        state.attached = [None] * n_envs
        state.next_try_s = np.zeros(n_envs)

    def reset_env(self, bank: ServoBank, env: int) -> None:
        state = bank.state(self)
        state.attached[env] = None
        state.next_try_s[env] = bank.time_s

    def attach(self, bank: ServoBank, env: int = 0) -> None:
        """Tie the thread where, in the current pose of `env`, its moment arm about `joint` is `lever_m`:
        walk from that joint along the arm to the tool frame until the lever is reached."""
        arm = bank.arm
        if arm is None:
            raise ValueError("the payload needs a rigid-body arm to hang on (a twin); this bank has none")
        anchor, axis, points, bodies = arm.chain_points(env, self.joint)
        lever_direction = np.cross([0.0, 0.0, 1.0], axis)
        levers = [abs(float(lever_direction @ (p - anchor))) for p in points]
        lever = float(np.asarray(self.lever_m).reshape(-1)[min(env, np.size(self.lever_m) - 1)])
        mass = float(np.asarray(self.mass_kg).reshape(-1)[min(env, np.size(self.mass_kg) - 1)])
        for body, start, stop, lever_start, lever_stop in zip(bodies, points, points[1:], levers, levers[1:]):
            if min(lever_start, lever_stop) <= lever <= max(lever_start, lever_stop):
                fraction = (lever - lever_start) / (lever_stop - lever_start or 1.0)
                world = start + fraction * (stop - start)
                bank.state(self).attached[env] = _Attachment(body, arm.to_local(env, body, world), mass * bank.gravity)
                return
        raise PayloadOutOfReach(
            f"payload.lever_m={lever} m is out of reach: in this pose the arm spans moment arms of "
            f"{min(levers):.3f}-{max(levers):.3f} m about {self.joint}"
        )

    def attached(self, bank: ServoBank, env: int = 0) -> bool:
        return bank.state(self).attached[env] is not None

    def external_torque(self, torque: np.ndarray, bank: ServoBank) -> np.ndarray:
        arm, state = bank.arm, bank.state(self)
        if arm is None:
            return torque
        for env, attachment in enumerate(state.attached):
            share = state.share[env]
            if attachment is None and share > 0.0 and bank.time_s >= state.next_try_s[env]:
                try:  # tie it by itself once the pose offers the lever (the folded home pose may not)
                    self.attach(bank, env)
                except PayloadOutOfReach:
                    state.next_try_s[env] = bank.time_s + self.retry_s
                attachment = state.attached[env]
            if attachment is not None and share != 0.0:
                force = attachment.weight_n * share
                torque[env] += arm.point_force_torque(env, attachment.body, attachment.local, force)
        return torque


def backdriven_motor_torque(effects: EffectSet, load_torque_nm: np.ndarray) -> np.ndarray:
    """|τ_m| [N·m] that holds `load_torque_nm` at the back-driven edge of the gear train, where a load that sagged
    a joint comes to rest: `GearEfficiency`'s friction budget solved for the motor torque at which the load starts
    to back-drive the motor, |τ_m| = (|τ|·(1 − K_e) − K_c·(1 − K_m)) / (1 + K_m), with `coulomb_friction`'s K_c
    (zero for an effect switched off)."""
    coulomb, gear = effects["coulomb_friction"], effects["gear_efficiency"]
    k_c = coulomb.base_nm if coulomb.enabled else 0.0
    k_m, k_e = (gear.motor_coeff, gear.external_coeff) if gear.enabled else (0.0, 0.0)
    return np.maximum(np.abs(load_torque_nm) * (1.0 - k_e) - k_c * (1.0 - k_m), 0.0) / (1.0 + k_m)
