"""So101LiftBatch: a batch of lift episodes on one batched twin gives, episode by episode, what So101LiftEnv
gives for the same seed and settings — bit for bit: every tick's joint reading, the expert's goals, the
cube's height and the outcome — and an episode that ends keeps its outcome while the others run on."""

import numpy as np
import pytest

from lerobot_tear.envs.expert import LiftExpert
from lerobot_tear.envs.lift import So101LiftEnv
from lerobot_tear.envs.lift_batch import EpisodeStart, So101LiftBatch
from lerobot_tear.envs.rollout import run_expert_batch, run_expert_episode
from lerobot_tear.sim.twin import TwinConfig

STARTS = [
    EpisodeStart(0),
    EpisodeStart(1, initial_temperature_c=62.0),  # a pre-heated arm
    EpisodeStart(2, supply_v=4.6),  # a sagging supply (the c001 variant's nominal is 5 V)
]


def single_env_episode(start: EpisodeStart, horizon: int) -> dict[str, np.ndarray]:
    """One episode of the expert on its own So101LiftEnv, tick by tick."""
    env = So101LiftEnv(
        TwinConfig(initial_temperature_c=start.initial_temperature_c, supply_v=start.supply_v),
        render_mode=None,
    )
    expert = LiftExpert()
    try:
        observation, info = env.reset(seed=start.seed)
        positions, goals, heights, success = [env.record.position], [], [info["cube_height_m"]], False
        while not success and len(goals) < horizon:
            goals.append(expert.act(observation))
            observation, _, success, _, info = env.step(goals[-1])
            positions.append(env.record.position)
            heights.append(info["cube_height_m"])
        return {"positions": np.array(positions), "goals": np.array(goals), "heights": np.array(heights),
                "success": success}  # fmt: skip
    finally:
        env.close()


def batch_episodes(starts: list[EpisodeStart], horizon: int) -> list[dict[str, np.ndarray]]:
    """The same episodes stepped together on one So101LiftBatch, each env's ticks kept until it ended."""
    batch = So101LiftBatch(horizon=horizon)
    experts = [LiftExpert() for _ in starts]
    observation, info = batch.reset(starts)
    runs = [
        {"positions": [r.position], "goals": [], "heights": [h]}
        for r, h in zip(batch.records, info["cube_height_m"])
    ]
    goals = np.zeros((len(starts), 6))
    while not batch.done.all():
        running = np.flatnonzero(~batch.done)
        for env in running:
            goals[env] = experts[env](observation["agent_pos"][env], observation["environment_state"][env])
            runs[env]["goals"].append(goals[env].copy())
        observation, _, _, _, info = batch.step(goals)
        for env in running:
            runs[env]["positions"].append(batch.records[env].position)
            runs[env]["heights"].append(info["cube_height_m"][env])
    batch.close()
    return [{key: np.array(value) for key, value in run.items()} | {"success": bool(batch.succeeded[env])}
            for env, run in enumerate(runs)]  # fmt: skip


def test_a_batch_reproduces_single_env_episodes_bit_for_bit() -> None:
    singles = [single_env_episode(start, horizon=250) for start in STARTS]
    batched = batch_episodes(STARTS, horizon=250)
    for start, single, batch in zip(STARTS, singles, batched):
        assert single["success"] and batch["success"], f"the expert lifts the cube of seed {start.seed}"
        for key in ("positions", "goals", "heights"):
            np.testing.assert_array_equal(batch[key], single[key], err_msg=f"{key} of {start}")


def test_run_expert_batch_gives_the_outcomes_of_run_expert_episode() -> None:
    starts = [EpisodeStart(3), EpisodeStart(4, initial_temperature_c=55.0)]
    batched = run_expert_batch(So101LiftBatch(), starts)
    singles = []
    for start in starts:
        env = So101LiftEnv(TwinConfig(initial_temperature_c=start.initial_temperature_c), render_mode=None)
        singles.append(run_expert_episode(env, LiftExpert(), start.seed)[0])
        env.close()
    assert batched == singles
    assert [outcome.seed for outcome in batched] == [3, 4]
    assert batched[1].max_temperature_c >= 55.0 > batched[0].max_temperature_c


def test_an_episode_that_reaches_the_horizon_is_truncated_and_keeps_its_outcome() -> None:
    batch = So101LiftBatch(horizon=3)
    observation, _ = batch.reset([5, 6])
    assert observation["agent_pos"].shape == (2, 6) and observation["environment_state"].shape == (2, 7)
    hold = observation["agent_pos"].astype(float)
    for _ in range(3):
        _, reward, terminated, truncated, info = batch.step(hold)
    assert truncated.tolist() == [True, True] and not terminated.any() and not reward.any()
    assert info["ticks"].tolist() == [3, 3]
    with pytest.raises(RuntimeError, match="every episode of the batch has ended"):
        batch.step(hold)
    batch.close()


def test_bad_input_is_refused_with_what_to_fix() -> None:
    batch = So101LiftBatch()
    with pytest.raises(RuntimeError, match="call reset"):
        batch.step(np.zeros((1, 6)))
    with pytest.raises(ValueError, match="at least one episode start"):
        batch.reset([])
    batch.reset([0, 1])
    with pytest.raises(ValueError, match=r"shape \(2, 6\); got shape \(6,\)"):
        batch.step(np.zeros(6))
    batch.close()
    with pytest.raises(ValueError, match="supply_v"):
        EpisodeStart(0, supply_v=40.0)
    with pytest.raises(ValueError, match="seed"):
        EpisodeStart(-1)
