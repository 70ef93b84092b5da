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
