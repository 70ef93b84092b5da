"""The base policy of a heated trial, and how each trial's success is judged.

Base policies (`--policy.*`):
- `lift_expert` (default): the project's scripted lift expert (lerobot_tear/envs/expert.py). It needs the
  cube's pose, which only the twin knows, so it runs on `so101_tear_sim` (direct or through the bus emulator).
- `--policy.path=<a LeRobot checkpoint>`: any LeRobot policy (ACT, Diffusion, ...), fed what the robot
  observes (`observation.state` = the six positions, `observation.images.<camera>`, and on the twin
  `observation.environment_state` = the cube pose). Its input and output features are checked against the
  robot's before the first episode; a mismatch fails naming the feature.

Judges: on the twin the lift env's own rule (the cube's centre 5 cm over the table for 10 ticks,
lerobot_tear/envs/task.py), checked every tick; on a real arm the operator places the cube before each trial
and confirms the lift after it (keyboard).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_tear.envs.expert import LiftExpert
from lerobot_tear.envs.lift import cube_pose, place_cube, table_top_z
from lerobot_tear.envs.task import CubePose, LiftProgress, LiftTask
from lerobot_tear.evaluation.arm import TrialArm, positions
from lerobot_tear.evaluation.safety import TrialSetupError

PARKED_CUBE = CubePose.resting(0.05, 0.25, 0.0)
"""Where the twin's cube waits during heat-up and cool-down: on the table, out of the arm's way to its left."""


@dataclass
class PolicyConfig:
    """The base policy (`--policy.*`)."""

    # lift_expert (the scripted expert; the twin only) or lerobot (a LeRobot checkpoint at `path`).
    type: str = "lift_expert"
    # A LeRobot policy checkpoint folder (pretrained_model/); giving it selects type=lerobot.
    path: Path | None = None
    # Device of a LeRobot policy.
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.path is not None:
            self.type = "lerobot"
        if self.type not in ("lift_expert", "lerobot"):
            raise ValueError(
                f"policy.type={self.type!r}: choose lift_expert, or give --policy.path=<checkpoint>"
            )
        if self.type == "lerobot" and self.path is None:
            raise ValueError("policy.type=lerobot needs --policy.path=<a LeRobot checkpoint folder>")

    def describe(self) -> str:
        return "LiftExpert (scripted)" if self.type == "lift_expert" else f"LeRobot policy {self.path}"


class ExpertPolicy:
    """The scripted lift expert on the twin's observation and cube pose."""

    name = "LiftExpert (scripted)"

    def __init__(self, fps: int) -> None:
        self.expert = LiftExpert(fps=float(fps))

    def check(self, arm: TrialArm) -> None:
        if not arm.simulated:
            raise TrialSetupError(
                "policy.type=lift_expert needs the cube's pose, which only the twin knows: on a real arm give "
                "--policy.path=<a LeRobot checkpoint>"
            )

    def reset(self) -> None:
        self.expert.reset()

    def __call__(self, observation: dict, arm: TrialArm) -> np.ndarray:
        return self.expert(positions(observation), cube_pose(arm.twin).state())


class LeRobotPolicy:
    """A LeRobot policy checkpoint, run as `lerobot-rollout` runs it (its own pre- and post-processors)."""

    def __init__(self, path: Path, device: str) -> None:
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors

        path = Path(path)
        if not path.is_dir():
            raise TrialSetupError(
                f"--policy.path={path}: no such folder (give a LeRobot pretrained_model folder)"
            )
        config = PreTrainedConfig.from_pretrained(path)
        config.device = device
        self.policy = get_policy_class(config.type).from_pretrained(path, config=config).eval()
        self.preprocessor, self.postprocessor = make_pre_post_processors(config, pretrained_path=str(path))
        self.config = config
        self.name = f"{config.type} ({path})"

    def check(self, arm: TrialArm) -> None:
        """Every input the policy reads must be one the robot provides, with the same shape; its action the six
        joint positions."""
        provided: dict[str, tuple[int, ...]] = {"observation.state": (6,)}
        for name, feature in arm.robot.observation_features.items():
            if isinstance(feature, tuple):
                height, width, channels = feature
                provided[f"observation.images.{name}"] = (channels, height, width)
        if arm.simulated:
            provided["observation.environment_state"] = (7,)
        self.check_features(provided, f"the robot {arm.robot.name}")

    def check_features(self, provided: dict[str, tuple[int, ...]], where: str) -> None:
        """Refuse a policy that reads a feature `provided` lacks (or with another shape), or whose action is
        not the six joint positions; the message names every mismatch."""
        problems = []
        for key, feature in self.config.input_features.items():
            if key not in provided:
                problems.append(f"it reads {key} {tuple(feature.shape)}, which {where} does not provide")
            elif tuple(feature.shape) != provided[key]:
                problems.append(f"it reads {key} as {tuple(feature.shape)}, {where} gives {provided[key]}")
        for key, feature in self.config.output_features.items():
            if tuple(feature.shape) != (6,):
                problems.append(f"its {key} is {tuple(feature.shape)}, the SO-101 takes 6 joint positions")
        if problems:
            raise TrialSetupError(
                f"the policy {self.name} does not match {where}: "
                + "; ".join(problems)
                + f". {where[0].upper() + where[1:]} provides {sorted(provided)}"
            )

    def reset(self) -> None:
        self.policy.reset()
        self.preprocessor.reset()
        self.postprocessor.reset()

    def __call__(self, observation: dict, arm: TrialArm) -> np.ndarray:
        frame: dict[str, Any] = {"observation.state": positions(observation).astype(np.float32)}
        for key in self.config.input_features:
            if key.startswith("observation.images."):
                frame[key] = observation[key.removeprefix("observation.images.")]
        if arm.simulated and "observation.environment_state" in self.config.input_features:
            frame["observation.environment_state"] = cube_pose(arm.twin).state().astype(np.float32)
        return self.select(frame)

    def select(self, frame: dict[str, Any]) -> np.ndarray:
        """The goal positions [6] for one frame of LeRobot features (`observation.state`, ...)."""
        import torch
        from lerobot.policies.utils import prepare_observation_for_inference

        device = next(iter(self.policy.parameters())).device
        with torch.inference_mode():
            batch = prepare_observation_for_inference(frame, device, "", None)
            action = self.postprocessor(self.policy.select_action(self.preprocessor(batch)))
        return action.squeeze(0).cpu().numpy().astype(float)


def make_policy(config: PolicyConfig, fps: int):
    return ExpertPolicy(fps) if config.type == "lift_expert" else LeRobotPolicy(config.path, config.device)


class TwinLiftJudge:
    """The lift env's success rule on the twin: the cube is placed by the trial's seed, checked every tick."""

    automatic = True

    def __init__(self, arm: TrialArm, task: LiftTask | None = None) -> None:
        self.arm = arm
        self.task = task or LiftTask()
        self.progress = LiftProgress(self.task)
        self._table_z = table_top_z(arm.twin)

    def park(self) -> None:
        with self.arm.twin.lock:
            place_cube(self.arm.twin, PARKED_CUBE)

    def prepare(self, seed: int, describe: str) -> None:
        with self.arm.twin.lock:
            place_cube(self.arm.twin, self.task.sample_cube(np.random.default_rng(seed)))
        self.progress.reset()

    def update(self) -> bool:
        height = float(self.arm.twin.body_position("cube")[2] - self._table_z)
        return bool(self.progress.update(np.array([height]))[0])

    def confirm(self, succeeded: bool, describe: str) -> bool:
        return succeeded


class OperatorJudge:
    """A person places the cube before each trial and says whether the lift succeeded after it."""

    automatic = False

    def __init__(self, ask: Callable[[str], str] = input) -> None:
        self.ask = ask

    def park(self) -> None:
        pass

    def prepare(self, seed: int, describe: str) -> None:
        self.ask(f"\n{describe}: place the cube in front of the arm, then press Enter to start ")

    def update(self) -> bool:
        return False  # the trial runs its whole horizon; the operator judges it afterwards

    def confirm(self, succeeded: bool, describe: str) -> bool:
        while True:
            answer = self.ask(f"{describe}: did the arm lift the cube and hold it? [y/n] ").strip().lower()
            if answer in ("y", "yes", "n", "no"):
                return answer.startswith("y")


def make_judge(arm: TrialArm):
    return TwinLiftJudge(arm) if arm.simulated else OperatorJudge()
