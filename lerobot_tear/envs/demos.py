"""Scripted-expert lift demonstrations on the twin, recorded as a LeRobot v3 dataset with telemetry beside it.

    <root>/meta, data/ ...                 the LeRobot dataset (`LeRobotDataset.create`), features
                                           `lerobot_tear.envs.configs.dataset_features()`
    <root>/telemetry/episode_000000.parquet  each saved episode's telemetry log, keyed like the dataset
                                           (written by the TeAR robots' `DatasetTelemetryRecorder`)
    <root>/demos.json                      the seeds: which seed each episode is, which seeds failed

Episode attempt k runs the env with seed `first_seed + k` (cube placement and sensor noise: the env's
`reset(seed=...)`). The default first seed, 100000, keeps demonstrations apart from the worlds the policies
are evaluated in (`lerobot-eval` starts at seed 1000, `lerobot-tear trial` and the demo at 0).

A failed expert episode (no success within the episode length) is discarded and its seed listed under
`skipped`: a behaviour-cloning policy learns whatever the demonstrations do, so a failed grasp in the data
teaches failing. More than `max_failures` failures stop the recording with an error that names the seeds.

Nothing is lost on Ctrl-C: the episode in progress is discarded, `save_episode` and the seed file are never
interrupted half-way (SIGINT waits for them), and the dataset is finalised, so the folder always holds
complete episodes. `resume=True` appends to such a folder from the next untried seed, after checking it was
recorded with the same settings.
"""

from __future__ import annotations

import json
import logging
import signal
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from lerobot.envs.configs import EnvConfig
from tqdm import tqdm

from lerobot_tear.control.tick import ControlTick
from lerobot_tear.envs.configs import ENV_TYPE, So101TearLiftEnvConfig, dataset_features
from lerobot_tear.envs.expert import LiftExpert
from lerobot_tear.envs.lift import So101LiftEnv
from lerobot_tear.json_files import read_json_object
from lerobot_tear.robots.dataset_recording import DatasetTelemetryRecorder
from lerobot_tear.so101 import JOINTS
from lerobot_tear.telemetry.log import LogMetadata
from lerobot_tear.validation import check_output_dir

logger = logging.getLogger(__name__)

SEEDS_FILE: Final = "demos.json"
DEFAULT_FIRST_SEED: Final = 100_000
ROBOT_TYPE: Final = "so101_tear_sim"
"""The dataset's `robot_type`: the arm is the twin the `so101_tear_sim` robot drives."""


class DemosError(ValueError):
    """The demonstrations cannot be recorded as asked (folder, resume, too many expert failures)."""


@dataclass
class DemosConfig:
    """A recording of scripted-expert lift demonstrations (`lerobot-tear demos`)."""

    # Dataset repo id stored in the dataset's metadata, e.g. local/so101_lift.
    repo_id: str = "local/so101_lift"
    # Folder of the dataset; must not exist yet unless --resume=true.
    root: Path = Path("data/so101_lift")
    # Successful episodes to save (failed expert episodes do not count).
    episodes: int = 50
    # Seed of the first attempt; attempt k uses first_seed + k.
    first_seed: int = DEFAULT_FIRST_SEED
    # Stop with an error after this many failed expert episodes.
    max_failures: int = 10
    # Append to the dataset at root, from the seed after the last one tried.
    resume: bool = False
    # The arm and the task: the flags of --env.type=so101_tear_lift (e.g. --env.initial_temperature_c=65).
    env: EnvConfig = field(default_factory=So101TearLiftEnvConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.env, So101TearLiftEnvConfig):
            raise ValueError(
                f"--env.type={self.env.type} is not the lift task: the expert demonstrates {ENV_TYPE} only"
            )
        for name in ("episodes", "max_failures"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < (1 if name == "episodes" else 0):
                raise ValueError(f"--{name}={value!r} must be a whole number >= {1 if name == 'episodes' else 0}")
        if self.first_seed < 0:
            raise ValueError(f"--first_seed={self.first_seed} must be >= 0 (numpy seeds are non-negative)")
        check_output_dir("root", self.root)
        if self.resume and not (self.root / SEEDS_FILE).is_file():
            raise ValueError(
                f"--resume=true but {self.root} holds no demonstrations recorded by lerobot-tear demos "
                f"({SEEDS_FILE} not found); leave --resume out to start a new dataset"
            )
        if not self.resume and self.root.exists() and any(self.root.iterdir()):
            raise ValueError(
                f"--root={self.root} exists and is not empty; pass --resume=true to add episodes to it, "
                "or choose another --root"
            )

    def settings(self) -> dict[str, Any]:
        """What makes two recordings the same kind of demonstration (checked when resuming)."""
        env = self.env
        return _plain(
            {
                "repo_id": self.repo_id,
                "first_seed": self.first_seed,
                "twin": asdict(env.twin),
                "lift": asdict(env.lift),
                "fps": env.fps,
                "episode_length": env.episode_length,
            }
        )


@dataclass
class DemoSeeds:
    """The seed file: the recording's settings, each saved episode's seed, the seeds the expert failed."""

    settings: dict[str, Any]
    episodes: list[dict[str, int]] = field(default_factory=list)
    """[{"episode_index", "seed", "frames"}] in episode order."""
    skipped: list[int] = field(default_factory=list)

    @property
    def next_seed(self) -> int:
        tried = [episode["seed"] for episode in self.episodes] + self.skipped
        return max(tried) + 1 if tried else int(self.settings["first_seed"])

    @classmethod
    def read(cls, root: Path) -> DemoSeeds:
        data = read_json_object(root / SEEDS_FILE, "demonstration seed file", DemosError)
        return cls(data["settings"], data["episodes"], data["skipped"])

    def write(self, root: Path) -> None:
        """Replace the file atomically: a reader sees the old or the new one, never a half-written one."""
        path = root / SEEDS_FILE
        temporary = path.with_suffix(".json.tmp")
        temporary.write_text(json.dumps(asdict(self), indent=1))
        temporary.replace(path)


@dataclass(frozen=True)
class DemosResult:
    root: Path
    saved: int
    """Episodes saved by this run."""
    total: int
    """Episodes in the dataset now."""
    skipped: list[int]
    """Seeds the expert failed in this run."""
    frames: int
    """Frames saved by this run."""


def record_demos(config: DemosConfig) -> DemosResult:
    """Record `config.episodes` successful expert episodes into the dataset at `config.root`."""
    from lerobot.datasets import LeRobotDataset

    if config.resume:
        seeds = DemoSeeds.read(config.root)
        if seeds.settings != config.settings():
            raise DemosError(
                f"{config.root} was recorded with other settings ({_differences(seeds.settings, config.settings())}); "
                "resume with the same flags, or record into another --root"
            )
        dataset = LeRobotDataset.resume(config.repo_id, root=config.root)
        _drop_unsaved_telemetry(config.root, dataset.meta.total_episodes)
    else:
        seeds = DemoSeeds(config.settings())
        dataset = LeRobotDataset.create(
            config.repo_id,
            fps=config.env.fps,
            features=dataset_features(),
            root=config.root,
            robot_type=ROBOT_TYPE,
            use_videos=False,
        )
        seeds.write(config.root)
    env = So101LiftEnv(config.env.twin, config.env.lift, fps=config.env.fps, render_mode=None)
    recorder = DatasetTelemetryRecorder(
        LogMetadata(
            ambient_temperature_c=config.env.ambient_c,
            servo_variant=config.env.variant,
            supply_voltage_v=config.env.twin.supply_v,
            rectifier="none",
        )
    )
    recorder.start()
    expert = LiftExpert()
    skipped: list[int] = []
    saved = frames = 0
    seed = seeds.next_seed
    bar = tqdm(total=config.episodes, desc="demos", unit="episode")
    try:
        while saved < config.episodes:
            succeeded, ticks = _run_episode(env, expert, dataset, recorder, seed, config.env.episode_length)
            with _sigint_deferred():
                if succeeded:
                    episode_index = dataset.meta.total_episodes
                    dataset.save_episode()
                    seeds.episodes.append({"episode_index": episode_index, "seed": seed, "frames": ticks})
                    saved, frames = saved + 1, frames + ticks
                    bar.update()
                else:
                    dataset.clear_episode_buffer()
                    seeds.skipped.append(seed)
                    skipped.append(seed)
                    bar.set_postfix(skipped=len(skipped))
                seeds.write(config.root)
            if len(skipped) > config.max_failures:
                raise DemosError(
                    f"the expert failed {len(skipped)} episodes (seeds {skipped}), more than --max_failures="
                    f"{config.max_failures}; {saved} episodes were saved. Is the arm's condition (--env.*) "
                    "one the expert can lift in? See docs/lift-task.md for its success rates"
                )
            seed += 1
    finally:
        bar.close()
        with _sigint_deferred():
            if dataset.has_pending_frames():
                dataset.clear_episode_buffer()  # an interrupted episode: not a demonstration
            dataset.finalize()
            recorder.close()
            env.close()
    return DemosResult(config.root, saved, dataset.meta.total_episodes, skipped, frames)


def ensure_demos(root: Path, episodes: int, first_seed: int = DEFAULT_FIRST_SEED) -> None:
    """Record `episodes` demonstrations on the cool twin at `root` unless it already holds a dataset (for the
    scripts that train on them, which re-use a recording)."""
    if not (Path(root) / "meta" / "info.json").is_file():
        record_demos(DemosConfig(root=Path(root), episodes=episodes, first_seed=first_seed))


def _run_episode(
    env: So101LiftEnv,
    expert: LiftExpert,
    dataset: Any,
    recorder: DatasetTelemetryRecorder,
    seed: int,
    length: int,
) -> tuple[bool, int]:
    """One expert episode into the dataset's episode buffer, one frame per tick: the observation the expert
    answered and the goal it sent, and that tick's telemetry for the recorder. (succeeded, frames)."""
    observation, _ = env.reset(seed=seed)
    expert.reset()
    for frame_index in range(length):
        goal = expert.act(observation).astype(np.float32)
        record = env.record
        next_observation, _, succeeded, _, _ = env.step(goal)
        recorder.write(
            ControlTick(
                episode_index=0,  # the recorder takes the dataset's indices
                frame_index=frame_index,
                record=record,
                base_goal=goal.astype(float),
                sent_goal=env.sent_goal,
                gate=np.zeros(len(JOINTS)),
                fault=np.zeros(len(JOINTS), np.uint8),
                joint_angles_rad=None,
            )
        )
        dataset.add_frame(
            {
                "observation.state": observation["agent_pos"],
                "observation.environment_state": observation["environment_state"],
                "action": goal,
                "task": env.task_description,
            }
        )
        observation = next_observation
        if succeeded:
            return True, frame_index + 1
    return False, length


def _drop_unsaved_telemetry(root: Path, total_episodes: int) -> None:
    """Telemetry logs of episodes the dataset does not have (a kill between the two writes) are removed, so
    the folder's logs match the dataset's episodes again before new ones are added."""
    from lerobot_tear.telemetry.dataset import dataset_episode_logs

    for episode, path in dataset_episode_logs(root).items():
        if episode >= total_episodes:
            logger.warning("%s belongs to no saved episode of the dataset; removed", path)
            path.unlink()


@contextmanager
def _sigint_deferred() -> Iterator[None]:
    """Run the block to its end even if Ctrl-C is pressed, then raise KeyboardInterrupt."""
    pressed: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, _frame: pressed.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if pressed:
        raise KeyboardInterrupt


def _plain(value: Any) -> Any:
    """`value` as JSON would store it (tuples as lists, paths as text), so settings compare after a reload."""
    return json.loads(json.dumps(value, default=str))


def _differences(saved: dict[str, Any], given: dict[str, Any], prefix: str = "") -> str:
    keys = sorted(set(saved) | set(given))
    parts = []
    for key in keys:
        a, b = saved.get(key), given.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            if inner := _differences(a, b, f"{prefix}{key}."):
                parts.append(inner)
        elif a != b:
            parts.append(f"{prefix}{key}: recorded {a!r}, given {b!r}")
    return "; ".join(parts)
