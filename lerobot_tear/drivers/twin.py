"""The SO-101 twin behind the arm-driver interface, without a serial port in between.

Reads and writes go to the same simulated control tables the bus emulator serves, and are decoded by
the same codec as the Feetech driver, so both paths report identical telemetry for the same state.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import draccus
import numpy as np
from lerobot.motors import MotorCalibration
from lerobot.utils.decorators import check_if_already_connected, check_if_not_connected

from lerobot_tear.drivers.base import ArmDriver
from lerobot_tear.drivers.codec import So101Codec, make_follower
from lerobot_tear.paths import CALIBRATION
from lerobot_tear.servo.control_table import TELEMETRY_BLOCK
from lerobot_tear.servo.model import encoder_steps
from lerobot_tear.sim.twin import So101Twin
from lerobot_tear.so101 import JOINTS, LEROBOT_D_COEFFICIENT, LEROBOT_I_COEFFICIENT, LEROBOT_P_COEFFICIENT
from lerobot_tear.telemetry.record import TelemetryRecord

TWIN_ROBOT_ID = "so101_twin"
"""Calibration id of the twin: `calibration/so101_twin.json` (encoder step 2048 = MJCF joint zero)."""


def lerobot_configuration(joint: str) -> dict[str, int]:
    """Registers LeRobot's `SOFollower.connect()` writes on one motor (configure_motors + configure).

    Kept as data so the twin can be configured without a serial port; `tests/drivers` checks it
    against what the real LeRobot code writes over the emulated bus.
    """
    values = {
        "Return_Delay_Time": 0,
        "Maximum_Acceleration": 254,
        "Acceleration": 254,
        "Operating_Mode": 0,
        "P_Coefficient": LEROBOT_P_COEFFICIENT,
        "I_Coefficient": LEROBOT_I_COEFFICIENT,
        "D_Coefficient": LEROBOT_D_COEFFICIENT,
    }
    if joint == "gripper":
        values |= {"Max_Torque_Limit": 500, "Protection_Current": 250, "Overload_Torque": 25}
    return values


def read_calibration(path: Path) -> dict[str, MotorCalibration]:
    """A LeRobot calibration file (the JSON `lerobot-calibrate` writes), by joint."""
    with Path(path).open() as file:
        return draccus.load(dict[str, MotorCalibration], file)


def write_calibration(twin: So101Twin, calibration: Mapping[str, MotorCalibration]) -> None:
    """Store a LeRobot calibration in the twin's servo EEPROM, as `lerobot-calibrate` does on a real arm."""
    for joint, device in zip(JOINTS, twin.devices):
        values = calibration[joint]
        device.write_value("Torque_Enable", 0)
        device.write_value("Lock", 0)
        device.write_value("Homing_Offset", values.homing_offset)
        device.write_value("Min_Position_Limit", values.range_min)
        device.write_value("Max_Position_Limit", values.range_max)


class TwinArmDriver(ArmDriver):
    """Drives a `So101Twin` like a real arm.

    Reading and writing never advance simulated time: the control loop's clock does
    (`lerobot_tear.control.clock.LockstepClock` or `RealTimeClock`), or a `RealTimeRunner` thread.

    Args:
        twin: the simulated arm.
        calibration_dir: where `so101_twin.json` lives (the shipped `calibration/` folder by default).
    """

    def __init__(self, twin: So101Twin, *, calibration_dir: Path = CALIBRATION) -> None:
        self.twin = twin
        self.robot = make_follower("twin", TWIN_ROBOT_ID, calibration_dir)
        self.codec = So101Codec(self.robot.bus)
        self._devices = dict(zip(self.codec.joints, twin.devices))
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def now(self) -> float:
        return self.twin.time

    @check_if_already_connected
    def connect(self) -> None:
        with self.twin.lock:
            write_calibration(self.twin, self.robot.calibration)
            for joint, device in self._devices.items():
                phase = device.registers.get("Phase")
                device.write_value("Phase", phase & ~0x10)
                for name, value in lerobot_configuration(joint).items():
                    device.write_value(name, value)
        self._connected = True
        self.set_torque(True)

    @check_if_not_connected
    def read(self) -> TelemetryRecord:
        with self.twin.lock:
            start, size = TELEMETRY_BLOCK
            blocks = {joint: device.read(start, size) for joint, device in self._devices.items()}
            return self.codec.record(blocks, self.twin.time)

    @check_if_not_connected
    def read_register(self, name: str) -> dict[str, int]:
        with self.twin.lock:
            return {joint: int(device.registers.get(name)) for joint, device in self._devices.items()}

    def joint_angles_rad(self) -> np.ndarray:
        with self.twin.lock:
            return self.twin.joint_positions()

    def goal_for(self, joint_angles_rad: Sequence[float]) -> dict[str, float]:
        """The goal (LeRobot units) that puts each joint at an MJCF angle, through the twin's calibration."""
        raw = {
            joint: round(encoder_steps(float(q))) - self.robot.calibration[joint].homing_offset
            for joint, q in zip(self.codec.joints, joint_angles_rad)
        }
        return self.codec.normalize(raw)

    @check_if_not_connected
    def write_goal(self, goal: Mapping[str, float], *, clamp: bool = True) -> dict[str, float]:
        clamped = self.codec.clamp(goal, limit=clamp)
        with self.twin.lock:
            for joint, raw in self.codec.raw_goal(clamped).items():
                self._devices[joint].write_value("Goal_Position", raw)
        return clamped

    @check_if_not_connected
    def set_torque(self, enabled: bool) -> None:
        with self.twin.lock:
            for device in self._devices.values():
                device.write_value("Torque_Enable", int(enabled))
                device.write_value("Lock", int(enabled))

    @check_if_not_connected
    def disconnect(self) -> None:
        self.set_torque(False)
        self._connected = False
