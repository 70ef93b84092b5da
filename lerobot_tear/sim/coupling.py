"""The servo model on MuJoCo joints: one `ServoBank` driving the hinge joints of one or more `MjData`.

The servo firmware updates its PWM output at a fixed interval (the STS3215's position loop runs at up to
1 kHz) and the output holds between updates. The coupling does the same at `servo_steps` physics steps per
update: it reads each joint's angle, speed and load, lets the bank compute the servos' output, and holds it
for the following physics steps, with the part of the motor torque that is linear in the joint speed (the
back-EMF, and the D term while the duty is not clipped: `ServoDrive.torque_slope_nm_s_per_rad`) handed to
MuJoCo as damping, which its implicit integrator follows continuously. Between updates the held torque is
therefore τ₀ − slope·(ω − ω₀), the servo's own linearisation, not a stale constant; `servo_steps = 1`
updates every physics step.

What the coupling hands MuJoCo each update, per joint: the motor torque as the actuator's `ctrl`, external
torques from the servo model's effects (a payload) as `qfrc_applied`, the friction budget as
`dof_frictionloss` (MuJoCo clips the stopping torque to it, as Rhoban/bam's `MujocoController` does) and
the gear train's viscous damping plus the slope as `dof_damping`. The load each servo sees is BAM's external
torque: gravity and external torques, plus contact and limit forces of the last step (friction excluded).
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable, Sequence
from pathlib import Path

import mujoco
import numba
import numpy as np

from lerobot_tear.servo.kernel import jit
from lerobot_tear.servo.model import ServoBank
from lerobot_tear.sim.batch_arrays import BatchArray, call_pointers, float64_pointer, gather, scatter

DIVERGENCE_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQPOS)
"""MuJoCo warnings that mean a state blew up (MuJoCo then resets that MjData by itself)."""
_DIVERGENCE_ROWS = np.array([int(w) for w in DIVERGENCE_WARNINGS])


def _mj_step_address() -> int:
    """The address of MuJoCo's C `mj_step`, in the library the `mujoco` package ships (and its bindings loaded)."""
    package = Path(mujoco.__file__).parent
    library = next((p for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll") for p in sorted(package.glob(pattern))), None)
    if library is None:
        raise ImportError(f"no MuJoCo library (libmujoco.so*, libmujoco*.dylib, mujoco.dll) in {package}")
    return ctypes.cast(ctypes.CDLL(str(library)).mj_step, ctypes.c_void_p).value


MJ_STEP = _mj_step_address()


class SimulationDiverged(RuntimeError):
    """The rigid-body simulation blew up (non-finite or huge accelerations); what follows is meaningless."""


class ServoCoupling:
    """Drives `joints` of every `MjData` in `datas` (one per environment, on the shared `model`) with `bank`.

    Args:
        model, datas: the MuJoCo model and one data per environment (`bank.n_envs` of them).
        joints: the hinge joints the bank's servos drive, in servo order.
        actuators: the motor actuator of each joint (gain 1: ctrl is the joint torque).
        bank: the servos.
        servo_steps: physics steps per servo update (the firmware's output holds in between).
        external_torque: returns the external torques [n_envs, n_servos] effects put on the joints
            (`bank.external_torque`, which may need the MuJoCo state to be current); None: the bank's own.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        datas: Sequence[mujoco.MjData],
        joints: Sequence[str],
        actuators: Sequence[str],
        bank: ServoBank,
        *,
        servo_steps: int = 1,
        external_torque: Callable[[], np.ndarray] | None = None,
    ) -> None:
        if servo_steps < 1:
            raise ValueError(f"servo_steps must be at least 1, got {servo_steps}")
        if len(datas) != bank.n_envs or len(joints) != bank.shape[1]:
            raise ValueError(f"{len(datas)} MjData and {len(joints)} joints for a bank of shape {bank.shape}")
        self.model, self.datas, self.bank = model, list(datas), bank
        self.servo_steps = int(servo_steps)
        self._external = external_torque or (lambda: bank.external_torque(refresh=False))
        joint_ids = [_id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in joints]
        self.qpos = _index([int(model.jnt_qposadr[j]) for j in joint_ids])
        self.dofs = _index([int(model.jnt_dofadr[j]) for j in joint_ids])
        self.actuators = _index([_id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in actuators])
        self._dof_list = np.arange(model.nv)[self.dofs]
        # Every environment's MjData arrays the coupling reads and writes, each gathered or scattered for the whole
        # batch in one compiled call (MuJoCo never moves them; `batch_arrays`).
        self._qpos_at, self._qvel_at = BatchArray([d.qpos for d in self.datas]), BatchArray([d.qvel for d in self.datas])
        self._bias_at = BatchArray([d.qfrc_bias for d in self.datas])
        self._ctrl_at, self._applied_at = BatchArray([d.ctrl for d in self.datas]), BatchArray([d.qfrc_applied for d in self.datas])
        self._qpos_index = self._qpos_at.index(np.arange(model.nq)[self.qpos])
        self._dof_index = self._qvel_at.index(self._dof_list)
        self._actuator_index = self._ctrl_at.index(np.arange(model.nu)[self.actuators])
        self._constraints = [data.qfrc_constraint for data in self.datas]
        shape = bank.shape
        self._q, self._qd, self._load = np.zeros(shape), np.zeros(shape), np.zeros(shape)
        self._frictionloss = np.zeros(shape)
        self._damping = np.zeros(shape)
        # Each arm's friction and damping, written into the shared model before that arm's physics step, and MuJoCo
        # stepped, by compiled code (`physics_steps`) that reaches the model, the data and mj_step by address.
        self._model_rows_at = BatchArray([model.dof_frictionloss, model.dof_damping])
        self._model_address = model._address
        self._data_addresses = np.array([data._address for data in self.datas], dtype=np.intp)
        self._phase = 0
        self.steps_taken = 0
        """Physics steps taken since the coupling was built (a stamp for the instant a sample reads)."""
        self.diverged = np.zeros(len(self.datas), dtype=bool)
        """Environments whose rigid-body state blew up (MuJoCo's divergence warnings)."""
        bank.joint_state, bank.joint_stamp = self.joint_state, self.stamp

    # --- state --------------------------------------------------------------------------------------------------
    def joint_state(self) -> tuple[float, np.ndarray, np.ndarray]:
        """A stamp of this instant (physics steps taken) and every environment's joint angles and speeds now
        [n_envs, n_servos] (what a sensor sample reads between two servo updates)."""
        q = self._qpos_at.gather(self._qpos_index, np.empty(self.bank.shape))
        return self.stamp(), q, self._qvel_at.gather(self._dof_index, np.empty(self.bank.shape))

    def stamp(self) -> float:
        """The stamp `joint_state` returns now."""
        return float(self.steps_taken)

    def restart(self) -> None:
        """The next physics step starts a servo update (after a reset or a jump of the state)."""
        self._phase = 0

    # --- stepping ------------------------------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance every environment by `n` physics steps: each servo update in Python, the physics steps between
        two updates of every arm in one compiled call (`physics_steps`, MuJoCo's `mj_step` called directly)."""
        rows_at = self._model_rows_at
        while n > 0:
            if self._phase == 0:
                self._update()
            steps = min(n, self.servo_steps - self._phase)
            physics_steps(MJ_STEP, self._model_address, self._data_addresses, rows_at.addresses, rows_at.size,
                          self._dof_list, self._frictionloss, self._damping, steps)  # fmt: skip
            self._phase = (self._phase + steps) % self.servo_steps
            self.steps_taken += steps
            n -= steps

    def check_divergence(self) -> np.ndarray:
        """Mark environments MuJoCo reported diverging (it resets such a state by itself); returns `diverged`."""
        for k, data in enumerate(self.datas):
            if not self.diverged[k] and data.warning.number[_DIVERGENCE_ROWS].any():  # one read of every count
                self.diverged[k] = True
        return self.diverged

    def divergence_report(self, env: int) -> str:
        warnings = self.datas[env].warning
        return ", ".join(f"{w.name} x{warnings[w].number}" for w in DIVERGENCE_WARNINGS if warnings[w].number)

    def _update(self) -> None:
        """One servo update: read the joints, step the bank over the interval, hand its output to MuJoCo."""
        model, datas, bank = self.model, self.datas, self.bank
        q, qd, load = self._q, self._qd, self._load
        bank.sync()
        qpos_at, qvel_at, bias_at = self._qpos_at, self._qvel_at, self._bias_at
        read_joints(qpos_at.addresses, qvel_at.addresses, bias_at.addresses, qpos_at.size, qvel_at.size,
                    self._qpos_index, self._dof_index, q, qd, load)  # fmt: skip
        dof_list = self._dof_list
        for k, data in enumerate(datas):  # contacts and limits push on the gears like gravity does
            subtract_constraint_load(load[k], self._constraints[k], dof_list, data.efc_id, data.efc_force, data.ne, data.nf)
        bank.q, bank.qd = q.copy(), qd.copy()  # what effects that push on the joints see
        pushing = bank.pushes_on_joints
        if pushing:
            external = self._external()
            load -= external
        drive = bank.step(self.servo_steps * float(model.opt.timestep), bank.q, bank.qd, load.copy())
        ctrl_at, applied_at = self._ctrl_at, self._applied_at
        write_drive(ctrl_at.addresses, applied_at.addresses, ctrl_at.size, applied_at.size, self._actuator_index,
                    self._dof_index, drive.torque_nm, drive.torque_slope_nm_s_per_rad, bank.qd, drive.damping_nm_s_per_rad,
                    drive.friction_nm, self._damping, self._frictionloss, external if pushing else load, pushing)  # fmt: skip



@jit
def physics_steps(
    mj_step: int, model: int, datas: np.ndarray, rows_at: np.ndarray, nv: int, dofs: np.ndarray, frictionloss: np.ndarray,
    damping: np.ndarray, n: int,
) -> None:  # fmt: skip
    """`n` physics steps of every arm (`mj_step` at that address, on the `MjModel` and each `MjData` at theirs),
    each arm's friction and damping ([n_envs, n_servos]) written into the shared model's `dof_frictionloss` and
    `dof_damping` (at `rows_at`, `nv` long) before its step: one model, each arm's own friction. MuJoCo's
    warnings are counted in each `MjData` as from Python (`check_divergence` reads them); a fatal MuJoCo error
    (`mju_error`, e.g. its arena exhausted) is not turned into a Python exception here as the bindings do."""
    model_frictionloss = numba.carray(float64_pointer(rows_at[0]), nv)
    model_damping = numba.carray(float64_pointer(rows_at[1]), nv)
    for _ in range(n):
        for e in range(datas.size):
            for j in range(dofs.size):
                model_frictionloss[dofs[j]] = frictionloss[e, j]
                model_damping[dofs[j]] = damping[e, j]
            call_pointers(mj_step, model, datas[e])


@jit
def read_joints(
    qpos_at: np.ndarray, qvel_at: np.ndarray, bias_at: np.ndarray, nq: int, nv: int, qpos_index: np.ndarray,
    dof_index: np.ndarray, q: np.ndarray, qd: np.ndarray, load: np.ndarray,
) -> None:  # fmt: skip
    """Every arm's servo joint angles, speeds and bias forces (`batch_arrays.gather` of each), in one call."""
    gather(qpos_at, nq, qpos_index, q)
    gather(qvel_at, nv, dof_index, qd)
    gather(bias_at, nv, dof_index, load)


@jit
def write_drive(
    ctrl_at: np.ndarray, applied_at: np.ndarray, nu: int, nv: int, actuator_index: np.ndarray, dof_index: np.ndarray,
    torque: np.ndarray, slope: np.ndarray, qd: np.ndarray, damping: np.ndarray, friction: np.ndarray,
    damping_out: np.ndarray, friction_out: np.ndarray, external: np.ndarray, pushing: bool,
) -> None:  # fmt: skip
    """A servo update's output handed to every arm, in one call: the held motor torque τ + slope·ω into `ctrl`, the
    gears' damping plus the slope into `damping_out` and the friction budget into `friction_out` (each arm's rows
    of the model, written before its physics steps) and, when effects push on the joints, their torques into
    `qfrc_applied`."""
    for e in range(ctrl_at.size):
        ctrl = numba.carray(float64_pointer(ctrl_at[e]), nu)
        for j in range(actuator_index.shape[1]):
            ctrl[actuator_index[e, j]] = torque[e, j] + slope[e, j] * qd[e, j]
            damping_out[e, j] = damping[e, j] + slope[e, j]
            friction_out[e, j] = friction[e, j]
    if pushing:
        scatter(applied_at, nv, dof_index, external)


@jit
def subtract_constraint_load(
    load: np.ndarray, constraint: np.ndarray, dofs: np.ndarray, efc_id: np.ndarray, efc_force: np.ndarray, ne: int, nf: int
) -> None:  # fmt: skip
    """`load[j] -= qfrc_constraint[dofs[j]] - friction[j]`: what contacts and limits put on each servo's gears, the
    constraint force less its dof friction-loss rows' (MuJoCo orders its rows equality, friction, ...; row r of
    the friction block acts on dof `efc_id[r]`)."""
    for j in range(dofs.size):
        friction, rows = 0.0, 0
        for row in range(ne, ne + nf):
            if efc_id[row] == dofs[j]:
                friction = efc_force[row] if rows == 0 else friction + efc_force[row]
                rows += 1
        load[j] -= constraint[dofs[j]] - friction


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    index = mujoco.mj_name2id(model, kind, name)
    if index < 0:
        raise ValueError(f"the MuJoCo model has no {kind.name.removeprefix('mjOBJ_').lower()} {name!r}")
    return index


def _index(addresses: list[int]) -> slice | np.ndarray:
    """A slice when the addresses are consecutive (cheaper to index with in the physics loop)."""
    if addresses == list(range(addresses[0], addresses[0] + len(addresses))):
        return slice(addresses[0], addresses[0] + len(addresses))
    return np.array(addresses)
