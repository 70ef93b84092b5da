"""Compiled physics kernels: each formula of the servo model written once, for arrays and for the compiled step.

A *kernel* is a scalar function of float arguments that numba compiles as a NumPy ufunc (`@kernel`): a Python
hook calls it on `[n_envs, n_servos]` arrays (it broadcasts like any ufunc), and the compiled servo step
(`lerobot_tear.servo.compiled`) calls the same function, compiled from the same source, on one servo's floats
(`Kernel.scalar`). So every effect's physics
and every formula of the firmware, motor and thermal core exists once, and both ways of stepping the model
compute it with the same operations in the same order (numba compiles without fast-math, so no reassociation
or fused multiply-adds: the two agree to the bit). Kernels of the same formula with more than one result are
plain `numba.njit` functions with a small array loop beside them (`advance_profile`).

Compiled once per machine: `cache=True` keeps the machine code in `__pycache__`, so only the first import
after a change pays numba's compile time. numba checks only the file of the function it loads, not the files
of the kernels it inlined (numba/numba#1833), so a cached compiled step would keep an edited kernel's old
code: `drop_stale_caches` deletes the servo package's cached machine code whenever any of its sources
changed since it was cached.
"""

from __future__ import annotations

import functools
import hashlib
import math
from collections.abc import Callable
from pathlib import Path

import numba
import numpy as np

from lerobot_tear.servo.control_table import STEPS_PER_REV

STEPS_PER_RAD = STEPS_PER_REV / (2.0 * math.pi)
ENCODER_ZERO = 2048
"""Encoder step of joint angle 0 (before Homing_Offset)."""


SOURCES_STAMP: str = "kernel-sources.sha256"
"""The file in the package's `__pycache__` that names the sources its cached machine code was compiled from."""


def drop_stale_caches(package: Path) -> bool:
    """Delete numba's cached machine code (`*.nbi`, `*.nbc`) under `package` if any of its Python sources
    changed since the code was cached; returns whether it did. Kernels of one file are inlined into the
    compiled functions of another, and numba only checks the latter's file (numba/numba#1833). A package
    that cannot be written to (an installed one) keeps its cache: its sources change only on reinstall,
    which rewrites every file and so invalidates numba's own check."""
    sources = sorted(path for path in package.rglob("*.py") if "__pycache__" not in path.parts)
    digest = hashlib.sha256()
    for path in sources:
        digest.update(path.relative_to(package).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    stamp = package / "__pycache__" / SOURCES_STAMP
    if stamp.is_file() and stamp.read_text() == digest.hexdigest():
        return False
    try:
        cached = [path for pattern in ("*.nbi", "*.nbc") for path in package.rglob(pattern)]
        for path in cached:
            path.unlink(missing_ok=True)
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(digest.hexdigest())
    except OSError:
        return False
    return bool(cached)


drop_stale_caches(Path(__file__).parent)
jit = numba.njit(cache=True, nogil=True)
"""How kernels and the compiled step are compiled (no fast-math: results equal to the bit)."""


class Kernel:
    """A scalar physics formula of float arguments, compiled twice from its one source: `scalar`, a numba
    function the compiled step calls, and, on the first call from Python, a NumPy ufunc that applies it to
    arrays (broadcasting like any ufunc). Built lazily: a process that never calls it from Python never pays
    for the ufunc."""

    def __init__(self, function: Callable[..., float], n_args: int) -> None:
        self.scalar = jit(function)
        self._function, self._signature = function, f"float64({', '.join(['float64'] * n_args)})"
        self._ufunc: np.ufunc | None = None
        functools.update_wrapper(self, function)

    def __call__(self, *args: float | np.ndarray) -> float | np.ndarray:
        ufunc = self._ufunc
        if ufunc is None:  # the bare ufunc: no numba dispatch on each call (~2 µs less than numba's DUFunc)
            ufunc = self._ufunc = numba.vectorize([self._signature], nopython=True, cache=True)(self._function).ufunc
        return ufunc(*args)


def kernel(n_args: int) -> Callable[[Callable[..., float]], Kernel]:
    """Decorator: a scalar float function of `n_args` arguments as a `Kernel`."""

    def make_kernel(function: Callable[..., float]) -> Kernel:
        return Kernel(function, n_args)

    return make_kernel


# --- the firmware's position loop ----------------------------------------------------------------------------
@kernel(1)
def encoder_reading(q_rad: float) -> float:
    """Where the magnetic encoder reads a joint angle [steps, unrounded, before Homing_Offset and effects]."""
    return ENCODER_ZERO + q_rad * STEPS_PER_RAD


@jit
def profile_step(target: float, velocity: float, goal: float, speed_cap: float, accel_cap: float, dt: float) -> tuple[float, float]:
    """One step of the firmware's trapezoidal motion profile: the profiled target [steps] and its speed
    [steps/s] move toward `goal` within `speed_cap` and `accel_cap` (finite; large for "no limit")."""
    remaining = goal - target
    wanted = math.copysign(np.minimum(speed_cap, np.sqrt(2.0 * accel_cap * np.abs(remaining))), remaining)
    step = accel_cap * dt
    velocity = velocity + np.minimum(step, np.maximum(-step, wanted - velocity))
    moved = velocity * dt
    if np.abs(moved) >= np.abs(remaining):
        return goal, 0.0
    return target + moved, velocity


@jit
def advance_profile(
    target: np.ndarray, velocity: np.ndarray, goal: np.ndarray, speed_cap: np.ndarray, accel_cap: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """`profile_step` for every servo (equally shaped arrays): new arrays of targets and speeds."""
    new_target, new_velocity = np.empty_like(target), np.empty_like(velocity)
    t, v, g, s, a = target.ravel(), velocity.ravel(), goal.ravel(), speed_cap.ravel(), accel_cap.ravel()
    out_t, out_v = new_target.ravel(), new_velocity.ravel()
    for k in range(t.size):
        out_t[k], out_v[k] = profile_step(t[k], v[k], g[k], s[k], a[k], dt)
    return new_target, new_velocity


@kernel(5)
def loop_demand(kp: float, error_steps: float, kd: float, profile_speed: float, qd: float) -> float:
    """Duty the position loop asks for: P on the error [steps], D on its rate of change (the profiled target's
    speed [steps/s] minus the joint's [rad/s])."""
    return (kp * error_steps + kd * profile_speed) / STEPS_PER_RAD - kd * qd


# --- the motor ---------------------------------------------------------------------------------------------
@kernel(4)
def motor_current(duty: float, v_bus: float, emf: float, resistance: float) -> float:
    """Winding current [A] of the PWM-averaged H-bridge: (d·V − e)/R."""
    return (duty * v_bus - emf) / resistance


@kernel(4)
def torque_slope(kt_per_ohm: float, slope_duty: float, v_bus: float, ke: float) -> float:
    """How fast the motor torque falls with joint speed [N·m·s/rad] while the duty follows the loop: the D
    term's duty slope through the bridge and the back-EMF (`ke` 0 without it)."""
    return kt_per_ohm * (slope_duty * v_bus + ke)


@jit
def supply_totals(idle_total_a: float, sensed_a: np.ndarray, duty: np.ndarray, resistance: np.ndarray) -> tuple[float, float]:
    """One arm's supply current [A] (its boards' idle current plus every servo's sensed duty·i) and its
    conductance dI/dV = Σ d²/R, summed in servo order."""
    current, conductance = idle_total_a, 0.0  # added in order, as NumPy reduces a row of [idle, servo 1, ...]
    for s in range(sensed_a.size):
        current += sensed_a[s]
        conductance += duty[s] * duty[s] / resistance[s]
    return current, conductance


# --- the thermal network -----------------------------------------------------------------------------------
@jit
def thermal_euler(
    t_winding: float, t_case: float, winding_w: float, case_w: float, ambient_c: float, dt: float,
    coupled: bool, cooled: bool, c_winding: float, r_winding_case: float, c_case: float, r_case_ambient: float,
) -> tuple[float, float]:  # fmt: skip
    """One explicit Euler step of the winding → case → ambient network (see `ThermalNetwork`): the winding
    and case temperatures [°C] after `dt` with heat [W] into each node."""
    if coupled:
        flow_to_case = (t_winding - t_case) / r_winding_case
        t_winding = t_winding + dt * (winding_w - flow_to_case) / c_winding
        case_input = flow_to_case + case_w
    else:
        case_input = winding_w + case_w
    if cooled:
        to_ambient = (t_case - ambient_c) / r_case_ambient
        t_case = t_case + dt * (case_input - to_ambient) / c_case
    if not coupled:
        t_winding = t_case
    return t_winding, t_case


@jit
def thermal_euler_flat(
    t_winding: np.ndarray, t_case: np.ndarray, winding_w: np.ndarray, case_w: np.ndarray, ambient_c: np.ndarray,
    dt: float, coupled: bool, cooled: bool, c_winding: np.ndarray, r_winding_case: np.ndarray, c_case: np.ndarray,
    r_case_ambient: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """`thermal_euler` for every servo (1-D arrays of one length): new arrays."""
    winding, case = np.empty_like(t_winding), np.empty_like(t_case)
    for k in range(t_winding.size):
        winding[k], case[k] = thermal_euler(
            t_winding[k], t_case[k], winding_w[k], case_w[k], ambient_c[k], dt, coupled, cooled,
            c_winding[k], r_winding_case[k], c_case[k], r_case_ambient[k],
        )  # fmt: skip
    return winding, case


@jit
def supply_arrays(
    idle_total_a: float, sensed_a: np.ndarray, duty: np.ndarray, resistance: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """`supply_totals` of every arm ([n_envs, n_servos] arrays): supply currents and conductances [n_envs, 1]."""
    n_envs = sensed_a.shape[0]
    current, conductance = np.empty((n_envs, 1)), np.empty((n_envs, 1))
    for e in range(n_envs):
        current[e, 0], conductance[e, 0] = supply_totals(idle_total_a, sensed_a[e], duty[e], resistance[e])
    return current, conductance
