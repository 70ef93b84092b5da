"""Many recorded sessions at once: one scenario on a batched twin, each environment a variant of the servo model.

`record_variants(config, variants, out_dir)` writes one telemetry log per variant, exactly what
`lerobot-tear sim-record` with that variant's `--effects` (and starting temperature) writes, in one run: the
twin steps every variant's arm together (`So101Twin(n_envs=K)`), each reads and writes its servos through
its own `TwinArmDriver` (on `twin.environment(env)`), and the scenario's commands (computed once, on
environment 0) go to all of them.
It is how the model-gap tests make a dataset per hidden effect without K separate simulations.

Variants differ in parameter values only: every effect a variant switches on must be on in all of them
(give the others a value that makes it inert, e.g. `latency:delay_s=0`), since one batched model has one
set of enabled effects. Scenarios that hang a payload mid-session set it on environment 0 only and are
refused; record those with `sim-record`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
from tqdm import tqdm

from lerobot_tear.control.clock import LockstepClock
from lerobot_tear.drivers.twin import TwinArmDriver
from lerobot_tear.servo.calibrated import build_servo_model
from lerobot_tear.servo.model import ServoModel
from lerobot_tear.servo.vector import ParameterVector
from lerobot_tear.sim.scenarios.script import Script
from lerobot_tear.sim.session import SessionConfig
from lerobot_tear.sim.twin import So101Twin, TwinConfig
from lerobot_tear.telemetry.log import LogMetadata, TelemetryLogWriter


@dataclass(frozen=True)
class Variant:
    """One environment of the batch: an `--effects` spec applied on top of the session's, and its start."""

    effects: str = ""
    initial_temperature_c: float | None = None
    """Starting servo temperature [°C]; default the session's (`--initial_temperature_c`, else idle)."""


def record_variants(
    config: SessionConfig, variants: Mapping[str, Variant | str], out_dir: Path | str, *, progress: bool = True
) -> dict[str, Path]:
    """Record `config`'s session once per variant into `out_dir/<name>.parquet`; returns the paths by name."""
    if not variants:
        raise ValueError("give at least one variant")
    variants = {name: v if isinstance(v, Variant) else Variant(v) for name, v in variants.items()}
    models = {name: _variant_model(config, name, variant) for name, variant in variants.items()}
    names = list(models)
    model = models[names[0]]
    config.scenario.configure(model.effects)
    if model.effects.payload.enabled:
        raise ValueError(
            f"scenario {type(config.scenario).__name__} hangs a payload, which a batch can only hang on its first "
            "arm; record payload sessions one at a time with lerobot-tear sim-record"
        )
    _batch_parameters(model, [models[n] for n in names])
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {name: out_dir / f"{name}.parquet" for name in names}
    twin_config = TwinConfig(**{f.name: getattr(config, f.name) for f in fields(TwinConfig)} | {"model": None, "effects": ""})
    twin = So101Twin(twin_config, servo_model=model, n_envs=len(names))
    twin.servos.reseed([config.seed] * len(names))  # each log is the one sim-record writes with this seed
    for env, name in enumerate(names):
        start = variants[name].initial_temperature_c
        if start is not None:
            twin.servos.set_temperatures(env, np.full(twin.servos.shape[1], float(start)))
    drivers = [TwinArmDriver(twin.environment(env)) for env in range(len(names))]
    metadata = LogMetadata(
        ambient_temperature_c=config.ambient_c, servo_variant=model.variant.name, supply_voltage_v=twin.servos.supply_v
    )
    writers = [TelemetryLogWriter(paths[name], metadata, overwrite=config.overwrite) for name in names]
    try:
        for driver in drivers:
            driver.connect()
        script = Script(config.scenario, twin, np.random.default_rng(config.seed))
        clock = LockstepClock(twin, 1.0 / config.fps)  # drivers never advance time: the clock steps the batch
        clock.start()
        episode, frame_index = 0, 0
        frames = round(config.duration * config.fps)
        for _ in tqdm(range(frames), desc=f"simulating {len(names)} variants", unit="tick", disable=not progress,
                      mininterval=0.5):  # fmt: skip
            clock.tick()
            records = [driver.read() for driver in drivers]
            command = script.command(records[0].timestamp)
            if script.episode != episode:
                episode, frame_index = script.episode, 0
            goal = drivers[0].goal_for(command)
            for driver, record, writer in zip(drivers, records, writers):
                sent = driver.write_goal(goal)
                writer.append(record, np.array([sent[j] for j in record.joints]), episode_index=episode,
                              frame_index=frame_index)  # fmt: skip
            frame_index += 1
    finally:
        for writer in writers:
            writer.close()
    return paths


def _variant_model(config: SessionConfig, name: str, variant: Variant) -> ServoModel:
    spec = ",".join(part for part in (config.effects, variant.effects) if part)
    try:
        return build_servo_model(config.variant, spec, config.model)
    except ValueError as error:
        raise ValueError(f"variant {name!r}: {error}") from None


def _batch_parameters(model: ServoModel, models: list[ServoModel]) -> None:
    """Give environment k of `model` the parameter values of `models[k]` (all must enable the same effects)."""
    enabled = set(model.effects.enabled())
    for other in models:
        if set(other.effects.enabled()) != enabled:
            differ = sorted(enabled ^ set(other.effects.enabled()))
            raise ValueError(
                f"variants must switch on the same effects (they differ in {', '.join(differ)}); switch each on in "
                "every variant, with a value that makes it inert where it should be off (e.g. latency:delay_s=0)"
            )
    names = ParameterVector.select(model, free_only=False, per_servo=True).names
    values = np.stack([ParameterVector.from_names(other, names).values() for other in models])
    differ = np.ptp(values, axis=0) > 0
    if differ.any():
        ParameterVector.from_names(model, [n for n, d in zip(names, differ) if d]).set_batch(values[:, differ], layout="envs")
