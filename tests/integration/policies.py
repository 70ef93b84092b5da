"""Small LeRobot policies and a TeAR adapter, built and saved by the tests with LeRobot's (and TeAR's) own
classes: random weights, no pretrained backbone, nothing downloaded. What the console-script tests deploy."""

from __future__ import annotations

from pathlib import Path

import torch
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.policies.act import ACTConfig, ACTPolicy
from lerobot.policies.diffusion import DiffusionConfig, DiffusionPolicy
from lerobot.policies.factory import make_pre_post_processors
from torch import nn

from lerobot_tear.tear.action_space import GRIPPER_INDEX, STATE_DIM
from lerobot_tear.tear.modeling_tear import TeARAdapter

IMAGE = 64
"""Side of the square camera images the policies see [px]."""
STATE_MEAN = [0.0, -30.0, 20.0, 40.0, 0.0, 30.0]
STATE_STD = [15.0, 15.0, 15.0, 15.0, 20.0, 15.0]


def features(cameras: tuple[str, ...]) -> tuple[dict[str, PolicyFeature], dict[str, PolicyFeature]]:
    inputs = {"observation.state": PolicyFeature(FeatureType.STATE, (6,))}
    inputs |= {
        f"observation.images.{name}": PolicyFeature(FeatureType.VISUAL, (3, IMAGE, IMAGE)) for name in cameras
    }
    return inputs, {"action": PolicyFeature(FeatureType.ACTION, (6,))}


def stats(cameras: tuple[str, ...]) -> dict[str, dict[str, torch.Tensor]]:
    """Normalisation statistics of SO-101 joint positions around the scripted operator's posture."""
    joints = {"mean": torch.tensor(STATE_MEAN), "std": torch.tensor(STATE_STD)}
    joints |= {"min": joints["mean"] - 3 * joints["std"], "max": joints["mean"] + 3 * joints["std"]}
    image = {"mean": torch.full((3, 1, 1), 0.5), "std": torch.full((3, 1, 1), 0.25)}
    image |= {"min": torch.zeros(3, 1, 1), "max": torch.ones(3, 1, 1)}
    return {"observation.state": joints, "action": joints} | {
        f"observation.images.{c}": image for c in cameras
    }


CUBE_STATE = {"mean": torch.tensor([0.0, 0.2, 0.02, 1.0, 0.0, 0.0, 0.0]), "std": torch.full((7,), 0.05)}
"""Statistics of the lift env's cube pose (`observation.environment_state`: centre [m], quaternion)."""


def save_act(
    folder: Path, cameras: tuple[str, ...] = ("front", "wrist"), environment_state: bool = False
) -> Path:
    """A small ACT; with `environment_state` it also reads the lift env's cube pose (7,)."""
    inputs, outputs = features(cameras)
    if environment_state:
        inputs["observation.environment_state"] = PolicyFeature(FeatureType.ENV, (7,))
    config = ACTConfig(
        input_features=inputs, output_features=outputs, device="cpu", pretrained_backbone_weights=None,
        chunk_size=10, n_action_steps=10, dim_model=32, n_heads=2, dim_feedforward=64, n_encoder_layers=1,
        n_decoder_layers=1, use_vae=False,
    )  # fmt: skip
    return _save(ACTPolicy(config), folder, cameras, environment_state)


def save_diffusion(folder: Path, cameras: tuple[str, ...] = ("front",)) -> Path:
    inputs, outputs = features(cameras)
    config = DiffusionConfig(
        input_features=inputs, output_features=outputs, device="cpu", pretrained_backbone_weights=None,
        n_obs_steps=2, horizon=8, n_action_steps=4, drop_n_last_frames=3, down_dims=(16, 32), kernel_size=3,
        n_groups=4, diffusion_step_embed_dim=16, spatial_softmax_num_keypoints=8, use_group_norm=True,
        noise_scheduler_type="DDIM", num_train_timesteps=20, num_inference_steps=2,
    )  # fmt: skip
    return _save(DiffusionPolicy(config), folder, cameras)


def _save(policy, folder: Path, cameras: tuple[str, ...], environment_state: bool = False) -> Path:
    torch.manual_seed(0)
    for parameter in policy.parameters():  # small random weights: actions stay near the statistics' mean
        nn.init.normal_(parameter, std=0.02)
    dataset_stats = stats(cameras) | (
        {"observation.environment_state": CUBE_STATE} if environment_state else {}
    )
    preprocessor, postprocessor = make_pre_post_processors(policy.config, dataset_stats=dataset_stats)
    policy.save_pretrained(folder)
    preprocessor.save_pretrained(folder)
    postprocessor.save_pretrained(folder)
    return folder


def save_adapter(folder: Path) -> Path:
    """A small SO-101 TeAR adapter with random correction heads: it corrects wherever its gate opens."""
    torch.manual_seed(1)
    adapter = TeARAdapter(
        state_dim=STATE_DIM,
        action_dim=6,
        passthrough_indices=(GRIPPER_INDEX,),
        d_model=32,
        n_heads=2,
        ffn_dim=64,
    )
    for head in (adapter.gain_head, adapter.residual_head):
        nn.init.normal_(head.weight)
        nn.init.normal_(head.bias)
    return adapter.save_pretrained(folder)
