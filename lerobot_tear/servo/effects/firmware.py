"""Firmware effects: dead band, overload protection, command latency and position-gain mismatch.

The position loop itself (P/D on the encoder error, speed and acceleration profile, torque limit) is
the nominal firmware in `lerobot_tear.servo.firmware`; these are the parts that can be switched.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from lerobot_tear.servo.control_table import StatusBit
from lerobot_tear.servo.effect import Effect
from lerobot_tear.servo.kernel import jit, kernel
from lerobot_tear.servo.parameter import Parameter

if TYPE_CHECKING:
    from lerobot_tear.servo.model import ServoBank


@kernel(5)
def dead_zone_duty(duty: float, error_steps: float, ccw_dead_zone: float, cw_dead_zone: float, min_duty: float) -> float:
    """Duty through the dead band: 0 within the CW/CCW dead zone of the target (error > 0 is counter-clockwise),
    at least Minimum_Startup_Force outside it."""
    if error_steps <= ccw_dead_zone and error_steps >= -cw_dead_zone:
        return 0.0
    return math.copysign(np.maximum(np.abs(duty), min_duty), duty)


@jit
def overload_step(
    timer_s: float, tripped: bool, demand: float, overload_duty: float, overload_time_s: float, armed: bool,
    protective_duty: float, limit: float, dt: float,
) -> tuple[float, bool, float]:  # fmt: skip
    """One servo's overload protection over `dt`: the time spent over the threshold (a drop below restarts
    it), the latch, and the output limit (Protective_Torque while tripped)."""
    timer_s = (timer_s + dt) * (1.0 if np.abs(demand) > overload_duty else 0.0)
    tripped = (tripped or timer_s >= overload_time_s) and armed
    return timer_s, tripped, (np.minimum(limit, protective_duty) if tripped else limit)


@jit
def overload_arrays(
    timer_s: np.ndarray, tripped: np.ndarray, demand: np.ndarray, overload_duty: np.ndarray,
    overload_time_s: np.ndarray, armed: np.ndarray, protective_duty: np.ndarray, limit: np.ndarray, dt: float,
) -> np.ndarray:  # fmt: skip
    """`overload_step` for every servo ([n_envs, n_servos]; `timer_s` and `tripped` updated in place): the
    output limits."""
    limited = np.empty_like(limit)
    for e in range(limit.shape[0]):
        for s in range(limit.shape[1]):
            timer_s[e, s], tripped[e, s], limited[e, s] = overload_step(
                timer_s[e, s], tripped[e, s], demand[e, s], overload_duty[e, s], overload_time_s[e, s],
                armed[e, s], protective_duty[e, s], limit[e, s], dt,
            )  # fmt: skip
    return limited


@kernel(2)
def scaled_gain(kp: float, p_scale: float) -> float:
    """The position gain the firmware applies: the register's times `p_scale`."""
    return kp * p_scale


@Effect.register_subclass("dead_zone")
class DeadZone(Effect):
    """Dead band: no drive within CW/CCW_Dead_Zone steps of the target, at least Minimum_Startup_Force outside.

    Leaves a small steady position error and makes a loaded joint settle with non-zero duty.
    """

    channels = ("position", "load", "current")

    def demand(self, duty: np.ndarray, bank: ServoBank) -> np.ndarray:
        # error > 0 is counter-clockwise (CCW_Dead_Zone), error < 0 clockwise (CW_Dead_Zone)
        config = bank.config
        return dead_zone_duty(duty, bank.error_steps, config.ccw_dead_zone, config.cw_dead_zone, config.min_duty)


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
        full = limit if isinstance(limit, np.ndarray) and limit.shape == bank.shape else np.broadcast_to(limit, bank.shape)
        limited = overload_arrays(
            state.timer_s, state.tripped, bank.demand, config.overload_duty, config.overload_time_s,
            config.overload_armed, config.protective_duty, full, float(bank.dt),
        )  # fmt: skip
        return limited if np.count_nonzero(state.tripped) else limit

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
    neutral = {"delay_s": 0.0}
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
    neutral = {"p_scale": 1.0}
    enabled_by_default = False
    p_scale = Parameter(
        1.0, 0.25, 4.0, "", "nominal 1 (firmware applies the P register as documented)", "gain ratio", log=True
    )

    def position_gain(self, kp: np.ndarray, bank: ServoBank) -> np.ndarray:
        return scaled_gain(kp, self.p_scale)
