"""The arm-driver interface: what the rest of the project needs from an SO-101 follower."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from types import TracebackType
from typing import Self

import numpy as np

from lerobot_tear.telemetry.record import TelemetryRecord


class ArmCommunicationError(ConnectionError):
    """The bus failed in a way the caller can act on; the message names the motor and the fix."""


class ArmDriver(ABC):
    """An SO-101 follower arm: positions and telemetry in, goal positions out.

    Positions use LeRobot's convention (degrees for the arm joints with the user's calibration, 0–100 for
    the gripper) so a driver can sit behind any LeRobot policy or dataset.

    Like LeRobot's devices, a driver refuses `read`, `write_goal`, `set_torque` and `disconnect` while
    disconnected and `connect` while connected, with `lerobot.utils.errors.DeviceNotConnectedError` /
    `DeviceAlreadyConnectedError` (both `ConnectionError`s).

    A driver never moves simulated time: a twin advances only when the control loop's clock says so
    (`lerobot_tear.control.clock`), as a real arm moves whether or not anyone reads it.
    """

    @property
    @abstractmethod
    def is_connected(self) -> bool: ...

    @abstractmethod
    def connect(self) -> None:
        """Open the arm, check every motor answers and configure it as LeRobot's SO follower does."""

    @abstractmethod
    def read(self) -> TelemetryRecord:
        """Positions and the whole telemetry block of every motor, in one bus transaction."""

    @abstractmethod
    def write_goal(self, goal: Mapping[str, float], *, clamp: bool = True) -> dict[str, float]:
        """Send goal positions (any subset of joints); returns what was sent after clamping to the
        calibrated range, which a goal never leaves. `clamp=False` sends the goal as LeRobot's SOFollower
        does: the servos' firmware then limits it to the same range."""

    @abstractmethod
    def set_torque(self, enabled: bool) -> None:
        """Enable or disable torque on every motor."""

    @abstractmethod
    def disconnect(self) -> None:
        """Release the arm (torque off, as LeRobot does by default)."""

    @abstractmethod
    def now(self) -> float:
        """Seconds on the clock `read()` stamps its records with (wall clock for hardware, simulated time for
        the twin): how old a record is, is `now() - record.timestamp`."""

    def read_register(self, name: str) -> dict[str, int]:
        """One control-table register of every motor (raw value, by joint), e.g. "Max_Temperature_Limit"
        (STS3215 memory table, EEPROM address 13): what the firmware itself acts on, not a default."""
        raise NotImplementedError(f"{type(self).__name__} cannot read the servos' control table")

    def joint_angles_rad(self) -> np.ndarray | None:
        """The joints' exact MJCF angles [rad] in `JOINTS` order where the driver knows them (the twin), else
        None (a real arm reports only its encoders)."""
        return None

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self.is_connected:
            self.disconnect()
