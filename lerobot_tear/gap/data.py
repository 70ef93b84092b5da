"""The measured data a model-gap analysis reads, made ready for replay, with what it cannot support.

`read_sources` reads each DATA argument — a telemetry log (Parquet/CSV), a LeRobot dataset folder with its
telemetry log, or another tool's CSV through a column mapping — with its data-quality report
(`lerobot_tear.telemetry.quality`). `prepare` joins them into one `GapData`:

- a dataset folder's telemetry is the one a TeAR robot saved beside it (`<root>/telemetry/`), or `telemetry`;
- one `TelemetryLog` holding every source's episodes (renumbered), each episode on a uniform clock: where
  an episode has gaps, the missing ticks are filled by interpolation so the twin and the thermal network
  can step through them, and only the rows that were measured are ever scored (`GapData.scored`);
- positions in LeRobot's calibrated units of the twin's calibration: a log whose positions are relative to
  an unknown origin (e.g. the public SO-101 load sweep, Minko82/xlerobot-pro-data) is placed at a named
  reference pose the user gives, and joints the log never reports hold that pose;
- inputs the replay needs but the log lacks are filled for replay only and never scored: velocity from the
  position's time derivative, voltage from the supply, readings of a dropped motor from its neighbours in
  time;
- `usable[joint, channel]`: False where the quality report says a channel is absent or in the wrong units,
  with the reasons (they become the analysis's `not_testable`).

Only measured channels and the goals are read, plus the operating conditions (`Conditions`: servo variant,
supply voltage, ambient temperature): from the flags, else the logs' metadata, else estimated from the data
(the report says which).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from lerobot_tear.drivers.codec import So101Codec, make_follower
from lerobot_tear.drivers.twin import TWIN_ROBOT_ID
from lerobot_tear.paths import CALIBRATION
from lerobot_tear.servo.model import encoder_steps
from lerobot_tear.servo.variant import DEFAULT_VARIANT, load_variant
from lerobot_tear.sim.poses import POSES
from lerobot_tear.sim.poses import pose as named_pose
from lerobot_tear.so101 import JOINTS
from lerobot_tear.telemetry.dataset import TELEMETRY_DIR, dataset_episode_logs, read_dataset_telemetry
from lerobot_tear.telemetry.external import CheckedLog, read_checked_log
from lerobot_tear.telemetry.log import LogMetadata, TelemetryLog, TelemetryLogError, column_dtypes
from lerobot_tear.telemetry.quality import FindingKind, assess_quality

CHANNELS = ("pos", "vel", "load", "current", "voltage", "temperature")
"""The measured channels an analysis scores, by their log names."""
EFFECT_CHANNELS = {
    "position": "pos", "velocity": "vel", "load": "load", "current": "current", "voltage": "voltage",
    "temperature": "temperature", "status": "status",
}  # fmt: skip
"""`Effect.channels` name → log channel name."""
LSB = {"pos": 360.0 / 4096, "vel": 360.0 / 4096, "load": 0.001, "current": 0.0065, "voltage": 0.1, "temperature": 1.0}
"""One register count of each channel in the log's units (positions: degrees of a joint)."""
GAP_FACTOR = 1.5
"""A step between rows longer than this times the episode's nominal step is a gap (as the quality report)."""
HIGH_VOLTAGE_VARIANT = "sts3215_c018"
HIGH_VOLTAGE_THRESHOLD_V = 8.5
"""Above this measured supply, a log without a stated variant is taken to be the 12 V servo."""


class GapInputError(TelemetryLogError):
    """The data cannot be analysed as given; the message says what to give instead. A `TelemetryLogError`: the
    CLI reports it as bad input (one line, exit code 2) like any unreadable log."""


@dataclass(frozen=True)
class Source:
    """One DATA argument as read: its checked log and the name the report uses for it."""

    name: str
    checked: CheckedLog


@dataclass(frozen=True)
class Conditions:
    """The operating conditions of the data, each with where it comes from."""

    variant: str
    supply_v: float
    ambient_c: float
    origin: dict[str, str] = field(default_factory=dict)
    """variant / supply_v / ambient_c → "--flag", "log metadata", "estimated from ..." or "default"."""

    def estimated(self, name: str) -> bool:
        return self.origin.get(name, "").startswith("estimated")

    def to_dict(self) -> dict:
        return {"variant": self.variant, "supply_v": self.supply_v, "ambient_c": self.ambient_c, "origin": dict(self.origin)}


@dataclass(frozen=True)
class EpisodeInfo:
    index: int
    source: str
    original_index: int
    label: str


@dataclass
class GapData:
    """Every source's episodes in one log on uniform clocks, and what of it may be scored."""

    log: TelemetryLog
    """Replay input: calibrated positions, gaps filled; episode indices 0..n-1 (see `episodes`)."""
    scored: dict[str, np.ndarray]
    """Per channel, [rows, joints] bool: a measured reading of a usable channel (never a filled one)."""
    usable: dict[tuple[str, str], tuple[str, ...]]
    """(joint, channel) → why it cannot be used (absent, wrong units, a joint never reported); usable if absent."""
    episodes: tuple[EpisodeInfo, ...]
    conditions: Conditions
    sources: tuple[Source, ...]
    notes: tuple[str, ...] = ()
    """What preparing the data did to it (placed at a pose, filled a channel for replay, resampled gaps)."""

    @property
    def joints(self) -> tuple[str, ...]:
        return self.log.joints

    @property
    def time_s(self) -> np.ndarray:
        return self.log.frame["timestamp"].to_numpy(dtype=float)

    @property
    def episode_index(self) -> np.ndarray:
        return self.log.frame["episode_index"].to_numpy()

    @property
    def period_s(self) -> float:
        """The step between rows: their mean spacing within episodes (the twin's ticks of 1/30 s on a 5 ms physics
        step are stamped 35, 35, 30 ms apart; the median would say 35)."""
        steps = np.diff(self.time_s)[np.diff(self.episode_index) == 0]
        return float(np.mean(steps)) if steps.size else 1.0

    @property
    def measured_rows(self) -> np.ndarray:
        """Rows the data had (False: ticks filled in a gap)."""
        return np.any([m.any(axis=1) for m in self.scored.values()], axis=0)

    def channel(self, name: str) -> np.ndarray:
        return self.log.channel(name)

    def is_usable(self, joint: str, channel: str) -> bool:
        return not self.usable.get((joint, channel))

    def with_log(self, log: TelemetryLog) -> GapData:
        return replace(self, log=log)


def read_sources(
    paths: Sequence[Path | str],
    *,
    mapping: str | Path | None = None,
    arm: str | None = None,
    telemetry: Path | str | None = None,
) -> list[Source]:
    """Read every DATA argument with its quality report (see the module docstring)."""
    if not paths:
        raise GapInputError("give the data to analyse: one or more telemetry logs, a dataset folder or a CSV")
    sources = []
    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            if not (path / "meta" / "info.json").is_file():
                raise GapInputError(f"{path} is a folder but not a LeRobot dataset (no meta/info.json)")
            if telemetry is not None:
                checked = read_checked_log(telemetry)
                sources.append(Source(f"{path.name} ({Path(telemetry).name})", checked))
                continue
            if not dataset_episode_logs(path):
                raise GapInputError(
                    f"{path} is a LeRobot dataset without telemetry beside it ({path / TELEMETRY_DIR} holds no "
                    "episode_*.parquet): give the telemetry log recorded with it, --telemetry=LOG.parquet (a dataset "
                    "stores the actions and positions, not the servos' current, voltage and temperature)"
                )
            log = read_dataset_telemetry(path)
            sources.append(Source(path.name, CheckedLog(log, assess_quality(log, source=str(path)))))
            continue
        if not path.exists():
            raise FileNotFoundError(f"{path} does not exist")
        if path.suffix.lower() not in (".parquet", ".csv"):
            raise GapInputError(f"{path}: give a telemetry log (.parquet, .csv), a dataset folder or a CSV with --mapping")
        checked = read_checked_log(path, mapping if path.suffix.lower() == ".csv" else None, arm=arm)
        name = path.stem if checked.arm is None else f"{path.stem}[{checked.arm}]"
        sources.append(Source(name, checked))
    return sources


def prepare(
    sources: Sequence[Source],
    *,
    variant: str | None = None,
    supply_v: float | None = None,
    ambient_c: float | None = None,
    reference_pose: str | None = None,
    episodes: Sequence[int] | None = None,
    calibration_dir: Path = CALIBRATION,
) -> GapData:
    """Join `sources` into one `GapData` (see the module docstring)."""
    codec = So101Codec(make_follower("gap", TWIN_ROBOT_ID, calibration_dir).bus)
    notes: list[str] = []
    frames, infos, usable = [], [], {}
    scored_parts: dict[str, list[np.ndarray]] = {c: [] for c in CHANNELS}
    conditions = _conditions(sources, variant, supply_v, ambient_c)
    for source in sources:
        log, quality = source.checked.log, source.checked.quality
        if log.joints != JOINTS:
            raise GapInputError(f"{source.name}: the analysis needs the SO-101's six joints, got {log.joints}")
        absent_joints = [j for j in JOINTS if quality.findings_about(j, None, kinds={FindingKind.ABSENT_MOTOR})]
        relative = log.metadata.position_origin is not None
        if (relative or absent_joints) and reference_pose is None:
            why = (
                f"its positions are {log.metadata.position_origin}" if relative
                else f"it never reports {', '.join(absent_joints)}"
            )  # fmt: skip
            raise GapInputError(
                f"{source.name}: {why}; the free-running twin needs every joint's absolute angle, so give the pose the "
                f"arm held, e.g. --reference_pose=upright (known poses: {', '.join(POSES)})"
            )
        for joint in JOINTS:
            for channel in CHANNELS:
                reasons = list(quality.unusable_reasons(joint, channel))
                if joint in absent_joints:
                    reasons = [f"{joint}: no reading in any row of {source.name}"]
                if reasons:
                    usable.setdefault((joint, channel), ())
                    usable[(joint, channel)] = tuple(dict.fromkeys((*usable[(joint, channel)], *reasons)))
        chosen = _chosen_episodes(log, episodes, source.name)
        for original in chosen:
            frame = log.frame[log.frame["episode_index"] == original].reset_index(drop=True)
            frame, measured, note = _uniform_clock(frame)
            if note:
                notes.append(f"{source.name} episode {original}: {note}")
            nan_before = {c: frame[[f"{j}.{c}" for j in JOINTS]].isna().to_numpy() for c in CHANNELS}
            if relative or absent_joints:
                frame = _place(frame, codec, reference_pose, absent_joints, relative)
            frame = _fill_for_replay(frame, conditions, usable)
            index = len(infos)
            infos.append(EpisodeInfo(index, source.name, int(original), source.checked.episode_labels.get(int(original), "")))
            frame["episode_index"] = index
            frame["frame_index"] = np.arange(len(frame))
            frames.append(frame)
            for channel in CHANNELS:
                ok = measured[:, None] & ~nan_before[channel]
                ok &= np.array([not usable.get((j, channel)) for j in JOINTS])[None, :]
                scored_parts[channel].append(ok)
        if relative:
            notes.append(
                f"{source.name}: positions are relative ({log.metadata.position_origin}); placed at the "
                f"{reference_pose!r} pose of the twin's calibration"
            )
        if absent_joints:
            notes.append(f"{source.name}: {', '.join(absent_joints)} never reported; held at the {reference_pose!r} pose")
    if not frames:
        raise GapInputError("no episode left to analyse (check --episodes)")
    metadata = LogMetadata(conditions.ambient_c, conditions.variant, conditions.supply_v)
    frame = pd.concat(frames, ignore_index=True).astype(column_dtypes(JOINTS))
    log = TelemetryLog(frame=frame, metadata=metadata, joints=JOINTS)
    scored = {c: np.concatenate(parts) for c, parts in scored_parts.items()}
    if not any(m.any() for m in scored.values()):
        raise GapInputError(
            f"the data share no measured channel with the model ({', '.join(CHANNELS)} are all absent or unusable); "
            "map at least one of them (a column mapping's `channels`, docs/external-logs.md)"
        )
    filled = sorted({c for (j, c), r in usable.items() if r and c in ("vel", "voltage")})
    if "vel" in filled:
        notes.append("velocity is absent: the replay starts from speeds derived from the position (never scored)")
    if "voltage" in filled:
        notes.append(f"voltage is absent: the electrical replay assumes the supply's {conditions.supply_v:g} V (never scored)")
    return GapData(log, scored, {k: v for k, v in usable.items() if v}, tuple(infos), conditions, tuple(sources), tuple(notes))


def strip_metadata(log: TelemetryLog) -> TelemetryLog:
    """The log without its metadata: only the measured channels and goals remain (what the tests analyse)."""
    return replace(log, metadata=LogMetadata())


# --- conditions ------------------------------------------------------------------------------------------------------


def _conditions(sources: Sequence[Source], variant: str | None, supply_v: float | None, ambient_c: float | None) -> Conditions:
    origin: dict[str, str] = {}
    metadata = [s.checked.log.metadata for s in sources]

    def stated(name: str) -> float | str | None:
        values = {getattr(m, name) for m in metadata if getattr(m, name) is not None}
        if len(values) > 1:
            raise GapInputError(
                f"the logs disagree on {name} ({', '.join(map(str, sorted(values)))}); analyse them separately or "
                f"state it with --{name.replace('_temperature', '').replace('servo_', '')}"
            )
        return values.pop() if values else None

    if variant is not None:
        origin["variant"] = "--variant"
    elif (value := stated("servo_variant")) is not None:
        variant, origin["variant"] = str(value), "log metadata"
    voltage = np.concatenate([s.checked.log.channel("voltage").ravel() for s in sources])
    measured_v = float(np.nanmedian(voltage)) if np.isfinite(voltage).any() else None
    if variant is None:
        if measured_v is not None:
            variant = HIGH_VOLTAGE_VARIANT if measured_v > HIGH_VOLTAGE_THRESHOLD_V else DEFAULT_VARIANT
            origin["variant"] = f"estimated from the measured supply ({measured_v:.1f} V)"
        else:
            variant, origin["variant"] = DEFAULT_VARIANT, "default (the logs state no variant and no voltage)"
    load_variant(variant)
    if supply_v is not None:
        origin["supply_v"] = "--supply_v"
    elif (value := stated("supply_voltage_v")) is not None:
        supply_v, origin["supply_v"] = float(value), "log metadata"
    elif measured_v is not None:
        supply_v = float(np.nanmax(voltage))
        origin["supply_v"] = "estimated: the highest measured voltage (the least loaded supply)"
    else:
        supply_v = load_variant(variant).nominal_supply_v
        origin["supply_v"] = f"default: the {variant} variant's nominal supply"
    if ambient_c is not None:
        origin["ambient_c"] = "--ambient_c"
    elif (value := stated("ambient_temperature_c")) is not None:
        ambient_c, origin["ambient_c"] = float(value), "log metadata"
    else:
        ambient_c, origin["ambient_c"] = 25.0, "estimated: to be fitted to the temperature readings"
    return Conditions(variant, float(supply_v), float(ambient_c), origin)


# --- episodes ---------------------------------------------------------------------------------------------------------


def _chosen_episodes(log: TelemetryLog, episodes: Sequence[int] | None, name: str) -> list[int]:
    available = [int(e) for e in log.frame["episode_index"].unique()]
    if episodes is None:
        return available
    missing = [e for e in episodes if e not in available]
    if missing:
        raise GapInputError(f"{name} has no episode {missing}; its episodes are {available}")
    return [e for e in available if e in episodes]


def _uniform_clock(frame: pd.DataFrame) -> tuple[pd.DataFrame, np.ndarray, str]:
    """The episode on a uniform clock at its nominal step: duplicate times dropped, gaps filled by interpolation.
    Returns the frame, which of its rows were measured, and a note of what was done (empty: nothing)."""
    t = frame["timestamp"].to_numpy(dtype=float)
    keep = np.r_[True, np.diff(t) > 0]
    dropped = int((~keep).sum())
    frame, t = frame[keep].reset_index(drop=True), t[keep]
    if len(t) < 2:
        return frame, np.ones(len(frame), dtype=bool), ""
    step = float(np.median(np.diff(t)))
    gaps = np.diff(t) > GAP_FACTOR * step
    notes = [f"{dropped} rows with a repeated timestamp dropped"] if dropped else []
    if not gaps.any():
        return frame, np.ones(len(frame), dtype=bool), "; ".join(notes)
    grid = t[0] + step * np.arange(int(round((t[-1] - t[0]) / step)) + 1)
    nearest = np.clip(np.searchsorted(t, grid), 1, len(t) - 1)
    nearest = np.where(np.abs(t[nearest - 1] - grid) <= np.abs(t[nearest] - grid), nearest - 1, nearest)
    measured = np.abs(t[nearest] - grid) <= 0.5 * step
    measured &= ~np.r_[False, measured[1:] & (nearest[1:] == nearest[:-1])]  # one grid tick per measured row
    out = {"timestamp": grid}
    for column in frame.columns:
        if column in ("timestamp", "episode_index", "frame_index"):
            continue
        values = frame[column].to_numpy(dtype=float)
        if column.endswith(".status"):
            out[column] = np.where(measured, values[nearest], 0)
            continue
        finite = np.isfinite(values)
        filled = np.interp(grid, t[finite], values[finite]) if finite.sum() >= 2 else np.full(len(grid), np.nan)
        out[column] = np.where(measured, values[nearest], filled)
    notes.append(
        f"{int(gaps.sum())} gaps ({(~measured).sum() * step:.0f} s without rows) filled on a uniform {step:g} s clock "
        "by interpolation for the replay; only measured rows are scored"
    )
    result = pd.DataFrame(out)
    result.insert(1, "episode_index", frame["episode_index"].iloc[0])
    result.insert(2, "frame_index", np.arange(len(grid)))
    return result[list(frame.columns)], measured, "; ".join(notes)


def _place(frame: pd.DataFrame, codec: So101Codec, pose_name: str, absent: list[str], relative: bool) -> pd.DataFrame:
    """Positions made absolute at a named pose (relative logs), absent joints held there."""
    frame = frame.copy()
    angles = named_pose(pose_name)
    for k, joint in enumerate(JOINTS):
        home = float(round(encoder_steps(float(angles[k]))) - codec.bus.calibration[joint].homing_offset)
        if joint in absent:
            value = codec.normalize({joint: int(home)})[joint]
            for channel in ("goal_pos", "pos"):
                frame[f"{joint}.{channel}"] = value
            frame[f"{joint}.vel"] = 0.0
            frame[f"{joint}.load"] = 0.0
            frame[f"{joint}.current"] = 0.0
            continue
        if relative:
            for channel in ("goal_pos", "pos"):
                steps = home + frame[f"{joint}.{channel}"].to_numpy(dtype=float) * 4095.0 / 360.0
                frame[f"{joint}.{channel}"] = [
                    codec.normalize({joint: int(round(s))})[joint] if np.isfinite(s) else np.nan for s in steps
                ]
    present = [j for j in JOINTS if j not in absent]
    temperature = frame[[f"{j}.temperature" for j in present]].mean(axis=1)
    for joint in absent:
        frame[f"{joint}.temperature"] = temperature
    return frame


def _fill_for_replay(frame: pd.DataFrame, conditions: Conditions, usable: dict) -> pd.DataFrame:
    """Inputs the replay needs and the log lacks, filled (they are never scored): a dropped reading from its
    neighbours in time, an absent velocity from the position's derivative, an absent voltage from the supply."""
    frame = frame.copy()
    t = frame["timestamp"].to_numpy(dtype=float)
    for joint in JOINTS:
        for channel in ("goal_pos", "pos", "vel", "load", "current", "voltage", "temperature"):
            column = f"{joint}.{channel}"
            values = frame[column].to_numpy(dtype=float)
            finite = np.isfinite(values)
            if finite.all():
                continue
            if channel == "vel" and finite.sum() == 0:
                position = frame[f"{joint}.pos"].interpolate(limit_direction="both").to_numpy(dtype=float)
                frame[column] = np.gradient(position, t) if len(t) > 1 else 0.0
            elif channel == "voltage" and finite.sum() == 0:
                frame[column] = conditions.supply_v
            elif finite.any():
                frame[column] = np.interp(t, t[finite], values[finite])
            else:
                frame[column] = 0.0
    return frame
