"""Named poses mean what their names say in the MJCF."""

import mujoco
import numpy as np
import pytest

from lerobot_tear.paths import asset
from lerobot_tear.sim.kinematics import forward_kinematics
from lerobot_tear.sim.poses import POSES, pose

CHAIN = ("shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll")


@pytest.fixture(scope="module")
def scene():
    model = mujoco.MjModel.from_xml_path(str(asset("so101", "scene.xml")))
    return model, mujoco.MjData(model)


def anchors(model, data, q):
    data.qpos[:6] = q
    mujoco.mj_kinematics(model, data)
    points = [data.xanchor[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in CHAIN]
    return np.array([*points, data.site_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "gripperframe")]])


def test_straight_out_holds_every_joint_and_the_tcp_at_shoulder_height(scene):
    heights = anchors(*scene, pose("straight_out"))[:, 2]
    assert np.abs(heights - heights[0]).max() < 0.005


def test_every_pose_is_within_the_joint_ranges(scene):
    model, _ = scene
    for name, q in POSES.items():
        low, high = model.jnt_range[:6].T
        assert np.all((low <= q) & (q <= high)), name


def test_the_home_pose_is_the_scene_keyframe(scene):
    model, _ = scene
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    np.testing.assert_allclose(model.key_qpos[key][:5], pose("home")[:5])


def test_the_working_pose_keeps_the_open_gripper_well_above_the_table(scene):
    position, _ = forward_kinematics(*scene, pose("ready")[:5])
    assert position[2] > 0.15


def test_unknown_pose_names_list_the_known_ones():
    with pytest.raises(ValueError, match="known poses: home, upright, straight_out, ready"):
        pose("flying")


def test_the_load_sweep_pose_holds_the_arm_clear_of_the_table_with_the_thread_at_shoulder_height(scene):
    # The public SO-101 load sweep hangs its weight on a thread 0.186 m (horizontally) ahead of shoulder_lift's axis.
    model, data = scene
    points = anchors(model, data, pose("load_sweep"))
    arm_bodies = set(range(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "base"), model.nbody)) - {
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) for name in ("table", "cube")
    }
    mujoco.mj_forward(model, data)
    touching = [c for c in data.contact[: data.ncon] if {model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]} & arm_bodies]
    assert touching == []
    assert points[1:, 2].min() > 0.10  # elbow, wrist, gripper and TCP at least 10 cm over the table top
    axis = data.xaxis[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "shoulder_lift")]
    forward = np.cross([0.0, 0.0, 1.0], axis)
    ahead = np.abs((points - points[0]) @ (forward / np.linalg.norm(forward)))  # moment arm about the shoulder
    tie_height = np.interp(0.186, ahead[1:], points[1:, 2])  # the chain runs forward from the elbow on
    assert np.all(np.diff(ahead[1:]) > 0)
    assert tie_height == pytest.approx(points[0, 2], abs=0.005)
