"""The Rerun recording of a model-gap run: what the arm measured beside what the starting and the final model
predict, on the untouched test blocks, per joint and channel.

Entities reuse the session recordings' names (`lerobot_tear.viz.entities`): the measurements go where a
recorded session puts them, the predictions beside them under `/gap`, so a view per joint shows the three
series together:

    /telemetry/<channel>/<joint>        measured (the data as first read)
    /gap/<channel>/<joint>/before       the starting model (free-running; temperature teacher-forced)
    /gap/<channel>/<joint>/after        the final model, with the accepted effects

One recording (application id `lerobot_tear`, recording id `gap`) on the `timestamp` timeline (the log's own
seconds); the test blocks are separate stretches of it. Its blueprint has a
tab per channel with one view per joint.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Final

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from lerobot_tear.gap.analysis import GapResult
from lerobot_tear.gap.report import UNITS, test_channels
from lerobot_tear.viz.entities import (
    APPLICATION_ID,
    CHANNEL_TITLES,
    ROLE_COLORS,
    TIMESTAMP,
    per_joint_views,
    telemetry_path,
)

GAP: Final = "/gap"
MODELS: Final = ("before", "after")
MODEL_COLORS: Final = {"before": ROLE_COLORS["base"], "after": ROLE_COLORS["sent"]}
"""The starting model grey, the final one orange, the measurement blue (the session views' roles)."""
RECORDING_ID: Final = "gap"


def model_path(channel: str, joint: str, model: str) -> str:
    """Where a model's prediction of one joint's channel goes (`model`: "before" or "after")."""
    if model not in MODELS:
        raise KeyError(f"unknown model {model!r}; choose one of {MODELS}")
    return f"{GAP}/{channel}/{joint}/{model}"


def comparison_blueprint(channels: Sequence[str], joints: Sequence[str]) -> rrb.Blueprint:
    """A tab per channel, a view per joint with its measurement and both predictions."""
    tabs = [
        rrb.Grid(
            *per_joint_views(f"{GAP}/{channel}", channel, joints, lambda joint, c=channel: f"{joint} [{UNITS[c]}]"),
            name=CHANNEL_TITLES[channel],
        )
        for channel in channels
    ]
    return rrb.Blueprint(rrb.Tabs(*tabs), collapse_panels=True)


def write_recording(result: GapResult, path: Path) -> Path:
    """Write `result`'s test-block comparison to the `.rrd` at `path` (see the module docstring)."""
    rows, channels = test_channels(result)
    joints = result.data.joints
    shown = [c for c, (measured, _, _) in channels.items() if np.isfinite(measured).any()]
    recording = rr.RecordingStream(APPLICATION_ID, recording_id=RECORDING_ID)
    recording.save(path)
    recording.send_blueprint(comparison_blueprint(shown, joints), make_active=True, make_default=True)
    time = result.test_predictions["before_data"].time_s[rows]
    for channel in shown:
        series = dict(zip(("measured", *MODELS), channels[channel]))
        for j, joint in enumerate(joints):
            for role, values in series.items():
                known = np.isfinite(values[:, j])
                if not known.any():
                    continue
                entity = telemetry_path(channel, joint) if role == "measured" else model_path(channel, joint, role)
                color = ROLE_COLORS["measured"] if role == "measured" else MODEL_COLORS[role]
                recording.log(entity, rr.SeriesLines(names=role, colors=color), static=True)
                recording.send_columns(
                    entity,
                    indexes=[rr.TimeColumn(TIMESTAMP, duration=time[known])],
                    columns=rr.Scalars.columns(scalars=values[known, j]),
                )
    recording.flush()
    recording.disconnect()
    return path
