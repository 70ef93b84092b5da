"""How much of a commanded step the arm of each world-(b) condition executes, against a cool arm and the ρ models.

    python scripts/probe_step_capacity.py --seeds 101000 101001 101002 --every 15

World (b) of `lerobot-tear eval` degrades the twin itself (pre-heated servos, a sagging supply, a lowered
current limit: `evaluation.conditions.physical_setting`), and TeAR's targets assume the executed step is
ρ·a (paper eq. sftarget), with ρ from the paper's nominal curves or from `physical_capacity_model`. This
measures what the servo model actually does with a step, from demonstration states:

1. The scripted expert lifts the cube on a cool arm (the demonstrations TeAR and the ACT base learnt from);
   every goal it sends and the step a = (goal − position)/s it makes are kept.
2. For each condition, one twin per probe (built by the evaluation's own `EvalWorld`, so with that
   condition's setting) is sent the demonstration's goals open loop up to the probe tick (every `--every`
   ticks), so it reaches that point of the lift as this arm does, with its own heat, lag and telemetry τ.
   There it is sent goal = position + x·s, held for 10 ticks, with x = a (the base), x = clip(a/ρ_phys(τ))
   (the physical inverse) and x = clip(a/ρ_nom(τ)) (the nominal inverse, TeAR's target).
3. Per arm joint, over probes with |a| ≥ `--min_step`: the executed fraction Σ sign(a)·Δpos_k / Σ |a|·s
   after k = 1, 3, 10 ticks, and the cool arm's, so ratio = condition / cool is the capacity the step
   really sees after k ticks; beside it the mean ρ_phys(τ) and ρ_nom(τ) the models predict.

The interpretation (is amplifying the step the right correction, and by how much) is ours. Every number
comes from the servo model through the twin; no physics is computed here.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_tear.degradation.curves import NOMINAL
from lerobot_tear.degradation.physical import physical_capacity_model
from lerobot_tear.envs.expert import LiftExpert
from lerobot_tear.envs.lift_batch import So101LiftBatch
from lerobot_tear.evaluation.conditions import CONDITIONS
from lerobot_tear.evaluation.episodes import EvalWorld
from lerobot_tear.servo.variant import load_variant
from lerobot_tear.so101 import JOINTS
from lerobot_tear.tear.action_space import GRIPPER_INDEX, So101ActionSpace

TICKS: tuple[int, ...] = (1, 3, 10)
"""Ticks after the command at which the executed fraction is reported."""
BRANCHES: tuple[str, ...] = ("base", "inverse_physical", "inverse_nominal")
"""What each condition's arm is sent: the step a, a/ρ_phys, a/ρ_nom (clipped to ±1)."""
ARM = [j for j in range(len(JOINTS)) if j != GRIPPER_INDEX]


@dataclass(frozen=True)
class Demonstration:
    """One cool expert episode: the goal it sent at every tick and the step a = (goal − position)/s it made."""

    seed: int
    goals: np.ndarray
    """[tick, joint] LeRobot units."""
    steps: np.ndarray
    """[tick, joint]."""


@dataclass(frozen=True)
class Probe:
    """Replay demonstration `demo` up to `tick`, then command its step there."""

    demo: int
    tick: int


def demonstrations(seeds: list[int], variant: str) -> list[Demonstration]:
    """One cool expert lift per seed, run to its end (success or horizon) on the evaluation's cool twin."""
    world = EvalWorld("physical", "cool", variant=variant)
    batch: So101LiftBatch = world.batch
    experts = [LiftExpert(fps=float(batch.fps)) for _ in seeds]
    observation, _ = batch.reset(seeds)
    goals: list[list[np.ndarray]] = [[] for _ in seeds]
    steps: list[list[np.ndarray]] = [[] for _ in seeds]
    try:
        while not batch.done.all():
            sent = np.stack(
                [
                    expert(observation["agent_pos"][k], observation["environment_state"][k])
                    for k, expert in enumerate(experts)
                ]
            )
            for k in np.flatnonzero(~batch.done):
                goals[k].append(sent[k])
                steps[k].append(
                    world.action_space.to_action(sent[k], np.asarray(batch.records[k].position, dtype=float))
                )
            observation, *_ = batch.step(sent)
    finally:
        world.close()
    return [Demonstration(seed, np.stack(g), np.stack(a)) for seed, g, a in zip(seeds, goals, steps)]


def probe_condition(
    condition: str, demos: list[Demonstration], probes: list[Probe], variant: str
) -> dict[str, np.ndarray]:
    """Run every probe on the arm of `condition` (one twin per probe and branch, built by the evaluation's own
    `EvalWorld`): replay its demonstration's goals open loop up to the probe tick, read the arm there (its
    position and telemetry τ), send goal = position + x·s for each branch's x and hold it `max(TICKS)` ticks.

    Returns positions [branch, probe, tick 0..max(TICKS), joint] from the probe tick on, and ρ_phys, ρ_nom,
    the case temperature [probe, joint] at the probe tick (of the first branch)."""
    world = EvalWorld("physical", condition, variant=variant)
    physical = physical_capacity_model(load_variant(variant))
    branches = BRANCHES if condition != "cool" else BRANCHES[:1]
    envs = [(probe, branch) for probe in probes for branch in branches]
    try:
        _, normalizations = world.reset([demos[probe.demo].seed for probe, _ in envs])
        batch, actions = world.batch, world.action_space
        goals = np.stack([demos[probe.demo].goals[0] for probe, _ in envs])
        trace = np.full((len(envs), max(TICKS) + 1, len(JOINTS)), np.nan)
        tau = np.full((len(envs), len(JOINTS), 3), np.nan)
        last = max(probe.tick for probe in probes) + max(TICKS)
        for tick in range(last + 1):
            for env, (probe, branch) in enumerate(envs):
                if tick < probe.tick:
                    goals[env] = demos[probe.demo].goals[tick]
                elif tick == probe.tick:
                    position = np.asarray(batch.records[env].position, dtype=float)
                    tau[env] = normalizations[env](batch.records[env])
                    goals[env] = actions.to_goal(
                        _command(branch, demos[probe.demo].steps[tick], tau[env], physical), position
                    )
                if 0 <= tick - probe.tick <= max(TICKS):
                    trace[env, tick - probe.tick] = batch.records[env].position
            if tick < last:
                _write_and_tick(batch, goals)
    finally:
        world.close()
    first = np.arange(0, len(envs), len(branches))
    rho_phys, rho_nom = physical.capacity(tau[first]), NOMINAL.capacity(tau[first])
    rho_phys[:, GRIPPER_INDEX] = rho_nom[:, GRIPPER_INDEX] = 1.0
    return {
        "positions": trace.reshape(len(probes), len(branches), max(TICKS) + 1, len(JOINTS)).transpose(
            1, 0, 2, 3
        ),
        "rho_physical": rho_phys,
        "rho_nominal": rho_nom,
        "temperature_c": tau[first, :, 0],
    }


def _command(branch: str, step: np.ndarray, tau: np.ndarray, physical) -> np.ndarray:
    """What a branch sends for the demonstration's step: a itself, or its inverse clip(a/ρ(τ), ±1) (gripper as is)."""
    if branch == "base":
        return step
    model = physical if branch == "inverse_physical" else NOMINAL
    rho = np.maximum(model.capacity(tau), 0.05)
    rho[GRIPPER_INDEX] = 1.0
    return np.clip(step / rho, -1.0, 1.0)


def _write_and_tick(batch: So101LiftBatch, goals: np.ndarray) -> None:
    """One control tick of every arm with `goals` written, without the task's success rule ending any of them."""
    for driver, goal in zip(batch.drivers, goals):
        driver.write_goal(dict(zip(JOINTS, goal.tolist())))
    batch.clock.tick()
    batch.records = [driver.read() for driver in batch.drivers]


def fractions(positions: np.ndarray, steps: np.ndarray, scale: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Executed fraction [tick, joint] = Σ sign(a)·Δpos_k / Σ |a|·s over the probes in `mask` [probe, joint]."""
    moved = (positions[:, TICKS, :] - positions[:, :1, :]) * np.sign(steps)[:, None, :]
    asked = np.abs(steps) * scale
    return np.stack(
        [
            np.sum(moved[:, t, :] * mask, axis=0) / np.maximum(np.sum(asked * mask, axis=0), 1e-9)
            for t in range(len(TICKS))
        ]
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[101000, 101001, 101002])
    parser.add_argument("--every", type=int, default=15, help="probe every this many demonstration ticks")
    parser.add_argument("--min_step", type=float, default=0.05, help="smallest |a| a probe joint counts with")
    parser.add_argument("--conditions", nargs="+", default=list(CONDITIONS))
    parser.add_argument("--variant", default="sts3215_c001")
    parser.add_argument("--out", type=Path, default=None, help="also write the table as JSON here")
    args = parser.parse_args()
    if args.every < 1 or not 0.0 <= args.min_step < 1.0:
        raise SystemExit("--every must be a positive number of ticks and --min_step lie in [0, 1)")
    demos = demonstrations(args.seeds, args.variant)
    probes = [
        Probe(d, tick)
        for d, demo in enumerate(demos)
        for tick in range(args.every, len(demo.goals) - max(TICKS), args.every)
    ]
    steps = np.stack([demos[p.demo].steps[p.tick] for p in probes])
    mask = (np.abs(steps) >= args.min_step).astype(float)
    scale = np.asarray(So101ActionSpace.for_servo(args.variant).step_scale, dtype=float)
    print(
        f"{len(probes)} probes from {len(args.seeds)} cool expert episodes; joints counted where |a| >= {args.min_step}"
    )
    print(
        "probes per joint:",
        dict(zip([JOINTS[j] for j in ARM], mask[:, ARM].sum(axis=0).astype(int).tolist())),
    )
    cool = probe_condition("cool", demos, probes, args.variant)
    cool_fraction = fractions(cool["positions"][0], steps, scale, mask)
    report: dict[str, dict] = {"cool": {"fraction": cool_fraction.tolist()}}
    header = "| condition | x | " + " | ".join(f"{JOINTS[j]} k={k}" for j in ARM for k in TICKS) + " |"
    print("\nExecuted fraction of the step, condition / cool (cool's own fraction on its row)")
    print(header)
    print("|" + "---|" * (2 + len(ARM) * len(TICKS)))
    print(
        "| cool | a | "
        + " | ".join(f"{cool_fraction[t, j]:.2f}" for j in ARM for t in range(len(TICKS)))
        + " |"
    )
    rho_rows = []
    for condition in args.conditions:
        if condition == "cool":
            continue
        probe = probe_condition(condition, demos, probes, args.variant)
        rows = {}
        for b, branch in enumerate(BRANCHES):
            ratio = fractions(probe["positions"][b], steps, scale, mask) / np.maximum(cool_fraction, 1e-9)
            rows[branch] = ratio.tolist()
            label = {"base": "a", "inverse_physical": "a/ρ_phys", "inverse_nominal": "a/ρ_nom"}[branch]
            print(
                f"| {condition} | {label} | "
                + " | ".join(f"{ratio[t, j]:.2f}" for j in ARM for t in range(len(TICKS)))
                + " |"
            )
        weights = np.maximum(mask.sum(axis=0), 1e-9)
        rho = {
            name: (np.sum(probe[name] * mask, axis=0) / weights)[ARM].tolist()
            for name in ("rho_physical", "rho_nominal")
        }
        rho_rows.append((condition, rho, float(np.median(probe["temperature_c"][:, ARM]))))
        report[condition] = {"ratio": rows, **rho}
    print("\nPredicted capacity at the probes' telemetry (mean over counted probes)")
    print("| condition | T median °C | " + " | ".join(f"{JOINTS[j]} ρ_phys / ρ_nom" for j in ARM) + " |")
    print("|" + "---|" * (2 + len(ARM)))
    for condition, rho, temperature in rho_rows:
        cells = " | ".join(f"{p:.2f} / {q:.2f}" for p, q in zip(rho["rho_physical"], rho["rho_nominal"]))
        print(f"| {condition} | {temperature:.0f} | {cells} |")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(
            json.dumps(
                {"probes": len(probes), "ticks": TICKS, "joints": [JOINTS[j] for j in ARM], **report},
                indent=1,
            )
        )


if __name__ == "__main__":
    main()
