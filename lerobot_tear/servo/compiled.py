"""The compiled servo step: one numba function steps every servo of a bank, calling each effect's own kernel.

`ServoBank.step` composes the enabled effects' Python hooks over `[n_envs, n_servos]` arrays, ~100 small
NumPy calls per step whatever the batch size. When every enabled effect that acts inside the physics step
is one of the library's (`COMPILED_EFFECTS`), the bank instead calls `compiled_step`: the same sequence of
hook points, for each servo in turn, calling the same kernels the Python hooks call (`lerobot_tear.servo.
kernel`, and each effect module's `@kernel` functions), so the numbers are equal to the bit. An effect set
with a hook that has no kernel, e.g. a user's pure-Python effect, runs the Python step (the bank says so
once at debug level); effects that only act outside the step (`external_torque`, events, sensing, status,
the thermal network's parameters) never prevent it.

Adding a library effect to the compiled step: give its hook body a kernel, call it from the hook, add the
class to `COMPILED_EFFECTS` with the parameters it needs, and call the kernel at its hook point below.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from lerobot_tear.servo import kernel
from lerobot_tear.servo.effects import electrical, firmware, mechanical, sensing, thermal
from lerobot_tear.servo.effects.electrical import BackEmf, CopperTempco, CurrentLimit, KtDerating, SupplySag
from lerobot_tear.servo.effects.firmware import ControllerGain, DeadZone, OverloadProtection, overload_step
from lerobot_tear.servo.effects.mechanical import (
    Backlash,
    CoulombFriction,
    GearEfficiency,
    ThermalFriction,
    ViscousFriction,
)
from lerobot_tear.servo.effects.sensing import SensorBias
from lerobot_tear.servo.effects.thermal import AmbientDrift, FrictionHeat
from lerobot_tear.servo.kernel import jit, profile_step, supply_totals, thermal_euler

if TYPE_CHECKING:
    from lerobot_tear.servo.effect import Effect
    from lerobot_tear.servo.model import LoopConfig, ServoBank

STEP_HOOKS = frozenset({
    "goal", "bus_voltage", "encoder", "position_gain", "demand", "output_limit", "motor_speed", "back_emf",
    "limit_duty", "transmit", "damping", "friction", "ambient", "heat", "resistance", "torque_constant",
    "back_emf_constant",
})  # fmt: skip
"""Hook points the physics step calls (the others run in Python whichever step runs)."""

# The kernels the compiled step calls: the numba functions of the kernels the Python hooks call.
encoder_reading, loop_demand = kernel.encoder_reading.scalar, kernel.loop_demand.scalar
motor_current, torque_slope = kernel.motor_current.scalar, kernel.torque_slope.scalar
back_emf_voltage = electrical.back_emf_voltage.scalar
copper_resistance = electrical.copper_resistance.scalar
flux_derated = electrical.flux_derated.scalar
current_limited_duty = electrical.current_limited_duty.scalar
sagged_bus_voltage = electrical.sagged_bus_voltage.scalar
dead_zone_duty, scaled_gain = firmware.dead_zone_duty.scalar, firmware.scaled_gain.scalar
added_friction = mechanical.added_friction.scalar
gear_mesh_friction = mechanical.gear_mesh_friction.scalar
grease_scaled = mechanical.grease_scaled.scalar
backlash_side, backlash_offset = mechanical.backlash_side.scalar, mechanical.backlash_offset.scalar
backlash_free_speed = mechanical.backlash_free_speed.scalar
biased_encoder = sensing.biased_encoder.scalar
added_friction_heat = thermal.added_friction_heat.scalar
drifted_ambient = thermal.drifted_ambient.scalar

# Parameter rows of `CompiledStep.params` ([N_PARAMS, n_envs, n_servos]).
(P_SUPPLY_R, P_COPPER_ALPHA, P_KT_BETA, P_DRIFT_RATE, P_VISCOUS_B, P_COULOMB, P_GREASE_BETA, P_MESH_MOTOR,
 P_MESH_EXTERNAL, P_P_SCALE, P_BIAS_DEG, P_R25, P_KT25, P_KE25, P_IDLE_A, P_C_WINDING, P_R_WINDING_CASE,
 P_C_CASE, P_R_CASE_AMBIENT, P_HALF_GAP, P_ARMATURE, N_PARAMS) = range(22)  # fmt: skip
COMPILED_EFFECTS: dict[type[Effect], dict[str, int]] = {
    SupplySag: {"r_ohm": P_SUPPLY_R},
    CopperTempco: {"alpha_per_k": P_COPPER_ALPHA},
    KtDerating: {"beta_per_k": P_KT_BETA},
    AmbientDrift: {"rate_k_per_h": P_DRIFT_RATE},
    CurrentLimit: {},
    OverloadProtection: {},
    BackEmf: {},
    CoulombFriction: {"base_nm": P_COULOMB},
    ViscousFriction: {"b_nm_s_per_rad": P_VISCOUS_B},
    ThermalFriction: {"beta_per_k": P_GREASE_BETA},
    DeadZone: {},
    ControllerGain: {"p_scale": P_P_SCALE},
    SensorBias: {"position_deg": P_BIAS_DEG},
    GearEfficiency: {"motor_coeff": P_MESH_MOTOR, "external_coeff": P_MESH_EXTERNAL},
    FrictionHeat: {},
    Backlash: {"half_gap_rad": P_HALF_GAP},
}
"""The library's effects the compiled step implements, with the parameter row of each parameter it reads."""
FLAGS = {cls: k for k, cls in enumerate(COMPILED_EFFECTS)}
"""Each compiled effect's switch in `CompiledStep.flags`."""
(F_SUPPLY_SAG, F_COPPER, F_KT_DERATING, F_DRIFT, F_CURRENT_LIMIT, F_OVERLOAD, F_BACK_EMF, F_COULOMB, F_VISCOUS,
 F_GREASE, F_DEAD_ZONE, F_GAIN, F_SENSOR_BIAS, F_MESH, F_FRICTION_HEAT, F_BACKLASH) = range(len(COMPILED_EFFECTS))  # fmt: skip
F_COUPLED, F_COOLED, N_FLAGS = len(COMPILED_EFFECTS), len(COMPILED_EFFECTS) + 1, len(COMPILED_EFFECTS) + 2
# Rows of the decoded control table (`config_rows`).
(C_SPEED_CAP, C_ACCEL_CAP, C_KP, C_KD, C_DUTY_LIMIT, C_CCW, C_CW, C_MIN_DUTY, C_CURRENT_LIMIT, C_OVERLOAD_DUTY,
 C_OVERLOAD_TIME, C_PROTECTIVE, C_OVERLOAD_ARMED, N_CONFIG) = range(14)  # fmt: skip
# Rows of the step's outputs.
(O_DUTY, O_CURRENT, O_SENSED, O_TORQUE, O_FRICTION, O_DAMPING, O_SLOPE, O_ERROR, O_DEMAND, O_EMF, O_MOTOR_SPEED,
 N_OUTPUTS) = range(12)  # fmt: skip


def uncompiled_hooks(effect: Effect) -> frozenset[str]:
    """The step-time hooks of `effect` the compiled step cannot run (empty: it can)."""
    if type(effect) in COMPILED_EFFECTS:
        return frozenset()
    return effect.hooks & STEP_HOOKS


class CompiledStep:
    """What the compiled step needs of a bank's model, packed once per `ServoBank.refresh`: which effects are
    on (`flags`) and every parameter they read, broadcast to `[n_envs, n_servos]` (`params`)."""

    def __init__(self, bank: ServoBank) -> None:
        shape, model = bank.shape, bank.model
        self.overload: OverloadProtection | None = None
        """The enabled overload protection, whose timers and latches (kept by the bank) the step updates."""
        self.backlash: Backlash | None = None
        """The enabled backlash, whose gear offsets and rotor speeds (kept by the bank) the step updates."""
        self.flags = np.zeros(N_FLAGS, dtype=np.bool_)
        self.params = np.ones((N_PARAMS, *shape))
        for effect in model.effects:
            rows = COMPILED_EFFECTS.get(type(effect))
            if not effect.enabled or rows is None:
                continue
            self.flags[FLAGS[type(effect)]] = True
            if isinstance(effect, OverloadProtection):
                self.overload = effect
            if isinstance(effect, Backlash):
                self.backlash = effect
            for name, row in rows.items():
                self.params[row] = np.broadcast_to(np.asarray(getattr(effect, name), dtype=float), shape)
        motor = model.motor
        for row, value in ((P_R25, motor.r25_ohm), (P_KT25, motor.kt25_nm_per_a), (P_KE25, motor.ke25_v_s_per_rad),
                           (P_IDLE_A, motor.idle_current_a), (P_ARMATURE, motor.armature_kg_m2)):  # fmt: skip
            self.params[row] = np.broadcast_to(np.asarray(value, dtype=float), shape)
        network = bank._network
        self.flags[F_COUPLED], self.flags[F_COOLED] = network.coupled, network.cooled
        for row, value in ((P_C_WINDING, network.c_winding_j_per_k), (P_R_WINDING_CASE, network.r_winding_case_k_per_w),
                           (P_C_CASE, network.c_case_j_per_k), (P_R_CASE_AMBIENT, network.r_case_ambient_k_per_w)):  # fmt: skip
            if value is not None:
                self.params[row] = np.broadcast_to(np.asarray(value, dtype=float), shape)



def python_step_reason(bank: ServoBank) -> str | None:
    """Why `bank` must run the Python step (the enabled effects with step-time hooks that have no kernel),
    or None when the compiled step can run it."""
    missing = {effect.name: sorted(uncompiled_hooks(effect)) for effect in bank.model.effects if effect.enabled}
    missing = {name: hooks for name, hooks in missing.items() if hooks}
    if not missing:
        return None
    return "no compiled kernel for " + ", ".join(f"{name} ({', '.join(hooks)})" for name, hooks in missing.items())


def config_rows(config: LoopConfig) -> np.ndarray:
    """The decoded control-table values the compiled step reads, as one float array [N_CONFIG, n_envs, n_servos]."""
    rows = np.empty((N_CONFIG, *config.kp.shape))
    for row, values in (
        (C_SPEED_CAP, config.speed_cap), (C_ACCEL_CAP, config.accel_cap), (C_KP, config.kp), (C_KD, config.kd),
        (C_DUTY_LIMIT, config.duty_limit), (C_CCW, config.ccw_dead_zone), (C_CW, config.cw_dead_zone),
        (C_MIN_DUTY, config.min_duty), (C_CURRENT_LIMIT, config.current_limit_a), (C_OVERLOAD_DUTY, config.overload_duty),
        (C_OVERLOAD_TIME, config.overload_time_s), (C_PROTECTIVE, config.protective_duty),
        (C_OVERLOAD_ARMED, config.overload_armed),
    ):  # fmt: skip
        rows[row] = values
    return rows


@jit
def compiled_step(
    dt: float, time_s: float, span_s: float, interval_s: float, fresh_targets: bool, all_driving: bool,
    flags: np.ndarray, p: np.ndarray, cfg: np.ndarray, torque_mode: np.ndarray, goal: np.ndarray,
    q: np.ndarray, qd: np.ndarray, load: np.ndarray,
    target: np.ndarray, speed: np.ndarray, winding: np.ndarray, case: np.ndarray, overcurrent_s: np.ndarray,
    overload_timer: np.ndarray, overload_tripped: np.ndarray, gear_offset: np.ndarray, rotor_speed: np.ndarray,
    constants: np.ndarray, heat_j: np.ndarray,
    friction_w: np.ndarray, source_v: np.ndarray, ambient_c: np.ndarray, idle_total_a: float,
    v_prev: np.ndarray, current_prev: np.ndarray, conductance_prev: np.ndarray, out: np.ndarray, supply: np.ndarray,
) -> bool:  # fmt: skip
    """One physics step of every servo, in the order of `ServoBank.step`'s hook points.

    Updates in place the firmware's profile (`target`, `speed`), temperatures, protection timers, the gear
    train's backlash state (`gear_offset`, `rotor_speed`), the motor
    constants (`constants`: R, kt, ke, kt/R) and the heat since the last thermal update (`heat_j`); writes the
    step's outputs to `out` [N_OUTPUTS, ...] and each arm's bus voltage, supply current and conductance to
    `supply` [3, n_envs, 1] (`v_prev`, `current_prev`, `conductance_prev` [n_envs, 1] are the last step's). Returns whether the thermal network advanced.
    """
    n_envs, n_servos = q.shape
    span = span_s + dt
    thermal = span >= interval_s - 1e-9
    for e in range(n_envs):
        v = source_v[e, 0]
        if flags[F_SUPPLY_SAG]:  # bus_voltage
            v = sagged_bus_voltage(v, p[P_SUPPLY_R, e, 0], current_prev[e, 0], conductance_prev[e, 0], v_prev[e, 0])
        supply[0, e, 0] = v
        for s in range(n_servos):
            mode = torque_mode[e, s]
            driving, closed = mode == 1, mode == 1 or mode == 2
            encoder = encoder_reading(q[e, s])
            if flags[F_SENSOR_BIAS]:  # encoder
                encoder = biased_encoder(encoder, p[P_BIAS_DEG, e, s])
            encoder = np.rint(encoder)
            t, profile_speed = target[e, s], speed[e, s]
            if (fresh_targets or not all_driving) and (not driving or np.isnan(t)):
                t, profile_speed = encoder, 0.0
            if goal[e, s] != t or profile_speed != 0.0:
                t, profile_speed = profile_step(t, profile_speed, goal[e, s], cfg[C_SPEED_CAP, e, s], cfg[C_ACCEL_CAP, e, s], dt)
            target[e, s], speed[e, s] = t, profile_speed
            error = t - encoder
            kp, kd = cfg[C_KP, e, s], cfg[C_KD, e, s]
            if flags[F_GAIN]:  # position_gain
                kp = scaled_gain(kp, p[P_P_SCALE, e, s])
            raw = loop_demand(kp, error, kd, profile_speed, qd[e, s])
            if flags[F_DEAD_ZONE]:  # demand
                raw = dead_zone_duty(raw, error, cfg[C_CCW, e, s], cfg[C_CW, e, s], cfg[C_MIN_DUTY, e, s])
            limit = cfg[C_DUTY_LIMIT, e, s]
            demand = np.minimum(limit, np.maximum(-limit, raw))
            duty = demand
            if flags[F_OVERLOAD]:  # output_limit
                timer, tripped, limit = overload_step(
                    overload_timer[e, s], overload_tripped[e, s], demand, cfg[C_OVERLOAD_DUTY, e, s],
                    cfg[C_OVERLOAD_TIME, e, s], cfg[C_OVERLOAD_ARMED, e, s] != 0.0, cfg[C_PROTECTIVE, e, s], limit, dt,
                )  # fmt: skip
                overload_timer[e, s], overload_tripped[e, s] = timer, tripped
                if tripped:
                    duty = np.minimum(limit, np.maximum(-limit, demand))
            if not driving:
                duty = 0.0
            resistance, kt, ke = constants[0, e, s], constants[1, e, s], constants[2, e, s]
            motor_speed, side = qd[e, s], 0.0
            if flags[F_BACKLASH]:  # motor_speed
                side = backlash_side(gear_offset[e, s], p[P_HALF_GAP, e, s])
                if side == 0.0:
                    motor_speed = rotor_speed[e, s]
            emf = 0.0
            if flags[F_BACK_EMF]:  # back_emf
                emf = back_emf_voltage(emf, ke, motor_speed)
            slope_duty = kd if (np.abs(raw) < limit and duty != 0.0) else 0.0
            if flags[F_CURRENT_LIMIT]:  # limit_duty
                limited = current_limited_duty(duty, v, emf, resistance, cfg[C_CURRENT_LIMIT, e, s])
                cut = np.abs(limited) < np.abs(duty)
                overcurrent_s[e, s] = (overcurrent_s[e, s] + dt) * (1.0 if cut else 0.0)
                duty = limited
                if cut:
                    slope_duty = 0.0
            current = motor_current(duty, v, emf, resistance)
            slope = torque_slope(constants[3, e, s], slope_duty, v, ke if flags[F_BACK_EMF] else 0.0)
            if not closed:
                current, slope = 0.0, 0.0
            elif not driving:
                slope = constants[3, e, s] * ke
            torque = kt * current
            if flags[F_BACKLASH]:  # transmit
                half = p[P_HALF_GAP, e, s]
                free_speed = backlash_free_speed(rotor_speed[e, s], dt, torque, p[P_ARMATURE, e, s])
                if side * torque > 0.0 or half <= 0.0:  # teeth in contact and pushing (no play: always): transmit
                    rotor_speed[e, s] = qd[e, s]
                else:
                    gear_offset[e, s] = backlash_offset(gear_offset[e, s], half, dt, free_speed, qd[e, s])
                    rotor_speed[e, s], torque = free_speed, 0.0
                if torque == 0.0:  # e.g. inside the gap nothing reaches the joint
                    slope = 0.0
            damping = 0.0
            if flags[F_VISCOUS]:  # damping
                damping = added_friction(damping, p[P_VISCOUS_B, e, s])
            if flags[F_GREASE]:
                damping = grease_scaled(damping, p[P_GREASE_BETA, e, s], case[e, s])
            friction = 0.0
            if flags[F_COULOMB]:  # friction
                friction = added_friction(friction, p[P_COULOMB, e, s])
            if flags[F_GREASE]:
                friction = grease_scaled(friction, p[P_GREASE_BETA, e, s], case[e, s])
            if flags[F_MESH]:
                friction = gear_mesh_friction(
                    friction, torque, damping, qd[e, s], p[P_MESH_MOTOR, e, s], p[P_MESH_EXTERNAL, e, s], load[e, s]
                )  # fmt: skip
            joint_speed = np.abs(qd[e, s])
            sliding_w = (friction + damping * joint_speed) * joint_speed
            heat_j[0, e, s] += current * current * resistance * dt
            heat_j[1, e, s] += v * p[P_IDLE_A, e, s] * dt
            heat_j[2, e, s] += sliding_w * dt
            out[O_DUTY, e, s], out[O_CURRENT, e, s], out[O_SENSED, e, s] = duty, current, duty * current
            out[O_TORQUE, e, s], out[O_FRICTION, e, s], out[O_DAMPING, e, s] = torque, friction, damping
            out[O_SLOPE, e, s], out[O_ERROR, e, s], out[O_DEMAND, e, s], out[O_EMF, e, s] = slope, error, demand, emf
            out[O_MOTOR_SPEED, e, s] = motor_speed
        supply[1, e, 0], supply[2, e, 0] = supply_totals(idle_total_a, out[O_SENSED, e], out[O_DUTY, e], constants[0, e])
        if not thermal:
            continue
        for s in range(n_servos):  # the thermal network, and what follows the temperatures
            mean_friction_w = heat_j[2, e, s] / span
            friction_w[e, s] = mean_friction_w
            winding_w, case_w = heat_j[0, e, s] / span, heat_j[1, e, s] / span
            ambient = ambient_c[e, 0]
            if flags[F_DRIFT]:  # ambient
                ambient = drifted_ambient(ambient, p[P_DRIFT_RATE, e, s], time_s)
            if flags[F_FRICTION_HEAT]:  # heat
                case_w = added_friction_heat(case_w, mean_friction_w)
            w, c = thermal_euler(
                winding[e, s], case[e, s], winding_w, case_w, ambient, span, flags[F_COUPLED], flags[F_COOLED],
                p[P_C_WINDING, e, s], p[P_R_WINDING_CASE, e, s], p[P_C_CASE, e, s], p[P_R_CASE_AMBIENT, e, s],
            )  # fmt: skip
            winding[e, s], case[e, s] = w, c
            resistance, kt, ke = p[P_R25, e, s], p[P_KT25, e, s], p[P_KE25, e, s]
            if flags[F_COPPER]:  # resistance
                resistance = copper_resistance(resistance, p[P_COPPER_ALPHA, e, s], w)
            if flags[F_KT_DERATING]:  # torque_constant, back_emf_constant
                kt = flux_derated(kt, p[P_KT_BETA, e, s], w)
                ke = flux_derated(ke, p[P_KT_BETA, e, s], w)
            constants[0, e, s], constants[1, e, s], constants[2, e, s], constants[3, e, s] = resistance, kt, ke, kt / resistance
            heat_j[0, e, s], heat_j[1, e, s], heat_j[2, e, s] = 0.0, 0.0, 0.0
    return thermal
