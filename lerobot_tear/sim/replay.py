"""Free-running replay: a telemetry log's goal positions played through the twin and its servo model.

The log is cut into segments (`segment_s`, never across an episode boundary), each started from the logged
state of its first row (joint angles, speeds, the case's temperature and the winding's above it that the model's
thermal network gives from the logged currents, the side of any backlash its duty drives) and
run as one environment of a batched twin, so an hour of 30 Hz data is a few dozen environments stepping
together (and `workers` processes split them). Each segment then follows only the logged goals: what it predicts for every later row is the
model's own. Predictions use the log's channel names and units (LeRobot positions through the arm's
calibration, deg/s, duty, A, V, °C, Status bits) and are aligned with its rows; `restart` marks the first
row of each segment, where the state was copied from the log rather than predicted.

A log does not record where loose objects (the cube) were, so in a replay they float where the keyframe has
them and touch nothing (a replayed arm would otherwise start inside a cube it was holding); a log's grasps
cannot be replayed. A payload effect that is on hangs from the first pose that offers its lever.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from lerobot_tear.drivers.codec import So101Codec, make_follower
from lerobot_tear.drivers.twin import TWIN_ROBOT_ID, lerobot_configuration
from lerobot_tear.paths import CALIBRATION
from lerobot_tear.servo.calibrated import servo_model_from_dict, servo_model_to_dict
from lerobot_tear.servo.control_table import CURRENT_LSB_A, LOAD_LSB, STEPS_PER_REV, VOLTAGE_LSB_V, duty_from_load
from lerobot_tear.servo.effect import effect_modules_of, load_effect_modules
from lerobot_tear.servo.model import ENCODER_ZERO, STEPS_PER_RAD, ServoModel
from lerobot_tear.servo.replay import Prediction, winding_above_case
from lerobot_tear.servo.vector import ParameterVector
from lerobot_tear.sim.twin import So101Twin, TwinConfig
from lerobot_tear.so101 import JOINTS

FREE_RUNNING_CHANNELS = ("pos", "vel", "load", "current", "voltage", "temperature", "status")


@dataclass(frozen=True)
class _Segments:
    """Where each segment starts in the log and what it is driven with, padded to the longest."""

    first_row: np.ndarray  # [E]
    length: np.ndarray  # [E]
    goal_raw: np.ndarray  # [E, L, S] Goal_Position steps
    start_q: np.ndarray  # [E, S] rad
    start_qd: np.ndarray  # [E, S] rad/s
    start_temperature: np.ndarray  # [E, S] °C, the case's (what Present_Temperature reads)
    start_winding: np.ndarray  # [E, S] °C
    start_duty: np.ndarray  # [E, S] the model's duty, positive toward higher positions (NaN where no load is logged)
    period_s: np.ndarray  # [E] the log's control period (its mean row spacing within episodes)
    index: np.ndarray  # [E] its sensor-noise seed less the config's (default the segment's number in the log)


def free_running(
    log: Any,
    *,
    config: TwinConfig | None = None,
    servo_model: ServoModel | None = None,
    segment_s: float = 60.0,
    workers: int = 1,
    calibration_dir: Path = CALIBRATION,
    robot_id: str = TWIN_ROBOT_ID,
    on_divergence: str = "mark",
    vector: ParameterVector | None = None,
    candidates: np.ndarray | None = None,
    progress: bool = False,
    executor: Executor | None = None,
    noise_seeds: np.ndarray | None = None,
    period_s: float | None = None,
    segment_values: np.ndarray | None = None,
    start_winding_c: np.ndarray | None = None,
    goal_counts: np.ndarray | None = None,
) -> Prediction:
    """Replay `log` (a `TelemetryLog`) free-running; see the module docstring.

    Args:
        config: the twin (variant, effects or `model` file, timestep, scene); supply and ambient default to
            the log's metadata.
        servo_model: a servo model to use instead of the one `config` describes (e.g. with fitted values).
        segment_s: length of the segments the log is cut into (each restarts from the logged state).
        workers: processes to split the segments across (1: in this process).
        calibration_dir, robot_id: the LeRobot calibration the log's positions were recorded with.
        on_divergence: "mark" a segment whose model diverged (its rows NaN, `Prediction.diverged`) or "raise".
        vector, candidates: K parameter vectors ([K, len(vector)]) to replay at once: every segment runs once per
            candidate, in the same batches, and each channel is `[K, n_rows, n_joints]`.
        executor: runs the `workers` jobs, even a single one (e.g. a process pool kept for many replays, so its
            processes start once); default this process for one worker, a new spawn pool per call for more.
        noise_seeds: each segment's sensor-noise seed, added to the config's seed (default: the segment's number in
            the log). A caller that replays the same stretch of data in different batches gives it the same seed
            every time, so its prediction does not depend on what it was batched with.
        period_s: the control period the goals are written at (default: the log's mean row spacing within
            episodes); a caller replaying parts of one log gives the whole log's, for the same reason.
        segment_values: each segment's own values of `vector`'s entries ([segments, len(vector)]), instead of
            `candidates`: segments of different models in one batch, e.g. the models of one
            `lerobot_tear.servo.union.UnionModel`, each segment with its model's row; channels stay [rows, joints].
        start_winding_c: [segments, joints] each segment's starting winding temperature [°C] (default: its
            logged case temperature plus `winding_above_case` of the log at that row, the model's thermal network
            driven by the logged currents, with `servo_model`'s own values even under `segment_values`). A caller
            replaying parts of one log, or segments of different models, gives each segment's own.
        goal_counts: [rows, joints] the Goal_Position counts of `log`'s goals (`goal_counts_of`), when the caller
            has them already (default: converted here, one LeRobot call per row; a caller replaying parts of one
            log many times converts the whole log once).
    """
    config = _config_for(log, config or TwinConfig())
    model = servo_model or config.servo_model()
    codec = replay_codec(calibration_dir, robot_id)
    if period_s is not None and not period_s > 0:
        raise ValueError(f"period_s must be a positive number of seconds, got {period_s}")
    if goal_counts is None:
        goal_counts = goal_counts_of(log, codec)
    elif np.shape(goal_counts) != (len(log), len(codec.joints)):
        raise ValueError(f"goal_counts must be [rows, joints] = [{len(log)}, {len(codec.joints)}], got {np.shape(goal_counts)}")
    segments = _segments(log, codec, segment_s, period_s, goal_counts)
    n_segments = len(segments.first_row)
    if start_winding_c is None:
        excess = winding_above_case(log, model, conditions=config.conditions())[segments.first_row]
        start_winding_c = segments.start_temperature + excess
    start_winding_c = np.asarray(start_winding_c, dtype=float)
    if start_winding_c.shape != segments.start_temperature.shape:
        raise ValueError(f"start_winding_c must give one temperature per segment and joint, shape "
                         f"{segments.start_temperature.shape}; got {start_winding_c.shape}")
    segments = replace(segments, start_winding=start_winding_c)
    if noise_seeds is not None:
        noise_seeds = np.asarray(noise_seeds, dtype=int)
        if noise_seeds.shape != (n_segments,):
            raise ValueError(f"noise_seeds must give one seed per segment ({n_segments}), got shape {noise_seeds.shape}")
        segments = replace(segments, index=noise_seeds)
    n_candidates = 1 if candidates is None else len(candidates)
    rows = None
    if segment_values is not None:
        if candidates is not None or vector is None:
            raise ValueError("segment_values need the ParameterVector they are values of (vector=...) and no candidates")
        rows = np.asarray(segment_values, dtype=float)
        if rows.shape != (n_segments, len(vector)):
            raise ValueError(f"segment_values must be [segments, len(vector)] = [{n_segments}, {len(vector)}], got {rows.shape}")
        vector.check(rows)
    if candidates is not None:
        if vector is None:
            raise ValueError("candidates need the ParameterVector they are values of (vector=...)")
        vector.check(np.asarray(candidates, dtype=float))  # every candidate's bounds, up front
        segments = _subset(segments, np.tile(np.arange(n_segments), n_candidates))
        rows = np.repeat(np.asarray(candidates, dtype=float), n_segments, axis=0)
    envs = len(segments.first_row)
    groups = np.array_split(np.arange(envs), max(1, min(workers, envs)))
    names = None if rows is None else vector.names
    jobs = [
        (_subset(segments, g), servo_model_to_dict(model), effect_modules_of(model), asdict(config), str(calibration_dir),
         robot_id, on_divergence, names, None if rows is None else rows[g])
        for g in groups
    ]  # fmt: skip
    if len(jobs) == 1 and executor is None:
        results = [_run(*jobs[0], progress=progress)]
    elif executor is not None:
        results = list(executor.map(_run, *zip(*jobs)))
    else:
        with ProcessPoolExecutor(len(jobs), mp_context=multiprocessing.get_context("spawn")) as pool:
            results = list(pool.map(_run, *zip(*jobs)))
    raw = {name: np.concatenate([r[0][name] for r in results]) for name in results[0][0]}
    diverged = np.concatenate([r[1] for r in results])
    tables = _position_tables(codec)
    if candidates is None:
        return _assemble(log, segments, raw, diverged, tables)
    parts = [
        _assemble(log, _subset(segments, np.arange(k * n_segments, (k + 1) * n_segments)),
                  {name: value[k * n_segments : (k + 1) * n_segments] for name, value in raw.items()},
                  diverged[k * n_segments : (k + 1) * n_segments], tables)
        for k in range(n_candidates)
    ]  # fmt: skip
    return Prediction(
        parts[0].time_s, {c: np.stack([p[c] for p in parts]) for c in parts[0].channels}, restart=parts[0].restart,
        diverged=np.stack([p.diverged for p in parts]),
    )


def _config_for(log: Any, config: TwinConfig) -> TwinConfig:
    metadata = log.metadata
    changes: dict[str, Any] = {}
    if config.supply_v is None and metadata.supply_voltage_v is not None:
        changes["supply_v"] = metadata.supply_voltage_v
    if metadata.ambient_temperature_c is not None and config.ambient_c == TwinConfig.ambient_c:
        changes["ambient_c"] = metadata.ambient_temperature_c
    if metadata.servo_variant and config.model is None and config.variant == TwinConfig.variant:
        changes["variant"] = metadata.servo_variant
    return replace(config, **changes) if changes else config


def replay_codec(calibration_dir: Path = CALIBRATION, robot_id: str = TWIN_ROBOT_ID) -> So101Codec:
    """The codec of the LeRobot calibration a replayed log's positions were recorded with."""
    return So101Codec(make_follower("replay", robot_id, calibration_dir).bus)


def goal_counts_of(log: Any, codec: So101Codec) -> np.ndarray:
    """[rows, joints] the Goal_Position counts of `log`'s LeRobot goal positions, by `codec`'s calibration."""
    return np.array([list(codec.raw_goal(dict(zip(codec.joints, row))).values()) for row in log.channel("goal_pos")], dtype=float)


def _segments(log: Any, codec: So101Codec, segment_s: float, period_s: float | None, raw_goal: np.ndarray) -> _Segments:
    frame = log.frame
    time_s = frame["timestamp"].to_numpy(dtype=float)
    episode = frame["episode_index"].to_numpy()
    # the mean spacing, not the median: a tick of 1/30 s on a 5 ms physics step is logged as 35, 35, 30 ms
    within = np.diff(time_s)[np.diff(episode) == 0]
    period = period_s if period_s is not None else float(np.mean(within)) if within.size else 1 / 30
    rows_per_segment = max(2, round(segment_s / period))
    starts, lengths = [], []
    for index in np.unique(episode):
        rows = np.flatnonzero(episode == index)
        for first in range(0, len(rows), rows_per_segment):
            chunk = rows[first : first + rows_per_segment]
            starts.append(chunk[0])
            lengths.append(len(chunk))
    starts, lengths = np.array(starts), np.array(lengths)
    length = lengths.max()
    padded = np.empty((len(starts), length, len(codec.joints)))
    for e, (first, n) in enumerate(zip(starts, lengths)):
        padded[e, :n] = raw_goal[first : first + n]
        padded[e, n:] = raw_goal[first + n - 1]
    start_q = joint_angles(log.channel("pos")[starts], codec)
    return _Segments(
        starts, lengths, padded, start_q, np.radians(log.channel("vel")[starts]), log.channel("temperature")[starts],
        log.channel("temperature")[starts], duty_from_load(log.channel("load")[starts]), np.full(len(starts), period),
        np.arange(len(starts)),
    )  # fmt: skip


def joint_angles(positions: np.ndarray, codec: So101Codec) -> np.ndarray:
    """MJCF joint angles [rad], [rows, joints], of LeRobot positions [rows, joints] recorded with `codec`'s calibration."""
    homing = np.array([codec.bus.calibration[j].homing_offset for j in codec.joints], dtype=float)
    raw_position = np.array([list(codec.raw_goal(dict(zip(codec.joints, row))).values()) for row in positions], dtype=float)
    return (raw_position + homing - ENCODER_ZERO) / STEPS_PER_RAD


def _subset(segments: _Segments, index: np.ndarray) -> _Segments:
    return _Segments(*(getattr(segments, f)[index] for f in _Segments.__dataclass_fields__))


def _run(
    segments: _Segments,
    model_dict: dict,
    effect_modules: list[str],
    config_fields: dict,
    calibration_dir: str,
    robot_id: str,
    on_divergence: str,
    names: list[str] | None = None,
    candidate_rows: np.ndarray | None = None,
    progress: bool = False,
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Simulate a batch of segments; returns raw register counts [E, L, S] per register and the diverged mask."""
    load_effect_modules(effect_modules)
    model = servo_model_from_dict(model_dict)
    if names is not None:
        ParameterVector.from_names(model, names).set_batch(candidate_rows)
    n_envs, length, _ = segments.goal_raw.shape
    config = TwinConfig(**{**config_fields, "model": None, "effect_modules": ""})
    twin = So101Twin(config, servo_model=model, n_envs=n_envs)
    _leave_loose_objects_alone(twin)
    bank = twin.servos
    bank.on_divergence = on_divergence
    bank.reseed(config.seed + segments.index)
    calibration = make_follower("replay", robot_id, Path(calibration_dir)).calibration
    for env in range(n_envs):
        for joint, registers in zip(JOINTS, bank.tables_of(env)):
            values = calibration[joint]
            registers.set_many({"Torque_Enable": 0, "Lock": 0, "Homing_Offset": values.homing_offset,
                                "Min_Position_Limit": values.range_min, "Max_Position_Limit": values.range_max,
                                "Phase": registers.get("Phase") & ~0x10, **lerobot_configuration(joint)})  # fmt: skip
        twin.set_joint_state(env, segments.start_q[env], segments.start_qd[env])
        bank.set_temperatures(env, segments.start_temperature[env], segments.start_winding[env])
        bank.restore_logged(env, {"duty": segments.start_duty[env]})
        for registers in bank.tables_of(env):
            registers.set("Torque_Enable", 1)
    names = ("Present_Position", "Present_Velocity", "Present_Load", "Present_Voltage", "Present_Temperature",
             "Present_Current", "Status")  # fmt: skip
    raw = {name: np.zeros((n_envs, length, bank.shape[1])) for name in names}
    period = float(segments.period_s[0])
    due = 0.0
    for j in tqdm(range(length), desc="replaying", unit="row", disable=not progress, mininterval=0.5):
        for name, value in bank.telemetry().items():
            raw[name][:, j] = value
        if j + 1 == length:
            break
        bank.write_goals(segments.goal_raw[:, j])
        due += period
        steps = max(0, round(due / twin.dt))
        twin.step(steps)
        due -= steps * twin.dt
    return raw, bank.diverged.copy()


def _leave_loose_objects_alone(twin: So101Twin) -> None:
    """Bodies on a free joint (not logged) float in place and collide with nothing."""
    import mujoco

    model = twin.model
    for joint in range(model.njnt):
        if model.jnt_type[joint] != mujoco.mjtJoint.mjJNT_FREE:
            continue
        body = model.jnt_bodyid[joint]
        model.body_gravcomp[body] = 1.0
        geoms = model.geom_bodyid == body
        model.geom_contype[geoms], model.geom_conaffinity[geoms] = 0, 0


_POSITION_TABLES: dict[str, dict[str, np.ndarray]] = {}


def _position_tables(codec: So101Codec) -> dict[str, np.ndarray]:
    """Per joint, the LeRobot position of every raw step (what `codec.normalize` returns), built once per
    calibration and normalisation: 4096 LeRobot calls per joint took a tenth of a model-gap run's replays."""
    key = repr([(j, codec.bus.calibration[j], codec.bus.motors[j]) for j in codec.joints])
    if key not in _POSITION_TABLES:
        _POSITION_TABLES[key] = {j: np.array([codec.normalize({j: r})[j] for r in range(STEPS_PER_REV)]) for j in codec.joints}
    return _POSITION_TABLES[key]


def _assemble(
    log: Any, segments: _Segments, raw: dict[str, np.ndarray], diverged: np.ndarray, tables: dict[str, np.ndarray]
) -> Prediction:
    n_rows, n = len(log), len(tables)
    channels = {name: np.full((n_rows, n), np.nan) for name in FREE_RUNNING_CHANNELS}
    restart = np.zeros(n_rows, dtype=bool)
    for e, (first, length) in enumerate(zip(segments.first_row, segments.length)):
        rows = slice(first, first + length)
        restart[first] = True
        if diverged[e]:
            continue
        position = raw["Present_Position"][e, :length].astype(int) % STEPS_PER_REV
        channels["pos"][rows] = np.stack([tables[j][position[:, k]] for k, j in enumerate(tables)], axis=1)
        channels["vel"][rows] = raw["Present_Velocity"][e, :length] * 360.0 / STEPS_PER_REV
        channels["load"][rows] = raw["Present_Load"][e, :length] * LOAD_LSB
        channels["current"][rows] = raw["Present_Current"][e, :length] * CURRENT_LSB_A
        channels["voltage"][rows] = raw["Present_Voltage"][e, :length] * VOLTAGE_LSB_V
        channels["temperature"][rows] = raw["Present_Temperature"][e, :length]
        channels["status"][rows] = raw["Status"][e, :length]
    return Prediction(log.frame["timestamp"].to_numpy(dtype=float), channels, restart=restart, diverged=diverged)
