"""The policies that ship in checkpoints/: the ACT base loads with LeRobot's own factory and fits the lift env;
the compared adapters load, are small, and behave as their training recipe says."""

from pathlib import Path

import numpy as np
import pytest
import torch
from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import NormalizationMode
from lerobot.envs.utils import env_to_policy_features, preprocess_observation
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.policies.factory import make_policy, make_pre_post_processors

from lerobot_tear.envs.configs import So101TearLiftEnvConfig
from lerobot_tear.envs.expert import LiftExpert
from lerobot_tear.envs.lift import So101LiftEnv
from lerobot_tear.paths import CHECKPOINTS
from lerobot_tear.tear.modeling_tear import TeARAdapter

ACT_BASE = CHECKPOINTS / "act_lift_base"
ADAPTERS = {  # name -> telemetry_inputs
    "tear_lift_nominal": True,
    "tear_lift_per_channel": True,
    "tear_lift_physical": True,
    "dr_tear_lift": True,
    "tear_lift_no_telemetry": False,
}


def folder_size(path: Path) -> int:
    return sum(file.stat().st_size for file in path.iterdir())


def test_the_act_base_is_a_lerobot_checkpoint_whose_features_are_the_lift_env_s():
    assert {"config.json", "model.safetensors"} <= {path.name for path in ACT_BASE.iterdir()}
    assert folder_size(ACT_BASE) < 3_000_000
    config = PreTrainedConfig.from_pretrained(ACT_BASE)
    config.pretrained_path = ACT_BASE
    env_config = So101TearLiftEnvConfig()
    policy = make_policy(config, env_cfg=env_config)  # LeRobot checks the policy against the env here
    assert isinstance(policy, ACTPolicy)
    features = env_to_policy_features(env_config)
    assert dict(policy.config.input_features) == {key: features[key] for key in policy.config.input_features}
    assert set(policy.config.input_features) == {"observation.state", "observation.environment_state"}
    assert policy.config.output_features["action"].shape == features["action"].shape


def test_the_act_base_normalises_the_cube_pose_it_must_follow():
    """ACT's default mapping has no ENV entry, and LeRobot's normaliser passes an unnamed feature type through
    raw: the first base trained so saw the cube's position (std 1.7 cm) ~60x weaker than the joints and lifted
    4/20 (checkpoints/act_lift_base/README.md). The shipped base's preprocessor puts a cube one standard
    deviation of the placement range off the centre at about ±1."""
    config = PreTrainedConfig.from_pretrained(ACT_BASE)
    config.device = "cpu"
    assert config.normalization_mapping["ENV"] is NormalizationMode.MEAN_STD
    preprocessor, _ = make_pre_post_processors(config, pretrained_path=str(ACT_BASE))
    # Cube centres are uniform over 6 cm in x and in y (docs/lift-task.md): std 0.06/sqrt(12) = 1.73 cm.
    cube = torch.tensor([[0.19 + 0.0173, 0.0 - 0.0173, 0.0125, 1.0, 0.0, 0.0, 0.0]])
    batch = preprocessor({"observation.state": torch.zeros(1, 6), "observation.environment_state": cube})
    np.testing.assert_allclose(batch["observation.environment_state"][0, :2].numpy(), [1.0, -1.0], atol=0.15)


def test_the_act_base_blends_a_new_chunk_every_tick_with_act_s_temporal_ensembling():
    """Executing 10 steps of each 20-step chunk, the same weights lifted 0/8 far cubes (x >= 0.20 m) of
    lerobot-eval's and the evaluation's seeds; ensembled with the ACT paper's weight 0.01, 6/8
    (checkpoints/act_lift_base/README.md). A regression guard on the shipped setting, which LeRobot's ACT
    accepts only with one executed step per chunk."""
    config = PreTrainedConfig.from_pretrained(ACT_BASE)
    assert (config.chunk_size, config.n_action_steps, config.temporal_ensemble_coeff) == (20, 1, 0.01)
    policy = ACTPolicy.from_pretrained(ACT_BASE, config=config)
    assert policy.temporal_ensembler.chunk_size == 20


def test_the_act_base_s_first_action_heads_where_the_expert_s_does():
    """Its processors load from the folder, and on a cube placement it never saw (seed 0; the demonstrations
    use seeds from 100000) its first goal is within a few degrees of the scripted expert's."""
    config = PreTrainedConfig.from_pretrained(ACT_BASE)
    config.device = "cpu"
    policy = ACTPolicy.from_pretrained(ACT_BASE, config=config).eval()
    preprocessor, postprocessor = make_pre_post_processors(config, pretrained_path=str(ACT_BASE))
    env = So101LiftEnv(render_mode=None)
    observation, _ = env.reset(seed=0)
    expert_goal = LiftExpert().act(observation)
    batch = preprocess_observation({key: value[None] for key, value in observation.items()})
    with torch.inference_mode():
        action = postprocessor(policy.select_action(preprocessor(batch)))
    env.close()
    assert action.shape == (1, 6)
    np.testing.assert_allclose(action[0].numpy(), expert_goal, atol=5.0)


@pytest.mark.parametrize("name", ADAPTERS)
def test_each_compared_adapter_is_small_and_passes_nominal_telemetry_through(name):
    path = CHECKPOINTS / name
    assert folder_size(path) < 300_000
    adapter = TeARAdapter.from_pretrained(path, state_dim=12, action_dim=6)
    assert adapter.config.d_model == 32 and adapter.config.telemetry_inputs is ADAPTERS[name]
    state = torch.zeros(1, 12)
    action = torch.tensor([[0.2, -0.2, 0.2, -0.2, 0.2, 0.5]])
    nominal = torch.tensor([30.0, 0.3, 0.96]).expand(1, 6, 3)
    hot = torch.tensor([65.0, 0.3, 0.96]).expand(1, 6, 3)
    with torch.inference_mode():
        cool_out, hot_out = adapter(state, action, nominal), adapter(state, action, hot)
    if ADAPTERS[name]:
        assert torch.equal(cool_out, action)  # the gate is shut on nominal telemetry: bit for bit
        # Heat makes a servo weaker for the same command; the paper's targets invert that by a larger step.
        assert torch.all(hot_out[0, :5].abs() > action[0, :5].abs())
    else:
        assert torch.equal(cool_out, hot_out)  # the telemetry is hidden from it
    assert hot_out[0, 5] == action[0, 5]  # the gripper is passed through
