"""Firmware effects: dead band, overload protection, command latency and position-gain mismatch.

The position loop itself (P/D on the encoder error, speed and acceleration profile, torque limit) is
the nominal firmware in `lerobot_tear.servo.firmware`; these are the parts that can be switched.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from lerobot_tear.servo.control_table import StatusBit
from lerobot_tear.servo.effect import Effect
from lerobot_tear.servo.parameter import Parameter

if TYPE_CHECKING:
    from lerobot_tear.servo.model import ServoBank


@Effect.register_subclass("dead_zone")
class DeadZone(Effect):
    """Dead band: no drive within CW/CCW_Dead_Zone steps of the target, at least Minimum_Startup_Force outside.

    Leaves a small steady position error and makes a loaded joint settle with non-zero duty.
    """

    channels = ("position", "load", "current")

    def demand(self, duty: np.ndarray, bank: ServoBank) -> np.ndarray:
        # error > 0 is counter-clockwise (CCW_Dead_Zone), error < 0 clockwise (CW_Dead_Zone)
        config, error = bank.config, bank.error_steps
        inside = (error <= config.ccw_dead_zone) & (error >= -config.cw_dead_zone)
        return np.where(inside, 0.0, np.copysign(np.maximum(np.abs(duty), config.min_duty), duty))


@Effect.register_subclass("overload_protection")
class OverloadProtection(Effect):
    """Overload protection: duty above Overload_Torque for Protection_Time drops the output to Protective_Torque.

    Sets Status bit 0x20 while tripped. The trip latches ("output drops to 20 % and stays there") until a new
    Goal_Position write or torque is enabled again (Feetech STS3215 memory table, Protection_Time /
    Protective_Torque). The timer counts uninterrupted time above the threshold and only a drop below it
    restarts it, so an overload that persists trips again at once after a goal write: a control loop that
    writes every tick cannot hold its way out of it (as LeRobot users report "Overload error!" while
    commanding at 30 Hz).
    """

    channels = ("load", "current", "position", "status")

    def reset(self, bank: ServoBank) -> None:
        state = bank.state(self)
        state.timer_s = np.zeros(bank.shape)
        state.tripped = np.zeros(bank.shape, dtype=bool)

    def reset_env(self, bank: ServoBank, env: int) -> None:
        state = bank.state(self)
        state.timer_s[env], state.tripped[env] = 0.0, False

    def output_limit(self, limit: np.ndarray, bank: ServoBank) -> np.ndarray:
        config, state = bank.config, bank.state(self)
        timer = state.timer_s
        over = np.abs(bank.demand) > config.overload_duty
        np.multiply(np.add(timer, bank.dt, out=timer), over, out=timer)  # time spent over the threshold
        tripped = state.tripped
        np.logical_or(tripped, timer >= config.overload_time_s, out=tripped)
        np.logical_and(tripped, config.overload_armed, out=tripped)
        if not np.count_nonzero(tripped):
            return limit
        return np.where(tripped, np.minimum(limit, config.protective_duty), limit)

    def status(self, bits: np.ndarray, bank: ServoBank) -> np.ndarray:
        return bits | np.where(bank.state(self).tripped, StatusBit.OVERLOAD, 0)

    def on_torque_enable(self, env: int, servo: int, bank: ServoBank) -> None:
        state = bank.state(self)
        state.tripped[env, servo], state.timer_s[env, servo] = False, 0.0

    def on_goal_write(self, env: int, servo: int, bank: ServoBank) -> None:
        bank.state(self).tripped[env, servo] = False


@Effect.register_subclass("latency")
class Latency(Effect):
    """Command transport delay: a goal written on the bus takes effect `delay_s` later.

    Shows as a phase lag between commanded and measured motion with the gain intact.
    """

    channels = ("position", "load", "current")
    enabled_by_default = False
    delay_s = Parameter(
        0.02, 0.0, 0.2, "s", "estimate: 10–40 ms of USB-serial and firmware delay; mujoco_playground's SO-101 sysid task estimates it first",
        "goal delay",
    )  # fmt: skip

    def reset(self, bank: ServoBank) -> None:
        state = bank.state(self)
        state.times, state.goals = [], []

    def reset_env(self, bank: ServoBank, env: int) -> None:
        for goals in bank.state(self).goals:
            goals[env] = np.nan

    def goal(self, goal: np.ndarray, bank: ServoBank) -> np.ndarray:
        delay = np.broadcast_to(self.delay_s, bank.shape)
        if not delay.any():
            return goal
        state = bank.state(self)
        state.times.append(bank.time_s)
        state.goals.append(goal.copy())
        due = bank.time_s - delay
        latest = np.searchsorted(np.asarray(state.times), due, side="right") - 1  # newest goal at or before `due`
        keep = int(latest.min()) if latest.min() > 0 else 0
        if keep:  # drop what can no longer come due
            del state.times[:keep], state.goals[:keep]
            latest -= keep
        history = np.stack(state.goals)
        envs, servos = np.indices(bank.shape)
        delayed = history[np.maximum(latest, 0), envs, servos]
        return np.where((latest >= 0) | (delay == 0.0), np.where(delay == 0.0, goal, delayed), np.nan)


@Effect.register_subclass("controller_gain")
class ControllerGain(Effect):
    """The position gain the firmware applies differs from what the P register implies by `p_scale`.

    BAM identified the STS3215 at P 32 while LeRobot writes P 16; a mismatch looks like a stiffer or
    softer servo with the same telemetry otherwise.
    """

    channels = ("position", "load", "current")
    enabled_by_default = False
    p_scale = Parameter(
        1.0, 0.25, 4.0, "", "nominal 1 (firmware applies the P register as documented)", "gain ratio", log=True
    )

    def position_gain(self, kp: np.ndarray, bank: ServoBank) -> np.ndarray:
        return kp * self.p_scale
