"""The SO-101 digital twin: the MuJoCo arm driven by six simulated STS3215 servos, one arm or a batch.

Each physics step the servo model (`lerobot_tear.servo.model.ServoBank`) reads joint angles, speeds and
loads, computes motor torque, friction and damping from its control tables, and MuJoCo integrates the arm.
A twin may hold several environments (one `MjData` each on one `MjModel`) that step together, so the
servo model runs once per step for all of them; `n_envs = 1` is the single arm the emulator, the drivers
and the tests use, and its `data` / `devices` / `joint_positions()` are that arm's. The servos' control
tables are exposed as bus devices, so the Feetech bus emulator and the twin arm driver talk to the twin
exactly as they would to the real servos.

Physics in one place: the twin only supplies rigid bodies and kinematics. Servo physics, and effects that
push on the arm from outside (the `payload` effect and its parameters, a user's spring), live in the servo
model; the twin applies their torques as generalised forces (`ArmKinematics`).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from lerobot_tear.bus.device import RegisterDevice
from lerobot_tear.paths import asset
from lerobot_tear.servo.calibrated import build_servo_model
from lerobot_tear.servo.effect import load_effect_modules
from lerobot_tear.servo.effects import EffectSet
from lerobot_tear.servo.effects.mechanical import Payload, PayloadOutOfReach
from lerobot_tear.servo.model import OperatingConditions, ServoBank, ServoModel
from lerobot_tear.servo.variant import DEFAULT_VARIANT, load_variant
from lerobot_tear.sim import limits
from lerobot_tear.sim.coupling import ServoCoupling, SimulationDiverged, _index
from lerobot_tear.sim.kinematics import TCP_SITE
from lerobot_tear.sim.scene import scene_info
from lerobot_tear.so101 import ARM_JOINTS, JOINTS, MOTOR_IDS
from lerobot_tear.validation import check_number

PAYLOAD_RETRY_S = Payload.retry_s
"""Simulated time between the payload's own tries to tie its thread while the pose keeps it out of reach."""

__all__ = [
    "PAYLOAD_RETRY_S", "PayloadOutOfReach", "SimulationDiverged", "So101Twin", "TwinConfig", "TwinEnvironment"
]  # fmt: skip


@dataclass
class TwinConfig:
    """How to build the simulated arm."""

    # Servo parameter set: sts3215_c001 (7.4 V servos on the stock 5 V supply) or sts3215_c018 (12 V).
    variant: str = DEFAULT_VARIANT
    # Source voltage of the shared supply [V]; default: the variant's nominal supply.
    supply_v: float | None = None
    # Room temperature [°C].
    ambient_c: float = 25.0
    # Starting servo temperature [°C]; default: idle steady state (powered for a while, not moving).
    initial_temperature_c: float | None = None
    # Servo-model effects to switch or tune, e.g. "supply_sag:r_ohm=0.4,-kt_derating" (see `lerobot-tear effects`);
    # applied on top of --model when both are given.
    effects: str = ""
    # Calibrated servo-model file (JSON, e.g. written by the model-gap workflow): variant, effects, every parameter.
    model: Path | None = None
    # Modules registering effects of your own, comma-separated: dotted names or .py paths (see docs/servo-model.md).
    effect_modules: str = ""
    # Seed of the sensor noise (and of a scenario's random draws).
    seed: int = 0
    # Physics step [s]; default the MJCF's 2 ms. Long static holds run well at 5-10 ms.
    timestep: float | None = None
    # Interval of the servos' firmware output updates [s] (rounded to whole physics steps; the output holds in
    # between, its speed-proportional part integrated implicitly by MuJoCo). The STS3215 updates at up to 1 kHz;
    # 4 ms keeps the physics tests within register resolution of updating every step.
    servo_interval_s: float = 0.004
    # Scene file under sim_assets/so101/.
    scene: str = "scene.xml"
    # Keyframe of the scene the arm (and cube) start in.
    keyframe: str = "home"

    def __post_init__(self) -> None:
        """Refuse settings no SO-101 can have, naming the flag (ranges and sources: `sim.limits`)."""
        if self.effect_modules:
            load_effect_modules(self.effect_modules)
        load_variant(self.variant)  # an unknown variant fails here, listing the available ones
        scene_info(self.scene, self.keyframe)
        limits.AMBIENT_C.check("ambient_c", self.ambient_c)
        if self.initial_temperature_c is not None:
            limits.SERVO_TEMPERATURE_C.check("initial_temperature_c", self.initial_temperature_c)
        if self.supply_v is not None:
            limits.SUPPLY_V.check("supply_v", self.supply_v)
        if self.timestep is not None:
            limits.TIMESTEP_S.check("timestep", self.timestep)
        limits.SERVO_INTERVAL_S.check("servo_interval_s", self.servo_interval_s)
        check_number("seed", self.seed, 0, why="numpy seeds are non-negative")
        if self.model is not None:
            self.model = Path(self.model)
            build_servo_model(self.variant, self.effects, self.model)  # a bad file fails here, naming the field

    def servo_model(self) -> ServoModel:
        """The servo model this configuration describes (`--model` file, then `--effects` on top)."""
        return build_servo_model(self.variant, self.effects, self.model)

    def conditions(self) -> OperatingConditions:
        return OperatingConditions(self.supply_v, self.ambient_c, self.initial_temperature_c)


class So101Twin:
    """A simulated SO-101 follower (or `n_envs` of them): MuJoCo rigid bodies plus the STS3215 servo model.

    Args:
        config: how to build it.
        effects: an effect set to use instead of the one `config` describes (scenarios adjust it first).
        servo_model: a whole servo model to use instead of the one `config` describes.
        n_envs: environments stepped together (independent arms on one MuJoCo model).

    Not thread-safe by itself: callers that step it from one thread while the bus emulator serves it
    from another hold `lock` (the devices in `devices` do so on every access).
    """

    def __init__(
        self,
        config: TwinConfig | None = None,
        *,
        effects: EffectSet | None = None,
        servo_model: ServoModel | None = None,
        n_envs: int = 1,
    ) -> None:
        self.config = config or TwinConfig()
        if servo_model is None:
            servo_model = self.config.servo_model()
            if effects is not None:
                servo_model.effects = effects
        self.model = mujoco.MjModel.from_xml_path(str(asset("so101", self.config.scene)))
        if self.config.timestep is not None:
            self.model.opt.timestep = self.config.timestep
        self.datas = [mujoco.MjData(self.model) for _ in range(n_envs)]
        self._joint_ids = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in JOINTS]
        self._qpos = _index([self.model.jnt_qposadr[j] for j in self._joint_ids])
        self._dofs = _index([self.model.jnt_dofadr[j] for j in self._joint_ids])
        self.servos = ServoBank(
            servo_model,
            n_envs=n_envs,
            ids=[MOTOR_IDS[j] for j in JOINTS],
            conditions=self.config.conditions(),
            seed=self.config.seed,
            arm=_TwinArm(self),
        )
        """The servo bank (every environment's six servos)."""
        self.servos.gravity = self.model.opt.gravity.copy()
        self.model.dof_armature[self._dofs] = self.servos.motor.armature_kg_m2
        # Constraint softness (limits, friction loss, contacts) is derived from the mass matrix at compile
        # time; recompute it with the rotor inertia, or limits and friction are ~2000x too soft.
        mujoco.mj_setConst(self.model, self.datas[0])
        self.coupling = ServoCoupling(
            self.model, self.datas, JOINTS, JOINTS, self.servos,
            servo_steps=max(1, round(self.config.servo_interval_s / self.dt)),
        )  # fmt: skip
        """How the servos drive the MuJoCo joints (the firmware's update interval, implicit back-EMF)."""
        self.lock = threading.RLock()
        self.devices = self.devices_of(0)
        self.reset()

    # --- the single arm (environment 0) and the batch -------------------------------------------------------------
    @property
    def data(self) -> mujoco.MjData:
        """Environment 0's MuJoCo state (the arm of a single twin)."""
        return self.datas[0]

    @property
    def n_envs(self) -> int:
        return len(self.datas)

    @property
    def effects(self) -> EffectSet:
        return self.servos.effects

    def devices_of(self, env: int) -> list[RegisterDevice]:
        """Bus devices of one environment's servos."""
        return [RegisterDevice(r, lock=self.lock, refresh=self.sample) for r in self.servos.tables_of(env)]

    def environment(self, env: int) -> TwinEnvironment:
        """One environment of the batch as a single arm, for a `TwinArmDriver` of its own."""
        if not 0 <= env < self.n_envs:
            raise IndexError(f"environment {env} of a twin with {self.n_envs}")
        return TwinEnvironment(self, env)

    @property
    def dt(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def payload_fraction(self) -> float:
        """Share of the payload's weight hanging on arm 0 (a scenario ramps it to hang the weight gently)."""
        return float(self.servos.state(self.effects.payload).share[0])

    @payload_fraction.setter
    def payload_fraction(self, share: float) -> None:
        self.servos.state(self.effects.payload).share[0] = share

    def reset(
        self,
        keyframe: str | None = None,
        env: int | None = None,
        *,
        servos: bool = False,
        temperature_c: float | None = None,
    ) -> None:
        """Put the arm (and scene objects) of every environment, or of `env`, in a keyframe's pose, at rest.

        By default the servos keep their temperatures and state (a scene reset does not cool the motors); with
        `servos=True` they start over too, as a freshly built twin's would: temperatures at the configured
        start (or `temperature_c`, e.g. pre-heated), protections and current timers cleared, the supply at
        its source voltage, every effect's per-servo state reset, each servo holding the new pose. Control
        tables (calibration, gains, torque) are kept, so a connected driver carries on.
        """
        name = keyframe or self.config.keyframe
        key = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, name)
        if key < 0:
            raise ValueError(f"scene {self.config.scene} has no keyframe {name!r}")
        payload = self.effects.payload
        for k in range(self.n_envs) if env is None else [env]:
            data = self.datas[k]
            mujoco.mj_resetDataKeyframe(self.model, data, key)
            mujoco.mj_forward(self.model, data)
            self.servos.q[k], self.servos.qd[k] = data.qpos[self._qpos], 0.0
            self.coupling.diverged[k] = False
            if servos or temperature_c is not None:
                self.servos.reset(k, temperature_c=temperature_c)
                self.servos.hold_position(k)
            else:
                payload.reset_env(self.servos, k)
        self.coupling.restart()

    def attach_payload(self, env: int = 0) -> None:
        """Tie the payload's thread to the arm where, in the current pose, its moment arm is `lever_m`.

        Scenarios call this in the pose they hang the weight in (they keep `payload_fraction` at 0 until
        then). Otherwise the payload ties itself once the arm is in a pose that offers that moment arm
        (the folded home pose may not), looking again every `PAYLOAD_RETRY_S` of simulated time.
        """
        if not self.effects.payload.enabled:
            raise ValueError("the payload effect is off; enable it, e.g. --effects payload:mass_kg=0.5")
        mujoco.mj_forward(self.model, self.datas[env])
        self.effects.payload.attach(self.servos, env)

    def reset_objects(self, env: int = 0) -> None:
        """Put the scene's loose objects (the cube) back where the keyframe has them, at rest; the arm stays."""
        key = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, self.config.keyframe)
        arm_qpos = set(np.arange(self.model.nq)[self._qpos].tolist())
        arm_dofs = set(np.arange(self.model.nv)[self._dofs].tolist())
        objects_qpos = [i for i in range(self.model.nq) if i not in arm_qpos]
        objects_dofs = [i for i in range(self.model.nv) if i not in arm_dofs]
        data = self.datas[env]
        data.qpos[objects_qpos] = self.model.key_qpos[key][objects_qpos]
        data.qvel[objects_dofs] = 0.0
        mujoco.mj_forward(self.model, data)

    def joint_positions(self, env: int = 0) -> np.ndarray:
        """Joint angles [rad] in `JOINTS` order."""
        return self.datas[env].qpos[self._qpos].copy()

    def joint_velocities(self, env: int = 0) -> np.ndarray:
        return self.datas[env].qvel[self._dofs].copy()

    def set_joint_state(self, env: int, positions: np.ndarray, velocities: np.ndarray | None = None) -> None:
        """Place one environment's arm at joint angles [rad] (and speeds), e.g. where a log says it was."""
        data = self.datas[env]
        data.qpos[self._qpos] = positions
        data.qvel[self._dofs] = 0.0 if velocities is None else velocities
        mujoco.mj_forward(self.model, data)
        self.servos.q[env], self.servos.qd[env] = data.qpos[self._qpos], data.qvel[self._dofs]
        self.coupling.restart()

    def set_body_pose(self, body: str, position: np.ndarray, quaternion: np.ndarray | None = None, env: int = 0) -> None:
        """Place a free body of the scene (the cube) at `position` [m, world] with orientation `quaternion`
        (w, x, y, z; default unchanged), at rest; the next step sees it there."""
        body_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, body)
        if body_id < 0:
            raise ValueError(f"scene has no body {body!r}")
        joint = int(self.model.body_jntadr[body_id])
        if self.model.body_jntnum[body_id] != 1 or self.model.jnt_type[joint] != mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError(f"body {body!r} is not a free body (one free joint); only free bodies can be placed")
        data, address, dof = self.datas[env], int(self.model.jnt_qposadr[joint]), int(self.model.jnt_dofadr[joint])
        data.qpos[address : address + 3] = position
        if quaternion is not None:
            quaternion = np.asarray(quaternion, dtype=float)
            norm = float(np.linalg.norm(quaternion))
            if not np.isfinite(norm) or norm == 0.0:
                raise ValueError(f"quaternion must be a non-zero (w, x, y, z), got {quaternion.tolist()}")
            data.qpos[address + 3 : address + 7] = quaternion / norm
        data.qvel[dof : dof + 6] = 0.0
        mujoco.mj_forward(self.model, data)

    def step(self, n: int = 1) -> None:
        """Advance every environment by `n` physics steps.

        Raises `SimulationDiverged` when an environment's rigid-body state blew up (MuJoCo resets such a state
        by itself, so without this a cube flung away and put back would look like a normal episode); with
        `servos.on_divergence = "mark"` the environment is only flagged in `diverged`.
        """
        self.coupling.step(n)
        diverged = self.coupling.check_divergence()
        if diverged.any():
            self.servos.diverged |= diverged
            if self.servos.on_divergence != "mark":
                env = int(np.flatnonzero(diverged)[0])
                raise SimulationDiverged(
                    f"the twin's simulation diverged in environment {env} at t = {self.datas[env].time:.3f} s "
                    f"(MuJoCo warnings: {self.coupling.divergence_report(env)}); what follows is meaningless"
                )

    @property
    def diverged(self) -> np.ndarray:
        """Environments whose rigid-body or servo state diverged since their last reset."""
        return self.coupling.diverged | self.servos.diverged

    def advance(self, seconds: float) -> None:
        """Advance by `seconds` of simulated time (rounded to whole physics steps)."""
        self.step(max(0, round(seconds / self.dt)))

    def sample(self) -> None:
        """Let the servos sample their sensors into the Present_* registers now."""
        self.servos.sample()

    def body_position(self, name: str, env: int = 0) -> np.ndarray:
        """World position of a body (e.g. the `cube`)."""
        body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
        if body < 0:
            raise ValueError(f"scene has no body {name!r}")
        return self.datas[env].xpos[body].copy()


class TwinEnvironment:
    """One environment of a batched twin as an arm driver sees a twin: its servos' bus devices and joint
    angles, the batch's clock and lock. Drivers never advance time; the batch steps every environment."""

    def __init__(self, twin: So101Twin, env: int) -> None:
        self.twin, self.env = twin, env
        self.devices = twin.devices_of(env)
        self.lock = twin.lock

    @property
    def time(self) -> float:
        return self.twin.time

    @property
    def dt(self) -> float:
        return self.twin.dt

    def joint_positions(self) -> np.ndarray:
        """This environment's joint angles [rad] in `JOINTS` order."""
        return self.twin.joint_positions(self.env)


class _TwinArm:
    """The twin's kinematics as effects need them (`lerobot_tear.servo.effects.mechanical.ArmKinematics`)."""

    def __init__(self, twin: So101Twin) -> None:
        self._twin = twin
        self._tcp = mujoco.mj_name2id(twin.model, mujoco.mjtObj.mjOBJ_SITE, TCP_SITE)
        self._zeros = np.zeros(3)
        self._frames = [(data.xpos, data.xmat.reshape(-1, 3, 3)) for data in twin.datas]
        """Each environment's body positions and orientations (views: fetching them costs ~0.5 µs a time)."""

    def chain_points(self, env: int, joint: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[int]]:
        model, data = self._twin.model, self._twin.datas[env]
        chain = ARM_JOINTS[ARM_JOINTS.index(joint) :]
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in chain]
        points = np.array([*(data.xanchor[i] for i in ids), data.site_xpos[self._tcp]])
        return data.xanchor[ids[0]].copy(), data.xaxis[ids[0]].copy(), points, [int(model.jnt_bodyid[i]) for i in ids]

    def to_local(self, env: int, body: int, world: np.ndarray) -> np.ndarray:
        data = self._twin.datas[env]
        return data.xmat[body].reshape(3, 3).T @ (world - data.xpos[body])

    def point_force_torque(self, env: int, body: int, local: np.ndarray, force: np.ndarray) -> np.ndarray:
        twin = self._twin
        xpos, xmat = self._frames[env]
        world = xpos[body] + xmat[body] @ local
        torque = np.zeros(twin.model.nv)
        mujoco.mj_applyFT(twin.model, twin.datas[env], force, self._zeros, world, body, torque)
        return torque[twin._dofs]
