"""The STS3215 position loop as LeRobot configures it (nominal, not switchable).

Each update the firmware moves a profiled target toward Goal_Position (speed cap Goal_Velocity or the
firmware maximum, acceleration Acceleration × 100 step/s²), and drives PWM duty from the encoder error e
and its rate of change: duty = k_p·P·e + k_d·D·de/dt, limited by Torque_Limit. The D term acts on the
error, so it damps the joint's motion relative to the profiled target and costs nothing while the joint
tracks it. Switchable parts of the loop (dead band,
overload protection, latency, gain mismatch) are effects in `lerobot_tear.servo.effects.firmware`. The loop's
formulas are kernels (`lerobot_tear.servo.kernel`: `profile_step`, `loop_demand`).
"""

from __future__ import annotations

from lerobot_tear.servo.parameter import Component, Parameter


class Firmware(Component):
    """Constants of the firmware's position loop and motion profile."""

    label = "firmware"
    kp_duty_per_rad = Parameter(
        0.166, 0.01, 1.0, "1/rad",
        "Rhoban/bam feetech/actuator.py: duty = 0.166·P·error [rad], measured with an oscilloscope",
        "duty per radian of error per unit of P_Coefficient", log=True, free=False,
    )  # fmt: skip
    kd_duty_per_rad_s = Parameter(
        0.00166, 0.0, 0.02, "s/rad",
        "estimate (no public identification; Rhoban/bam recorded with D 0): the P scale applied to the error's "
        "change over 10 ms; at LeRobot's D 32 it adds about half the back-EMF's damping",
        "duty per rad/s of the error's rate of change, per unit of D_Coefficient",
    )  # fmt: skip
    max_speed_steps_s = Parameter(
        3400.0, 100.0, 10000.0, "step/s",
        "Feetech: Goal_Velocity 0 = maximum ≈ 3400 step/s; BAM uses 5.215 rad/s", "speed cap", free=False,
    )  # fmt: skip
