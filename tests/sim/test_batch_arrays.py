"""The compiled gather and scatter over every environment's MjData arrays read and write what NumPy indexing does."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from lerobot_tear.paths import asset
from lerobot_tear.sim.batch_arrays import BatchArray


@pytest.fixture(scope="module")
def datas() -> list[mujoco.MjData]:
    model = mujoco.MjModel.from_xml_path(str(asset("so101", "scene.xml")))
    datas = [mujoco.MjData(model) for _ in range(3)]
    for k, data in enumerate(datas):
        data.qpos[:] = np.arange(model.nq) + 100.0 * k
    return datas


def test_gather_reads_the_chosen_elements_of_each_environment(datas):
    qpos = BatchArray([d.qpos for d in datas])
    out = qpos.gather(qpos.index([5, 0, 2]), np.empty((3, 3)))
    np.testing.assert_array_equal(out, [[5, 0, 2], [105, 100, 102], [205, 200, 202]])
    # one row of elements per environment
    rows = qpos.index([[1, 2], [3, 4], [5, 6]])
    np.testing.assert_array_equal(qpos.gather(rows, np.empty((3, 2))), [[1, 2], [103, 104], [205, 206]])


def test_scatter_writes_into_each_environments_own_array(datas):
    ctrl = BatchArray([d.ctrl for d in datas])
    ctrl.scatter(ctrl.index([1, 3]), np.array([[1.5, -2.0], [3.0, 4.0], [5.0, 6.0]]))
    np.testing.assert_array_equal([d.ctrl[[1, 3]] for d in datas], [[1.5, -2.0], [3.0, 4.0], [5.0, 6.0]])
    assert all(d.ctrl[0] == 0.0 for d in datas)


def test_arrays_it_cannot_address_safely_are_refused(datas):
    with pytest.raises(ValueError, match="one size"):
        BatchArray([datas[0].qpos, datas[1].qvel])
    with pytest.raises(ValueError, match="C-contiguous float64"):
        BatchArray([datas[0].xmat[:, 0]])
    with pytest.raises(IndexError, match="outside"):
        BatchArray([d.qpos for d in datas]).index([datas[0].qpos.size])


def test_compiled_physics_steps_step_each_arm_as_mujoco_does_with_its_own_friction_and_damping():
    from lerobot_tear.sim.coupling import MJ_STEP, physics_steps

    model = mujoco.MjModel.from_xml_path(str(asset("so101", "scene.xml")))
    dofs = np.arange(6)
    friction, damping = np.array([[0.0] * 6, [0.3] * 6]), np.array([[0.1] * 6, [2.0] * 6])
    compiled, stepped = ([mujoco.MjData(model) for _ in range(2)] for _ in range(2))
    for data in compiled + stepped:
        data.qpos[:6] = [0.4, -0.3, 0.5, 0.2, -0.1, 0.3]
    rows = BatchArray([model.dof_frictionloss, model.dof_damping])
    addresses = np.array([d._address for d in compiled], dtype=np.intp)
    physics_steps(MJ_STEP, model._address, addresses, rows.addresses, rows.size, dofs, friction, damping, 25)
    for _ in range(25):
        for k, data in enumerate(stepped):
            model.dof_frictionloss[dofs], model.dof_damping[dofs] = friction[k], damping[k]
            mujoco.mj_step(model, data)
    for mine, theirs in zip(compiled, stepped):
        np.testing.assert_array_equal(mine.qpos, theirs.qpos)
        np.testing.assert_array_equal(mine.qvel, theirs.qvel)
    assert not np.array_equal(compiled[0].qpos, compiled[1].qpos)  # each arm had its own friction and damping
