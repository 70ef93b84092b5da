"""The SO-101 follower over a Feetech bus (real arm or the bus emulator), through LeRobot's own driver.

Positions and the whole telemetry block (registers 56–70) of all six motors come back from ONE
SYNC_READ per tick, instead of one transaction per register; goals go out in one SYNC_WRITE.
"""

from __future__ import annotations

import termios
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path

from lerobot.motors.feetech import FeetechMotorsBus
from lerobot.motors.motors_bus import get_address
from lerobot.robots.so_follower import SOFollower
from lerobot.utils.decorators import check_if_already_connected, check_if_not_connected
from serial import SerialException

from lerobot_tear.drivers.base import ArmCommunicationError, ArmDriver
from lerobot_tear.drivers.codec import So101Codec, make_follower
from lerobot_tear.servo.control_table import TELEMETRY_BLOCK
from lerobot_tear.telemetry.record import TelemetryRecord


def read_telemetry_blocks(bus: FeetechMotorsBus, num_retry: int = 2) -> dict[str, bytes]:
    """Registers 56–70 of every motor on `bus` in one SYNC_READ, retried like LeRobot's sync_read.

    Raises ArmCommunicationError naming the first motor that did not answer (the SDK stops reading at
    the first missing reply, so motors after it are unknown).
    """
    start, size = TELEMETRY_BLOCK
    motors = bus.motors
    bus._setup_sync_reader([m.id for m in motors.values()], start, size)
    for _ in range(1 + num_retry):
        # The SDK's clearPort() flushes only the output: a status packet that arrived after an earlier
        # transaction timed out would be taken for a reply to this one (a 6-byte acknowledgement from the
        # same ID read as its 15-byte block). Nothing may be pending before a request, so drop it.
        bus.port_handler.ser.reset_input_buffer()
        comm = bus.sync_reader.txRxPacket()
        missing = [n for n, m in motors.items() if not bus.sync_reader.isAvailable(m.id, start, size)]
        if bus._is_comm_success(comm) and not missing:
            break
    else:
        culprit = f"{missing[0]} (ID {motors[missing[0]].id})" if missing else "a motor"
        success = bus._is_comm_success(comm)
        result = "its reply was too short." if success else bus.packet_handler.getTxRxResult(comm)
        raise ArmCommunicationError(
            f"{culprit} did not answer the telemetry SYNC_READ on {bus.port} after {num_retry + 1} tries: "
            f"{result} Check that motor's cable and the arm's power supply."
        )
    return {
        name: bytes(bus.sync_reader.getData(m.id, start + offset, 1) for offset in range(size))
        for name, m in motors.items()
    }


class FeetechArmDriver(ArmDriver):
    """An SO-101 follower on a serial port, with the calibration made by `lerobot-calibrate`.

    Args:
        port: serial port of the arm, or the link path of `lerobot-tear emulate`.
        robot_id: the `--robot.id` the arm was calibrated under.
        calibration_dir: where `<robot_id>.json` is; default LeRobot's calibration folder.
        num_read_retries: extra attempts of a failed telemetry read (LeRobot's default: 2).
    """

    def __init__(
        self, port: str, robot_id: str, calibration_dir: Path | None = None, *, num_read_retries: int = 2
    ) -> None:
        self._attach(make_follower(port, robot_id, calibration_dir, num_read_retries=num_read_retries))

    @classmethod
    def around(cls, robot: SOFollower, clock: Callable[[], float] | None = None) -> FeetechArmDriver:
        """The driver of a follower someone else connects and commands (the TeAR follower robot): its telemetry
        reads share `robot`'s bus. Records are stamped with `clock` (seconds) if given, e.g. a simulated arm's
        time, else with the wall clock from now."""
        driver = cls.__new__(cls)
        driver._attach(robot, clock)
        return driver

    def _attach(self, robot: SOFollower, clock: Callable[[], float] | None = None) -> None:
        self.robot = robot
        self.bus = robot.bus
        self.codec = So101Codec(self.bus)
        self.num_read_retries = robot.config.num_read_retries
        self._clock = clock
        self._clock_start = time.monotonic()

    @property
    def is_connected(self) -> bool:
        return self.robot.is_connected

    def now(self) -> float:
        return self._clock() if self._clock is not None else time.monotonic() - self._clock_start

    @check_if_already_connected
    def connect(self) -> None:
        try:
            self.robot.connect(calibrate=False)
            calibrated = self.bus.is_calibrated
        except (ConnectionError, RuntimeError) as error:
            # LeRobot leaves the port open when the handshake or configure fails; close it so the driver
            # reads as disconnected and connect() can be tried again.
            if self.bus.port_handler.is_open:
                self.bus.port_handler.closePort()
            message = f"cannot connect to the SO-101 on {self.bus.port}: {error}"
            raise ArmCommunicationError(message) from error
        if not calibrated:
            self.disconnect()
            raise ArmCommunicationError(
                f"the motors' calibration registers differ from {self.robot.calibration_fpath}. Re-run "
                f"lerobot-calibrate --robot.type=so101_follower --robot.port={self.bus.port} --robot.id={self.robot.id}"
            )
        self._clock_start = time.monotonic()

    @check_if_not_connected
    def read(self) -> TelemetryRecord:
        with self._port_guard("the telemetry SYNC_READ of every motor"):
            blocks = read_telemetry_blocks(self.bus, self.num_read_retries)
        return self.codec.record(blocks, self.now())

    @check_if_not_connected
    def read_register(self, name: str) -> dict[str, int]:
        with self._port_guard(f"the {name} SYNC_READ of every motor"):
            values = self.bus.sync_read(name, normalize=False, num_retry=self.num_read_retries)
        return {joint: int(value) for joint, value in values.items()}

    @check_if_not_connected
    def write_goal(self, goal: Mapping[str, float], *, clamp: bool = True) -> dict[str, float]:
        clamped = self.codec.clamp(goal, limit=clamp)
        if clamped:
            with self._port_guard(f"the Goal_Position SYNC_WRITE to {', '.join(clamped)}"):
                self.bus.sync_write("Goal_Position", clamped)
        return clamped

    @check_if_not_connected
    def set_torque(self, enabled: bool, num_retry: int = 2) -> None:
        """Torque_Enable, then Lock, on every motor, as LeRobot's enable/disable_torque write them, except
        that a status packet reporting a protection (overheat, overload, ...) counts as done: the servo
        applied the write and its error bits only report its state. LeRobot raises on them, which would leave
        a hot or overloaded arm impossible to release. A motor that does not acknowledge (after `num_retry`
        more tries of the idempotent write) raises."""
        value = int(enabled)
        for name, motor in self.bus.motors.items():
            for register in ("Torque_Enable", "Lock"):
                address, length = get_address(self.bus.model_ctrl_table, motor.model, register)
                with self._port_guard(f"writing {register}={value} to {name} (ID {motor.id})"):
                    comm, _ = self.bus._write(
                        address, length, motor.id, value, num_retry=num_retry, raise_on_error=False
                    )
                if not self.bus._is_comm_success(comm):
                    raise ArmCommunicationError(
                        f"{name} (ID {motor.id}) did not acknowledge {register}={value} on {self.bus.port}: "
                        f"{self.bus.packet_handler.getTxRxResult(comm)} Check that motor's cable and the "
                        "arm's power supply."
                    )

    @check_if_not_connected
    def disconnect(self) -> None:
        """Torque off (unless the follower config keeps it on) and close the port, also when a motor is in
        protection."""
        try:
            if self.robot.config.disable_torque_on_disconnect:
                # As LeRobot's disconnect: drop stale bytes and the busy flag an interrupted transaction left.
                with self._port_guard("clearing the port before switching torque off"):
                    self.bus.port_handler.clearPort()
                self.bus.port_handler.is_using = False
                self.set_torque(False, num_retry=5)  # LeRobot's disconnect retries as much
        finally:
            if self.is_connected:
                self.bus.disconnect(disable_torque=False)

    @contextmanager
    def _port_guard(self, transaction: str) -> Iterator[None]:
        """Turn the port vanishing under `transaction` (USB unplugged, emulator stopped: pyserial's
        SerialException, termios.error or OSError) into an ArmCommunicationError naming the port and the
        motors, after releasing the port so that `connect()` on this same driver can open it again."""
        try:
            yield
        except ConnectionError:
            raise  # a motor that did not answer (ours, LeRobot's): the port itself is fine
        except (OSError, SerialException, termios.error) as error:
            self._release_port()
            raise ArmCommunicationError(
                f"the serial port {self.bus.port} failed during {transaction} ({_describe(error)}). Is the "
                "arm's USB cable still plugged in (or the emulator still running)? Once it is back, call "
                "connect() again."
            ) from error

    def _release_port(self) -> None:
        """Close a port whose device has gone, and clear the SDK's busy flag an interrupted transaction
        leaves set (the next transaction would otherwise fail as "port in use", blaming the cable)."""
        handler = self.bus.port_handler
        handler.is_using = False
        try:
            handler.closePort()
        except (OSError, SerialException, termios.error):
            pass  # the device is gone; only the Python object is left to drop
        handler.is_open = False


def _describe(error: BaseException) -> str:
    """`termios.error` and some `OSError`s carry (errno, text) without a message: say "Input/output error"."""
    if isinstance(error, termios.error) and len(error.args) == 2:
        return str(error.args[1])
    return str(error) or type(error).__name__
