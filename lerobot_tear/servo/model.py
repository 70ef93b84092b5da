"""The STS3215 servo model: the only place the project's physics lives.

`ServoModel` is the physics description: a servo variant's motor, firmware and sensor constants plus the
registered effects, each parameter shared or per servo. `ServoBank` steps it: `n_servos` servos on one
shared supply in each of `n_envs` independent environments, every quantity an array `[n_envs, n_servos]`.
The twin (one arm, or a batch of arms on one MuJoCo model), the bus emulator, training targets, replay and
the model-gap workflow all use these two classes; the single twin is simply `n_envs = 1`.

Every physics step, for all servos at once: the firmware turns its control table (Goal_Position, P/D,
limits, protections) and the encoder reading into a PWM duty; the motor turns duty, supply voltage and
speed into current and torque; the gear train transmits it with friction (and, when on, backlash); the
losses heat the winding and case; the protections watch load, current and temperature. Effects enter at
the hook points of `lerobot_tear.servo.effect.HOOKS`. On demand the sensors sample this state into the
Present_* registers, quantised like the real ones. The step is compiled (`lerobot_tear.servo.compiled`) when
every enabled effect has kernels, and composed of the effects' Python hooks otherwise, with the same numbers.

Units are SI at the output shaft. Joint angle 0 rad is encoder step 2048 (the middle of a turn), which is
where the SO-101 MJCF puts each joint's zero.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from lerobot_tear.servo.compiled import (
    F_CURRENT_LIMIT,
    N_OUTPUTS,
    O_CURRENT,
    O_DAMPING,
    O_DEMAND,
    O_DUTY,
    O_EMF,
    O_ERROR,
    O_FRICTION,
    O_MOTOR_SPEED,
    O_SENSED,
    O_SLOPE,
    O_TORQUE,
    CompiledStep,
    compiled_step,
    config_rows,
    python_step_reason,
)
from lerobot_tear.servo.control_table import (
    BY_NAME,
    CURRENT_LSB_A,
    LOAD_LSB,
    PRESENT_LOAD_SIGN,
    STEPS_PER_REV,
    TABLE_SIZE,
    VOLTAGE_LSB_V,
    Register,
    StatusBit,
    UnloadBit,
)
from lerobot_tear.servo.effect import HOOKS, Effect
from lerobot_tear.servo.effects import EffectSet
from lerobot_tear.servo.effects.mechanical import backdriven_motor_torque
from lerobot_tear.servo.firmware import Firmware
from lerobot_tear.servo.kernel import (
    ENCODER_ZERO,
    STEPS_PER_RAD,
    advance_profile,
    encoder_reading,
    loop_demand,
    motor_current,
    supply_arrays,
    torque_slope,
)
from lerobot_tear.servo.motor import DcMotor
from lerobot_tear.servo.parameter import Component, model_version
from lerobot_tear.servo.registers import RegisterFile
from lerobot_tear.servo.sensors import Sensors
from lerobot_tear.servo.thermal import Heat, ThermalNetwork, idle_temperature
from lerobot_tear.servo.variant import ServoVariant, load_variant
from lerobot_tear.so101 import JOINTS

if TYPE_CHECKING:
    from lerobot_tear.servo.effects.mechanical import ArmKinematics

logger = logging.getLogger(__name__)

MOVING_SPEED_STEPS_S = 20
"""Speed above which the Moving register reads 1 (estimate)."""
THERMAL_INTERVAL_S = 0.01
"""How often the thermal network (and what follows the temperatures: R, kt, the overheat check) advances:
its fastest time constant, the winding's, is ~15 s, so 10 ms steps are exact to far below a sensor LSB."""
NO_ACCELERATION_LIMIT = 1e9
"""Acceleration register 0 means "no limit"; a large finite value keeps the profile arithmetic finite."""


def encoder_steps(angle_rad: float | np.ndarray, bias_steps: float = 0.0) -> float | np.ndarray:
    """Where the magnetic encoder reads a joint angle, before Homing_Offset (unrounded)."""
    return ENCODER_ZERO + angle_rad * STEPS_PER_RAD + bias_steps


class ServoModelDiverged(FloatingPointError):
    """The model produced a non-finite state: its parameters make the simulation unstable."""


# --- the physics description -----------------------------------------------------------------------------------


class ServoModel:
    """A servo variant with its effects and every parameter value: what a calibrated-model file holds.

    Args:
        variant: the servo variant (name or `ServoVariant`); its motor, firmware and sensor constants,
            register defaults and effect values are the defaults.
        effects: the effects, on or off; default the variant's nominal set. A spec string applies on top of it.
        servo_names: the servos in order (default the SO-101's joints); per-servo values follow this order.
    """

    def __init__(
        self,
        variant: ServoVariant | str,
        effects: EffectSet | str | None = None,
        *,
        servo_names: Sequence[str] = JOINTS,
    ) -> None:
        self.variant = load_variant(variant) if isinstance(variant, str) else variant
        if effects is None or isinstance(effects, str):
            effects = self.variant.make_effects(effects or "")
        self.effects = effects
        self.motor: DcMotor = self.variant.make_motor()
        self.firmware: Firmware = self.variant.make_firmware()
        self.sensors: Sensors = self.variant.make_sensors()
        self.servo_names = tuple(servo_names)

    @property
    def n_servos(self) -> int:
        return len(self.servo_names)

    def components(self) -> dict[str, Component]:
        """Every parameter owner by its qualified prefix: motor, firmware, sensors, then each effect."""
        return {"motor": self.motor, "firmware": self.firmware, "sensors": self.sensors, **self.effects.by_name()}

    def motor_constants(self, winding_c: Any, case_c: Any | None = None) -> tuple[Any, Any]:
        """Winding resistance [Ω] and torque constant [N·m/A] at winding temperature(s) `winding_c`, through the
        enabled effects' `resistance` and `torque_constant` hooks (which read `winding_c` and `case_c`)."""
        probe = _Probe(np.asarray(winding_c, dtype=float), np.asarray(winding_c if case_c is None else case_c, dtype=float))
        resistance, kt = self.motor.r25_ohm, self.motor.kt25_nm_per_a
        for effect in self.effects.implementing("resistance"):
            resistance = effect.resistance(resistance, probe)
        for effect in self.effects.implementing("torque_constant"):
            kt = effect.torque_constant(kt, probe)
        return resistance, kt

    def backdriven_hold_duty(self, load_torque_nm: Any, winding_c: Any, supply_v: Any) -> np.ndarray:
        """Duty that holds `load_torque_nm` [N·m] on a joint at rest at the back-driven edge of its gears, with the
        load's sign (positive where the load pushes toward higher positions): τ_m·R(T_w)/(kt(T_w)·V), τ_m from
        `backdriven_motor_torque`. A loaded joint comes to rest there as it sags under the weight (the public
        SO-101 load sweep's loaded joints creep down as they warm), so a hold's duty follows from its load torque."""
        load = np.asarray(load_torque_nm, dtype=float)
        resistance, kt = self.motor_constants(winding_c)
        return np.sign(load) * backdriven_motor_torque(self.effects, load) * resistance / (kt * supply_v)

    def back_emf_constant(self, winding_c: Any, case_c: Any | None = None) -> Any:
        """Back-EMF constant [V·s/rad] at winding temperature(s) `winding_c`, through the enabled effects'
        `back_emf_constant` hooks."""
        probe = _Probe(np.asarray(winding_c, dtype=float), np.asarray(winding_c if case_c is None else case_c, dtype=float))
        ke = self.motor.ke25_v_s_per_rad
        for effect in self.effects.implementing("back_emf_constant"):
            ke = effect.back_emf_constant(ke, probe)
        return ke

    def thermal_network(self) -> ThermalNetwork:
        """The thermal network the enabled effects build (see `lerobot_tear.servo.thermal`)."""
        network = ThermalNetwork()
        for effect in self.effects.implementing("thermal_network"):
            network = effect.thermal_network(network)
        return network

    def idle_temperature(self, ambient_c: Any, supply_v: Any) -> Any:
        """Steady temperature [°C] of a servo that has been powered a while without moving: ambient plus the
        board's idle heat V·I_idle through the case's resistance to ambient.

        Computed with every thermal effect's parameters whether or not it is switched on, so switching one off
        (say thermal_rc, to see what it explains) starts from the same temperature and compares like with like.
        """
        network = ThermalNetwork()
        for effect in self.effects:
            if "thermal_network" in effect.hooks:
                network = effect.thermal_network(network)
        return idle_temperature(ambient_c, np.asarray(supply_v) * self.motor.idle_current_a, network)


@dataclass(frozen=True)
class _Probe:
    """The state a temperature-dependent hook reads, outside a running bank."""

    winding_c: np.ndarray
    case_c: np.ndarray
    time_s: float = 0.0


# --- decoded control table -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LoopConfig:
    """The control-table values the firmware acts on, decoded for every servo at once ([n_envs, n_servos])."""

    torque_mode: np.ndarray
    homing: np.ndarray
    min_limit: np.ndarray
    max_limit: np.ndarray
    kp: np.ndarray
    """Duty per step of error: the P register times the firmware's scale (before the position_gain hook)."""
    kd: np.ndarray
    """Duty per rad/s: the D register times the firmware's scale."""
    speed_cap: np.ndarray
    accel_cap: np.ndarray
    duty_limit: np.ndarray
    cw_dead_zone: np.ndarray
    ccw_dead_zone: np.ndarray
    min_duty: np.ndarray
    current_limit_a: np.ndarray
    protective_duty: np.ndarray
    overload_duty: np.ndarray
    overload_time_s: np.ndarray
    overcurrent_time_s: np.ndarray
    max_temperature_c: np.ndarray
    min_voltage_v: np.ndarray
    max_voltage_v: np.ndarray
    unloading: np.ndarray
    goal_steps: np.ndarray
    """Goal in encoder steps: Goal_Position clamped to the position limits (when set), plus Homing_Offset."""

    @property
    def driving(self) -> np.ndarray:
        return self.torque_mode == 1

    @property
    def closed(self) -> np.ndarray:
        """The motor circuit is closed: torque on, or shorted (Torque_Enable 2, damping)."""
        return (self.torque_mode == 1) | (self.torque_mode == 2)

    @property
    def all_driving(self) -> bool:
        return self._all_driving

    @property
    def negative_duty_limit(self) -> np.ndarray:
        return self._negative_duty_limit

    @property
    def overheat_cuts(self) -> np.ndarray:
        """Servos the overheat protection would unload (armed by Unloading_Condition, torque not off)."""
        return self._overheat_cuts

    @property
    def overcurrent_cuts(self) -> np.ndarray:
        """Servos the over-current protection would unload (armed by Unloading_Condition, torque not off)."""
        return self._overcurrent_cuts

    @property
    def any_overcurrent_cut(self) -> bool:
        return self._any_overcurrent_cut

    @property
    def overload_armed(self) -> np.ndarray:
        """Servos whose Unloading_Condition lets the overload protection act."""
        return self._overload_armed

    def __post_init__(self) -> None:
        object.__setattr__(self, "_all_driving", bool((self.torque_mode == 1).all()))
        object.__setattr__(self, "_negative_duty_limit", -self.duty_limit)
        armed = self.torque_mode != 0
        object.__setattr__(self, "_overheat_cuts", ((self.unloading & UnloadBit.OVERHEAT) != 0) & armed)
        overcurrent = ((self.unloading & UnloadBit.OVERCURRENT) != 0) & armed
        object.__setattr__(self, "_overcurrent_cuts", overcurrent)
        object.__setattr__(self, "_any_overcurrent_cut", bool(overcurrent.any()))
        object.__setattr__(self, "_overload_armed", (self.unloading & UnloadBit.OVERLOAD) != 0)

    @classmethod
    def read(cls, tables: np.ndarray, shape: tuple[int, int], model: ServoModel) -> LoopConfig:
        """Decode `tables` (uint8 [n_envs·n_servos, TABLE_SIZE]) with `model`'s firmware constants."""

        def get(name: str) -> np.ndarray:
            return decode_column(tables, BY_NAME[name]).reshape(shape)

        firmware, duty_max = model.firmware, model.motor.duty_max
        goal_velocity = np.abs(get("Goal_Velocity")).astype(float)
        acceleration = get("Acceleration") * 100.0
        goal, low, high, homing = (get(n).astype(float) for n in ("Goal_Position", "Min_Position_Limit", "Max_Position_Limit", "Homing_Offset"))
        max_speed = firmware.max_speed_steps_s
        return cls(
            torque_mode=get("Torque_Enable"),
            homing=homing,
            min_limit=low,
            max_limit=high,
            kp=firmware.kp_duty_per_rad * get("P_Coefficient").astype(float),
            kd=firmware.kd_duty_per_rad_s * get("D_Coefficient").astype(float),
            speed_cap=np.where(goal_velocity > 0, np.minimum(goal_velocity, max_speed), max_speed),
            accel_cap=np.where(acceleration > 0, acceleration, NO_ACCELERATION_LIMIT),
            duty_limit=np.minimum(duty_max, get("Torque_Limit") * LOAD_LSB),
            cw_dead_zone=get("CW_Dead_Zone").astype(float),
            ccw_dead_zone=get("CCW_Dead_Zone").astype(float),
            min_duty=get("Minimum_Startup_Force") * LOAD_LSB,
            current_limit_a=get("Protection_Current") * CURRENT_LSB_A,
            protective_duty=get("Protective_Torque") / 100.0,
            overload_duty=get("Overload_Torque") / 100.0,
            overload_time_s=get("Protection_Time") * 0.01,
            overcurrent_time_s=get("Over_Current_Protection_Time") * 0.01,
            max_temperature_c=get("Max_Temperature_Limit").astype(float),
            min_voltage_v=get("Min_Voltage_Limit") * VOLTAGE_LSB_V,
            max_voltage_v=get("Max_Voltage_Limit") * VOLTAGE_LSB_V,
            unloading=get("Unloading_Condition"),
            goal_steps=goal_steps(goal, low, high, homing),
        )


def goal_steps(goal: Any, min_limit: Any, max_limit: Any, homing: Any) -> Any:
    """Goal in encoder steps: Goal_Position clamped to the position limits (when set), plus Homing_Offset."""
    if isinstance(goal, float):  # one servo's goal write (a control loop's, every tick): plain floats, no numpy scalars
        return (min(max_limit, max(min_limit, goal)) if min_limit < max_limit else goal) + homing
    clamped = np.where(min_limit < max_limit, np.minimum(max_limit, np.maximum(min_limit, goal)), goal)
    return clamped + homing


def decode_column(tables: np.ndarray, register: Register) -> np.ndarray:
    """One register of every table (rows of `tables`), decoded to signed integers."""
    raw = np.zeros(tables.shape[0], dtype=np.int64)
    for byte in range(register.size):
        raw |= tables[:, register.address + byte].astype(np.int64) << (8 * byte)
    if register.sign_bit is not None:
        raw = np.where(raw & (1 << register.sign_bit), -(raw & ((1 << register.sign_bit) - 1)), raw)
    return raw


def encode_column(tables: np.ndarray, register: Register, values: np.ndarray) -> None:
    """Store integers (already in range) into one register of every table row."""
    values = values.astype(np.int64).reshape(-1)
    if register.sign_bit is not None:
        values = np.where(values < 0, -values | (1 << register.sign_bit), values)
    for byte in range(register.size):
        tables[:, register.address + byte] = (values >> (8 * byte)) & 0xFF


class RegisterColumns:
    """Several registers of every table row encoded or decoded in one go (what `encode_column` and
    `decode_column` do for one): the sensor sample writes nine registers of every servo per call, and a
    telemetry read decodes seven, in one indexed store or load instead of column-by-column ones."""

    def __init__(self, registers: Sequence[Register]) -> None:
        self.registers = tuple(registers)
        self._columns = np.array([r.address + b for r in self.registers for b in range(r.size)])
        self._rows = np.array([i for i, r in enumerate(self.registers) for _ in range(r.size)])
        self._shifts = np.array([8 * b for r in self.registers for b in range(r.size)])[:, None]
        sign_bits = [0 if r.sign_bit is None else 1 << r.sign_bit for r in self.registers]
        self._sign = np.array(sign_bits, dtype=np.int64)[:, None]
        self._signed = self._sign != 0
        self._first_byte = np.cumsum([0] + [r.size for r in self.registers[:-1]])

    def encode(self, tables: np.ndarray, values: np.ndarray) -> None:
        """Store integers (already in range; `values[i]` for register i, any shape of one value per row)."""
        values = values.astype(np.int64).reshape(len(self.registers), -1)
        values = np.where(self._signed & (values < 0), -values | self._sign, values)  # sign-magnitude
        tables[:, self._columns] = ((values[self._rows] >> self._shifts) & 0xFF).T

    def decode(self, tables: np.ndarray) -> np.ndarray:
        """Every register of every table row as signed integers, [registers, rows] (`decode_column` of each)."""
        raw = np.add.reduceat(tables[:, self._columns].T.astype(np.int64) << self._shifts, self._first_byte, axis=0)
        return np.where(self._signed & (raw & self._sign != 0), -(raw & (self._sign - 1)), raw)


SAMPLED = RegisterColumns([BY_NAME[name] for name in (
    "Present_Position", "Present_Velocity", "Present_Load", "Present_Voltage", "Present_Temperature",
    "Present_Current", "Status", "Moving", "Goal_Position_2",
)])  # fmt: skip
"""The registers a sensor sample writes, in the order `ServoBank.sample` computes them."""
TELEMETRY = RegisterColumns([BY_NAME[name] for name in (
    "Present_Position", "Present_Velocity", "Present_Load", "Present_Voltage", "Present_Temperature",
    "Present_Current", "Status",
)])  # fmt: skip
"""The registers `ServoBank.telemetry` returns (a SYNC_READ of the telemetry block), in its order."""
SAMPLED_LOW = np.array([-np.inf, -32767, -1000, 0, 0, 0, -np.inf, -np.inf, -np.inf])[:, None, None]
SAMPLED_HIGH = np.array([np.inf, 32767, 1000, 255, 255, 32767, np.inf, np.inf, np.inf])[:, None, None]
"""Each sampled register's range (the position and the profiled target wrap instead, Status and Moving are
bits)."""


def _state_array(value: Any, shape: tuple[int, int]) -> np.ndarray:
    """`value` as the compiled step reads and writes it: a writable C-contiguous float [n_envs, n_servos] array
    (itself when it is one already)."""
    if type(value) is np.ndarray and value.shape == shape and value.dtype == np.float64 and value.flags.c_contiguous and value.flags.writeable:
        return value
    return np.array(np.broadcast_to(value, shape), dtype=float)


def _full(value: Any, shape: tuple[int, int]) -> np.ndarray:
    """`value` as a [n_envs, n_servos] array; one shared by every arm stays a broadcast view (stride 0 over arms)."""
    if isinstance(value, np.ndarray) and value.shape == shape:
        return value
    if isinstance(value, (float, int)) or np.ndim(value) == 0:  # the common case, built directly (np.broadcast_to costs ~10 µs)
        return np.ndarray(shape, dtype=float, buffer=np.array([float(value)]), strides=(0, 0))
    return np.broadcast_to(value, shape)


# --- readings and outputs --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Readings:
    """Physical quantities the sensors report, before noise and quantisation (the `sensed` hook's value)."""

    current_a: np.ndarray
    voltage_v: np.ndarray
    temperature_c: np.ndarray

    def offset(self, *, current_a: Any = 0.0, voltage_v: Any = 0.0, temperature_c: Any = 0.0) -> Readings:
        return Readings(self.current_a + current_a, self.voltage_v + voltage_v, self.temperature_c + temperature_c)


class ServoDrive(NamedTuple):
    """What the servos apply to the rigid-body joints during the next physics step ([n_envs, n_servos]).

    A named tuple: built once per servo update, where a frozen dataclass's construction costs several times more.
    """

    torque_nm: np.ndarray
    """Motor torque reaching each joint through the gears."""
    friction_nm: np.ndarray
    """Coulomb / static friction limit of each joint (MuJoCo dof_frictionloss)."""
    damping_nm_s_per_rad: np.ndarray
    """Viscous damping of the gear train of each joint (MuJoCo dof_damping)."""
    torque_slope_nm_s_per_rad: np.ndarray
    """How fast `torque_nm` falls with joint speed while the duty holds its course (−∂τ/∂ω: the back-EMF, and the
    D term where the duty is not clipped). A simulator that holds the torque over several physics steps applies
    τ + slope·ω₀ − slope·ω, the speed-proportional part as damping its integrator treats implicitly."""


@dataclass(frozen=True)
class OperatingConditions:
    """User settings of a session, kept apart from identified parameters: scalars, or one value per env."""

    supply_v: float | Sequence[float] | None = None
    """Source voltage of the shared supply [V]; default the variant's nominal supply."""
    ambient_c: float | Sequence[float] = 25.0
    """Room temperature [°C]."""
    initial_temperature_c: float | Sequence[float] | None = None
    """Starting case and winding temperature; default the idle steady state (powered a while, not moving)."""


# --- the stepped servos ----------------------------------------------------------------------------------------


class ServoBank:
    """`n_envs` × `n_servos` STS3215 servos; the servos of one environment share one supply.

    Args:
        model: the physics (`ServoModel`); a bare `ServoVariant` or variant name builds its nominal model.
        n_envs: independent environments stepped together (1 for a single arm).
        ids: servo IDs, in servo order (default 1..n_servos).
        conditions: supply voltage, ambient and starting temperature (user settings).
        seed: seed of the sensor noise; environment k draws from seed + k.
        arm: the rigid-body arm effects like `payload` push on (the twin sets it); None without one.

    Arrays the hooks read (the step's context): `q`, `qd` [rad, rad/s], `load_nm` (the static load on each
    joint: gravity and external torques), `winding_c`, `case_c`, `v_bus` and `supply_current_a` ([n_envs, 1]),
    `config` (`LoopConfig`), `error_steps`, `demand`, `resistance`, `torque_constant`, `motor_speed`, `emf`,
    `dt`, `time_s`.
    """

    def __init__(
        self,
        model: ServoModel | ServoVariant | str,
        *,
        n_envs: int = 1,
        ids: Sequence[int] | None = None,
        conditions: OperatingConditions = OperatingConditions(),
        seed: int = 0,
        arm: ArmKinematics | None = None,
    ) -> None:
        self.model = model if isinstance(model, ServoModel) else ServoModel(model)
        n = self.model.n_servos
        if n_envs < 1:
            raise ValueError(f"n_envs must be at least 1, got {n_envs}")
        self.shape = (n_envs, n)
        self.ids = tuple(ids) if ids is not None else tuple(range(1, n + 1))
        if len(self.ids) != n:
            raise ValueError(f"{len(self.ids)} ids for {n} servos ({', '.join(self.model.servo_names)})")
        self.arm = arm
        self.gravity = np.array([0.0, 0.0, -9.81])
        self.conditions = conditions
        variant = self.model.variant
        self.supply_v = variant.nominal_supply_v if conditions.supply_v is None else conditions.supply_v
        self._source_v = np.broadcast_to(np.asarray(self.supply_v, dtype=float).reshape(-1, 1), (n_envs, 1)).copy()
        self._ambient_c = np.broadcast_to(np.asarray(conditions.ambient_c, dtype=float).reshape(-1, 1), (n_envs, 1)).copy()
        self._seeds = [seed + k for k in range(n_envs)]

        self.tables = np.zeros((n_envs * n, TABLE_SIZE), dtype=np.uint8)
        self.registers = tuple(
            RegisterFile({**variant.register_values, "ID": self.ids[k % n]}, storage=self.tables[k])
            for k in range(n_envs * n)
        )
        """Every servo's control table, environment-major: `registers[env * n_servos + servo]`."""
        self._index = {id(r): divmod(k, n) for k, r in enumerate(self.registers)}
        for registers in self.registers:
            registers.add_write_listener(self._on_write)
        self.time_s = 0.0
        self.dt = 0.0
        self.thermal_interval_s = THERMAL_INTERVAL_S
        self.diverged = np.zeros(n_envs, dtype=bool)
        """Environments whose state went non-finite (their registers keep the last finite values)."""
        self.on_divergence = "raise"
        """"raise" `ServoModelDiverged` when an environment's state goes non-finite, or "mark" it in `diverged`."""
        self.joint_state: Callable[[], tuple[float, np.ndarray, np.ndarray]] | None = None
        """Where a sensor sample reads a stamp of the instant and the joints' angles and speeds now, when the bank is
        stepped less often than its joints move (a simulator holding the servos' output over several physics steps
        sets it, with `joint_stamp`)."""
        self.joint_stamp: Callable[[], float] | None = None
        """The stamp `joint_state` would return now, without reading the joints (optional: with it, a sample at an
        instant already sampled costs one call)."""
        self.compiled = True
        """Step with the compiled step when every enabled effect has kernels (`lerobot_tear.servo.compiled`); False
        forces the Python step (the same numbers, to the bit, ~10x slower). Call `refresh()` after changing it."""
        self._python_step_reason: str | None = None
        self.refresh()
        self.reset()

    # --- setup ---------------------------------------------------------------------------------------------------
    @property
    def effects(self) -> EffectSet:
        return self.model.effects

    @property
    def motor(self) -> DcMotor:
        return self.model.motor

    @property
    def n_envs(self) -> int:
        return self.shape[0]

    def tables_of(self, env: int) -> tuple[RegisterFile, ...]:
        """The control tables of one environment's servos, in servo order."""
        n = self.shape[1]
        return self.registers[env * n : (env + 1) * n]

    def refresh(self) -> None:
        """Re-read the model after its parameters or effects changed (which hooks run, the thermal network)."""
        effects = self.model.effects
        self._hooks = {hook: [e for e in effects.implementing(hook)] for hook in HOOKS}
        self.pushes_on_joints = bool(self._hooks["external_torque"])
        """Some enabled effect applies torques from outside the servo (a simulator must ask `external_torque`)."""
        self._version = model_version()
        self._network = self.model.thermal_network()
        self._idle_current = self.model.motor.idle_current_a
        reason = python_step_reason(self) if self.compiled else "compiled=False"
        if reason is not None and reason != self._python_step_reason:
            logger.debug("servo bank %s: the Python step runs (%s)", self.shape, reason)
        self._python_step_reason = reason
        self._compiled = CompiledStep(self) if reason is None else None
        if hasattr(self, "winding_c"):
            self._update_motor_constants()

    def state(self, effect: Effect) -> SimpleNamespace:
        """The per-servo state `effect` keeps in this bank (timers, histories): effects own parameters and
        physics, banks own state, so one model can drive several banks."""
        state = self._effect_states.get(effect.name)
        if state is None:
            state = self._effect_states[effect.name] = SimpleNamespace()
        return state

    def sync(self) -> None:
        """`refresh` if a parameter was set or an effect switched since (one integer compare otherwise)."""
        if self._version != model_version():
            self.refresh()

    def reset(self, env: int | None = None, *, temperature_c: float | None = None) -> None:
        """Start over (all environments, or one): temperatures at the start value (the conditions' initial
        temperature, else the idle steady state; or `temperature_c`), firmware at rest, protections and every
        effect's per-servo state cleared, clock kept."""
        envs = range(self.n_envs) if env is None else [env]
        initial = self.conditions.initial_temperature_c if temperature_c is None else temperature_c
        idle = self.model.idle_temperature(self._ambient_c, self._source_v)
        start = idle if initial is None else np.broadcast_to(
            np.asarray(initial, dtype=float).reshape(-1, 1), (self.n_envs, 1)
        )
        start = np.broadcast_to(start, self.shape)
        if env is None:
            shape = self.shape
            self.q, self.qd, self.load_nm = np.zeros(shape), np.zeros(shape), np.zeros(shape)
            self.winding_c, self.case_c = start.copy(), start.copy()
            self.target_steps = np.full(shape, np.nan)
            self.profile_speed = np.zeros(shape)
            self.duty, self.motor_current_a, self.sensed_current_a = np.zeros(shape), np.zeros(shape), np.zeros(shape)
            self.overcurrent_s = np.zeros(shape)
            self.overcurrent_tripped = np.zeros(shape, dtype=bool)
            self.goal_written = np.zeros(shape, dtype=bool)
            self.goal_written_any = False
            self._fresh_targets = True
            self._idle_total_a = float(shape[1] * self._idle_current)
            """The supply current of one arm's boards at rest [A]."""
            self.v_bus = self._source_v.copy()
            self.supply_current_a = np.full((self.n_envs, 1), shape[1] * self._idle_current)
            self.supply_conductance = np.zeros((self.n_envs, 1))
            self._rngs = [np.random.default_rng(s) for s in self._seeds]
            self._heat_j = np.zeros((3, *shape))
            self._rows_of: LoopConfig | None = None
            self._no_overload = SimpleNamespace(timer_s=np.zeros(shape), tripped=np.zeros(shape, dtype=bool))
            self._no_backlash = SimpleNamespace(offset_rad=np.zeros(shape), rotor_speed=np.zeros(shape))
            self._thermal_span = 0.0
            self.friction_w = np.zeros(shape)
            self.motor_torque_nm = np.zeros(shape)
            self.viscous_nm_s_per_rad = np.zeros(shape)
            self._check_overheat = True
            self._stepped = False
            self._update_motor_constants()
            self._sampled_at: float | None = None
            self._config: LoopConfig | None = None
            self.torque_mode = self.config.torque_mode.copy()
            self.diverged[:] = False
            self._effect_states: dict[str, SimpleNamespace] = {}
            for effect in self.effects:
                effect.reset(self)
            return
        for k in envs:
            self.winding_c[k], self.case_c[k] = start[k], start[k]
            self.target_steps[k], self.profile_speed[k] = np.nan, 0.0
            self._fresh_targets = True
            self.duty[k] = self.motor_current_a[k] = self.sensed_current_a[k] = self.overcurrent_s[k] = 0.0
            self.supply_current_a[k] = self.shape[1] * self._idle_current
            self.supply_conductance[k] = 0.0
            self.overcurrent_tripped[k] = False
            self.v_bus[k] = self._source_v[k]
            self.diverged[k] = False
            for effect in self.effects:
                effect.reset_env(self, k)
        self._update_motor_constants()

    def reseed(self, seeds: Sequence[int]) -> None:
        """Give each environment its own sensor-noise seed (e.g. a replay segment's, whichever batch runs it)."""
        if len(seeds) != self.n_envs:
            raise ValueError(f"{len(seeds)} seeds for {self.n_envs} environments")
        self._seeds = [int(s) for s in seeds]
        self._rngs = [np.random.default_rng(s) for s in self._seeds]

    def hold_position(self, env: int) -> None:
        """Let one environment's servos hold where their joints are now (`q`): Goal_Position and the firmware's
        profiled target move to the present position, as when torque is switched on."""
        register = BY_NAME["Goal_Position"]
        steps = np.rint(self.encoder()[env])
        config = self.config
        present = np.mod(steps - config.homing[env], STEPS_PER_REV)
        rows = self.tables[env * self.shape[1] : (env + 1) * self.shape[1]]
        encode_column(rows, register, present)
        config.goal_steps[env] = goal_steps(present, config.min_limit[env], config.max_limit[env], config.homing[env])
        self.target_steps[env], self.profile_speed[env] = steps, 0.0

    def set_source_voltage(self, env: int, volts: float) -> None:
        """Put one environment's servos on a supply of `volts` [V] (a batch of arms on different supplies;
        `supply_v` stays the batch's default). Call `reset(env)` after it to start that environment's servos
        at their idle temperature on this supply, as a bank built with it would."""
        self._source_v[env] = volts
        self.v_bus[env] = volts

    def restore_logged(self, env: int, logged: dict[str, np.ndarray]) -> None:
        """Restart one environment's effect states from a logged row (`Effect.restore_env`), e.g. which side of its
        backlash the gear teeth touch: a replay restarted in the wrong state drifts from the log for no physical
        reason."""
        for effect in self.effects:
            if effect.enabled:
                effect.restore_env(self, env, logged)

    def set_temperatures(self, env: int, case_c: np.ndarray, winding_c: np.ndarray | None = None) -> None:
        """Start one environment's servos at these temperatures [°C] (the winding at the case's unless given)."""
        self.case_c[env] = case_c
        self.winding_c[env] = case_c if winding_c is None else winding_c
        self._update_motor_constants()

    @property
    def config(self) -> LoopConfig:
        """The decoded control tables (re-read after any write other than a Goal_Position)."""
        if self._config is None:
            self._config = LoopConfig.read(self.tables, self.shape, self.model)
            self._check_overheat = True  # e.g. torque switched on again on a hot servo: cut at the next step
        return self._config

    # --- simulation ---------------------------------------------------------------------------------------------
    def external_torque(self, *, refresh: bool = True) -> np.ndarray:
        """Torques [N·m] effects put on the joints from outside the servo (before the next step), at the joints'
        present state (`refresh=False`: at `q`, `qd` as set by the caller)."""
        self.sync()
        if refresh and self.joint_state is not None:
            _, self.q, self.qd = self.joint_state()
        torque = np.zeros(self.shape)
        for effect in self._hooks["external_torque"]:
            torque = effect.external_torque(torque, self)
        return torque

    def step(self, dt: float, q: np.ndarray, qd: np.ndarray, load_nm: np.ndarray) -> ServoDrive:
        """Advance every servo by `dt` given each joint's angle, speed and the static load torque on it
        (all [n_envs, n_servos]); returns what the servos apply to the joints.

        Runs the compiled step when every enabled effect has kernels, else composes the hooks in Python
        (`python_step`): the same hook points in the same order, the same numbers."""
        self.sync()
        if self._compiled is None:
            return self.python_step(dt, q, qd, load_nm)
        config, shape = self.config, self.shape
        self.dt, self.q, self.qd, self.load_nm = dt, q, qd, load_nm
        q, qd, load = (_state_array(x, shape) for x in (q, qd, load_nm))
        if self._rows_of is not config:
            self._config_rows, self._rows_of = config_rows(config), config
        constants = self._constants
        if constants is None:
            constants = self._constants = np.empty((4, *shape))
            for row, value in enumerate((self.resistance, self.torque_constant, self.back_emf_constant, self._kt_per_ohm)):
                constants[row] = value
            self.resistance, self.torque_constant, self.back_emf_constant, self._kt_per_ohm = constants
        compiled = self._compiled
        overload = self.state(compiled.overload) if compiled.overload is not None else self._no_overload
        backlash = self.state(compiled.backlash) if compiled.backlash is not None else self._no_backlash
        out, supply = np.empty((N_OUTPUTS, *shape)), np.empty((3, shape[0], 1))
        thermal = compiled_step(
            float(dt), self.time_s, self._thermal_span, self.thermal_interval_s, self._fresh_targets,
            config.all_driving, compiled.flags, compiled.params, self._config_rows, config.torque_mode,
            config.goal_steps, q, qd, load, self.target_steps, self.profile_speed, self.winding_c, self.case_c,
            self.overcurrent_s, overload.timer_s, overload.tripped, backlash.offset_rad, backlash.rotor_speed,
            constants, self._heat_j, self.friction_w,
            self._source_v, self._ambient_c, self._idle_total_a, self.v_bus, self.supply_current_a,
            self.supply_conductance, out, supply,
        )  # fmt: skip
        self._fresh_targets = False
        self.v_bus, self.supply_current_a, self.supply_conductance = supply
        self.duty, self.motor_current_a, self.sensed_current_a = out[O_DUTY], out[O_CURRENT], out[O_SENSED]
        self.motor_torque_nm, self.viscous_nm_s_per_rad = out[O_TORQUE], out[O_DAMPING]
        self.error_steps, self.demand, self.emf, self.motor_speed = out[O_ERROR], out[O_DEMAND], out[O_EMF], out[O_MOTOR_SPEED]
        self._thermal_span = 0.0 if thermal else self._thermal_span + dt
        self._protect(thermal, compiled.flags[F_CURRENT_LIMIT])
        self.time_s += dt
        return ServoDrive(out[O_TORQUE], out[O_FRICTION], out[O_DAMPING], out[O_SLOPE])

    def _protect(self, thermal_update: bool, current_limited: bool) -> None:
        """After a step: the protections (`_unload_protected`) where that step's physics calls for them, and
        the goal-write flags cleared."""
        config = self.config
        if thermal_update or self._check_overheat:
            self._unload_protected()
        if current_limited and config.any_overcurrent_cut and np.count_nonzero(self.overcurrent_s >= config.overcurrent_time_s):
            self._unload_protected()
        if self.goal_written_any:
            self.goal_written[:] = False
            self.goal_written_any = False
        self._stepped = True

    def python_step(self, dt: float, q: np.ndarray, qd: np.ndarray, load_nm: np.ndarray) -> ServoDrive:
        """`step` composed of the enabled effects' Python hooks (any effect set; `step` uses it when an effect
        has no kernel)."""
        hooks, config = self._hooks, self.config
        self.dt, self.q, self.qd, self.load_nm = dt, q, qd, load_nm
        goal = config.goal_steps
        for effect in hooks["goal"]:
            goal = effect.goal(goal, self)
        v_bus = self._source_v
        for effect in hooks["bus_voltage"]:
            v_bus = effect.bus_voltage(v_bus, self)
        self.v_bus = v_bus

        # firmware: profiled target and position loop
        encoder = np.rint(self.encoder())
        if self._fresh_targets or not config.all_driving:
            # with torque off the servo follows its own position, so enabling torque holds the arm there
            hold = ~config.driving | np.isnan(self.target_steps)
            self.target_steps = np.where(hold, encoder, self.target_steps)
            self.profile_speed = np.where(hold, 0.0, self.profile_speed)
            self._fresh_targets = False
        target, speed = self.target_steps, self.profile_speed
        moving = (goal != target) | (speed != 0.0)
        if hooks["goal"]:
            moving &= ~np.isnan(goal)
        if np.count_nonzero(moving):
            advanced, speed = advance_profile(target, speed, goal, config.speed_cap, config.accel_cap, float(dt))
            if hooks["goal"]:  # a goal not yet due (NaN) leaves its servo's profile where it is
                advanced, speed = np.where(moving, advanced, target), np.where(moving, speed, self.profile_speed)
            # (otherwise every goal is finite, and the profile leaves a servo at rest on its goal as it is)
            self.target_steps = target = advanced
            self.profile_speed = speed
        self.error_steps = error = target - encoder
        kp = config.kp
        for effect in hooks["position_gain"]:
            kp = effect.position_gain(kp, self)
        # P on the error, D on the error's rate of change (the profiled target's speed minus the joint's)
        raw = loop_demand(kp, error, config.kd, self.profile_speed, qd)
        for effect in hooks["demand"]:
            raw = effect.demand(raw, self)
        limit = config.duty_limit
        self.demand = demand = np.minimum(limit, np.maximum(config.negative_duty_limit, raw))
        for effect in hooks["output_limit"]:
            limit = effect.output_limit(limit, self)
        duty = demand if limit is config.duty_limit else np.minimum(limit, np.maximum(-limit, demand))
        if not config.all_driving:
            duty = np.where(config.driving, duty, 0.0)

        # motor (resistance and the motor constants follow the winding temperature, updated at the thermal rate)
        resistance, kt, motor_speed = self.resistance, self.torque_constant, qd
        for effect in hooks["motor_speed"]:
            motor_speed = effect.motor_speed(motor_speed, self)
        self.motor_speed = motor_speed
        emf = 0.0
        for effect in hooks["back_emf"]:
            emf = effect.back_emf(emf, self)
        self.emf = emf
        # how fast the motor torque falls with joint speed while the duty follows the loop: the back-EMF, and the
        # D term where the duty is not clipped (a simulator may integrate this part implicitly)
        slope_duty = np.where((np.abs(raw) < limit) & (duty != 0.0), config.kd, 0.0)
        if hooks["limit_duty"]:
            limited = duty
            for effect in hooks["limit_duty"]:
                limited = effect.limit_duty(limited, self)
            cut = np.abs(limited) < np.abs(duty)
            np.multiply(np.add(self.overcurrent_s, dt, out=self.overcurrent_s), cut, out=self.overcurrent_s)
            duty = limited
            if np.count_nonzero(cut):
                slope_duty = np.where(cut, 0.0, slope_duty)
        current = motor_current(duty, v_bus, emf, resistance)
        slope = torque_slope(self._kt_per_ohm, slope_duty, v_bus, self.back_emf_constant if hooks["back_emf"] else 0.0)
        if not config.all_driving:
            current = np.where(config.closed, current, 0.0)
            slope = np.where(config.closed, np.where(config.driving, slope, self._kt_per_ohm * self.back_emf_constant), 0.0)
        torque = kt * current
        if hooks["transmit"]:
            for effect in hooks["transmit"]:
                torque = effect.transmit(torque, self)
            slope = np.where(torque == 0.0, 0.0, slope)  # e.g. inside a backlash gap nothing reaches the joint
        self.duty, self.motor_current_a, self.motor_torque_nm = duty, current, torque
        self.sensed_current_a = sensed = duty * current
        self.supply_current_a, self.supply_conductance = supply_arrays(  # dI/dV at this duty
            self._idle_total_a, sensed, _full(duty, self.shape), _full(resistance, self.shape)
        )

        # friction: viscous first, then the budget (gear_efficiency reads the torque the motor makes and the
        # no-load losses); grease follows the case temperature of the last thermal update
        damping = friction = 0.0
        for effect in hooks["damping"]:
            damping = effect.damping(damping, self)
        self.viscous_nm_s_per_rad = damping
        for effect in hooks["friction"]:
            friction = effect.friction(friction, self)
        joint_speed = np.abs(qd)
        friction_w = (friction + damping * joint_speed) * joint_speed  # sliding: the budget is spent, as heat

        # heat: the network advances at the thermal rate, with the mean heat of the steps since
        joule_w, idle_w = current * current * resistance, v_bus * self._idle_current
        heat_j = self._heat_j  # [joule, idle, friction] energy since the last thermal update [J]
        heat_j[0] += joule_w * dt
        heat_j[1] += idle_w * dt
        heat_j[2] += friction_w * dt
        self._thermal_span += dt
        thermal = self._thermal_span >= self.thermal_interval_s - 1e-9
        if thermal:
            span = self._thermal_span
            self.friction_w = heat_j[2] / span
            self._advance_heat(Heat(heat_j[0] / span, heat_j[1] / span), span)
            heat_j[:] = 0.0
            self._thermal_span = 0.0
        self._protect(thermal, bool(hooks["limit_duty"]))
        self.time_s += dt
        return ServoDrive(torque, _full(friction, self.shape), _full(damping, self.shape), _full(slope, self.shape))

    def _advance_heat(self, heat: Heat, span: float) -> None:
        """Advance the thermal network by `span` seconds with `heat`, then update what follows the
        temperatures: resistance, torque constant, the overheat protection."""
        ambient = self._ambient_c
        for effect in self._hooks["ambient"]:
            ambient = effect.ambient(ambient, self)
        for effect in self._hooks["heat"]:
            heat = effect.heat(heat, self)
        self.winding_c, self.case_c = self._network.euler_step(self.winding_c, self.case_c, heat, ambient, span)
        self._update_motor_constants()

    def _update_motor_constants(self) -> None:
        motor = self.model.motor
        resistance, kt, ke = motor.r25_ohm, motor.kt25_nm_per_a, motor.ke25_v_s_per_rad
        for effect in self._hooks["resistance"]:
            resistance = effect.resistance(resistance, self)
        for effect in self._hooks["torque_constant"]:
            kt = effect.torque_constant(kt, self)
        for effect in self._hooks["back_emf_constant"]:
            ke = effect.back_emf_constant(ke, self)
        self.resistance, self.torque_constant, self.back_emf_constant = resistance, kt, ke
        self._kt_per_ohm = kt / resistance
        self._constants: np.ndarray | None = None  # the compiled step's copy [R, kt, ke, kt/R], rebuilt on use

    def encoder(self) -> np.ndarray:
        """Where each encoder reads its joint now [steps, unrounded, before Homing_Offset], through the hooks."""
        encoder = encoder_reading(self.q)
        for effect in self._hooks["encoder"]:
            encoder = effect.encoder(encoder, self)
        return encoder

    def readings(self) -> Readings:
        """What the sensors measure now (physical units, no noise), through the `sensed` hooks."""
        readings = Readings(np.abs(self.sensed_current_a), self.v_bus, self.case_c)
        for effect in self._hooks["sensed"]:
            readings = effect.sensed(readings, self)
        return readings

    def _unload_protected(self) -> None:
        """The protections that cut torque when Unloading_Condition arms them: overheat (checked every step, at
        Max_Temperature_Limit) and over-current (the current limit cutting for Over_Current_Protection_Time)."""
        config = self.config
        temperature = self.readings().temperature_c if self._hooks["sensed"] else self.case_c
        cut = (np.rint(temperature) >= config.max_temperature_c) & config.overheat_cuts
        if self._hooks["limit_duty"]:
            overcurrent = (self.overcurrent_s >= config.overcurrent_time_s) & config.overcurrent_cuts
            self.overcurrent_tripped |= overcurrent
            cut |= overcurrent
        self._check_overheat = False
        if cut.any():
            for env, servo in zip(*np.nonzero(cut)):
                self.registers[env * self.shape[1] + servo].store("Torque_Enable", 0)
                self.torque_mode[env, servo] = 0
            self._config = None

    def status(self) -> np.ndarray:
        """Status register bits of every servo, as the firmware's last step left them (0 before the first)."""
        if not self._stepped:
            return np.zeros(self.shape, dtype=np.int64)
        config, readings = self.config, self.readings()
        bits = np.where(np.rint(readings.temperature_c) >= config.max_temperature_c, StatusBit.OVERHEAT, 0)
        overcurrent = (self.overcurrent_s >= config.overcurrent_time_s) | self.overcurrent_tripped
        bits |= np.where(overcurrent, StatusBit.OVERCURRENT, 0)
        voltage = readings.voltage_v
        bits |= np.where((voltage < config.min_voltage_v) | (voltage > config.max_voltage_v), StatusBit.VOLTAGE, 0)
        for effect in self._hooks["status"]:
            bits = effect.status(bits, self)
        return bits

    # --- sensors ---------------------------------------------------------------------------------------------------
    def sample(self) -> None:
        """Write the Present_* registers of every servo from the current state (once per simulation instant)."""
        now = self.time_s
        if self.joint_state is not None:
            if self.joint_stamp is not None and self._sampled_at == self.joint_stamp():
                return  # e.g. the other servos of one SYNC_READ: this instant is sampled already
            now, q, qd = self.joint_state()
            if self._sampled_at == now:
                return
            self.q, self.qd = q, qd
        elif self._sampled_at == now:
            return
        self._sampled_at = now
        sensors, config = self.model.sensors, self.config
        draws = np.stack([rng.normal(size=(5, self.shape[1])) for rng in self._rngs], axis=1)  # [5, E, S]
        encoder = self.encoder()
        readings = self.readings()
        present = np.mod(np.rint(encoder - config.homing + sensors.position_noise_steps * draws[0]), STEPS_PER_REV)
        velocity = np.rint(self.qd * STEPS_PER_RAD + sensors.velocity_noise_steps_s * draws[1])
        target = np.where(np.isnan(self.target_steps), encoder, self.target_steps)
        moving = (np.abs(velocity) > MOVING_SPEED_STEPS_S) | (np.abs(config.goal_steps - target) > 1)
        values = np.stack([  # in SAMPLED order, each rounded and clipped to its register's range below
            present,
            velocity,
            PRESENT_LOAD_SIGN * self.duty / LOAD_LSB,
            readings.voltage_v / VOLTAGE_LSB_V + sensors.voltage_noise_counts * draws[2],
            readings.temperature_c + sensors.temperature_noise_c * draws[3],
            readings.current_a / CURRENT_LSB_A + sensors.current_noise_counts * draws[4],
            self.status(),
            moving,
            np.mod(np.rint(target - config.homing), STEPS_PER_REV),
        ])  # fmt: skip
        values = np.minimum(np.maximum(np.rint(values), SAMPLED_LOW), SAMPLED_HIGH)
        finite = self._physical() & np.isfinite(values).all(axis=0)
        if not finite.all():
            self._diverged(finite)
        SAMPLED.encode(self.tables, np.where(finite, values, 0.0))
        released = (config.torque_mode == 0) & finite
        if np.count_nonzero(released):  # with torque off Goal_Position follows the joint
            encode_column(self.tables, BY_NAME["Goal_Position"], np.where(released, present, decode_column(
                self.tables, BY_NAME["Goal_Position"]).reshape(self.shape)))
            config.goal_steps[:] = np.where(released, goal_steps(present, config.min_limit, config.max_limit, config.homing), config.goal_steps)

    def _physical(self) -> np.ndarray:
        """Servos whose state is still physical: finite, the bus between 0 V and well above its source, the
        windings below 1000 °C, currents below 1000 A. Anything else is a diverging simulation (NaN compares
        False, without a warning)."""
        bus = (self.v_bus >= 0.0) & (self.v_bus <= 2.0 * self._source_v + 1.0)  # [n_envs, 1]: broadcasts
        return (
            (np.abs(self.winding_c) < 1000.0) & bus
            & (np.abs(self.case_c) < 1000.0)
            & (np.abs(self.motor_current_a) < 1000.0)
            & np.isfinite(self.q)
            & np.isfinite(self.qd)
        )

    def _diverged(self, finite: np.ndarray) -> None:
        envs = sorted({int(e) for e in np.nonzero(~finite)[0]})
        self.diverged[envs] = True
        if self.on_divergence == "mark":
            return
        names = [self.model.servo_names[s] for s in sorted({int(s) for s in np.nonzero(~finite)[1]})]
        raise ServoModelDiverged(
            f"the servo model diverged (a non-finite or unphysical state) in environment(s) {envs}, servo(s) "
            f"{', '.join(names)}: its parameters make the simulation unstable; nothing of it was written to the registers"
        )

    # --- control table -----------------------------------------------------------------------------------------
    def write_goals(self, goal_position: np.ndarray) -> None:
        """Write Goal_Position [steps, as on the bus] of every servo of every environment at once ([n_envs,
        n_servos]): the vectorised form of a SYNC_WRITE, seen by the model exactly like one."""
        goal = np.asarray(goal_position)
        if goal.shape != self.shape:
            raise ValueError(f"goal_position must have shape {self.shape}, got {goal.shape}")
        register = BY_NAME["Goal_Position"]
        if np.any(np.abs(goal) >= 1 << register.sign_bit):
            raise ValueError("Goal_Position must fit below its sign bit (|goal| < 32768 steps)")
        encode_column(self.tables, register, np.rint(goal))
        config = self.config
        config.goal_steps[:] = goal_steps(np.rint(goal).astype(float), config.min_limit, config.max_limit, config.homing)
        self.goal_written[:] = True
        self.goal_written_any = True
        if self._hooks["on_goal_write"]:
            envs, servos = np.indices(self.shape).reshape(2, -1)
            for effect in self._hooks["on_goal_write"]:
                effect.on_goal_write(envs, servos, self)

    def telemetry(self) -> dict[str, np.ndarray]:
        """The Present_* registers and Status of every servo as signed counts ([n_envs, n_servos]), sampled
        now: what a SYNC_READ of the telemetry block returns, without the bytes."""
        self.sample()
        values = TELEMETRY.decode(self.tables)
        return {register.name: row.reshape(self.shape) for register, row in zip(TELEMETRY.registers, values)}

    def _on_write(self, registers: RegisterFile, names: tuple[str, ...]) -> None:
        """Firmware reactions to a write, from the bus or through `RegisterFile.set`: the model sees every write."""
        env, servo = self._index[id(registers)]
        if names == ("Goal_Position",) and self._config is not None:
            # The write a control loop makes every tick: update the goal without re-reading the table.
            config = self._config
            config.goal_steps[env, servo] = goal_steps(
                float(registers.get("Goal_Position")), float(config.min_limit[env, servo]),
                float(config.max_limit[env, servo]), float(config.homing[env, servo]),
            )  # fmt: skip
            self._goal_written(env, servo)
            return
        if "Max_Torque_Limit" in names:
            registers.store("Torque_Limit", registers.get("Max_Torque_Limit"))
        was_driving = self.torque_mode[env, servo] == 1
        self.torque_mode[env, servo] = registers.get("Torque_Enable")
        if self.torque_mode[env, servo] == 1 and not was_driving:
            # Enabling torque holds the present position: goal and profile start where the joint is.
            for effect in self._hooks["on_torque_enable"]:
                effect.on_torque_enable(env, servo, self)
            self.overcurrent_tripped[env, servo], self.overcurrent_s[env, servo] = False, 0.0
            step = float(np.rint(self.encoder()[env, servo]))
            registers.store("Goal_Position", int(step - registers.get("Homing_Offset")) % STEPS_PER_REV)
            self.target_steps[env, servo], self.profile_speed[env, servo] = step, 0.0
        if "Goal_Position" in names:
            self._goal_written(env, servo)
        self._config = None

    def _goal_written(self, env: int, servo: int) -> None:
        self.goal_written[env, servo] = True
        self.goal_written_any = True
        for effect in self._hooks["on_goal_write"]:
            effect.on_goal_write(env, servo, self)
