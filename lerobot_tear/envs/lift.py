"""`So101LiftEnv`: the lift task on the SO-101 twin as a gymnasium env, driven like a real LeRobot SO-101.

An action is what a LeRobot SO-101 policy outputs: the six goal positions `<joint>.pos` in LeRobot units
(degrees, gripper 0–100), written through the twin's LeRobot calibration by the arm-driver interface
(`TwinArmDriver`), so the servo model — heating, supply sag, current limits, protections — decides how the
arm follows. Each `step` is one control tick: write the goal, advance the twin by 1/fps, read positions and
telemetry in one bus transaction.

Observations (LeRobot's gym conventions, mapped by `preprocess_observation`):
    agent_pos           [6] float32  joint positions, LeRobot units        -> observation.state
    environment_state   [7] float32  cube centre [m] and quaternion (w≥0)  -> observation.environment_state

Every `reset(seed=...)` builds a fresh twin from the env's `TwinConfig` — the arm in the `home` keyframe at
the configured starting temperature and supply — and puts the cube where the seed's draw says; the sensor
noise is seeded from the same draw, so one seed fixes the whole episode's world.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from lerobot_tear.control.clock import LockstepClock
from lerobot_tear.drivers.twin import TwinArmDriver
from lerobot_tear.envs.task import CUBE_STATE_NAMES, CubePose, LiftProgress, LiftTask
from lerobot_tear.sim.twin import So101Twin, TwinConfig
from lerobot_tear.so101 import JOINTS
from lerobot_tear.telemetry.record import TelemetryRecord

CUBE_BODY = "cube"
TABLE_TOP_GEOM = "table_top"
TASK_DESCRIPTION = "Pick up the red cube and lift it off the table."


def place_cube(twin: So101Twin, cube: CubePose, env: int = 0) -> None:
    """Put the scene's cube of environment `env` at `cube`, at rest (its free joint `cube`); the next physics
    step sees it there."""
    model, data = twin.model, twin.datas[env]
    joint = model.joint(CUBE_BODY)
    data.qpos[joint.qposadr[0] : joint.qposadr[0] + 7] = np.concatenate([cube.position, cube.quaternion])
    data.qvel[joint.dofadr[0] : joint.dofadr[0] + 6] = 0.0
    mujoco.mj_forward(model, data)


def cube_pose(twin: So101Twin, env: int = 0) -> CubePose:
    """Where the scene's cube of environment `env` is now."""
    body = twin.datas[env].body(CUBE_BODY)
    return CubePose(body.xpos.copy(), body.xquat.copy())


def table_top_z(twin: So101Twin) -> float:
    """Height of the scene's table top [m, world]."""
    table = twin.model.geom(TABLE_TOP_GEOM)
    return float(table.pos[2] + table.size[2])


class So101LiftEnv(gym.Env):
    """The SO-101 lift task on the twin (see the module docstring).

    Args:
        twin: how to build the simulated arm (variant, supply, ambient and starting temperature, effects);
            its `seed` seeds the first `reset()` that is given no seed.
        task: cube placement and success rule.
        fps: control rate [Hz]; one `step` advances the twin by 1/fps.
        render_mode: "rgb_array" (a frame from the scene's default view) or None.
        render_size: (height, width) of rendered frames [px].
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        twin: TwinConfig | None = None,
        task: LiftTask | None = None,
        *,
        fps: int = 30,
        render_mode: str | None = "rgb_array",
        render_size: tuple[int, int] = (240, 320),
    ) -> None:
        if not (isinstance(fps, int) and fps > 0):
            raise ValueError(f"fps must be a positive whole number of control ticks per second, got {fps!r}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        self.twin_config = twin or TwinConfig()
        self.task = task or LiftTask()
        self.fps = fps
        self.render_mode = render_mode
        self.render_size = tuple(render_size)
        self.metadata = {**self.metadata, "render_fps": fps}
        self.task_description = TASK_DESCRIPTION
        self.progress = LiftProgress(self.task)
        self._first_seed: int | None = self.twin_config.seed
        self._renderer: mujoco.Renderer | None = None
        self._build(self.twin_config.seed)
        low, high = zip(*(self.driver.codec.bounds[joint] for joint in JOINTS))
        self.action_space = spaces.Box(
            np.array(low, np.float32), np.array(high, np.float32), dtype=np.float32
        )
        # Present positions: degrees about the middle of the calibrated range (within a turn), gripper 0-100.
        position_low = np.array([-180.0] * (len(JOINTS) - 1) + [0.0], np.float32)
        position_high = np.array([180.0] * (len(JOINTS) - 1) + [100.0], np.float32)
        self.observation_space = spaces.Dict(
            {
                "agent_pos": spaces.Box(position_low, position_high, dtype=np.float32),
                "environment_state": spaces.Box(
                    -np.inf, np.inf, shape=(len(CUBE_STATE_NAMES),), dtype=np.float32
                ),
            }
        )

    # --- gymnasium API -----------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        if seed is None and self._first_seed is not None:
            seed = self._first_seed  # the config's seed makes an unseeded first episode reproducible too
        self._first_seed = None
        super().reset(seed=seed)
        cube = self.task.sample_cube(self.np_random)
        self._build(int(self.np_random.integers(2**31)))
        self.place_cube(cube)
        self.progress.reset()
        self.clock.tick()  # the first tick of the episode: samples the present instant
        self.record = self.driver.read()
        return self.observation(), self._info(False)

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        goal = np.asarray(action, dtype=float)
        if goal.shape != (len(JOINTS),):
            raise ValueError(
                f"action must be the {len(JOINTS)} goal positions {[f'{j}.pos' for j in JOINTS]}, "
                f"got shape {goal.shape}"
            )
        sent = self.driver.write_goal(dict(zip(JOINTS, goal.tolist())))
        self.sent_goal = np.array([sent[joint] for joint in JOINTS])
        self.clock.tick()  # simulated time moves on by one control tick
        self.record = self.driver.read()
        succeeded = bool(self.progress.update(np.array([self.cube_height_m()]))[0])
        return self.observation(), float(succeeded), succeeded, False, self._info(succeeded)

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        if self._renderer is None:
            # Every episode's twin compiles the same scene file, so one renderer draws them all; creating a
            # renderer costs about a second on a CPU-only machine.
            self._renderer = mujoco.Renderer(self.twin.model, *self.render_size)
        self._renderer.update_scene(self.twin.data)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self.driver.is_connected:
            self.driver.disconnect()

    # --- the world ---------------------------------------------------------------------------------
    def observation(self) -> dict[str, np.ndarray]:
        """What a policy sees now: the last read's positions and the cube's pose (what `step` returns)."""
        return {
            "agent_pos": self.record.position.astype(np.float32),
            "environment_state": self.cube_pose().state().astype(np.float32),
        }

    def place_cube(self, cube: CubePose) -> None:
        """Put the cube at `cube`, at rest (the scene's free joint `cube`); the next `step` sees it there."""
        place_cube(self.twin, cube)

    def cube_pose(self) -> CubePose:
        """Where the cube is now (what `environment_state` reports)."""
        return cube_pose(self.twin)

    def cube_height_m(self) -> float:
        """Height of the cube's centre above the table top [m]."""
        return float(self.twin.body_position(CUBE_BODY)[2] - self._table_top_z)

    # --- internals ---------------------------------------------------------------------------------
    def _build(self, noise_seed: int) -> None:
        """A fresh twin and driver: arm in the keyframe, servos at the configured temperatures, torque on."""
        self.twin = So101Twin(replace(self.twin_config, seed=noise_seed))
        self.driver = TwinArmDriver(self.twin)
        self.driver.connect()
        self.clock = LockstepClock(self.twin, 1.0 / self.fps)
        self.clock.start()
        self._table_top_z = table_top_z(self.twin)
        self.record: TelemetryRecord | None = None
        """The last read: positions and telemetry of every servo (what a rectifier works from)."""
        self.sent_goal: np.ndarray | None = None
        """The goal the last `step` wrote, after clamping to the calibrated range (LeRobot units)."""

    def _info(self, succeeded: bool) -> dict[str, Any]:
        return {"is_success": succeeded, "cube_height_m": self.cube_height_m()}
