"""One job of the evaluation: a (world, condition, method) block of seeded episodes, stepped together.

The block's episodes run side by side on one `So101LiftBatch` (one batched twin), each with its own base
policy, rectifier and degradation stream, so every episode is what it would be alone: a block of one seed
gives the same trajectory, bit for bit, as that seed inside a larger block (tests/evaluation/test_eval.py),
and the batch itself reproduces single `So101LiftEnv` episodes (tests/envs/test_lift_batch.py).

Per control tick of each episode, with the arm's reading r and the base policy's goal g (LeRobot units), as
the TeAR robots' rectifier step does it (`lerobot_tear.processor.tear_rectifier`):

    s = So101StateSpace(r, previous r)      a = So101ActionSpace.to_action(g, r.position)
    τ = the episode's fixed telemetry (world a) or TelemetryNormalization(r) (world b)
    a' = rectifier(s, a, τ)
    a_exec = GroupedActionDegradation(a', τ) (world a: the paper's V(C(T(a)))) or a' (world b: the twin's
             servo model degrades the motion itself)
    goal sent = So101ActionSpace.rectified_goal(g, r.position, a_exec)   (= g bit for bit where a_exec = a)

MRAC observes a_exec in world (a) and the achieved step `to_action(next position, position)` in world (b).
Pairing: episode `seed` of every method has the same cube placement and sensor noise (the env's seed), the
same telemetry or twin setting (`conditions`) and the same degradation noise stream (the action model's
seed), so methods differ only by what they send. Each episode's trajectory (positions and goals sent, every
tick) is hashed, so the nominal check compares whole trajectories bit for bit.
"""

from __future__ import annotations

import copy
import hashlib
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from lerobot_tear.control.tick import ControlTick, TickSink
from lerobot_tear.degradation.action_model import SO101_GROUPS, GroupedActionDegradation
from lerobot_tear.degradation.curves import NOMINAL, CapacityModel
from lerobot_tear.degradation.physical import physical_capacity_model
from lerobot_tear.envs.expert import LiftExpert
from lerobot_tear.envs.lift_batch import EpisodeStart, So101LiftBatch
from lerobot_tear.envs.task import HORIZON_TICKS
from lerobot_tear.evaluation.conditions import episode_telemetry, physical_setting
from lerobot_tear.evaluation.methods import make_rectifier
from lerobot_tear.evaluation.policies import LeRobotPolicy
from lerobot_tear.servo.variant import load_variant
from lerobot_tear.sim.twin import TwinConfig
from lerobot_tear.so101 import JOINTS
from lerobot_tear.tear.action_space import So101ActionSpace, So101StateSpace
from lerobot_tear.tear.normalization import TelemetryNormalization
from lerobot_tear.tear.rectifier import GuardedRectifier
from lerobot_tear.telemetry.record import TelemetryRecord


@dataclass(frozen=True)
class EpisodeResult:
    """How one paired episode went."""

    seed: int
    success: bool
    ticks: int
    """Control ticks until success, or the horizon."""
    mean_gate: float
    """Mean gate over ticks and arm joints (0: the method never corrected)."""
    max_temperature_c: float
    """Hottest servo reading of the episode (the twin's own, in both worlds)."""
    trajectory_sha256: str
    """Hash of every tick's positions and sent goals (float64 bytes): equal hashes = identical trajectories."""


class LeRobotEnvPolicy:
    """A LeRobot policy checkpoint on the lift env: the env's observation as the LeRobot features
    `observation.state` (six positions) and `observation.environment_state` (cube pose); no cameras."""

    PROVIDED: ClassVar[dict[str, tuple[int, ...]]] = {
        "observation.state": (6,),
        "observation.environment_state": (7,),
    }

    def __init__(self, path: Path, device: str = "cpu") -> None:
        self.policy = LeRobotPolicy(Path(path), device)
        self.policy.check_features(self.PROVIDED, "the lift env of lerobot-tear eval (no cameras)")

    def reset(self) -> None:
        self.policy.reset()

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        return self.policy.select(
            {
                "observation.state": observation["agent_pos"],
                "observation.environment_state": observation["environment_state"],
            }
        )


BasePolicy = LiftExpert | LeRobotEnvPolicy


def make_base(policy_path: str | None, fps: int = 30, device: str = "cpu") -> BasePolicy:
    """The frozen base: the scripted lift expert, or the LeRobot checkpoint at `policy_path`."""
    return LiftExpert(fps=float(fps)) if policy_path is None else LeRobotEnvPolicy(Path(policy_path), device)


def copies(template: BasePolicy | GuardedRectifier, n: int) -> list:
    """`n` independent copies of a base policy or rectifier, one per episode of a batch: both keep
    per-episode state (an expert's phase, ACT's action queue, MRAC's gain estimate)."""
    return [template] + [copy.deepcopy(template) for _ in range(n - 1)]


def _recording(path: Path) -> TickSink:
    from lerobot_tear.viz.config import DisplayConfig
    from lerobot_tear.viz.sink import RerunSink

    path.parent.mkdir(parents=True, exist_ok=True)
    return RerunSink(
        DisplayConfig(mode="save", rrd=path, overwrite=True), session=path.stem, scene="scene.xml"
    )


class EvalWorld:
    """What a job needs to run episodes of one world and condition: the batched env, spaces, curves,
    normalisation."""

    def __init__(
        self,
        world: str,
        condition: str,
        curves: CapacityModel | None = None,
        variant: str = "sts3215_c001",
        step_scale: float = 1.0,
        horizon: int = HORIZON_TICKS,
    ) -> None:
        if world not in ("action", "physical"):
            raise ValueError(f"world={world!r} must be action or physical")
        if not step_scale > 0:
            raise ValueError(f"step_scale={step_scale!r} must be a positive multiple of the saturation step")
        self.world, self.condition, self.variant = world, condition, variant
        self.batch = So101LiftBatch(TwinConfig(variant=variant), horizon=horizon)
        saturation = So101ActionSpace.for_servo(variant)
        # `step_scale` multiplies the arm joints' s (the sweep); the gripper passes through at its own scale.
        self.action_space = replace(
            saturation,
            step_scale=tuple(
                s if j in saturation.passthrough_indices else s * step_scale
                for j, s in enumerate(saturation.step_scale)
            ),
        )
        self.state_space = So101StateSpace.for_servo(variant)
        self.normalization = TelemetryNormalization.load(variant)
        self.max_temperature_c = float(load_variant(variant).register_values.get("Max_Temperature_Limit", 70))
        # The curves that degrade the command (world a) and that the oracle knows (both worlds).
        self.curves = (
            (curves or NOMINAL) if world == "action" else physical_capacity_model(load_variant(variant))
        )

    def close(self) -> None:
        self.batch.close()

    def reset(self, seeds: Sequence[int]) -> tuple[dict[str, np.ndarray], list[TelemetryNormalization]]:
        """Start one episode per seed, the twin of each set up for the condition; returns the batched
        observation and the normalisation each episode's telemetry is read with."""
        if self.world == "action":
            observation, _ = self.batch.reset([int(seed) for seed in seeds])
            return observation, [self.normalization] * len(seeds)
        settings = [physical_setting(self.condition, int(seed), self.max_temperature_c) for seed in seeds]
        starts = [
            EpisodeStart(
                int(seed),
                initial_temperature_c=setting.initial_temperature_c,
                supply_v=None
                if setting.supply_ratio is None
                else setting.supply_ratio * self.normalization.nominal_voltage_v,
            )
            for seed, setting in zip(seeds, settings)
        ]
        observation, _ = self.batch.reset(starts)
        for env, setting in enumerate(settings):
            count = setting.protection_current_count()
            if count is not None:
                for joint, table in zip(JOINTS, self.batch.twin.servos.tables_of(env)):
                    if joint != "gripper":
                        table.set("Protection_Current", count)
        return observation, [setting.normalization(self.normalization) for setting in settings]

    def degradations(self, seeds: Sequence[int]) -> list[GroupedActionDegradation] | None:
        """World (a): one action-level degradation per episode, seeded by it (its own noise stream)."""
        if self.world != "action":
            return None
        return [
            GroupedActionDegradation(len(JOINTS), SO101_GROUPS, self.curves, seed=int(seed)) for seed in seeds
        ]


class _EpisodeTrace:
    """What one episode of a batch accumulates tick by tick for its `EpisodeResult`."""

    def __init__(self, first: TelemetryRecord) -> None:
        self.digest = hashlib.sha256()
        self.previous: TelemetryRecord | None = None
        self.gates: list[np.ndarray] = []
        self.hottest = float(first.temperature.max())

    def tick(self, position: np.ndarray, sent: np.ndarray, gate: np.ndarray, after: TelemetryRecord) -> None:
        self.digest.update(position.tobytes())
        self.digest.update(sent.tobytes())
        self.gates.append(gate[: len(JOINTS) - 1])
        self.hottest = max(self.hottest, float(after.temperature.max()))

    def result(self, seed: int, success: bool, ticks: int) -> EpisodeResult:
        return EpisodeResult(
            seed=seed,
            success=success,
            ticks=ticks,
            mean_gate=float(np.mean(self.gates)) if self.gates else 0.0,
            max_temperature_c=self.hottest,
            trajectory_sha256=self.digest.hexdigest(),
        )


def run_episodes(
    world: EvalWorld,
    bases: Sequence[BasePolicy],
    rectifiers: Sequence[GuardedRectifier],
    seeds: Sequence[int],
    sink: TickSink | None = None,
) -> list[EpisodeResult]:
    """Paired episodes, one per seed, of each `bases[k]` behind `rectifiers[k]` in `world`, stepped together
    until each has lifted the cube or reached the horizon (see the module docstring). The first episode's
    ticks also go to `sink` (a `RerunSink`), with the telemetry its rectifier read as extras `rectifier_T/C/V`."""
    if not len(bases) == len(rectifiers) == len(seeds):
        raise ValueError(
            f"give one base and one rectifier per seed, got {len(bases)}, {len(rectifiers)}, {len(seeds)}"
        )
    batch, actions = world.batch, world.action_space
    observation, normalizations = world.reset(seeds)
    degradations = world.degradations(seeds)
    telemetry = None if degradations is None else [episode_telemetry(world.condition, int(s)) for s in seeds]
    for base, rectifier in zip(bases, rectifiers):
        base.reset()
        rectifier.reset()
    traces = [_EpisodeTrace(record) for record in batch.records]
    goals = np.zeros((len(seeds), len(JOINTS)))
    while not batch.done.all():
        running = np.flatnonzero(~batch.done)
        records = list(batch.records)
        steps = {}
        for k in running:
            record = records[k]
            goal = np.asarray(bases[k].act({key: value[k] for key, value in observation.items()}), dtype=float)
            position = np.asarray(record.position, dtype=float)
            state = world.state_space.from_record(record, traces[k].previous)
            action = actions.to_action(goal, position)
            tau = telemetry[k] if telemetry is not None else normalizations[k](record)
            out = rectifiers[k].rectify_with_details(state, action, tau)
            executed = degradations[k](out.action, tau) if degradations is not None else out.action
            goals[k] = actions.rectified_goal(goal, position, executed)
            steps[k] = (goal, position, tau, out, executed)
        observation, _, _, _, _ = batch.step(goals)
        for k, (goal, position, tau, out, executed) in steps.items():
            record, after = records[k], batch.records[k]
            if telemetry is not None:
                rectifiers[k].observe(executed)
            else:
                rectifiers[k].observe(actions.to_action(after.position, position))
            if sink is not None and k == 0:
                sink.write(
                    ControlTick(
                        0,
                        int(batch.ticks[0]) - 1,
                        record,
                        goal,
                        batch.sent_goals[0].copy(),
                        out.gate,
                        out.fault,
                        joint_angles_rad=batch.twin.joint_positions(0),
                        extras={f"rectifier_{c}": tau[:, i] for i, c in enumerate("TCV")},
                    )
                )
            traces[k].tick(position, batch.sent_goals[k], out.gate, after)
            traces[k].previous = record
    return [
        trace.result(int(seed), bool(batch.succeeded[k]), int(batch.ticks[k]))
        for k, (trace, seed) in enumerate(zip(traces, seeds))
    ]


def run_block(
    *,
    world: str,
    condition: str,
    method: str,
    seeds: Sequence[int],
    adapter: str | None = None,
    curves: dict[str, Any] | None = None,
    horizon: int = HORIZON_TICKS,
    fps: int = 30,
    policy_path: str | None = None,
    device: str = "cpu",
    alpha: float | None = None,
    gamma_max: float | None = None,
    step_scale: float = 1.0,
    rrd: str | None = None,
) -> list[dict[str, Any]]:
    """The job of one (world, condition, method) block: its episodes, one per seed, stepped together on one
    batched twin, as JSON-ready dicts.

    Module-level with plain arguments (`curves` as `CapacityModel.to_dict()`) so an executor can pickle it.
    `alpha`, `gamma_max` replace an adapter's deployment bounds and `step_scale` multiplies the arm joints'
    step scale (the sweep). With `rrd`, the block's first episode is also saved there as a Rerun recording.
    """
    import torch

    torch.set_num_threads(1)  # batch-1 adapter calls: a second thread only waits on a shared CPU
    if not seeds:
        raise ValueError("a block needs at least one episode seed")
    model = None if curves is None else CapacityModel.from_dict(curves)
    env_world = EvalWorld(world, condition, model, step_scale=step_scale, horizon=horizon)
    sink = None
    try:
        rectifier = make_rectifier(
            method,
            env_world.curves,
            None if adapter is None else Path(adapter),
            alpha=alpha,
            gamma_max=gamma_max,
        )
        bases = copies(make_base(policy_path, fps, device), len(seeds))
        rectifiers = copies(rectifier, len(seeds))
        if rrd is not None:
            sink = _recording(Path(rrd))
            sink.begin_episode(0)
        episodes = run_episodes(env_world, bases, rectifiers, seeds, sink)
        if sink is not None:
            sink.end_episode(0)
        return [asdict(episode) for episode in episodes]
    finally:
        if sink is not None:
            sink.close()
        env_world.close()
