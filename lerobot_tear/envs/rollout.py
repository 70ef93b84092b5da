"""Run the scripted expert (or a replay of its goals) through the lift env, one episode at a time or a
batch of them together (`run_expert_batch`), and summarise its success rate.

What `scripts/measure_lift_expert.py` and the tests use to measure the expert on cool and heated arms; the
evaluation of learned policies goes through LeRobot's `lerobot-eval` (or the project's evaluation) instead.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from lerobot_tear.envs.expert import LiftExpert
from lerobot_tear.envs.lift import So101LiftEnv
from lerobot_tear.envs.lift_batch import EpisodeStart, So101LiftBatch
from lerobot_tear.envs.task import HORIZON_TICKS
from lerobot_tear.so101 import JOINTS
from lerobot_tear.telemetry.record import TelemetryRecord


@dataclass(frozen=True)
class EpisodeOutcome:
    """How one seeded episode went."""

    seed: int
    success: bool
    ticks: int
    """Control ticks until success, or the horizon."""
    max_cube_height_m: float
    """Highest the cube's centre got above the table."""
    max_temperature_c: float
    """Hottest servo reading of the episode."""
    min_voltage_v: float
    """Lowest supply voltage a servo read."""
    expert_failure: str | None
    """Why the expert gave up (a cube out of reach), if it did."""


def run_expert_episode(
    env: So101LiftEnv, expert: LiftExpert, seed: int, horizon: int = HORIZON_TICKS
) -> tuple[EpisodeOutcome, np.ndarray]:
    """One episode of `expert` on `env` from `reset(seed=seed)`, until success or `horizon` ticks.

    Returns the outcome and the goals the expert sent, `[ticks, 6]` (LeRobot units), e.g. to `replay_goals`.
    """
    observation, info = env.reset(seed=seed)
    expert.reset()
    goals = []
    outcome = _Watch(env.record, info["cube_height_m"])
    while not outcome.success and outcome.ticks < horizon:
        goals.append(expert.act(observation))
        observation, _, _, _, info = env.step(goals[-1])
        outcome.tick(env.record, info["is_success"], info["cube_height_m"])
    return outcome.result(seed, expert.failure), np.array(goals)


def run_expert_batch(
    batch: So101LiftBatch, starts: Sequence[int | EpisodeStart], expert: LiftExpert | None = None
) -> list[EpisodeOutcome]:
    """One episode of the scripted expert per entry of `starts`, stepped together on `batch` until every
    episode has succeeded or reached the batch's horizon: what `run_expert_episode` gives for each seed.

    Each episode gets its own expert (experts keep per-episode state), sharing `expert`'s planner and
    settings."""
    template = expert or LiftExpert(fps=float(batch.fps))
    observation, info = batch.reset(starts)
    experts = [replace(template) for _ in range(batch.n_envs)]  # replace() runs __post_init__: a fresh reset
    watches = [_Watch(record, height) for record, height in zip(batch.records, info["cube_height_m"])]
    goals = np.zeros((batch.n_envs, len(JOINTS)))
    while not batch.done.all():
        running = np.flatnonzero(~batch.done)
        for env in running:
            goals[env] = experts[env](observation["agent_pos"][env], observation["environment_state"][env])
        observation, _, _, _, info = batch.step(goals)
        for env in running:
            watches[env].tick(batch.records[env], info["is_success"][env], info["cube_height_m"][env])
    seeds = [start.seed if isinstance(start, EpisodeStart) else int(start) for start in starts]
    return [watch.result(seed, e.failure) for watch, seed, e in zip(watches, seeds, experts)]


def replay_goals(
    env: So101LiftEnv, goals: np.ndarray, seed: int, horizon: int = HORIZON_TICKS
) -> EpisodeOutcome:
    """Send a fixed goal sequence blind to what the arm does, then hold its last goal, from
    `reset(seed=seed)` until success or `horizon` ticks: how commands that lifted the cube on one arm fare on
    another, as an open-loop policy would."""
    if len(goals) == 0:
        raise ValueError("goals must hold at least one goal to replay")
    _, info = env.reset(seed=seed)
    outcome = _Watch(env.record, info["cube_height_m"])
    while not outcome.success and outcome.ticks < horizon:
        _, _, _, _, info = env.step(goals[min(outcome.ticks, len(goals) - 1)])
        outcome.tick(env.record, info["is_success"], info["cube_height_m"])
    return outcome.result(seed, None)


class _Watch:
    """Accumulates an episode's outcome tick by tick, from the arm's reading and the cube's height."""

    def __init__(self, record: TelemetryRecord, cube_height_m: float) -> None:
        self.success, self.ticks = False, 0
        self.highest = float(cube_height_m)
        self.hottest, self.lowest = float(record.temperature.max()), float(record.voltage.min())

    def tick(self, record: TelemetryRecord, success: bool, cube_height_m: float) -> None:
        self.ticks += 1
        self.success = bool(success)
        self.highest = max(self.highest, float(cube_height_m))
        self.hottest = max(self.hottest, float(record.temperature.max()))
        self.lowest = min(self.lowest, float(record.voltage.min()))

    def result(self, seed: int, failure: str | None) -> EpisodeOutcome:
        return EpisodeOutcome(
            seed, self.success, self.ticks, self.highest, self.hottest, self.lowest, failure
        )


@dataclass(frozen=True)
class SuccessRate:
    """Successes out of episodes, with a 95 % Wilson score interval (sound at 0 % and 100 % too)."""

    successes: int
    episodes: int

    @classmethod
    def of(cls, outcomes: Sequence[EpisodeOutcome]) -> SuccessRate:
        return cls(sum(outcome.success for outcome in outcomes), len(outcomes))

    @property
    def rate(self) -> float:
        return self.successes / self.episodes if self.episodes else math.nan

    def interval(self, z: float = 1.959964) -> tuple[float, float]:
        """Wilson score interval (Wilson 1927) of the success probability."""
        n, p = self.episodes, self.rate
        if n == 0:
            return (math.nan, math.nan)
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
        return (max(0.0, centre - half), min(1.0, centre + half))

    def __str__(self) -> str:
        low, high = self.interval()
        share = f"{self.successes}/{self.episodes} = {100 * self.rate:.0f} %"
        return f"{share} (95 % CI {100 * low:.0f}-{100 * high:.0f} %)"


def median_ticks(outcomes: Sequence[EpisodeOutcome]) -> float:
    """Median control ticks to success over the successful episodes (NaN if none)."""
    ticks = [outcome.ticks for outcome in outcomes if outcome.success]
    return float(np.median(ticks)) if ticks else math.nan
