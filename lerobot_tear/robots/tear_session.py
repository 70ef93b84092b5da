"""What a TeAR robot adds to LeRobot's loop, per connection: the shared control step and its recordings.

LeRobot's record and rollout loops call `get_observation()` then `send_action()` once per tick; a TeAR robot
maps them onto the project's per-tick core (`lerobot_tear.control.step.ControlStep`):

    get_observation  →  session.observe(positions)   one telemetry read (SYNC_READ of registers 56-70)
    send_action      →  session.send(action, write)  TeAR rectifier, LeRobot's own write, the tick to sinks

`prepare()` runs before the arm is touched (a missing or mismatched adapter fails there), `start()` right
after the bus is up (the first reading is checked against the telemetry normalisation), `stop()` on
disconnect. The session publishes every reading in the process's telemetry store, for the TeAR policy
wrapper, and refuses to rectify when a policy-side TeAR is loaded.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import replace

import numpy as np

from lerobot_tear.control.sinks import TelemetryLogSink
from lerobot_tear.control.step import ControlStep
from lerobot_tear.control.store import DOUBLE_RECTIFICATION_FIX, TELEMETRY, DoubleRectificationError
from lerobot_tear.control.tick import TickSink
from lerobot_tear.drivers.base import ArmDriver
from lerobot_tear.health.config import ForecastConfig
from lerobot_tear.health.live import LOGGED_CHANNELS, ForecastHook
from lerobot_tear.processor.tear_rectifier import TeARRectifierStep, TeARSettings
from lerobot_tear.robots.config import OBSERVED_CHANNELS, TelemetryRecordingConfig
from lerobot_tear.robots.dataset_recording import DatasetTelemetryRecorder
from lerobot_tear.so101 import JOINTS
from lerobot_tear.telemetry.log import LogMetadata
from lerobot_tear.telemetry.record import TelemetryRecord
from lerobot_tear.viz.config import DisplayConfig

logger = logging.getLogger(__name__)

POSITION_KEYS = tuple(f"{joint}.pos" for joint in JOINTS)


class TeARSession:
    """One connection's TeAR: rectifier, control step, sinks.

    Args:
        settings: the robot's `tear` settings, with the servo variant resolved.
        telemetry: the robot's `telemetry` settings.
        display: the robot's Rerun view (`display`); a `RerunSink` joins the sinks when it shows or saves.
        name: the session's name in Rerun (recording ids `<name>-<start time>/episode_<index>`).
        scene: the MJCF Rerun draws the arm from (`so101.xml`: the arm; the twin's `scene.xml`: its table).
        ambient_c: the room temperature, when known (the twin's), for the logs' metadata and the forecast.
        forecast: the robot's `forecast` settings; when enabled, a `ForecastHook` joins the control step and
            its channels the telemetry logs (`lerobot_tear.health.live`). It forecasts in a worker thread
            (never inside a tick) unless `forecast_in_background` is False: a lock-step twin, whose simulated
            time does not wait for the wall clock, forecasts every tick in line, reproducibly.
    """

    def __init__(
        self,
        settings: TeARSettings,
        telemetry: TelemetryRecordingConfig,
        display: DisplayConfig | None = None,
        *,
        name: str = "so101",
        scene: str = "so101.xml",
        ambient_c: float | None = None,
        forecast: ForecastConfig | None = None,
    ) -> None:
        self.settings = settings
        self.forecast = forecast or ForecastConfig()
        self.forecast_hook: ForecastHook | None = None
        self.forecast_in_background = True
        self.telemetry = telemetry
        self.display = display
        self.name = name
        self.scene = scene
        self.ambient_c = ambient_c
        self.rectifier: TeARRectifierStep | None = None
        self.step: ControlStep | None = None
        self._images: dict[str, np.ndarray] = {}

    @property
    def rectifies(self) -> bool:
        return self.rectifier is not None

    def prepare(self) -> None:
        """Build the rectifier before anything connects: bad settings fail here, before the arm moves."""
        if self.settings.enabled:
            policy_side = TELEMETRY.policy_rectifiers()
            if policy_side:
                raise DoubleRectificationError(
                    f"this robot would rectify its actions with TeAR, and so does the loaded {policy_side[0]}: "
                    f"every action would be corrected twice. {DOUBLE_RECTIFICATION_FIX}"
                )
            self.rectifier = TeARRectifierStep(**self.settings.settings_dict())
        else:
            self.rectifier = None

    def start(self, driver: ArmDriver, sinks: list[TickSink] | None = None) -> TelemetryRecord:
        """The bus is up: check the first reading against the normalisation, then open the control step.
        `sinks` are added to the ones the telemetry settings ask for. Returns the first reading."""
        first = driver.read()
        if self.rectifier is not None:
            self.rectifier.check_reading(first)
        supply = float(np.nanmedian(first.voltage)) if np.isfinite(first.voltage).any() else None
        metadata = LogMetadata(
            ambient_temperature_c=self.ambient_c,
            servo_variant=self.settings.variant,
            supply_voltage_v=None if supply is None else round(supply, 2),
            rectifier=self.settings.describe(),
        )
        hooks = []
        if self.forecast.enabled:
            self.forecast_hook = ForecastHook.for_arm(
                self.forecast, self.settings.variant, ambient_c=self.ambient_c,
                background=self.forecast_in_background, driver=driver,
            )
            hooks.append(self.forecast_hook)
        extra_channels = LOGGED_CHANNELS if self.forecast_hook is not None else ()
        all_sinks: list[TickSink] = []
        if self.telemetry.beside_dataset:
            recorder = DatasetTelemetryRecorder(metadata, extra_channels=extra_channels)
            recorder.start()
            all_sinks.append(recorder)
        if self.telemetry.log is not None:
            all_sinks.append(
                TelemetryLogSink(
                    self.telemetry.log,
                    metadata,
                    extra_channels=extra_channels,
                    overwrite=self.telemetry.overwrite_log,
                )
            )
        if self.display is not None and self.display.enabled:
            from lerobot_tear.viz.sink import RerunSink  # imports Rerun: only when it is used

            session = f"{self.name}-{time.strftime('%Y%m%d-%H%M%S')}"
            all_sinks.append(RerunSink(self.display, session=session, scene=self.scene))
        all_sinks += sinks or []
        self.step = ControlStep(
            driver,
            rectifier=self.rectifier,
            sinks=all_sinks,
            hooks=hooks,
            store=TELEMETRY,
            telemetry_every=self.telemetry.every,
        )
        self.step.begin_episode(0)
        return first

    def observe(self, positions: Mapping[str, float] | None = None) -> TelemetryRecord:
        """This tick's reading; `positions` ({"<joint>.pos": value}, LeRobot's own read) replace its positions."""
        position = (
            None if positions is None else np.array([positions[key] for key in POSITION_KEYS], dtype=float)
        )
        self._images = {}
        return self.step.observe(position)

    def attach_images(self, images: Mapping[str, np.ndarray]) -> None:
        """Camera frames of this tick, to go with it to the sinks (Rerun)."""
        self._images |= dict(images)

    def observation(self, record: TelemetryRecord) -> dict[str, float]:
        """The telemetry observation features, if `--robot.telemetry.observe=true`, and the latest forecast
        (the previous tick's), if `--robot.forecast.observe=true` (else nothing)."""
        observation = {}
        if self.telemetry.observe:
            observation = {
                f"{joint}.{channel}": float(getattr(record, channel)[j])
                for channel in OBSERVED_CHANNELS
                for j, joint in enumerate(JOINTS)
            }
        if self.forecast_hook is not None and self.forecast.observe:
            observation |= self.forecast_hook.observation()
        return observation

    def send(
        self, action: Mapping[str, float], write: Callable[[dict[str, float]], Mapping[str, float]]
    ) -> dict[str, float]:
        """Rectify `action` with this tick's reading, send it with `write` (LeRobot action dicts in and out) and
        emit the tick. An action that does not give every joint is sent as it is, outside the tick record."""
        if not all(key in action for key in POSITION_KEYS):
            return dict(write(dict(action)))

        def write_joints(goal: Mapping[str, float]) -> dict[str, float]:
            sent = write({f"{joint}.pos": value for joint, value in goal.items()})
            return {key.removesuffix(".pos"): value for key, value in sent.items()}

        if not self.step.has_reading:  # an action without a reading this tick (e.g. a return-to-start move)
            self.step.observe()
        sent = self.step.act({key: action[key] for key in POSITION_KEYS}, write_joints, images=self._images)
        return {f"{joint}.pos": value for joint, value in sent.items()}

    def stop(self) -> None:
        """Close the control step (the sinks make every finished episode durable)."""
        try:
            if self.step is not None:
                try:
                    self.step.close()
                finally:
                    self.step = None
        finally:
            if self.forecast_hook is not None:
                self.forecast_hook.close()
            self.rectifier = None
            self.forecast_hook = None


def resolved(settings: TeARSettings, servo_variant: str) -> TeARSettings:
    """`settings` with the servo variant filled in where it was left to the robot."""
    return settings if settings.servo_variant is not None else replace(settings, servo_variant=servo_variant)
