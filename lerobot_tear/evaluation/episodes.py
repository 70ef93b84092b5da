"""One evaluation episode on the lift env, and one job: a (world, condition, method) block of seeded episodes.

Per control tick, with the arm's reading r and the base policy's goal g (LeRobot units), as the TeAR robots'
rectifier step does it (`lerobot_tear.processor.tear_rectifier`):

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
from lerobot_tear.envs.lift import So101LiftEnv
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


def _recording(path: Path) -> TickSink:
    from lerobot_tear.viz.config import DisplayConfig
    from lerobot_tear.viz.sink import RerunSink

    path.parent.mkdir(parents=True, exist_ok=True)
    return RerunSink(
        DisplayConfig(mode="save", rrd=path, overwrite=True), session=path.stem, scene="scene.xml"
    )


class EvalWorld:
    """What a job needs to run episodes of one world and condition: the env, spaces, curves, normalisation."""

    def __init__(
        self,
        world: str,
        condition: str,
        curves: CapacityModel | None = None,
        variant: str = "sts3215_c001",
        step_scale: float = 1.0,
    ) -> None:
        if world not in ("action", "physical"):
            raise ValueError(f"world={world!r} must be action or physical")
        if not step_scale > 0:
            raise ValueError(f"step_scale={step_scale!r} must be a positive multiple of the saturation step")
        self.world, self.condition, self.variant = world, condition, variant
        self.twin_config = TwinConfig(variant=variant)
        self.env = So101LiftEnv(self.twin_config, render_mode=None)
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
        self.degradation = GroupedActionDegradation(len(JOINTS), SO101_GROUPS, self.curves)

    def close(self) -> None:
        self.env.close()

    def reset(self, seed: int) -> tuple[dict[str, np.ndarray], TelemetryNormalization]:
        """Start episode `seed`: the twin set up for the condition; returns the observation and the
        normalisation its telemetry is read with."""
        normalization = self.normalization
        if self.world == "physical":
            setting = physical_setting(self.condition, seed, self.max_temperature_c)
            supply = (
                None
                if setting.supply_ratio is None
                else setting.supply_ratio * self.normalization.nominal_voltage_v
            )
            self.env.twin_config = replace(
                self.twin_config, initial_temperature_c=setting.initial_temperature_c, supply_v=supply
            )
            observation, _ = self.env.reset(seed=seed)
            count = setting.protection_current_count()
            if count is not None:
                tables = self.env.twin.servos.tables_of(0)
                for joint, table in zip(JOINTS, tables):
                    if joint != "gripper":
                        table.set("Protection_Current", count)
            normalization = setting.normalization(self.normalization)
        else:
            observation, _ = self.env.reset(seed=seed)
            self.degradation.reset(seed)
        return observation, normalization


def run_episode(
    world: EvalWorld,
    base: BasePolicy,
    rectifier: GuardedRectifier,
    seed: int,
    horizon: int = HORIZON_TICKS,
    sink: TickSink | None = None,
) -> EpisodeResult:
    """One paired episode of `base` behind `rectifier` in `world` (see the module docstring); every tick also
    goes to `sink` (a `RerunSink`), with the telemetry the rectifier read as extras `rectifier_T/C/V`."""
    env, actions = world.env, world.action_space
    observation, normalization = world.reset(seed)
    telemetry = episode_telemetry(world.condition, seed) if world.world == "action" else None
    base.reset()
    rectifier.reset()
    digest = hashlib.sha256()
    previous, gates, success, ticks = None, [], False, 0
    hottest = float(env.record.temperature.max())
    while not success and ticks < horizon:
        record = env.record
        goal = np.asarray(base.act(observation), dtype=float)
        position = np.asarray(record.position, dtype=float)
        state = world.state_space.from_record(record, previous)
        action = actions.to_action(goal, position)
        tau = telemetry if telemetry is not None else normalization(record)
        out = rectifier.rectify_with_details(state, action, tau)
        executed = world.degradation(out.action, tau) if telemetry is not None else out.action
        sent = actions.rectified_goal(goal, position, executed)
        observation, _, success, _, _ = env.step(sent)
        ticks += 1
        if telemetry is not None:
            rectifier.observe(executed)
        else:
            rectifier.observe(actions.to_action(env.record.position, position))
        if sink is not None:
            sink.write(
                ControlTick(
                    0,
                    ticks - 1,
                    record,
                    goal,
                    env.sent_goal.copy(),
                    out.gate,
                    out.fault,
                    joint_angles_rad=env.twin.joint_positions(0),
                    extras={f"rectifier_{c}": tau[:, i] for i, c in enumerate("TCV")},
                )
            )
        digest.update(position.tobytes())
        digest.update(env.sent_goal.tobytes())
        gates.append(out.gate[: len(JOINTS) - 1])
        hottest = max(hottest, float(env.record.temperature.max()))
        previous = record
    return EpisodeResult(
        seed=seed,
        success=bool(success),
        ticks=ticks,
        mean_gate=float(np.mean(gates)) if gates else 0.0,
        max_temperature_c=hottest,
        trajectory_sha256=digest.hexdigest(),
    )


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
    """The job of one (world, condition, method) block: its episodes, one per seed, as JSON-ready dicts.

    Module-level with plain arguments (`curves` as `CapacityModel.to_dict()`) so an executor can pickle it.
    `alpha`, `gamma_max` replace an adapter's deployment bounds and `step_scale` multiplies the arm joints'
    step scale (the sweep). With `rrd`, the block's first episode is also saved there as a Rerun recording.
    """
    import torch

    torch.set_num_threads(1)  # batch-1 adapter calls: a second thread only waits on a shared CPU
    model = None if curves is None else CapacityModel.from_dict(curves)
    env_world = EvalWorld(world, condition, model, step_scale=step_scale)
    try:
        rectifier = make_rectifier(
            method,
            env_world.curves,
            None if adapter is None else Path(adapter),
            alpha=alpha,
            gamma_max=gamma_max,
        )
        base = make_base(policy_path, fps, device)
        episodes = []
        for k, seed in enumerate(seeds):
            sink = _recording(Path(rrd)) if rrd is not None and k == 0 else None
            try:
                if sink is not None:
                    sink.begin_episode(0)
                episodes.append(asdict(run_episode(env_world, base, rectifier, int(seed), horizon, sink)))
                if sink is not None:
                    sink.end_episode(0)
            finally:
                if sink is not None:
                    sink.close()
        return episodes
    finally:
        env_world.close()
