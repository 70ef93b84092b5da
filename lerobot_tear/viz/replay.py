"""Finished data into Rerun: a telemetry log, or a LeRobot dataset with its telemetry log, as one recording
per episode (the same entities and blueprint as the live view), sent as whole columns.

A telemetry log (docs/telemetry-log.md) gives the telemetry and the goal sent each tick; the control loop's
log also has, per joint, the command source's goal (`<joint>.base_goal_pos`), the TeAR gate (`<joint>.gate`)
and the fault code (`<joint>.fault`, as `ControlTick.fault`), shown when present; the log's extra channels
(e.g. the actuator-health forecast's, `lerobot_tear.health.live.LOGGED_CHANNELS`) are drawn as the live view
draws the tick's extras: the forecast path and limit line per joint, the rest in the Extras tab. A dataset adds its camera
frames and its `action` as the base goal (LeRobot records the action before the robot rectifies it). Rows are matched by `episode_index` and `frame_index`.
"""

from __future__ import annotations

import csv
import json
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
from tqdm import tqdm

from lerobot_tear.tear.rectifier import FAULT_REASONS
from lerobot_tear.telemetry.dataset import read_dataset_telemetry
from lerobot_tear.telemetry.log import TelemetryLog, TelemetryLogError, column_dtypes, read_telemetry_log
from lerobot_tear.telemetry.record import CHANNELS
from lerobot_tear.viz.arm import ArmModel
from lerobot_tear.viz.entities import EpisodeRecording, TickColumns, encode_jpeg
from lerobot_tear.viz.output import RerunOutput

CONTROL_CHANNELS: Final[dict[str, str]] = {"base_goal_pos": "base_goal", "gate": "gate", "fault": "fault"}
"""Per-joint columns (`<joint>.<channel>`) the control loop adds to a telemetry log → `TickColumns` field."""


class ReplayInputError(ValueError):
    """What was given to replay cannot be replayed; the message says what to give instead."""


@dataclass(frozen=True)
class LoggedSession:
    """A telemetry log with the control loop's columns it has (`CONTROL_CHANNELS` → [rows, joints])."""

    log: TelemetryLog
    control: dict[str, np.ndarray]

    def episode_columns(self, episode_index: int) -> TickColumns:
        rows = (self.log.frame["episode_index"] == episode_index).to_numpy()
        frame = self.log.frame[rows]
        return TickColumns(
            joints=self.log.joints,
            frame_index=frame["frame_index"].to_numpy(np.int64),
            timestamp=frame["timestamp"].to_numpy(np.float64),
            telemetry={suffix: _channel(frame, self.log.joints, suffix) for suffix in CHANNELS},
            status=_channel(frame, self.log.joints, "status").astype(np.uint8),
            sent_goal=_channel(frame, self.log.joints, "goal_pos"),
            extras={name: _channel(frame, self.log.joints, name) for name in self.log.extra_channels},
            **{CONTROL_CHANNELS[name]: values[rows] for name, values in self.control.items()},
        )

    @property
    def episodes(self) -> list[int]:
        return [int(e) for e in self.log.frame["episode_index"].unique()]


def read_logged_session(path: Path) -> LoggedSession:
    """Read and validate a telemetry log, with the control loop's columns where the file has them."""
    names = _column_names(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # columns the format does not define: reported below, minus ours
        log = read_telemetry_log(path)
    control_columns = {
        channel: [f"{joint}.{channel}" for joint in log.joints]
        for channel in CONTROL_CHANNELS
        if all(f"{joint}.{channel}" in names for joint in log.joints)
    }
    ours = {column for columns in control_columns.values() for column in columns}
    known = column_dtypes(log.joints, log.extra_channels)
    ignored = [name for name in names if name not in known and name not in ours]
    if ignored:
        warnings.warn(
            f"{path}: ignoring columns the telemetry log format does not define: {ignored}", stacklevel=2
        )
    # The control loop's columns are not (yet) part of the format read_telemetry_log validates: read them here.
    raw = _read_columns(path, sorted(ours)) if ours else pd.DataFrame()
    control = {}
    for channel, columns in control_columns.items():
        values = raw[columns].apply(pd.to_numeric, errors="coerce").to_numpy(np.float64)
        if channel == "fault":
            codes = np.arange(len(FAULT_REASONS) + 1)
            if not np.isin(values, codes).all():
                raise TelemetryLogError(
                    f"{path}: the fault columns must hold codes {codes.tolist()} (0 = usable telemetry, else 1 + "
                    f"the index of the reason in {list(FAULT_REASONS)}) in every row"
                )
            values = values.astype(np.uint8)
        control[channel] = values
    return LoggedSession(log, _shown(control, log))


def _shown(control: dict[str, np.ndarray], log: TelemetryLog) -> dict[str, np.ndarray]:
    """The control columns worth a view: a log that says nothing rectified its commands (`rectifier` "none",
    e.g. sim-record's) has base goal = goal sent and gate 0 by construction; its faults show if any is set."""
    if log.metadata.rectifier != "none":
        return control
    return {name: values for name, values in control.items() if name == "fault" and values.any()}


def read_dataset_session(root: Path) -> LoggedSession:
    """The telemetry a TeAR robot saved beside the LeRobot dataset at `root` (`lerobot_tear.telemetry.dataset`:
    one log per episode, keyed like the dataset), with the control loop's columns."""
    try:
        log = read_dataset_telemetry(root)
    except FileNotFoundError as error:
        raise ReplayInputError(
            f"{root} is a dataset without telemetry beside it ({error}): give its telemetry log too, "
            "--telemetry=PATH.parquet"
        ) from None
    return LoggedSession(log, _shown({channel: log.channel(channel) for channel in CONTROL_CHANNELS}, log))


def replay_log(
    session: LoggedSession,
    output: RerunOutput,
    *,
    name: str,
    arm: ArmModel | None,
    episodes: Sequence[int] | None = None,
    progress: bool = True,
) -> list[str]:
    """Send each episode of a telemetry log as one recording `<name>/episode_<index>`; their ids."""
    chosen = _chosen(session.episodes, episodes, "the telemetry log")
    return _send(
        output,
        name,
        session.log.joints,
        arm,
        ((e, session.episode_columns(e)) for e in chosen),
        len(chosen),
        progress,
    )


def replay_dataset(
    dataset,
    session: LoggedSession,
    output: RerunOutput,
    *,
    name: str,
    arm: ArmModel | None,
    episodes: Sequence[int] | None = None,
    images: bool = True,
    progress: bool = True,
    warn: Callable[[str], None] = print,
) -> list[str]:
    """Send each episode of a LeRobot dataset (`open_dataset`), joined with its telemetry log, as one recording."""
    available = sorted(int(e) for e in dataset.meta.episodes["episode_index"])
    chosen = _chosen(available, episodes, f"dataset {dataset.root}")
    action_index = _action_index(dataset, session.log.joints)
    frames = dataset.hf_dataset.with_format("numpy")
    episode_of_row = np.asarray(frames["episode_index"])

    def episodes_columns() -> Iterator[tuple[int, TickColumns]]:
        for episode in chosen:
            rows = np.flatnonzero(episode_of_row == episode)
            columns = _dataset_episode(frames, rows, episode, session, action_index, warn)
            if images:
                columns.images = _camera_frames(dataset, rows)
            yield episode, columns

    return _send(output, name, session.log.joints, arm, episodes_columns(), len(chosen), progress)


# --- helpers ------------------------------------------------------------------------------------------------


def _send(
    output: RerunOutput,
    name: str,
    joints: tuple[str, ...],
    arm: ArmModel | None,
    episodes: Iterator[tuple[int, TickColumns]],
    total: int,
    progress: bool,
) -> list[str]:
    sent = []
    for episode, columns in tqdm(
        episodes, total=total, desc="replaying", unit="episode", disable=not progress
    ):
        opened = output.open(f"{name}/episode_{episode:06d}")
        try:
            for stream in (opened.live, opened.file):
                if stream is not None:
                    EpisodeRecording(stream, joints, arm).send(columns)
        finally:
            output.finish(opened)
        sent.append(opened.recording_id)
    return sent


def _chosen(available: list[int], wanted: Sequence[int] | None, source: str) -> list[int]:
    if wanted is None:
        return available
    missing = sorted(set(wanted) - set(available))
    if missing:
        raise ReplayInputError(f"{source} has no episodes {missing}; it has {available}")
    return list(wanted)


def _dataset_episode(
    frames,
    rows: np.ndarray,
    episode: int,
    session: LoggedSession,
    action_index: list[int],
    warn: Callable[[str], None],
) -> TickColumns:
    """One dataset episode's frames joined with the log's rows of the same frame indices."""
    frame_index = np.asarray(frames["frame_index"][rows], dtype=np.int64)
    dataset_time = np.asarray(frames["timestamp"][rows], dtype=np.float64)
    base = np.asarray(frames["action"][rows], dtype=np.float64)[:, action_index]
    n, n_joints = len(rows), len(session.log.joints)
    if episode not in session.episodes:
        warn(f"episode {episode}: the telemetry log has no rows for it; it is shown without telemetry")
        nothing = np.full((n, n_joints), np.nan)
        return TickColumns(
            joints=session.log.joints,
            frame_index=frame_index,
            timestamp=dataset_time,
            telemetry=dict.fromkeys(CHANNELS, nothing),
            status=np.zeros((n, n_joints), np.uint8),
            base_goal=base,
        )
    logged = session.episode_columns(episode)
    row_of_frame = {int(f): i for i, f in enumerate(logged.frame_index)}
    matched = np.array([row_of_frame.get(int(f), -1) for f in frame_index])
    have = matched >= 0
    if not have.all():
        missing = frame_index[~have]
        warn(
            f"episode {episode}: {missing.size} of {n} frames have no row in the telemetry log (frames "
            f"{missing[0]}-{missing[-1]}); they are shown without telemetry"
        )

    def take(values: np.ndarray | None, fill: float = np.nan) -> np.ndarray | None:
        """The log's values at the dataset's frames; `fill` where a frame has no row."""
        if values is None:
            return None
        out = np.full((n, n_joints), fill, dtype=values.dtype if np.isfinite(fill) else np.float64)
        out[have] = values[matched[have]]
        return out

    # The log's clock; frames without a row get the dataset's time moved onto that clock.
    timestamp = dataset_time + (
        np.median(logged.timestamp[matched[have]] - dataset_time[have]) if have.any() else 0.0
    )
    timestamp[have] = logged.timestamp[matched[have]]
    return TickColumns(
        joints=session.log.joints,
        frame_index=frame_index,
        timestamp=timestamp,
        telemetry={suffix: take(values) for suffix, values in logged.telemetry.items()},
        status=take(logged.status, 0),
        sent_goal=take(logged.sent_goal),
        base_goal=base,  # LeRobot records the action the robot was given, before it rectifies it
        gate=take(logged.gate),
        fault=take(logged.fault, 0),
    )


def _camera_frames(dataset, rows: np.ndarray) -> dict[str, list[bytes | None]]:
    keys = dataset.meta.camera_keys
    frames: dict[str, list[bytes | None]] = {key.removeprefix("observation.images."): [] for key in keys}
    for row in rows:
        item = dataset[int(row)]
        for key in keys:
            image = item[key].numpy()  # C×H×W float in [0, 1]
            frames[key.removeprefix("observation.images.")].append(
                encode_jpeg(np.round(np.moveaxis(image, 0, -1) * 255).astype(np.uint8))
            )
    return frames


def _action_index(dataset, joints: tuple[str, ...]) -> list[int]:
    """Where each joint's `<joint>.pos` sits in the dataset's `action`."""
    feature = dataset.meta.features.get("action")
    names = list(feature.get("names") or []) if feature else []
    wanted = [f"{joint}.pos" for joint in joints]
    missing = [name for name in wanted if name not in names]
    if missing:
        raise ReplayInputError(
            f"dataset {dataset.root}: its 'action' feature has names {names}, not the arm's {missing}; record it with "
            "an SO-101 robot (so101_follower, so101_tear_follower, so101_tear_sim)"
        )
    return [names.index(name) for name in wanted]


def open_dataset(root: Path):
    """A LeRobot dataset from its local root folder, never downloading anything."""
    info = root / "meta" / "info.json"
    if not info.is_file():
        raise ReplayInputError(f"{root} is not a LeRobot dataset: it has no meta/info.json")
    try:
        json.loads(info.read_text())
    except json.JSONDecodeError as error:
        raise ReplayInputError(f"{info} is not valid JSON ({error})") from error
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    # root is given, so LeRobot reads the local copy; download_videos=False keeps it from fetching any.
    return LeRobotDataset(f"local/{root.name}", root=root, download_videos=False)


def _channel(frame: pd.DataFrame, joints: tuple[str, ...], suffix: str) -> np.ndarray:
    return frame[[f"{joint}.{suffix}" for joint in joints]].to_numpy()


def _column_names(path: Path) -> list[str]:
    """The file's column names, or [] if it cannot be read (read_telemetry_log then says why)."""
    try:
        if path.suffix.lower() == ".parquet":
            return list(pq.read_schema(path).names)
        with path.open(encoding="utf-8") as file:
            for _ in range(_comment_lines(path)):
                file.readline()
            return next(csv.reader([file.readline()]), [])
    except (OSError, UnicodeDecodeError, ValueError):
        return []


def _read_columns(path: Path, columns: list[str]) -> pd.DataFrame:
    if path.suffix.lower() == ".parquet":
        return pq.read_table(path, columns=columns).to_pandas()
    return pd.read_csv(path, skiprows=_comment_lines(path), usecols=columns, float_precision="round_trip")


def _comment_lines(path: Path) -> int:
    """How many `#` lines a CSV log starts with (its metadata)."""
    count = 0
    with path.open(encoding="utf-8") as file:
        for line in file:
            if not line.startswith("#"):
                break
            count += 1
    return count
