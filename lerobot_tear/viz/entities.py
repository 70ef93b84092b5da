"""What a session looks like in Rerun: the entity paths, the blueprint built from them, and the logging.

One place owns the names. Every episode is one Rerun recording (application id `lerobot_tear`, as
LeRobot's own dataset viewer shows one episode per recording), with two timelines taken from the data:
`frame_index` (LeRobot's, a sequence) and `timestamp` (the telemetry's own clock: a duration in seconds, or
wall-clock time when the source stamps Unix time). Entities, one per joint so each can be plotted alone:

    /telemetry/<channel>/<joint>    pos, vel, load, current, voltage, temperature (`TelemetryRecord` units)
    /command/<joint>/base           the command source's goal (scenario, teleoperator, policy)
    /command/<joint>/sent           the goal written to the servos (after TeAR and clamping)
    /gate/<joint>                   the TeAR gate g in [0, 1]
    /faults/<joint>                 on ticks whose telemetry was unusable: 1 + the index of the reason
                                    (`FAULT_REASONS`); the command passed through unchanged
    /events                         text: fault onsets and recoveries, Status register changes, notes
    /arm/<body>, /arm/<body>/<geom> the MJCF drawn in 3D (`lerobot_tear.viz.arm`)
    /cameras/<name>                 camera frames (JPEG)
    /extras/<name>/<joint>          further per-joint channel groups of a `ControlTick`
    /health/<joint>/forecast        the actuator-health forecast (issue #10): the case temperature predicted
                                    5 minutes on, at each tick [°C] (from the tick's `forecast_c` extra)
    /health/<joint>/limit           the limit it is forecast against [°C] (`limit_c`), drawn as a line

Data goes in columns (`send_columns`) — whole episodes for finished data, short stretches of ticks live —
which costs a fraction of one `log` call per value. Only Rerun API that works across LeRobot 0.6.1's pin
(0.24 <= rerun-sdk < 0.34) is used.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Final

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from PIL import Image

from lerobot_tear.servo.control_table import StatusBit
from lerobot_tear.tear.rectifier import FAULT_REASONS
from lerobot_tear.telemetry.record import CHANNELS, UNITS

if TYPE_CHECKING:
    from lerobot_tear.control.tick import ControlTick
    from lerobot_tear.viz.arm import ArmModel, Geom

APPLICATION_ID: Final = "lerobot_tear"
FRAME_INDEX: Final = "frame_index"
TIMESTAMP: Final = "timestamp"
UNIX_TIME_AFTER_S: Final = 1e9
"""Timestamps above this (2001-09-09 in Unix time) are wall-clock time; below, seconds since the source
started (the twin's simulation time, the Feetech driver's monotonic clock)."""

TELEMETRY: Final = "/telemetry"
COMMAND: Final = "/command"
GATE: Final = "/gate"
FAULTS: Final = "/faults"
EVENTS: Final = "/events"
ARM: Final = "/arm"
CAMERAS: Final = "/cameras"
EXTRAS: Final = "/extras"
HEALTH: Final = "/health"

COMMAND_KINDS: Final = ("base", "sent")
PLOTTED_CHANNELS: Final = ("temperature", "current", "voltage", "load", "vel")
"""Telemetry channels with a view of their own (all joints); positions are plotted beside the commands."""
CHANNEL_TITLES: Final = {
    "temperature": "Temperature",
    "current": "Current",
    "voltage": "Voltage",
    "load": "Load",
    "vel": "Velocity",
    "pos": "Position",
}
STATUS_BITS: Final[dict[str, int]] = {
    name.lower(): bit for name, bit in vars(StatusBit).items() if name.isupper()
}

JOINT_COLORS: Final = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
)
"""One colour per joint, in joint order, the same in every view (matplotlib's tab10)."""
ROLE_COLORS: Final = {"base": (150, 150, 150), "sent": (255, 127, 14), "measured": (31, 119, 180)}
JPEG_QUALITY: Final = 90
FAULT_LEGEND: Final = ", ".join(f"{code + 1} {reason}" for code, reason in enumerate(FAULT_REASONS))


# --- Entity paths ---------------------------------------------------------------------------------------


def telemetry_path(channel: str, joint: str) -> str:
    """A telemetry channel of one joint; `channel` is a `CHANNELS` suffix (`temperature`, `pos`, ...)."""
    if channel not in CHANNELS:
        raise KeyError(f"unknown telemetry channel {channel!r}; choose one of {list(CHANNELS)}")
    return f"{TELEMETRY}/{channel}/{joint}"


def command_path(joint: str, kind: str) -> str:
    """The `base` (command source) or `sent` (to the servos) goal of one joint."""
    if kind not in COMMAND_KINDS:
        raise KeyError(f"unknown command kind {kind!r}; choose one of {COMMAND_KINDS}")
    return f"{COMMAND}/{joint}/{kind}"


def gate_path(joint: str) -> str:
    return f"{GATE}/{joint}"


def fault_path(joint: str) -> str:
    return f"{FAULTS}/{joint}"


def camera_path(name: str) -> str:
    return f"{CAMERAS}/{name}"


def extra_path(name: str, joint: str) -> str:
    return f"{EXTRAS}/{name}/{joint}"


def body_path(body: str) -> str:
    """A rigid body of the MJCF; its transform is the body's pose in the world (the table top's frame)."""
    return f"{ARM}/{body}"


def geom_path(body: str, geom: str) -> str:
    """A geom, in its body's frame."""
    return f"{body_path(body)}/{geom}"


def forecast_path(joint: str) -> str:
    """Where the actuator-health forecast (issue #10) logs a joint's predicted temperature path [°C]."""
    return f"{HEALTH}/{joint}/forecast"


def limit_path(joint: str) -> str:
    """Where the forecast logs the temperature limit it predicts against [°C] (drawn as a line)."""
    return f"{HEALTH}/{joint}/limit"


HEALTH_EXTRAS: Final[dict[str, tuple[Callable[[str], str], str]]] = {
    "forecast_c": (forecast_path, "forecast, 5 min on"),
    "limit_c": (limit_path, "limit"),
}
"""Tick extras the actuator-health forecast (`lerobot_tear.health.live.ForecastHook`) adds that go to the
per-joint actuator-health views, not to the Extras tab: extra name -> (entity path, series name)."""
HEALTH_COLORS: Final = {"forecast_c": (214, 39, 40), "limit_c": (0, 0, 0)}


# --- Blueprint ------------------------------------------------------------------------------------------


def blueprint(
    joints: Sequence[str],
    *,
    cameras: Sequence[str] = (),
    arm: bool = True,
    rectifier: bool = True,
    extras: Sequence[str] = (),
) -> rrb.Blueprint:
    """The layout: arm, cameras and events on the left; tabs of plots on the right.

    Tabs: Telemetry (one view per channel, all joints), Commands (one view per joint: base, sent and
    measured position), Rectifier (gate and faults, when there is one), Actuator health (one view per
    joint: temperature, and the forecast and limit of issue #10 once they are logged), and any extras.
    """
    telemetry = rrb.Grid(
        *(
            rrb.TimeSeriesView(
                origin=f"{TELEMETRY}/{channel}", name=f"{CHANNEL_TITLES[channel]} [{UNITS[channel]}]"
            )
            for channel in PLOTTED_CHANNELS
        ),
        name="Telemetry",
    )
    commands = per_joint_views(COMMAND, "pos", joints, lambda joint: f"{joint} [{position_unit(joint)}]")
    tabs: list[rrb.Container] = [telemetry, rrb.Grid(*commands, name="Commands")]
    if rectifier:
        tabs.append(
            rrb.Vertical(
                rrb.TimeSeriesView(origin=GATE, name="TeAR gate", axis_y=rrb.ScalarAxis(range=(0.0, 1.0))),
                rrb.TimeSeriesView(
                    origin=FAULTS, name=f"Telemetry faults, command passed through: {FAULT_LEGEND}"
                ),
                name="Rectifier",
            )
        )
    temperature = f"temperature [{UNITS['temperature']}]"
    health = per_joint_views(HEALTH, "temperature", joints, lambda joint: f"{joint} {temperature}")
    tabs.append(rrb.Grid(*health, name="Actuator health"))
    if extras:
        tabs.append(
            rrb.Grid(
                *(rrb.TimeSeriesView(origin=f"{EXTRAS}/{name}", name=name) for name in extras), name="Extras"
            )
        )
    left: list[rrb.View] = []
    if arm:
        left.append(rrb.Spatial3DView(origin=ARM, name="Arm"))
    left += [rrb.Spatial2DView(origin=camera_path(name), name=name) for name in cameras]
    left.append(rrb.TextLogView(origin=EVENTS, name="Events"))
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*left), rrb.Tabs(*tabs), column_shares=[2, 3]),
        collapse_panels=True,
    )


def per_joint_views(
    root: str, channel: str, joints: Sequence[str], name: Callable[[str], str]
) -> list[rrb.TimeSeriesView]:
    """One view per joint of everything under `<root>/<joint>`, with that joint's telemetry `channel`."""
    return [
        rrb.TimeSeriesView(
            origin=f"{root}/{joint}",
            contents=["$origin/**", telemetry_path(channel, joint)],
            name=name(joint),
        )
        for joint in joints
    ]


def position_unit(joint: str) -> str:
    return "0-100" if joint == "gripper" else "deg"


# --- Columns of ticks -----------------------------------------------------------------------------------


@dataclass
class TickColumns:
    """Consecutive ticks of one episode, channel by channel: what `EpisodeRecording.send` logs.

    Per-joint arrays are `[n_ticks, n_joints]` in `joints` order; NaN marks a value that is not known
    (a failed telemetry read), which is then not logged.
    """

    joints: tuple[str, ...]
    frame_index: np.ndarray
    """[n] int64, LeRobot's frame index within the episode."""
    timestamp: np.ndarray
    """[n] float64 seconds on the telemetry source's clock."""
    telemetry: Mapping[str, np.ndarray]
    """`CHANNELS` suffix → [n, J] float."""
    status: np.ndarray
    """[n, J] Status register bytes."""
    sent_goal: np.ndarray | None = None
    base_goal: np.ndarray | None = None
    gate: np.ndarray | None = None
    fault: np.ndarray | None = None
    """[n, J] uint8: 0 = usable telemetry, else 1 + the index of the reason in `FAULT_REASONS`."""
    joint_angles_rad: np.ndarray | None = None
    """[n, J] exact MJCF joint angles (the twin); NaN rows are drawn from the measured positions."""
    images: Mapping[str, Sequence[bytes | None]] = field(default_factory=dict)
    """Camera name → one JPEG per tick (None: no frame on that tick)."""
    extras: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.frame_index)

    @classmethod
    def from_ticks(cls, ticks: Sequence[ControlTick], jpegs: Sequence[Mapping[str, bytes]]) -> TickColumns:
        """Stack control ticks; `jpegs[i]` holds tick i's camera frames, encoded with `encode_jpeg`."""
        joints = ticks[0].record.joints
        records = [tick.record for tick in ticks]
        n_joints = len(joints)
        unknown = np.full(n_joints, np.nan)
        return cls(
            joints=joints,
            frame_index=np.array([tick.frame_index for tick in ticks], dtype=np.int64),
            timestamp=np.array([tick.timestamp for tick in ticks], dtype=np.float64),
            telemetry={
                suffix: np.array([getattr(record, name) for record in records], dtype=np.float64)
                for suffix, name in CHANNELS.items()
            },
            status=np.array([record.status for record in records], dtype=np.uint8),
            sent_goal=np.array([tick.sent_goal for tick in ticks], dtype=np.float64),
            base_goal=np.array([tick.base_goal for tick in ticks], dtype=np.float64),
            gate=np.array([tick.gate for tick in ticks], dtype=np.float64),
            fault=np.array([tick.fault for tick in ticks], dtype=np.uint8),
            joint_angles_rad=np.array(
                [unknown if tick.joint_angles_rad is None else tick.joint_angles_rad for tick in ticks],
                dtype=np.float64,
            ),
            images={
                name: [frames.get(name) for frames in jpegs]
                for name in dict.fromkeys(name for frames in jpegs for name in frames)
            },
            extras={
                name: np.array([tick.extras.get(name, unknown) for tick in ticks], dtype=np.float64)
                for name in dict.fromkeys(name for tick in ticks for name in tick.extras)
            },
        )


def encode_jpeg(image: np.ndarray) -> bytes:
    """An H×W×3 (or H×W) uint8 camera frame as JPEG: ~10x smaller in the .rrd and on the wire than raw."""
    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buffer, format="JPEG", quality=JPEG_QUALITY)
    return buffer.getvalue()


# --- Logging --------------------------------------------------------------------------------------------


class EpisodeRecording:
    """Logs one episode to one `RecordingStream`: styles, geometry and the default blueprint with the first
    columns, then every `TickColumns` as it comes (in tick order)."""

    def __init__(self, recording: rr.RecordingStream, joints: Sequence[str], arm: ArmModel | None) -> None:
        self.recording = recording
        self.joints = tuple(joints)
        self.arm = arm
        self._started = False
        self._unix_time = False
        self._rectifier = False
        self._cameras: list[str] = []
        self._extras: list[str] = []
        self._layout_sent = False
        self._fault = np.zeros(len(self.joints), dtype=np.uint8)
        self._status = np.zeros(len(self.joints), dtype=np.uint8)
        self._last_time: tuple[int, float] | None = None

    def send(self, columns: TickColumns) -> None:
        if not len(columns):
            return
        if columns.joints != self.joints:
            raise ValueError(f"columns are for joints {columns.joints}, this recording logs {self.joints}")
        if not self._started:
            self._start(columns)
        self._follow_layout(columns)
        indexes = self._indexes(columns.frame_index, columns.timestamp)
        for suffix in CHANNELS:
            self._send_per_joint(
                indexes, columns, columns.telemetry[suffix], lambda j, s=suffix: telemetry_path(s, j)
            )
        for kind, values in (("base", columns.base_goal), ("sent", columns.sent_goal)):
            if values is not None:
                self._send_per_joint(indexes, columns, values, lambda j, k=kind: command_path(j, k))
        if columns.gate is not None:
            self._send_per_joint(indexes, columns, columns.gate, gate_path)
        if columns.fault is not None:
            faults = np.where(columns.fault > 0, columns.fault, np.nan)
            self._send_per_joint(indexes, columns, faults, fault_path)
        for name, values in columns.extras.items():
            path = HEALTH_EXTRAS[name][0] if name in HEALTH_EXTRAS else lambda j, n=name: extra_path(n, j)
            self._send_per_joint(indexes, columns, values, path)
        self._send_events(columns)
        for name, frames in columns.images.items():
            rows = np.array([frame is not None for frame in frames])
            if rows.any():
                self.recording.send_columns(
                    camera_path(name),
                    indexes=self._indexes(columns.frame_index[rows], columns.timestamp[rows]),
                    columns=rr.EncodedImage.columns(
                        blob=[frame for frame in frames if frame is not None],
                        media_type=["image/jpeg"] * int(rows.sum()),
                    ),
                )
        if self.arm is not None:
            self._send_arm_poses(columns)
        self._last_time = (int(columns.frame_index[-1]), float(columns.timestamp[-1]))

    def note(self, text: str, level: str = "INFO") -> None:
        """A line in the events view at the last logged tick (or the episode's start)."""
        frame_index, timestamp = self._last_time or (0, 0.0)
        self.recording.send_columns(
            EVENTS,
            indexes=self._indexes(np.array([frame_index]), np.array([timestamp])),
            columns=rr.TextLog.columns(text=[text], level=[level]),
        )

    def _start(self, columns: TickColumns) -> None:
        """Statics of the episode and the default blueprint, from what its first columns hold."""
        self._unix_time = bool(columns.timestamp[0] > UNIX_TIME_AFTER_S)
        self._rectifier = columns.gate is not None or columns.fault is not None
        log = self.recording.log
        for j, joint in enumerate(self.joints):
            color = JOINT_COLORS[j % len(JOINT_COLORS)]
            for suffix in PLOTTED_CHANNELS:
                log(telemetry_path(suffix, joint), rr.SeriesLines(names=joint, colors=color), static=True)
            log(
                telemetry_path("pos", joint),
                rr.SeriesLines(names="measured", colors=ROLE_COLORS["measured"]),
                static=True,
            )
            for kind, values in (("base", columns.base_goal), ("sent", columns.sent_goal)):
                if values is not None:
                    log(
                        command_path(joint, kind),
                        rr.SeriesLines(names=kind, colors=ROLE_COLORS[kind]),
                        static=True,
                    )
            if columns.gate is not None:
                log(gate_path(joint), rr.SeriesLines(names=joint, colors=color), static=True)
            if columns.fault is not None:
                log(
                    fault_path(joint),
                    rr.SeriesPoints(names=joint, colors=color, markers="cross", marker_sizes=4.0),
                    static=True,
                )
        if self.arm is not None:
            self._log_arm_geometry()
        self._started = True

    def _follow_layout(self, columns: TickColumns) -> None:
        """(Re)send the default blueprint when cameras or extras appear that it does not show yet."""
        cameras = [name for name in columns.images if name not in self._cameras]
        extras = [name for name in columns.extras if name not in self._extras]
        if self._layout_sent and not cameras and not extras:
            return
        for name in extras:
            for j, joint in enumerate(self.joints):
                if name in HEALTH_EXTRAS:
                    path, series = HEALTH_EXTRAS[name]
                    style = rr.SeriesLines(names=series, colors=HEALTH_COLORS[name])
                    self.recording.log(path(joint), style, static=True)
                    continue
                color = JOINT_COLORS[j % len(JOINT_COLORS)]
                self.recording.log(
                    extra_path(name, joint), rr.SeriesLines(names=joint, colors=color), static=True
                )
        self._cameras += cameras
        self._extras += extras
        self._layout_sent = True
        layout = blueprint(
            self.joints,
            cameras=self._cameras,
            arm=self.arm is not None,
            rectifier=self._rectifier,
            extras=[name for name in self._extras if name not in HEALTH_EXTRAS],
        )
        self.recording.send_blueprint(layout, make_active=False, make_default=True)

    def _log_arm_geometry(self) -> None:
        log, arm = self.recording.log, self.arm
        log(ARM, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)  # MuJoCo's world: z up
        for body, (position, quaternion) in arm.fixed_bodies.items():
            log(body_path(body), rr.Transform3D(translation=position, quaternion=quaternion), static=True)
        for geom in arm.geoms:
            log(geom_path(geom.body, geom.name), geom_shape(geom), static=True)

    def _send_arm_poses(self, columns: TickColumns) -> None:
        angles = self.arm.angles(columns.telemetry["pos"], columns.joint_angles_rad)
        positions, quaternions = self.arm.poses(angles)
        rows = np.isfinite(positions[:, 0, 0])
        if not rows.any():
            return
        indexes = self._indexes(columns.frame_index[rows], columns.timestamp[rows])
        for b, body in enumerate(self.arm.moving_bodies):
            self.recording.send_columns(
                body_path(body),
                indexes=indexes,
                columns=rr.Transform3D.columns(
                    translation=positions[rows, b], quaternion=quaternions[rows, b]
                ),
            )

    def _indexes(self, frame_index: np.ndarray, timestamp: np.ndarray) -> list[rr.TimeColumn]:
        time = {"timestamp": timestamp} if self._unix_time else {"duration": timestamp}
        return [rr.TimeColumn(FRAME_INDEX, sequence=frame_index), rr.TimeColumn(TIMESTAMP, **time)]

    def _send_per_joint(self, indexes, columns: TickColumns, values: np.ndarray, path) -> None:
        known = np.isfinite(values)
        for j, joint in enumerate(self.joints):
            rows = known[:, j]
            if rows.all():
                self.recording.send_columns(
                    path(joint), indexes=indexes, columns=rr.Scalars.columns(scalars=values[:, j])
                )
            elif rows.any():
                self.recording.send_columns(
                    path(joint),
                    indexes=self._indexes(columns.frame_index[rows], columns.timestamp[rows]),
                    columns=rr.Scalars.columns(scalars=values[rows, j]),
                )

    def _send_events(self, columns: TickColumns) -> None:
        """Text lines where a joint's telemetry becomes unusable or usable again, and where a Status
        register changes (overheat, overload, ...)."""
        rows: list[int] = []
        texts: list[str] = []
        levels: list[str] = []
        faults = columns.fault if columns.fault is not None else np.zeros_like(columns.status)
        for row in range(len(columns)):
            fault, status = faults[row], columns.status[row]
            if np.array_equal(fault, self._fault) and np.array_equal(status, self._status):
                continue
            for j, joint in enumerate(self.joints):
                if fault[j] != self._fault[j]:
                    if fault[j]:
                        reason = (
                            FAULT_REASONS[fault[j] - 1]
                            if fault[j] <= len(FAULT_REASONS)
                            else f"fault {fault[j]}"
                        )
                        texts.append(f"{joint}: telemetry {reason}, command passed through unchanged")
                        levels.append("WARN")
                    else:
                        texts.append(f"{joint}: telemetry usable again")
                        levels.append("INFO")
                    rows.append(row)
                if status[j] != self._status[j]:
                    flags = [name for name, bit in STATUS_BITS.items() if status[j] & bit]
                    texts.append(f"{joint}: Status 0x{status[j]:02x} ({', '.join(flags) or 'clear'})")
                    levels.append("WARN" if flags else "INFO")
                    rows.append(row)
            self._fault, self._status = fault.copy(), status.copy()
        if rows:
            at = np.array(rows)
            self.recording.send_columns(
                EVENTS,
                indexes=self._indexes(columns.frame_index[at], columns.timestamp[at]),
                columns=rr.TextLog.columns(text=texts, level=levels),
            )


def geom_shape(geom: Geom) -> rr.Boxes3D | rr.Cylinders3D | rr.Ellipsoids3D | rr.Capsules3D:
    """A geom as a Rerun shape at its pose in its body's frame; solid, in its material's colour."""
    center, rotation, color, name = (
        [geom.position],
        [rr.Quaternion(xyzw=geom.quaternion_xyzw)],
        [geom.rgba],
        geom.name,
    )
    solid = {"colors": color, "fill_mode": "solid", "labels": [name], "show_labels": False}
    if geom.shape == "box":
        return rr.Boxes3D(half_sizes=[geom.size], centers=center, quaternions=rotation, **solid)
    if geom.shape == "cylinder":
        radius, half_length = geom.size[:2]
        return rr.Cylinders3D(
            lengths=[2 * half_length], radii=[radius], centers=center, quaternions=rotation, **solid
        )
    if geom.shape in ("sphere", "ellipsoid"):
        half_sizes = np.full(3, geom.size[0]) if geom.shape == "sphere" else geom.size
        return rr.Ellipsoids3D(half_sizes=[half_sizes], centers=center, quaternions=rotation, **solid)
    # A Rerun capsule runs along +z from its translation; MuJoCo's is centred on the geom's position.
    radius, half_length = geom.size[:2]
    start = geom.position - _rotate(geom.quaternion_xyzw, np.array([0.0, 0.0, half_length]))
    return rr.Capsules3D(
        lengths=[2 * half_length], radii=[radius], translations=[start], quaternions=rotation, **solid
    )


def _rotate(quaternion_xyzw: np.ndarray, vector: np.ndarray) -> np.ndarray:
    x, y, z, w = quaternion_xyzw
    u = np.array([x, y, z])
    return vector + 2.0 * np.cross(u, np.cross(u, vector) + w * vector)
