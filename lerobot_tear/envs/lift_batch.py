"""`So101LiftBatch`: n lift episodes stepped together on one batched twin, each as `So101LiftEnv` runs it.

The twin holds n independent arms on one MuJoCo model (`So101Twin(n_envs=n)`); its servo model steps all
of them in one vectorised call per servo update, which is where a batch saves time over n single envs.
Each environment reads and writes its servos through its own `TwinArmDriver`, as the single env does.

Per environment: its seed (cube placement and sensor noise, drawn exactly as `So101LiftEnv.reset(seed=...)`
draws them), its starting servo temperature and its supply voltage (`EpisodeStart`), and anything written
to its servos' control tables after `reset` (`twin.servos.tables_of(k)`, e.g. a lowered
Protection_Current). Shared by the batch: the servo model (one set of enabled effects and parameter values),
the ambient temperature, the scene and the control rate. Every `reset` builds a fresh twin, so all episodes
start at simulated time 0, as each single env's episode does; an episode that ends (success, or the
horizon) stops taking goals and keeps its outcome while the others run on. `tests/envs/test_lift_batch.py`
checks that a batch reproduces single-env episodes with the same seeds bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium.utils import seeding

from lerobot_tear.control.clock import LockstepClock
from lerobot_tear.drivers.twin import TwinArmDriver
from lerobot_tear.envs.lift import CUBE_BODY, cube_pose, place_cube, table_top_z
from lerobot_tear.envs.task import HORIZON_TICKS, LiftProgress, LiftTask
from lerobot_tear.sim import limits
from lerobot_tear.sim.twin import So101Twin, TwinConfig
from lerobot_tear.so101 import JOINTS
from lerobot_tear.telemetry.record import TelemetryRecord
from lerobot_tear.validation import check_number


@dataclass(frozen=True)
class EpisodeStart:
    """How one episode of a batch starts (None: the batch's `TwinConfig` value)."""

    seed: int
    # Starting servo temperature [°C]; default the config's (else the idle steady state on this supply).
    initial_temperature_c: float | None = None
    # Source voltage of this arm's supply [V].
    supply_v: float | None = None

    def __post_init__(self) -> None:
        check_number("seed", self.seed, 0, why="numpy seeds are non-negative")
        if self.initial_temperature_c is not None:
            limits.SERVO_TEMPERATURE_C.check("initial_temperature_c", self.initial_temperature_c)
        if self.supply_v is not None:
            limits.SUPPLY_V.check("supply_v", self.supply_v)


class So101LiftBatch:
    """Lift episodes on one batched twin (see the module docstring). Rendering is not supported.

    Args:
        twin: how to build the arms (variant, effects, ambient, default supply and start temperature).
        task: cube placement and success rule.
        fps: control rate [Hz]; one `step` advances every arm by 1/fps.
        horizon: control ticks after which an episode without success is truncated.
    """

    def __init__(
        self,
        twin: TwinConfig | None = None,
        task: LiftTask | None = None,
        *,
        fps: int = 30,
        horizon: int = HORIZON_TICKS,
    ) -> None:
        if not (isinstance(fps, int) and fps > 0):
            raise ValueError(f"fps must be a positive whole number of control ticks per second, got {fps!r}")
        if not (isinstance(horizon, int) and horizon > 0):
            raise ValueError(f"horizon must be a positive number of control ticks, got {horizon!r}")
        self.twin_config = twin or TwinConfig()
        self.task = task or LiftTask()
        self.fps, self.horizon = fps, horizon
        self.twin: So101Twin | None = None
        self.drivers: list[TwinArmDriver] = []
        self.records: list[TelemetryRecord] = []
        """The last read of every environment: positions and telemetry (what a rectifier works from)."""
        self.sent_goals = np.zeros((0, len(JOINTS)))
        """The goals the last `step` wrote ([n, 6], LeRobot units, clamped); ended episodes keep theirs."""

    @property
    def n_envs(self) -> int:
        return len(self.drivers)

    # --- episodes ----------------------------------------------------------------------------------
    def reset(self, starts: Sequence[int | EpisodeStart]) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start one episode per entry of `starts` (a seed, or an `EpisodeStart`) on a fresh twin.

        Returns the batched observation (`agent_pos` [n, 6], `environment_state` [n, 7]) and info."""
        starts = [start if isinstance(start, EpisodeStart) else EpisodeStart(start) for start in starts]
        if not starts:
            raise ValueError("give at least one episode start (a seed)")
        # The single env's draws in its order: gymnasium's generator of the seed, the cube, the noise seed.
        generators = [seeding.np_random(start.seed)[0] for start in starts]
        cubes = [self.task.sample_cube(rng) for rng in generators]
        noise_seeds = [int(rng.integers(2**31)) for rng in generators]
        self.close()
        twin = self.twin = So101Twin(self.twin_config, n_envs=len(starts))
        twin.servos.reseed(noise_seeds)
        for env, start in enumerate(starts):
            if start.supply_v is not None:
                twin.servos.set_source_voltage(env, start.supply_v)
            if start.supply_v is not None or start.initial_temperature_c is not None:
                twin.servos.reset(env, temperature_c=start.initial_temperature_c)
        self.drivers = [TwinArmDriver(twin.environment(env)) for env in range(len(starts))]
        for driver in self.drivers:
            driver.connect()
        for env, cube in enumerate(cubes):
            place_cube(twin, cube, env)
        self._table_top_z = table_top_z(twin)
        self.progress = LiftProgress(self.task, len(starts))
        self.succeeded = np.zeros(len(starts), dtype=bool)
        """Episodes that lifted the cube (they ended there)."""
        self.ticks = np.zeros(len(starts), dtype=int)
        """Control ticks each episode ran: until its success, or the horizon."""
        self.done = np.zeros(len(starts), dtype=bool)
        self.sent_goals = np.full((len(starts), len(JOINTS)), np.nan)
        self.clock = LockstepClock(twin, 1.0 / self.fps)
        self.clock.start()
        self.clock.tick()  # the first tick of the episodes: samples the present instant
        self.records = [driver.read() for driver in self.drivers]
        return self.observation(), self._info()

    def step(
        self, goals: np.ndarray
    ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One control tick of every running episode: write its goal ([n, 6] LeRobot units; rows of ended
        episodes are ignored), advance all arms by 1/fps, read them.

        Returns observation, reward (1 at success), terminated (succeeded), truncated (horizon reached
        without success) and info, each per environment; an ended episode keeps its values."""
        if self.twin is None:
            raise RuntimeError("call reset(seeds) before step()")
        goals = np.asarray(goals, dtype=float)
        if goals.shape != (self.n_envs, len(JOINTS)):
            raise ValueError(
                f"goals must hold one row of the {len(JOINTS)} goal positions {[f'{j}.pos' for j in JOINTS]} "
                f"per environment, shape ({self.n_envs}, {len(JOINTS)}); got shape {goals.shape}"
            )
        running = ~self.done
        if not running.any():
            raise RuntimeError("every episode of the batch has ended; call reset(seeds) to start new ones")
        for env in np.flatnonzero(running):
            sent = self.drivers[env].write_goal(dict(zip(JOINTS, goals[env].tolist())))
            self.sent_goals[env] = [sent[joint] for joint in JOINTS]
        self.clock.tick()
        self.records = [driver.read() for driver in self.drivers]
        lifted = self.progress.update(self.cube_heights_m())
        self.ticks[running] += 1
        self.succeeded[running] = lifted[running]
        truncated = running & ~self.succeeded & (self.ticks >= self.horizon)
        self.done |= self.succeeded | truncated
        return (
            self.observation(),
            self.succeeded.astype(float),
            self.succeeded.copy(),
            truncated,
            self._info(),
        )

    def close(self) -> None:
        for driver in self.drivers:
            if driver.is_connected:
                driver.disconnect()
        self.drivers, self.twin = [], None

    # --- the world ---------------------------------------------------------------------------------
    def observation(self) -> dict[str, np.ndarray]:
        """What each policy sees now, stacked: the last read's positions and the cube's pose."""
        return {
            "agent_pos": np.stack([record.position for record in self.records]).astype(np.float32),
            "environment_state": np.stack(
                [cube_pose(self.twin, env).state() for env in range(self.n_envs)]
            ).astype(np.float32),
        }

    def cube_heights_m(self) -> np.ndarray:
        """Height of each cube's centre above the table top [m]."""
        return np.array(
            [self.twin.body_position(CUBE_BODY, env)[2] - self._table_top_z for env in range(self.n_envs)]
        )

    def _info(self) -> dict[str, Any]:
        return {
            "is_success": self.succeeded.copy(),
            "cube_height_m": self.cube_heights_m(),
            "ticks": self.ticks.copy(),
        }
