"""`TrialArm`: a connected TeAR robot (`so101_tear_sim` or `so101_tear_follower`) as a heated trial drives it.

Every tick goes through LeRobot's robot interface — `get_observation()`, then `send_action()` — and so through
the robot's own `ControlStep` (lerobot_tear/control/step.py): the rectifier, the telemetry log and Rerun sinks
and the trial's safety hook see every tick of heat-up, trial and cool-down alike. A real arm is paced by a
real-time clock at `fps`; the twin in lock-step advances by 1/fps inside `get_observation()`.

TeAR is switched per trial within one connection (`rectifying(True/False)`): a base trial runs the same
session with the rectifier taken out, so base and TeAR trials share the arm, its heat and its logs' format.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from contextlib import contextmanager

import numpy as np

from lerobot_tear.control.clock import RealTimeClock
from lerobot_tear.control.step import ControlStep
from lerobot_tear.control.tick import TickSink
from lerobot_tear.evaluation.safety import TrialAbort
from lerobot_tear.robots.tear_session import POSITION_KEYS, TeARSession
from lerobot_tear.sim.twin import So101Twin
from lerobot_tear.so101 import JOINTS


class TrialArm:
    """A connected TeAR robot, for heat-up, trials and cool-down.

    Args:
        robot: a connected `SO101TearSim` or `SO101TearFollower`.
        fps: control rate [Hz].
    """

    def __init__(self, robot, fps: int) -> None:
        self.robot = robot
        self.fps = fps
        self.session: TeARSession = robot.session if hasattr(robot, "session") else robot.tear
        self.step: ControlStep = self.session.step
        self.rectifier = self.step.rectifier
        self.twin: So101Twin | None = getattr(robot, "twin", None)
        self.variant = self.session.settings.variant
        self.ambient_c = self.session.ambient_c
        self.joints = JOINTS
        self.initial_temperatures_c = (
            self.twin.servos.case_c[0].copy() if self.twin is not None else np.full(len(JOINTS), np.nan)
        )
        """The twin's servo temperatures when it was built (its idle state, or --robot.initial_temperature_c)."""
        self.last_goal: np.ndarray | None = None
        clock = getattr(robot.config, "clock", "realtime")
        self._clock = None if self.twin is not None and clock == "lockstep" else RealTimeClock(1.0 / fps)
        if self._clock is not None:
            self._clock.start()

    @property
    def simulated(self) -> bool:
        return self.twin is not None

    # --- ticks -------------------------------------------------------------------------------------------

    def observe(self) -> dict:
        """One tick's observation (paced: the twin advances, a real arm waits for its tick)."""
        if self._clock is not None:
            self._clock.tick()
        return self.robot.get_observation()

    def send(self, goal: Mapping[str, float] | np.ndarray) -> dict[str, float]:
        """Send a goal ({"<joint>.pos": value} or an array in joint order) through the robot (and its hooks).

        A goal that is not finite everywhere — made from positions a failed read left unknown — is replaced by
        the last goal sent: the arm holds still while the safety watch counts how long it has been blind."""
        values = np.array(
            [goal[key] for key in POSITION_KEYS] if isinstance(goal, Mapping) else goal, dtype=float
        )
        if not np.isfinite(values).all():
            if self.last_goal is None:
                raise TrialAbort(
                    "telemetry", "the arm's positions could not be read before its first command"
                )
            values = self.last_goal
        self.last_goal = values
        return self.robot.send_action(dict(zip(POSITION_KEYS, values.tolist())))

    def tick(self, goal_of=None) -> tuple[dict, np.ndarray]:
        """observe → goal_of(observation) (default: hold the present positions) → send. Returns the observation
        and the tick's telemetry temperatures."""
        observation = self.observe()
        goal = goal_of(observation) if goal_of is not None else positions(observation)
        self.send(goal)
        return observation, np.asarray(self.step.last_tick.record.temperature, dtype=float)

    def move_to(self, target: np.ndarray, seconds: float) -> dict:
        """A minimum-jerk move in LeRobot units from the present positions to `target` [6]."""
        observation = self.observe()
        start = positions(observation)
        ticks = max(1, round(seconds * self.fps))
        self.send(start)
        for i in range(1, ticks + 1):
            s = i / ticks
            observation = self.observe()
            self.send(start + (target - start) * s**3 * (10.0 - 15.0 * s + 6.0 * s * s))
        return observation

    # --- TeAR, episodes, sinks ---------------------------------------------------------------------------

    @contextmanager
    def rectifying(self, enabled: bool) -> Iterator[None]:
        """Within the block the session rectifies (TeAR) or sends every action unchanged (the frozen base)."""
        self.step.rectifier = self.rectifier if enabled else None
        try:
            yield
        finally:
            self.step.rectifier = self.rectifier

    def begin_episode(self, index: int) -> None:
        self.step.begin_episode(index)

    def end_episode(self) -> None:
        self.step.end_episode()

    def add_sink(self, sink: TickSink) -> None:
        self.step.sinks.add(sink)

    def add_hook(self, hook) -> None:
        self.step.hooks.append(hook)

    # --- the servos --------------------------------------------------------------------------------------

    @property
    def driver(self):
        return self.step.driver

    def max_temperature_limits_c(self) -> np.ndarray:
        """Each servo's Max_Temperature_Limit [°C], read from its control table (EEPROM address 13)."""
        values = self.driver.read_register("Max_Temperature_Limit")
        return np.array([float(values[joint]) for joint in self.joints])

    def torque_off(self) -> None:
        """Every servo limp (a servo in protection still takes the write)."""
        self.driver.set_torque(False)

    def torque_on(self) -> None:
        self.driver.set_torque(True)

    def set_temperatures(self, temperatures_c: np.ndarray) -> None:
        """The twin only: put its servos (case and winding) at these temperatures [°C] at once."""
        if self.twin is None:
            raise RuntimeError("only the twin's temperatures can be set; a real arm is heated by the heat-up")
        finite = np.isfinite(temperatures_c)
        with self.twin.lock:
            case = self.twin.servos.case_c[0].copy()
            case[finite] = np.asarray(temperatures_c)[finite]
            self.twin.servos.set_temperatures(0, case)

    def reseed(self, seed: int) -> None:
        """The twin only: restart its sensor noise from `seed`, so paired trials see the same noise."""
        if self.twin is not None:
            self.twin.servos.reseed([seed])


def positions(observation: Mapping[str, float]) -> np.ndarray:
    """The six positions of a robot observation, in joint order (LeRobot units)."""
    return np.array([float(observation[key]) for key in POSITION_KEYS])


def finite_max(values: np.ndarray) -> float:
    finite = np.asarray(values, dtype=float)[np.isfinite(values)]
    return float(finite.max()) if finite.size else math.nan
